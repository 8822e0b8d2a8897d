"""The preference shift of one seed: E2M2 and MOMA-TD3 on one schedule, side by side.

:func:`run_preference_shift` is the pipeline behind ``notebooks/05_preference_shift.ipynb`` and
``python -m e2m2 preference-shift`` (the same function, so a cluster or a script needs no
papermill): each method's final policy of seed ``seed`` plays deterministic episodes in which
the preference follows a schedule, next to baselines that hold each segment's preference from
the start (:func:`e2m2.learn.policy.shift_trained_run`); each run's ``shift.csv`` and one
figure are written. Reading never writes over a stored result: runs that hold their
``shift.csv`` of this schedule, with the figure, are shown as stored, and ``recompute`` runs
the episodes again into the reader's folder (:func:`e2m2.runs.reader_copy`). torch is imported
only when the episodes run.
"""

from __future__ import annotations

import dataclasses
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
from e2m2.methods import DEFAULT_METHODS
from e2m2.runs import (
    REPOSITORY_ROOT,
    IncompleteRunError,
    RunDir,
    reader_copy,
    reader_run,
    set_folder,
)

SHIFT_METHODS = DEFAULT_METHODS
"""The methods ``05_preference_shift`` compares (``<results_dir>/<env>/<method>/
seed<seed>``), the candidate and its baseline."""
SHIFT_FIGURE = "preference_shift_{env}"
"""The figure's file name (without ``.png`` / ``.pdf``) under ``<results_dir>/
figures/``."""


@dataclasses.dataclass
class PreferenceShiftOutcome:
    """What ``05_preference_shift`` shows: every run's ``shift.csv`` rows, their summary per
    (method, switch), the per-step curves drawn, the figure and the files written."""

    rows: pd.DataFrame
    summary: pd.DataFrame
    steps: pd.DataFrame
    figure: Any
    written: dict[str, Path]


def check_shift_parameters(results_dir: Any, env: Any, seed: Any, shift: Any,
                           episodes: Any) -> tuple[dict[str, Path], Any, int, Path]:
    """Validate ``05``'s parameters before any work.

    Returns:
        ``(runs, schedule, episodes, figure_stem)``: the run folder of each of
        :data:`SHIFT_METHODS` (complete, with its ``policy.pt``), the parsed
        :class:`e2m2.preferences.PreferenceSchedule`, the episode count, and where the figure
        goes (``<results_dir>/figures/preference_shift_<env>``).

    Raises:
        ConfigError: naming the parameter: a path that is not a set's folder, an
            unknown env, a seed or episode count below its minimum, a schedule that does not
            parse or fit the env (:func:`e2m2.eval.shift.parse_shift`), or a method's run that
            is missing, unfinished or without its policy.
    """
    from e2m2.envs import SCENARIOS
    from e2m2.eval.shift import parse_shift
    from e2m2.preferences import PreferenceError

    root = set_folder(project_path(results_dir, "results_dir"))
    if not isinstance(env, str) or env not in SCENARIOS:
        raise ConfigError(f"env={env!r} is not allowed: one of {', '.join(SCENARIOS)}")
    seed = integer_parameter("seed", seed, 0)
    episodes = integer_parameter("episodes", episodes, 1)
    try:
        schedule = parse_shift(shift, env, what="shift")
    except PreferenceError as err:
        raise ConfigError(str(err)) from None
    runs = {}
    for method in SHIFT_METHODS:
        run = RunDir(root / env / method / f"seed{seed}")
        try:
            run.require_complete(policy=True, what="run_dir")
        except IncompleteRunError as err:
            raise ConfigError(f"env={env!r}, seed={seed}: the {method} run is missing: {err}"
                              ) from None
        runs[method] = run.path
    return runs, schedule, episodes, root / "figures" / SHIFT_FIGURE.format(env=env)


def run_preference_shift(results_dir: Any = "results/quick", env: Any = "Ant-2x4",
                         seed: Any = 0,
                         shift: Any = "0.9,0.1@0;0.1,0.9@500", episodes: Any = 1,
                         progress: bool = True, recompute: Any = False
                         ) -> PreferenceShiftOutcome:
    """Evaluate the E2M2 and MOMA-TD3 runs of one seed on a preference schedule, side by side
    (``05_preference_shift``, ``python -m e2m2 preference-shift``).

    Each run's final policy (``policy.pt``) plays ``episodes`` deterministic episodes in which
    the preference follows ``shift`` (:data:`e2m2.preferences.SCHEDULE_SYNTAX`), plus baseline
    episodes that hold each segment's preference from the start
    (:func:`e2m2.learn.policy.shift_trained_run`); each run's ``shift.csv`` is written, and
    the figure
    (:func:`e2m2.analysis.plots_shift.plot_preference_shift`) is saved as PNG and PDF to
    ``<results_dir>/figures/preference_shift_<env>.{png,pdf}``. Imports torch.

    Reading never writes over a stored result: where both runs hold a ``shift.csv`` of this
    schedule and episode count and the figure is there (every shipped set), they are shown
    as they are (``steps`` is then None: the per-step curves are not stored). With
    ``recompute`` the episodes run again on this machine into the reader's folder
    (:func:`e2m2.runs.reader_copy`).

    Raises:
        ConfigError: see :func:`check_shift_parameters` (raised before anything is loaded).
    """
    runs, schedule, episodes, stem = check_shift_parameters(results_dir, env, seed,
                                                            shift, episodes)
    again = boolean_parameter("recompute", recompute)
    from e2m2.analysis.plots import save_figure, stored_image
    from e2m2.analysis.plots_shift import plot_preference_shift
    from e2m2.eval.shift import SETTLE_WINDOW, shift_summary
    from e2m2.learn.policy import shift_trained_run

    png, pdf = (figure_file(stem, fmt) for fmt in ("png", "pdf"))
    if not again and png.is_file() and all(RunDir(f).has_shift() for f in runs.values()):
        rows = pd.concat([RunDir(f).read_shift() for f in runs.values()], ignore_index=True)
        if (set(rows["schedule"]) == {str(schedule)}
                and all(rows.groupby("method")["episode"].nunique() == episodes)):
            stored_note("preference-shift episodes", png.parent.parent,
                         reader_copy(png.parent.parent, REPOSITORY_ROOT))
            return PreferenceShiftOutcome(rows, shift_summary(rows), None, stored_image(png),
                                          {"png": png, "pdf": pdf})
        print(f"the stored shift.csv files are of another schedule or episode count than "
              f"shift={shift!r}, episodes={episodes}: running it into the reader's folder")
        again = True
    if again:
        stem = reader_copy(stem, REPOSITORY_ROOT)
        stem.parent.mkdir(parents=True, exist_ok=True)

    frames, curves = [], []
    for method, folder in runs.items():
        out = reader_run(folder) if again else folder
        frame, result = shift_trained_run(folder, schedule, episodes, progress=progress,
                                          out_dir=out)
        print(f"wrote {RunDir(out).shift}: {len(frame)} (episode, switch) rows")
        frames.append(frame)
        curves.append(result.step_frame().assign(env=env, method=method, seed=seed))
    rows = pd.concat(frames, ignore_index=True)
    steps = pd.concat(curves, ignore_index=True)
    figure, _ = plot_preference_shift(steps, SETTLE_WINDOW)  # the settling comparison's
    written = save_figure(figure, stem)
    print(f"wrote {written['png']} and {written['pdf']}")
    return PreferenceShiftOutcome(rows, shift_summary(rows), steps, figure, written)
