"""The run-folder layer: every file of a run, its schema, writing, reading and completeness.

One run lives in ``results/<profile>/<env>/<method>/seed<k>/``::

    config.json      {"config": ..., "provenance": ..., <extra>..., "started_at": ...}
    metrics.csv      one row per evaluation: env, method, seed, step, hypervolume, eum,
                     cardinality, sparsity, wall_time_s
    evaluations.csv  one row per (evaluation, preference): env, method, seed, step,
                     pref_index, w_<objective>..., return_<objective>..., episode_length,
                     terminated
    train_log.csv    training statistics in long form: step, name, agent, expert, value
    episodes.csv     one row per finished training episode
    sweep.csv        the final policy's preference sweep (columns of evaluations.csv)
    policy.pt        the final actor (of a run trained here; never shipped with results)
    checkpoint/      what resuming needs (removed when the run completes)
    run.json         written last, when the run is complete (the Make target)

:class:`RunDir` is the one place that knows these names; every other module goes through it.
Every file is replaced atomically (:mod:`e2m2.io`), so a process killed at any moment leaves
either the old or the new file, never a truncated one. The CSV files are plain:
``pd.read_csv(path)`` with no options reads them back. Statistics over runs are in
:mod:`e2m2.analysis.stats`.

This module never imports torch; callers add torch threads / GPU to the provenance themselves.
"""

from __future__ import annotations

import json
import numbers
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from e2m2.config import PROFILES, ConfigError
from e2m2.io import atomic_write_json, atomic_write_text, now, provenance

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
EVALUATIONS_FILE = "evaluations.csv"
RUN_FILE = "run.json"
SWEEP_FILE = "sweep.csv"
"""The final policy's preference sweep (same columns as evaluations.csv)."""
POLICY_FILE = "policy.pt"
"""The final actor of a run trained here (never shipped with results)."""

RUN_KEY = ("env", "method", "seed")
"""Columns that identify a run (one run folder holds one value of each)."""
METRIC_NAMES = ("hypervolume", "eum", "cardinality", "sparsity")
"""The sweep metrics of :func:`e2m2.metrics.sweep_metrics`."""
METRICS_COLUMNS = (*RUN_KEY, "step", *METRIC_NAMES, "wall_time_s")
"""Required columns of ``metrics.csv``, in file order (extra columns follow them)."""
EVALUATION_KEY_COLUMNS = (*RUN_KEY, "step", "pref_index")
"""Leading columns of ``evaluations.csv``; then ``w_*``, ``return_*`` and the tail columns."""
EVALUATION_TAIL_COLUMNS = ("episode_length", "terminated")
"""Required columns of ``evaluations.csv`` after the per-objective ones."""


TRAIN_LOG_FILE = "train_log.csv"
"""Training statistics in long form: one row per (step, name, agent, expert)."""
TRAIN_LOG_COLUMNS = ("step", "name", "agent", "expert", "value")
"""Columns of ``train_log.csv``: ``agent`` / ``expert`` are empty for team-wide statistics
(losses, gradient norms) and set for per-agent ones (router entropy, expert utilisation)."""
EPISODES_FILE = "episodes.csv"
"""Training episodes: step at the end, length, terminated, ``w_*`` and ``return_*``."""
CHECKPOINT_DIR = "checkpoint"
"""Folder of what resuming needs (removed when the run completes)."""
CHECKPOINT_MANIFEST = "manifest.json"
"""The checkpoint folder's index (:mod:`e2m2.learn.checkpoint`): each kept checkpoint's
file, step, size and SHA-256, newest first."""
_CHECKPOINT_SLOT = re.compile(r"step-(\d+)\.pt")


def checkpoint_name(step: int) -> str:
    """``step-<step>.pt``: the file of the checkpoint taken at ``step``."""
    return f"step-{int(step):010d}.pt"


def checkpoint_step(name: str) -> int | None:
    """The step of a checkpoint file name, or None for any other name."""
    match = _CHECKPOINT_SLOT.fullmatch(name)
    return int(match[1]) if match else None
LOCK_FILE = ".lock"
"""The ``flock`` of the process writing the run."""
OUTPUT_FILES = (METRICS_FILE, EVALUATIONS_FILE, TRAIN_LOG_FILE, EPISODES_FILE, SWEEP_FILE,
                POLICY_FILE)
"""Files a training writes; a fresh start removes stale ones of an abandoned attempt."""


class IncompleteRunError(FileNotFoundError):
    """A run folder lacks what the caller needs (``run.json``, ``policy.pt``, ...)."""


