"""What the routers of a set's E2M2 seeds learned: the routing analysis of one env.

:func:`routing_analysis` is the pipeline behind ``notebooks/04_routing.ipynb`` and
``python -m e2m2 routing`` (the same function, so a cluster or a script needs no papermill):
for every complete E2M2 seed of ``<results_dir>/<env>/e2m2/`` it reads the router
weights off the final actor (:func:`e2m2.eval.routing.router_weights`), the router entropy and
expert utilisation of the training log, a collapse diagnostic
(:func:`e2m2.analysis.routing.collapse_diagnostic`) and, with ``ablations``, every expert
ablation (:func:`e2m2.eval.routing.expert_ablations`); it writes the tables and figures of
:func:`routing_files`. Reading never writes over a stored result: a set that holds them is
shown as stored, and ``recompute`` runs it again into the reader's folder
(:func:`e2m2.runs.reader_copy`). torch is imported only when the analysis runs.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.config import ConfigError
from e2m2.launch.inputs import (
    boolean_parameter,
    figure_file,
    integer_parameter,
    project_path,
    stored_note,
)
from e2m2.methods import CANDIDATE
from e2m2.runs import REPOSITORY_ROOT, IncompleteRunError, RunDir, reader_copy, set_folder

ROUTING_METHOD = CANDIDATE
"""The method whose routers are read (``<results_dir>/<env>/e2m2/``): the
candidate, whose actor has experts."""


def _seed_number(path: Path) -> int:
    suffix = path.name[len("seed"):]
    return int(suffix) if suffix.isdigit() else -1


def routing_runs(results_dir: Any, env: Any) -> list[Path]:
    """The complete E2M2 runs with their ``policy.pt`` under
    ``<results_dir>/<env>/e2m2/seed<k>`` (a set's folder), by seed; incomplete ones are skipped with
    one printed line each.

    Raises:
        ConfigError: a path that is not a set's folder (:func:`e2m2.runs.set_folder`), an
            env with no E2M2 runs there (the message lists those that have some), or no
            complete run with its policy.
    """
    root = set_folder(project_path(results_dir, "results_dir"))
    if not isinstance(env, str) or not env or Path(env).name != env or env in (".", ".."):
        raise ConfigError(f"env={env!r} is not allowed: a scenario name such as 'Ant-2x4'")
    folder = root / env / ROUTING_METHOD
    if not folder.is_dir():
        available = sorted(p.parent.name for p in root.glob(f"*/{ROUTING_METHOD}") if p.is_dir())
        raise ConfigError(f"env={env!r} is not allowed: {root} holds no {ROUTING_METHOD} runs of "
                          f"{env} (no {folder}); envs with {ROUTING_METHOD} runs there: "
                          f"{', '.join(available) or 'none'}")
    runs = []
    for seed_dir in sorted((p for p in folder.glob("seed*") if p.is_dir()), key=_seed_number):
        try:
            RunDir(seed_dir).require_complete(policy=True, what="run")
        except IncompleteRunError as err:
            print(f"skipping {err}")
            continue
        runs.append(seed_dir)
    if not runs:
        raise ConfigError(f"env={env!r} is not allowed: {folder} holds no complete "
                          f"{ROUTING_METHOD} run with its policy.pt (train one first, e.g. "
                          f"`make reproduce RESULTS={results_dir}`)")
    return runs


@dataclasses.dataclass
class RoutingAnalysis:
    """What :func:`routing_analysis` computed and wrote (its tables are stacked over seeds, with
    ``env``, ``method`` and ``seed`` columns)."""

    weights: pd.DataFrame
    """:func:`e2m2.eval.routing.router_weights` of every seed."""
    curves: pd.DataFrame
    """:func:`e2m2.analysis.routing.routing_training_curves` (mean over seeds)."""
    diagnostic: Any
    """:func:`e2m2.analysis.routing.collapse_diagnostic` (dead experts, frozen agents,
    dominant expert per preference and its segments)."""
    ablations: pd.DataFrame | None
    """:func:`e2m2.eval.routing.expert_ablations` of every seed (None when not asked)."""
    written: dict[str, Path]
    """Every file written: ``weights_csv``, ``ablations_csv``, ``<figure>_png`` /
    ``<figure>_pdf`` for ``weights``, ``training`` and ``ablations``."""


def routing_files(results_dir: str | os.PathLike, env: str) -> dict[str, Path]:
    """Where :func:`routing_analysis` writes: ``<results_dir>/routing_<env>_weights.csv``,
    ``routing_<env>_ablations.csv`` and ``figures/routing_<env>_{weights,training,ablations}``
    (figure stems, ``.png`` and ``.pdf`` added when saved)."""
    from e2m2.analysis.report import FIGURES_DIR

    base = Path(results_dir)
    files = {f"{table}_csv": base / f"routing_{env}_{table}.csv"
             for table in ("weights", "ablations")}
    files.update({f"{figure}_figure": base / FIGURES_DIR / f"routing_{env}_{figure}"
                  for figure in ("weights", "training", "ablations")})
    return files


def _write_table(path: Path, frame: pd.DataFrame) -> None:
    from e2m2.io import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, frame.to_csv(index=False, lineterminator="\n"))


def routing_analysis(results_dir: Any = "results/quick", env: Any = "Ant-2x4",
                     n_preferences: Any = 21, episodes_per_preference: Any = 1,
                     ablations: Any = True, progress: bool = True,
                     recompute: Any = False) -> RoutingAnalysis:
    """What the routers of every E2M2 seed of one env learned (``04_routing``,
    ``python -m e2m2 routing``).

    Checks the parameters first (nothing is loaded before they pass), then for every complete
    seed of ``<results_dir>/<env>/e2m2/`` (:func:`routing_runs`): its router weights
    on :data:`e2m2.eval.routing.ROUTER_GRID_POINTS` points of the simplex, its training log's
    router entropy and expert utilisation, and (with ``ablations``) every expert ablation
    over ``n_preferences`` preferences of the linear sweep, ``episodes_per_preference``
    episodes each
    (:func:`e2m2.eval.routing.expert_ablations`). Writes the tables and figures of
    :func:`routing_files` (PNG and PDF) and returns them with the collapse diagnostic.

    Reading never writes over a stored result: where the tables and figures are already
    there (every shipped set), they are read and shown as they are (the diagnostic and the
    training curves computed from them and the logs). With ``recompute`` the analysis runs
    again on this machine into the reader's folder (:func:`e2m2.runs.reader_copy`).

    Raises:
        ConfigError: naming the parameter that is not allowed.
    """
    n = integer_parameter("n_preferences", n_preferences, 2)
    episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
    ablate = boolean_parameter("ablations", ablations)
    again = boolean_parameter("recompute", recompute)
    runs = routing_runs(results_dir, env)
    root = project_path(results_dir, "results_dir")
    files = routing_files(root, env)
    tables = ["weights_csv", *(["ablations_csv"] if ablate else [])]
    figures = ["weights", *(["ablations"] if ablate else [])]
    if not again and all(files[t].is_file() for t in tables) and all(
            figure_file(files[f"{f}_figure"], "png").is_file() for f in figures):
        return _stored_routing(runs, files, ablate, reader_copy(root, REPOSITORY_ROOT))
    if again:
        files = routing_files(reader_copy(root, REPOSITORY_ROOT), env)

    from e2m2.analysis import plots, plots_routing
    from e2m2.analysis.routing import collapse_diagnostic, routing_training_curves
    from e2m2.eval.routing import ROUTER_GRID_POINTS, expert_ablations, router_weights
    from e2m2.learn.policy import load_policy

    weights, logs, ablated = [], [], []
    for run_dir in runs:
        learner, cfg = load_policy(run_dir)
        key = {"env": cfg.env, "method": cfg.method, "seed": cfg.seed}
        frame = router_weights(learner, ROUTER_GRID_POINTS, cfg=cfg)
        weights.append(frame.assign(**key)[[*key, *frame.columns]])
        log = RunDir(run_dir).read_train_log()
        logs.append(log.assign(**key))
        if ablate:
            frame = expert_ablations(learner, cfg, n, episodes, progress=progress)
            ablated.append(frame.assign(**key)[[*key, *frame.columns]])
    weights_frame = pd.concat(weights, ignore_index=True)
    curves = routing_training_curves(pd.concat(logs, ignore_index=True))
    diagnostic = collapse_diagnostic(weights_frame)
    ablations_frame = pd.concat(ablated, ignore_index=True) if ablated else None

    written: dict[str, Path] = {}
    _write_table(files["weights_csv"], weights_frame)
    written["weights_csv"] = files["weights_csv"]
    figures = [("weights", plots_routing.plot_routing_weights(weights_frame, env)[0])]
    if not curves.empty:
        figures.append(("training", plots_routing.plot_routing_training(curves, env)[0]))
    if ablations_frame is not None:
        _write_table(files["ablations_csv"], ablations_frame)
        written["ablations_csv"] = files["ablations_csv"]
        figures.append(("ablations", plots_routing.plot_expert_ablations(ablations_frame, env)[0]))
    for name, figure in figures:
        stem = files[f"{name}_figure"]
        stem.parent.mkdir(parents=True, exist_ok=True)
        for fmt, path in plots.save_figure(figure, stem).items():
            written[f"{name}_{fmt}"] = path
    seeds = ", ".join(str(_seed_number(p)) for p in runs)
    print(f"{env}: {len(runs)} E2M2 seed(s) ({seeds}); wrote {len(written)} files under "
          f"{files['weights_csv'].parent}")
    return RoutingAnalysis(weights_frame, curves, diagnostic, ablations_frame, written)


def _stored_routing(runs: list[Path], files: dict[str, Path], ablate: bool,
                    again: Path) -> RoutingAnalysis:
    """:func:`routing_analysis` of a set that holds its tables and figures: read, not run."""
    from e2m2.analysis.routing import collapse_diagnostic, routing_training_curves

    weights = pd.read_csv(files["weights_csv"])
    logs = []
    for run_dir in runs:
        run = RunDir(run_dir)
        logs.append(run.read_train_log().assign(**run.run_key()))
    written = {"weights_csv": files["weights_csv"]}
    ablations = None
    if ablate:
        ablations = pd.read_csv(files["ablations_csv"])
        written["ablations_csv"] = files["ablations_csv"]
    for name in ("weights", "training", "ablations"):
        for fmt in ("png", "pdf"):
            path = figure_file(files[f"{name}_figure"], fmt)
            if path.is_file() and (name != "ablations" or ablate):
                written[f"{name}_{fmt}"] = path
    stored_note("routing analysis", files["weights_csv"].parent, again)
    return RoutingAnalysis(weights, routing_training_curves(pd.concat(logs, ignore_index=True)),
                           collapse_diagnostic(weights), ablations, written)
