"""What the notebooks call: parameter checks, the preference sweep of a trained run, logs.

The notebooks (``notebooks/0*.ipynb``) stay thin: a ``parameters`` cell of scalars, then one
cell that validates those parameters and calls into the package, then plots. Everything they
need beyond :mod:`e2m2.learn`, :mod:`e2m2.analysis.plots` and :mod:`e2m2.analysis.report`
lives here, so that it is tested and reusable outside Jupyter.

Parameters arrive from papermill as Python values or as strings (``-p x 1e-3``, ``-y``, or a
list written as ``"[64, 64]"``); every check here accepts both and raises
:class:`e2m2.config.ConfigError` (a ``ValueError``) naming the value and what is allowed.

Importing this module does not import torch (:mod:`e2m2.launch.inputs`, which it imports,
silences tqdm's "IProgress not found" warning: progress bars are text in these kernels); only
:func:`sweep_policy` (which loads a policy) does, when it is called. ``03_figures`` therefore
runs without the training stack.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.config import (
    ConfigError,
    RunConfig,
    build_config,
    check_folder_path,
    default_results_dir,
    flat_fields,
    parse_seeds,
)
from e2m2.launch.inputs import (
    boolean_parameter,
    integer_parameter,
    project_path,
    stored_note,
)
from e2m2.runs import (
    REPOSITORY_ROOT,
    IncompleteRunError,
    RunDir,
    reader_copy,
    reader_run,
    set_folder,
)

TRAIN_COMMON_PARAMETERS = ("total_steps", "eval_every", "n_eval_preferences")
"""The knobs ``01_train`` names on its own (None = the profile's default)."""
TRAIN_PARAMETERS = ("env", "method", "seed", "seeds", "profile", "results_dir",
                    *TRAIN_COMMON_PARAMETERS, "overrides")
"""Parameters of ``01_train.ipynb``: the run (or with ``seeds`` a fleet of runs), a few common
knobs, and ``overrides`` for the rest of the config fields (:func:`parse_overrides`)."""
SWEEP_PARAMETERS = ("run_dir", "n_preferences", "episodes_per_preference", "render_steps",
                    "recompute")
"""Parameters of ``02_preference_sweep.ipynb`` (``render_steps``: :func:`render_front_gifs`;
``recompute``: sweep and render a stored run again into the reader's folder)."""
FIGURES_PARAMETERS = ("results_dir",)
"""Parameters of ``03_figures.ipynb``."""


# --- 01_train --------------------------------------------------------------------------------
def parse_overrides(text: Any) -> dict[str, str]:
    """``"batch_size=128; hidden_sizes=[64, 64]"`` -> ``{"batch_size": "128", ...}``.

    Pairs ``field=value`` separated by ``;`` (values may hold commas and spaces); an empty
    string or None is no override. The values stay strings: :func:`e2m2.config.build_config`
    coerces and checks them.

    Raises:
        ConfigError: not a string, a pair without ``=``, an unknown field or one given twice.
    """
    if text is None:
        return {}
    if not isinstance(text, str):
        raise ConfigError(f"overrides={text!r} is not allowed: a string such as "
                          '"batch_size=128; hidden_sizes=[64, 64]"')
    known = flat_fields()
    out: dict[str, str] = {}
    for pair in (p.strip() for p in text.split(";")):
        if not pair:
            continue
        name, sep, value = (part.strip() for part in pair.partition("="))
        if not sep or not name or not value:
            raise ConfigError(f"overrides={text!r} is not allowed: {pair!r} is not "
                              "field=value")
        if name not in known:
            raise ConfigError(f"overrides={text!r} is not allowed: unknown field {name!r}; "
                              f"known: {', '.join(known)}")
        if name in out:
            raise ConfigError(f"overrides={text!r} is not allowed: {name} is given twice")
        out[name] = value
    return out


def train_configs(**parameters: Any) -> list[RunConfig]:
    """The validated configs of ``01_train``'s runs: one run (``seed``), or with ``seeds``
    (``"0 1 2"``, ``"0,1,2"`` or a list; ``""`` / None = just ``seed``) a fleet trained
    together, the other parameters as in :func:`train_config`.

    Raises:
        ConfigError: as :func:`train_config`, or seeds that are not distinct integers in
            [0, 2**31).
    """
    values = dict(parameters)
    seeds = values.pop("seeds", None)
    cfg = train_config(**values)
    if seeds is None or (isinstance(seeds, str) and not seeds.strip()):
        return [cfg]
    return [dataclasses.replace(cfg, seed=s) for s in parse_seeds(seeds, "seeds")]


def train_config(**parameters: Any) -> RunConfig:
    """The validated :class:`RunConfig` of ``01_train``'s parameters.

    ``parameters`` are :data:`TRAIN_PARAMETERS` (``None`` = the profile's default); strings are
    coerced as on the command line; ``overrides`` sets any other config field
    (:func:`parse_overrides`). ``results_dir`` (the set's folder; ``""`` or None:
    ``results/<profile>``) is resolved by :func:`project_path`.

    Raises:
        ConfigError: an unknown parameter, a field set twice, or a value that is not allowed.
    """
    unknown = sorted(set(parameters) - (set(TRAIN_PARAMETERS) - {"seeds"}))
    if unknown:
        raise ConfigError(f"unknown parameter(s) {unknown}; known: {', '.join(TRAIN_PARAMETERS)}")
    values = dict(parameters)
    profile = values.pop("profile", "paper")
    extra = parse_overrides(values.pop("overrides", None))
    twice = sorted(k for k in extra if values.get(k) is not None or k in ("profile",))
    if twice:
        raise ConfigError(f"overrides sets {', '.join(twice)}, which is a parameter of its own: "
                          "give it once")
    values.update(extra)
    # "" or None: the profile's own set folder, results/<profile>
    given = values.get("results_dir")
    values["results_dir"] = os.fspath(project_path(
        default_results_dir(str(profile)) if given is None or given == "" else given,
        "results_dir"))
    check_folder_path("results_dir", values["results_dir"])  # 01 writes its runs there
    return build_config(profile, **values)


def router_figure(cfg: RunConfig, run_dir: str | os.PathLike):
    """``(figure, note)``: each agent's router weights alpha(w) along the simplex for a run
    with experts (E2M2), else ``(None, why there is nothing to draw)``.

    The router sees only w (paper eq. 1), so alpha is read straight from the final policy's
    router (:func:`e2m2.eval.routing.router_weights`, the grid ``04_routing`` reads too) and
    drawn as ``04_routing`` draws it. Imports torch (it loads ``policy.pt``).
    """
    if not cfg.algorithm.spec.has_experts:
        return None, f"{cfg.method} has no router (one multi-head actor): nothing to show."
    run = RunDir(project_path(run_dir))
    if not run.has_policy():
        return None, (f"{run.policy.name} is not in {run.path} (every shipped run has its own: "
                      "restore it with git, or retrain the run here to see its router weights).")
    from e2m2.analysis.plots_routing import plot_routing_weights
    from e2m2.eval.routing import router_weights
    from e2m2.learn.policy import load_policy

    learner, cfg = load_policy(run.path)
    weights = router_weights(learner, cfg=cfg).assign(env=cfg.env, method=cfg.method,
                                                      seed=cfg.seed)
    figure, _ = plot_routing_weights(weights, cfg.env)
    return figure, f"router weights of {cfg.method} seed {cfg.seed} ({run.path})"


def read_training_logs(run_dir: str | os.PathLike) -> tuple[pd.DataFrame, pd.DataFrame]:
    """A run's ``metrics.csv`` and its ``train_log.csv`` in long form (step, name, agent,
    expert, value), as :func:`e2m2.analysis.plots.plot_training_curves` takes them; empty
    frames where not written yet.

    Raises:
        FileNotFoundError: ``run_dir`` is not a run folder (no ``config.json``).
    """
    run = RunDir(run_dir)
    if not run.is_run():
        raise FileNotFoundError(f"{run.config} not found: {run_dir} is not a run folder")
    return run.read_metrics(), run.read_train_log()


# --- 02_preference_sweep ---------------------------------------------------------------------
def check_sweep_parameters(run_dir: Any, n_preferences: Any,
                           episodes_per_preference: Any,
                           render_steps: Any = 0, recompute: Any = False
                           ) -> tuple[Path, int, int]:
    """Validate ``02``'s parameters: a complete run with its policy.pt and two counts (and
    ``render_steps``, an integer >= 0, and ``recompute``, a boolean, checked but not
    returned).

    Returns:
        ``(run_dir, n_preferences, episodes_per_preference)`` as a path and two integers.

    Raises:
        ConfigError: naming the parameter (a missing folder, an unfinished run, a run without
            its final policy, or a count below its minimum).
    """
    n = integer_parameter("n_preferences", n_preferences, 2)
    episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
    integer_parameter("render_steps", render_steps, 0)
    boolean_parameter("recompute", recompute)
    run = RunDir(project_path(run_dir, "run_dir"))
    try:
        run.require_complete(policy=True, what="run_dir")
    except IncompleteRunError as err:
        raise ConfigError(str(err)) from None
    return run.path, n, episodes


def sweep_policy(run_dir: Any, n_preferences: Any = 100, episodes_per_preference: Any = 1,
                 progress: bool = True, recompute: Any = False) -> pd.DataFrame:
    """The sweep of a complete run's final policy: the stored one, or a new one.

    The preferences are the paper's linear sweep (:func:`e2m2.preferences.evaluation_sweep`,
    ``n_preferences`` points from ``[0.01, 0.99]`` to ``[0.99, 0.01]``); each is rolled out
    ``episodes_per_preference`` times deterministically from the run's evaluation seeds, so
    with the run's own ``n_eval_preferences`` the rows equal its final evaluation.

    Reading never writes over a stored result: a run that holds its ``sweep.csv`` (every
    shipped run does) shows that file and says so. A run without one (trained here, before
    its first sweep) is swept and its ``sweep.csv`` written, as ``make reproduce`` needs. With
    ``recompute`` the policy is swept again on this machine into the reader's folder
    (:func:`e2m2.runs.reader_copy`: ``local/<run_dir>/sweep.csv``); the stored file stays.

    Returns:
        The sweep: env, method, seed, step (the policy's training steps), then
        :meth:`e2m2.eval.sweep.SweepResult.to_frame`'s columns (pref_index, ``w_*``,
        ``return_*``, episode_length, terminated).

    Raises:
        ConfigError: see :func:`check_sweep_parameters`, or ``recompute`` not a boolean
            (raised before anything is loaded).
    """
    n = integer_parameter("n_preferences", n_preferences, 2)
    episodes = integer_parameter("episodes_per_preference", episodes_per_preference, 1)
    again = boolean_parameter("recompute", recompute)
    run = RunDir(project_path(run_dir, "run_dir"))
    if run.is_complete() and run.has_sweep() and not again:
        frame = run.read_sweep()
        stored = frame["pref_index"].nunique()
        asked = ("" if stored == n else
                 f" (it has {stored} preferences; n_preferences={n} applies to a new sweep)")
        stored_note(f"sweep{asked}", run.sweep, reader_copy(run.sweep, REPOSITORY_ROOT))
        return frame
    folder, n, episodes = check_sweep_parameters(run_dir, n_preferences, episodes_per_preference)
    from e2m2.learn.policy import sweep_trained_run

    out = reader_run(folder) if again else folder
    frame = sweep_trained_run(folder, n, episodes, progress=progress, out_dir=out)[0]
    print(f"wrote {RunDir(out).sweep}: {len(frame)} preferences")
    return frame


def reproduction_table(run_dir: Any, sweep: pd.DataFrame, recompute: Any = False
                       ) -> pd.DataFrame | None:
    """``02``'s last section: with ``recompute``, ``sweep`` (swept again here into the
    reader's folder) against the run's stored ``sweep.csv``, one row of
    :func:`e2m2.launch.verify.compare_sweeps`; else None, with one line saying how to get it."""
    run = RunDir(project_path(run_dir, "run_dir"))
    if not boolean_parameter("recompute", recompute):
        print("this is the run's stored sweep: recompute=True sweeps it again here and "
              "compares the two (make verify does it for every run of a set)")
        return None
    stored = run.read_sweep()
    if len(stored) != len(sweep):
        print(f"the stored sweep has {len(stored)} preferences and this one {len(sweep)}: "
              "another protocol, nothing to compare")
        return None
    from e2m2.launch.verify import compare_sweeps

    return pd.DataFrame([compare_sweeps(run, stored, sweep)])


# --- 03_figures ------------------------------------------------------------------------------
def check_figures_parameters(results_dir: Any) -> Path:
    """Validate ``03``'s parameters; returns the set's folder (``<results_dir>``) as a path.

    Raises:
        ConfigError: a path that is not a set's folder (:func:`e2m2.runs.set_folder`).
    """
    return set_folder(project_path(results_dir, "results_dir"))


# --- 04_routing and 05_preference_shift: e2m2.launch.routing, e2m2.launch.shift ------------
ROUTING_PARAMETERS = ("results_dir", "env", "n_preferences",
                      "episodes_per_preference", "ablations", "recompute")
"""Parameters of ``04_routing.ipynb`` (:func:`e2m2.launch.routing.routing_analysis`'s)."""
SHIFT_PARAMETERS = ("results_dir", "env", "seed", "shift", "episodes", "recompute")
"""Parameters of ``05_preference_shift.ipynb`` (:func:`e2m2.launch.shift.
run_preference_shift`'s)."""


# --- 02_preference_sweep: GIFs of the front --------------------------------------------------
def render_front_gifs(run_dir: Any, steps: Any = 300, recompute: Any = False
                      ) -> list[dict[str, Any]]:
    """GIFs of ``02``'s run at both ends of the front and its middle, ``steps``
    (``render_steps``) environment steps each (:func:`e2m2.learn.policy.render_trained_front`);
    returns their sidecars, each with ``path`` (the GIF) and a one-line ``caption``.

    Reading never writes over a stored result: where ``<run_dir>/gifs/`` already holds all
    three GIFs with their sidecars, they are shown as they are. Missing ones are rendered
    there; with ``recompute`` they are rendered again into the reader's folder
    (:func:`e2m2.runs.reader_copy`: ``local/<run_dir>/gifs/``).

    Prints one line and returns [] instead of failing where there is nothing to render, so
    the notebook's sweep and front stand: ``steps`` 0, a run of the analytic task, a run
    without its policy.pt, or no headless OpenGL (the line says what to install).

    Raises:
        ConfigError: ``steps`` is not an integer >= 0, ``recompute`` not a boolean, or
            ``run_dir`` is not a complete run.
    """
    n = integer_parameter("render_steps", steps, 0)
    again = boolean_parameter("recompute", recompute)
    if n == 0:
        print("render_steps=0: no GIFs rendered")
        return []
    run = RunDir(project_path(run_dir, "run_dir"))
    try:
        run.require_complete(what="run_dir")
    except IncompleteRunError as err:
        raise ConfigError(str(err)) from None
    from e2m2.envs import get_scenario
    from e2m2.eval.render import FRONT_PREFERENCES, GIF_DIR, gif_stem
    from e2m2.runs import read_config

    env = read_config(run.path)["config"]["env"]
    if get_scenario(env).kind != "mamujoco":
        print(f"{env} is not a MuJoCo robot: no GIFs to render")
        return []
    stored_dir = run.path / GIF_DIR
    stems = [gif_stem(w) for w in FRONT_PREFERENCES]
    if not again and all((stored_dir / f"{stem}.{kind}").is_file()
                         for stem in stems for kind in ("gif", "json")):
        stored_note("GIFs of the front", stored_dir, reader_copy(stored_dir, REPOSITORY_ROOT))
        gifs = [{**json.loads((stored_dir / f"{stem}.json").read_text(encoding="utf-8")),
                 "path": str(stored_dir / f"{stem}.gif")} for stem in stems]
        return _captioned(gifs)
    if not run.has_policy():
        print(f"{run.policy.name} is not in {run.path}: retrain the run here to render it")
        return []
    from e2m2.eval.render import RenderBackendError, backend_problem
    from e2m2.learn.policy import render_trained_front

    problem = backend_problem()
    if problem is not None:
        print(problem)
        return []
    out = reader_copy(stored_dir, REPOSITORY_ROOT) if again else None
    try:
        gifs = render_trained_front(run.path, out_dir=out, steps=n, progress=True)
    except RenderBackendError as err:  # a context that draws nothing: the same one line
        print(err)
        return []
    return _captioned(gifs)


def _captioned(gifs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The front GIFs' sidecars, each with a one-line ``caption``."""
    for gif in gifs:
        returns = ", ".join(f"{k} {v:.4g}" for k, v in gif["returns"].items())
        fell = f", fell at step {gif['steps']}" if gif["terminated"] else ""
        gif["caption"] = (f"w = {gif['preference']}: returns over {gif['steps']} steps "
                          f"{returns}{fell} ({Path(gif['path']).name}, "
                          f"{gif['bytes'] / 1024:.0f} kB)")
    return gifs