# --- objective columns -----------------------------------------------------------------------
def preference_column(objective: str) -> str:
    """``w_<objective>``: the preference weight of ``objective`` in a results file."""
    return f"w_{objective}"


def return_column(objective: str) -> str:
    """``return_<objective>``: the undiscounted episode return of ``objective``."""
    return f"return_{objective}"


def objective_columns(objectives: Sequence[str], preferences: Any, returns: Any
                      ) -> dict[str, Any]:
    """``{w_<o>: preferences[:, k]..., return_<o>: returns[:, k]...}`` in file order."""
    prefs, rets = np.asarray(preferences), np.asarray(returns)
    out: dict[str, Any] = {preference_column(o): prefs[..., k] for k, o in enumerate(objectives)}
    out.update({return_column(o): rets[..., k] for k, o in enumerate(objectives)})
    return out


def objectives_of(frame: pd.DataFrame) -> list[str]:
    """The objective names of a results frame, from its ``w_*`` / ``return_*`` columns.

    Raises ValueError unless there is one ``w_<o>`` and one ``return_<o>`` per objective, in
    the same order.
    """
    weights = [c[len("w_"):] for c in frame.columns if c.startswith("w_")]
    returns = [c[len("return_"):] for c in frame.columns if c.startswith("return_")]
    if not weights or weights != returns:
        raise ValueError(f"results rows need one w_<objective> and one return_<objective> "
                         f"column per objective, in the same order; got columns "
                         f"{list(frame.columns)}")
    return weights


def _write_csv(path: Path, frame: pd.DataFrame) -> None:
    atomic_write_text(path, frame.to_csv(index=False, lineterminator="\n"))


# --- writing a run ---------------------------------------------------------------------------
def write_config(run_dir: str | os.PathLike, config: Mapping[str, Any],
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Write ``config.json`` = ``{"config": config, "provenance": ..., **extra, "started_at"}``.

    ``config`` is the resolved configuration as plain JSON (e.g. ``RunConfig.to_dict()``).
    ``extra`` adds top-level keys (e.g. ``{"torch": {"threads": 1}}``); it may not reuse
    ``config``, ``provenance`` or ``started_at``. Calling it again (on resume) replaces the
    file, so ``started_at`` is then the time of that call. Returns the written document.
    """
    extra = dict(extra or {})
    clash = sorted({"config", "provenance", "started_at"} & set(extra))
    if clash:
        raise ValueError(f"extra keys {clash} are not allowed: config.json sets them itself")
    document = {"config": dict(config), "provenance": provenance(), **extra,
                "started_at": now()}
    atomic_write_json(Path(run_dir) / CONFIG_FILE, document)
    return document


def evaluation_frame(*, env: str, method: str, seed: int, step: int,
                     objectives: Sequence[str], preferences: Any, returns: Any,
                     episode_lengths: Any, terminated: Any) -> pd.DataFrame:
    """Build the ``evaluations.csv`` rows of one sweep in the file's column order.

    Args:
        objectives: the scenario's objective names (Ant: ``("speed", "efficiency")``); they
            name the ``w_<objective>`` and ``return_<objective>`` columns.
        preferences, returns: arrays ``(n, d)``; row ``i`` becomes ``pref_index = i``.
        episode_lengths: ``(n,)`` (mean over episodes when there are several per preference).
        terminated: ``(n,)``: whether the episode ended by termination rather than the time
            limit (a fraction when there are several episodes per preference).
    """
    names = list(objectives)
    prefs = np.asarray(preferences, dtype=np.float64)
    rets = np.asarray(returns, dtype=np.float64)
    n = prefs.shape[0] if prefs.ndim == 2 else -1
    if prefs.shape != (n, len(names)) or rets.shape != prefs.shape:
        raise ValueError(f"preferences {prefs.shape} and returns {rets.shape} must both have "
                         f"shape (n, {len(names)}) for objectives {names}")
    lengths, ended = np.asarray(episode_lengths), np.asarray(terminated)
    if lengths.shape != (n,) or ended.shape != (n,):
        raise ValueError(f"episode_lengths {lengths.shape} and terminated {ended.shape} must "
                         f"have shape ({n},)")
    columns: dict[str, Any] = {"env": [env] * n, "method": [method] * n, "seed": [seed] * n,
                               "step": [step] * n, "pref_index": np.arange(n)}
    columns.update(objective_columns(names, prefs, rets))
    columns.update({"episode_length": lengths, "terminated": ended})
    return pd.DataFrame(columns)


def record_sweep(run_dir: str | os.PathLike, sweep: Any, *, env: str, method: str, seed: int,
                 step: int, reference_point: Sequence[float], wall_time_s: float
                 ) -> dict[str, Any]:
    """Score one evaluation sweep and append it to the run's files; returns the metrics row.

    ``sweep`` is an :class:`e2m2.eval.sweep.SweepResult` (returns, preferences, episode
    lengths and terminations per preference; the episode means are recorded).
    """
    from e2m2.metrics import sweep_metrics

    row = {"env": env, "method": method, "seed": seed, "step": step,
           **sweep_metrics(sweep.returns, sweep.preferences, reference_point),
           "wall_time_s": wall_time_s}
    frame = evaluation_frame(
        env=env, method=method, seed=seed, step=step, objectives=sweep.objective_names,
        preferences=sweep.preferences, returns=sweep.returns,
        episode_lengths=sweep.episode_lengths.mean(axis=1),
        terminated=sweep.terminated.mean(axis=1))
    append_evaluation(run_dir, row, frame)
    return row


def _objective_columns(frame: pd.DataFrame) -> tuple[list[str], list[str]]:
    names = objectives_of(frame)
    return [preference_column(o) for o in names], [return_column(o) for o in names]


def _ordered(columns: Iterable[str], leading: Sequence[str]) -> list[str]:
    columns = list(columns)
    return [*leading, *(c for c in columns if c not in leading)]


def _same_run(frame: pd.DataFrame, key: Mapping[str, Any], where: str) -> None:
    """Every row of ``frame`` belongs to the run ``key`` (a run folder holds one run)."""
    for col in RUN_KEY:
        wrong = frame[col] != key[col]
        if wrong.any():
            raise ValueError(f"{where} has {col}={frame.loc[wrong, col].iloc[0]!r}, but this "
                             f"run is {key['env']}/{key['method']}/seed{key['seed']}")


def _replace_step(path: Path, new: pd.DataFrame, key: Mapping[str, Any],
                  sort_by: Sequence[str]) -> None:
    """Write ``path`` = its rows of other steps + ``new`` (re-evaluating a step replaces it)."""
    if path.is_file():
        old = pd.read_csv(path)
        _same_run(old, key, str(path))
        old = old[old["step"] != key["step"]]
        columns = [*old.columns, *(c for c in new.columns if c not in old.columns)]
        frames = [f for f in (old, new) if not f.empty]
        combined = pd.concat(frames, ignore_index=True) if len(frames) > 1 else new
        combined = combined.reindex(columns=columns)
    else:
        combined = new
    _write_csv(path, combined.sort_values(list(sort_by), kind="stable"))


def append_evaluation(run_dir: str | os.PathLike, metrics_row: Mapping[str, Any],
                      evaluation_rows: pd.DataFrame) -> None:
    """Record one evaluation: a row of ``metrics.csv`` and its rows of ``evaluations.csv``.

    Rows already stored for the same ``step`` are replaced, so re-evaluating a step after a
    resume is idempotent; rows of other steps are kept. Each file is rewritten atomically
    (:func:`atomic_write_text`), ``evaluations.csv`` first: a ``metrics.csv`` row thus implies
    that its evaluation rows exist, and a process killed between the two writes leaves a step
    that the resumed run re-evaluates and replaces. One process writes a run folder (there is
    no lock).

    Args:
        metrics_row: the :data:`METRICS_COLUMNS` (extra keys become extra columns).
        evaluation_rows: one row per preference with env, method, seed, step, pref_index,
            ``w_<objective>...``, ``return_<objective>...``, episode_length, terminated (see
            :func:`evaluation_frame`); env/method/seed/step must equal ``metrics_row``'s.

    Raises:
        ValueError: on a missing column, rows of another run or step, or a repeated
            pref_index.
    """
    run_dir = Path(run_dir)
    row = dict(metrics_row)
    missing = [c for c in METRICS_COLUMNS if c not in row]
    if missing:
        raise ValueError(f"metrics_row lacks {missing}; required: {list(METRICS_COLUMNS)}")
    step = row["step"]
    if not isinstance(step, numbers.Integral) or isinstance(step, bool) or step < 0:
        raise ValueError(f"metrics_row step={step!r} is not allowed: an integer >= 0")
    if not isinstance(evaluation_rows, pd.DataFrame) or evaluation_rows.empty:
        raise ValueError("evaluation_rows must be a non-empty DataFrame, one row per preference")
    missing = [c for c in (*EVALUATION_KEY_COLUMNS, *EVALUATION_TAIL_COLUMNS)
               if c not in evaluation_rows.columns]
    if missing:
        raise ValueError(f"evaluation_rows lack columns {missing}")
    weights, returns = _objective_columns(evaluation_rows)
    _same_run(evaluation_rows, row, "evaluation_rows")
    if (evaluation_rows["step"] != step).any():
        raise ValueError(f"evaluation_rows hold step(s) {sorted(set(evaluation_rows['step']))}"
                         f", but metrics_row is step {step}")
    if evaluation_rows["pref_index"].duplicated().any():
        raise ValueError("evaluation_rows repeat a pref_index; one row per preference")

    leading = [*EVALUATION_KEY_COLUMNS, *weights, *returns, *EVALUATION_TAIL_COLUMNS]
    evaluations = evaluation_rows[_ordered(evaluation_rows.columns, leading)]
    metrics = pd.DataFrame([row], columns=_ordered(row, METRICS_COLUMNS))
    _replace_step(run_dir / EVALUATIONS_FILE, evaluations, row, ("step", "pref_index"))
    _replace_step(run_dir / METRICS_FILE, metrics, row, ("step",))


def write_run_json(run_dir: str | os.PathLike, info: Mapping[str, Any]) -> None:
    """Write ``run.json`` (``info`` + ``completed_at``): the run is complete. Call it last."""
    document = dict(info)
    document.setdefault("completed_at", now())
    atomic_write_json(Path(run_dir) / RUN_FILE, document)


def is_complete(run_dir: str | os.PathLike) -> bool:
    """True when ``run.json`` exists and is a JSON object (it is written atomically, last)."""
    try:
        with open(Path(run_dir) / RUN_FILE, encoding="utf-8") as handle:
            return isinstance(json.load(handle), dict)
    except (OSError, ValueError):
        return False


# --- reading ---------------------------------------------------------------------------------
def _read_csv(path: Path, columns: Sequence[str]) -> pd.DataFrame:
    return pd.read_csv(path) if path.is_file() else pd.DataFrame(columns=list(columns))


def read_config(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The whole ``config.json`` document of a run folder (the configuration is its
    ``"config"``, next to ``provenance`` and ``started_at``).

    Raises:
        FileNotFoundError: when ``config.json`` is missing (not a run folder).
    """
    run_dir = Path(run_dir)
    config_path = run_dir / CONFIG_FILE
    if not config_path.is_file():
        raise FileNotFoundError(f"{config_path} not found: {run_dir} is not a run folder")
    with open(config_path, encoding="utf-8") as handle:
        return json.load(handle)


def read_run(run_dir: str | os.PathLike) -> tuple[dict[str, Any], pd.DataFrame, pd.DataFrame]:
    """Read one run folder.

    Returns:
        ``(document, metrics, evaluations)``: ``document`` is the whole of ``config.json``
        (:func:`read_config`); the two frames are empty (with the required columns) before the
        first evaluation.

    Raises:
        FileNotFoundError: when ``config.json`` is missing (not a run folder).
    """
    run_dir = Path(run_dir)
    document = read_config(run_dir)
    metrics = _read_csv(run_dir / METRICS_FILE, METRICS_COLUMNS)
    evaluations = _read_csv(run_dir / EVALUATIONS_FILE,
                            (*EVALUATION_KEY_COLUMNS, *EVALUATION_TAIL_COLUMNS))
    return document, metrics, evaluations


def load_results(results_dir: str | os.PathLike,
                 complete_only: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """All runs under ``results_dir`` (any depth) as two tidy frames: metrics, evaluations.

    Every folder holding a ``metrics.csv`` is a run; its ``evaluations.csv`` is read when
    present. Both frames get a ``run_dir`` column (the folder, as a path usable with
    :func:`read_run`). Pass one profile's folder (``results/<profile>``) so that runs of
    different profiles are not mixed (:func:`e2m2.analysis.stats.aggregate` rejects such
    mixtures).

    Args:
        complete_only: keep only runs whose ``run.json`` exists (finished runs).
    """
    root = Path(results_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"results folder {root} not found")
    metric_frames, evaluation_frames = [], []
    for metrics_path in sorted(root.rglob(METRICS_FILE)):
        run_dir = metrics_path.parent
        if complete_only and not is_complete(run_dir):
            continue
        metric_frames.append(pd.read_csv(metrics_path).assign(run_dir=str(run_dir)))
        if (run_dir / EVALUATIONS_FILE).is_file():
            evaluations = pd.read_csv(run_dir / EVALUATIONS_FILE)
            evaluation_frames.append(evaluations.assign(run_dir=str(run_dir)))
    metrics = (pd.concat(metric_frames, ignore_index=True) if metric_frames else
               pd.DataFrame(columns=[*METRICS_COLUMNS, "run_dir"]))
    evaluations = (pd.concat(evaluation_frames, ignore_index=True) if evaluation_frames else
                   pd.DataFrame(columns=[*EVALUATION_KEY_COLUMNS, *EVALUATION_TAIL_COLUMNS,
                                         "run_dir"]))
    return metrics, evaluations


# --- a profile's folder ----------------------------------------------------------------------
def check_profile(profile: Any) -> str:
    """``profile`` when it is one of :data:`e2m2.config.PROFILES`; a ConfigError otherwise."""
    if not isinstance(profile, str) or profile not in PROFILES:
        raise ConfigError(f"profile={profile!r} is not allowed: one of {', '.join(PROFILES)}")
    return profile


def profile_dir(results_dir: str | os.PathLike, profile: Any) -> Path:
    """``<results_dir>/<profile>``: the runs of one profile (the folder :func:`load_results`
    reads for the figures).

    Raises:
        ConfigError: an unknown profile, or no such folder (nothing was trained there yet).
    """
    root = Path(results_dir) / check_profile(profile)
    if not root.is_dir():
        raise ConfigError(f"results_dir={os.fspath(results_dir)!r} is not allowed: {root} does "
                          "not exist (train some runs first, e.g. `make reproduce "
                          f"PROFILE={profile}`)")
    return root


# --- one run folder ---------------------------------------------------------------------------
class RunDir:
    """One run folder: every file name, its reading and writing, and completeness.

    The only place that knows the names of a run's files; training, evaluation, the command
    line, the notebooks, the plan and the figures all go through it::

        run = RunDir("results/quick/Ant-2x4/e2m2/seed0")
        run.is_complete(); run.metrics; run.read_metrics(); run.record_sweep(...)
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def __fspath__(self) -> str:
        return os.fspath(self.path)

    # --- file names ---
    config = property(lambda self: self.path / CONFIG_FILE, doc="``config.json``")
    metrics = property(lambda self: self.path / METRICS_FILE, doc="``metrics.csv``")
    evaluations = property(lambda self: self.path / EVALUATIONS_FILE, doc="``evaluations.csv``")
    train_log = property(lambda self: self.path / TRAIN_LOG_FILE, doc="``train_log.csv``")
    episodes = property(lambda self: self.path / EPISODES_FILE, doc="``episodes.csv``")
    sweep = property(lambda self: self.path / SWEEP_FILE, doc="``sweep.csv``")
    policy = property(lambda self: self.path / POLICY_FILE, doc="``policy.pt``")
    run_json = property(lambda self: self.path / RUN_FILE, doc="``run.json``")
    checkpoint_dir = property(lambda self: self.path / CHECKPOINT_DIR, doc="``checkpoint/``")
    lock = property(lambda self: self.path / LOCK_FILE, doc="``.lock``")

    # --- state ---
    def is_run(self) -> bool:
        """True when ``config.json`` exists (a training or evaluation started here)."""
        return self.config.is_file()

    def is_complete(self) -> bool:
        """True when ``run.json`` exists and is a JSON object (written atomically, last)."""
        return is_complete(self.path)

    def has_policy(self) -> bool:
        """True when the final actor (``policy.pt``) is here (trained locally, or shipped)."""
        return self.policy.is_file()

    def has_sweep(self) -> bool:
        """True when the final policy's sweep (``sweep.csv``) is here."""
        return self.sweep.is_file()

    def has_checkpoint(self) -> bool:
        """True when ``checkpoint/`` holds a checkpoint, usable or not (a manifest or a
        ``step-<k>.pt`` file): training resumes from it, or stops naming what is damaged."""
        folder = self.checkpoint_dir
        return (folder / CHECKPOINT_MANIFEST).is_file() or any(
            checkpoint_step(p.name) is not None for p in folder.glob("step-*.pt"))

    def checkpoint_files(self) -> list[Path]:
        """The checkpoint files present, newest (largest step) first."""
        found = [(checkpoint_step(p.name), p) for p in self.checkpoint_dir.glob("step-*.pt")]
        return [p for step, p in sorted((x for x in found if x[0] is not None), reverse=True)]

    def require_complete(self, *, policy: bool = False, what: str = "run_dir") -> None:
        """Raise :class:`IncompleteRunError` unless this is a complete run folder and, with
        ``policy``, one whose final policy is present (a run trained here).

        The message names the folder as the caller's parameter ``what`` (``run_dir`` in a
        notebook, ``--run-dir`` on the command line): ``"<what>='<path>' is not a complete
        run: <why>"`` (``"... complete, locally trained run ..."`` with ``policy``).
        """
        kind = "a complete, locally trained run" if policy else "a complete run"
        head = f"{what}={str(self.path)!r} is not {kind}"
        if not self.path.is_dir():
            raise IncompleteRunError(f"{head}: no such folder")
        if not self.is_run():
            raise IncompleteRunError(f"{head}: not a run folder (no {CONFIG_FILE}); expected "
                                     "<results_dir>/<profile>/<env>/<method>/seed<k>")
        if not self.is_complete():
            raise IncompleteRunError(f"{head}: it has no {RUN_FILE} (its training is not "
                                     "finished; finish it first)")
        if policy and not self.has_policy():
            raise IncompleteRunError(f"{head}: it has no {POLICY_FILE} (policies are not "
                                     "shipped with results; retrain the run here to get one)")

    def clear_outputs(self) -> None:
        """Remove the output files of an earlier, abandoned attempt (a fresh start)."""
        for name in OUTPUT_FILES:
            (self.path / name).unlink(missing_ok=True)

    # --- writing ---
    def write_config(self, config: Mapping[str, Any],
                     extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """:func:`write_config` into this folder."""
        return write_config(self.path, config, extra)

    def record_sweep(self, sweep: Any, **key: Any) -> dict[str, Any]:
        """:func:`record_sweep` into this folder (``env, method, seed, step,
        reference_point, wall_time_s``)."""
        return record_sweep(self.path, sweep, **key)

    def write_train_log(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write ``train_log.csv`` from long-form rows (:data:`TRAIN_LOG_COLUMNS`)."""
        if rows:
            _write_csv(self.train_log, pd.DataFrame(list(rows),
                                                    columns=list(TRAIN_LOG_COLUMNS)))

    def write_episodes(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write ``episodes.csv`` (one row per finished training episode)."""
        if rows:
            _write_csv(self.episodes, pd.DataFrame(list(rows)))

    def write_sweep(self, frame: pd.DataFrame) -> None:
        """Write ``sweep.csv`` (the final policy's preference sweep)."""
        _write_csv(self.sweep, frame)

    def write_run_json(self, info: Mapping[str, Any]) -> None:
        """:func:`write_run_json`: the run is complete. Call it last."""
        write_run_json(self.path, info)

    # --- reading ---
    def read(self) -> tuple[dict[str, Any], pd.DataFrame, pd.DataFrame]:
        """:func:`read_run`: ``(config.json document, metrics, evaluations)``."""
        return read_run(self.path)

    def read_config(self) -> dict[str, Any]:
        """The whole ``config.json`` document (the configuration is its ``"config"``)."""
        return read_config(self.path)

    def read_metrics(self) -> pd.DataFrame:
        """``metrics.csv`` (empty, with its columns, before the first evaluation)."""
        return _read_csv(self.metrics, METRICS_COLUMNS)

    def read_evaluations(self) -> pd.DataFrame:
        """``evaluations.csv`` (empty, with its key columns, before the first evaluation)."""
        return _read_csv(self.evaluations, (*EVALUATION_KEY_COLUMNS, *EVALUATION_TAIL_COLUMNS))

    def read_train_log(self) -> pd.DataFrame:
        """``train_log.csv`` in long form (empty before the first log row)."""
        return _read_csv(self.train_log, TRAIN_LOG_COLUMNS)

    def read_episodes(self) -> pd.DataFrame:
        """``episodes.csv`` (empty before the first finished episode)."""
        return _read_csv(self.episodes, ("step", "length", "terminated"))

    def read_sweep(self) -> pd.DataFrame:
        """``sweep.csv``; FileNotFoundError when the final policy was not swept yet."""
        if not self.sweep.is_file():
            raise FileNotFoundError(f"{self.sweep} not found: the run's final sweep is not made")
        return pd.read_csv(self.sweep)

    def read_run_json(self) -> dict[str, Any]:
        """``run.json`` (what the finished run reported)."""
        with open(self.run_json, encoding="utf-8") as handle:
            return json.load(handle)

