"""Writing a run: ``config.json`` with its provenance (:func:`write_config`), each
evaluation's rows of ``evaluations.csv`` and ``metrics.csv`` (:func:`evaluation_frame`;
:func:`record_sweep` scores a sweep and stores it through :func:`append_evaluation`), and
``run.json`` last (:func:`write_run_json`).

Every file is replaced atomically (:mod:`e2m2.io`); :func:`write_csv` writes a frame as the
plain CSV that ``pd.read_csv(path)`` reads back.
"""

from __future__ import annotations

import numbers
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from e2m2.io import atomic_write_json, atomic_write_text, now, provenance
from e2m2.methods import eum_of
from e2m2.runs.read import check_same_run, read_results_csv
from e2m2.runs.schema import (
    CONFIG_FILE,
    EVALUATION_KEY_COLUMNS,
    EVALUATION_TAIL_COLUMNS,
    EVALUATIONS_FILE,
    EVALUATIONS_SCHEMA,
    METRICS_COLUMNS,
    METRICS_FILE,
    METRICS_SCHEMA,
    RUN_FILE,
    UTILITY_PREFERENCES_COLUMN,
    CsvSchema,
    objective_columns,
    weight_and_return_columns,
)
from e2m2.runs.score import score_sweep


def write_csv(path: Path, frame: pd.DataFrame) -> None:
    """Replace ``path`` with ``frame`` as plain CSV (no index column, Unix line ends): what
    ``pd.read_csv(path)`` reads back."""
    atomic_write_text(path, frame.to_csv(index=False, lineterminator="\n"))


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
    # outputs are not code: this run's folder and its set's folder never make the tree dirty
    outputs = [run_dir] + ([config["results_dir"]] if config.get("results_dir") else [])
    document = {"config": dict(config), "provenance": provenance(outputs), **extra,
                "started_at": now()}
    atomic_write_json(Path(run_dir) / CONFIG_FILE, document)
    return document


def evaluation_frame(*, env: str, method: str, seed: int, step: int,
                     objectives: Sequence[str], preferences: Any, returns: Any,
                     episode_lengths: Any, terminated: Any,
                     utility_preferences: int | None = None) -> pd.DataFrame:
    """Build the ``evaluations.csv`` rows of one sweep in the file's column order.

    Args:
        objectives: the scenario's objective names (Ant: ``("speed", "efficiency")``); they
            name the ``w_<objective>`` and ``return_<objective>`` columns.
        preferences, returns: arrays ``(n, d)``; row ``i`` becomes ``pref_index = i``.
        episode_lengths: ``(n,)`` (mean over episodes when there are several per preference).
        terminated: ``(n,)``: whether the episode ended by termination rather than the time
            limit (a fraction when there are several episodes per preference).
        utility_preferences: the sweep's number of preferences, written in the
            :data:`UTILITY_PREFERENCES_COLUMN` of a coverage-set method's rows (required for
            one; ignored for the others, whose rows are the sweep's preferences).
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
    if eum_of(method) == "coverage_set":
        if not (isinstance(utility_preferences, int) and utility_preferences >= 1):
            raise ValueError(f"method {method!r} scores a coverage set: utility_preferences "
                             f"must be the sweep's number of preferences, got "
                             f"{utility_preferences!r}")
        columns[UTILITY_PREFERENCES_COLUMN] = [utility_preferences] * n
    return pd.DataFrame(columns)


def record_sweep(run_dir: str | os.PathLike, sweep: Any, *, env: str, method: str, seed: int,
                 step: int, reference_point: Sequence[float], wall_time_s: float,
                 utility_preferences: int | None = None) -> dict[str, Any]:
    """Score one evaluation sweep (:func:`score_sweep`) and append it to the run's files;
    returns the metrics row.

    ``sweep`` is an :class:`e2m2.eval.sweep.SweepResult` (returns, preferences, episode
    lengths and terminations per preference; the episode means are recorded); for a
    coverage-set method (``ma-td3``) it holds its P policies, each at its own preference, and
    ``utility_preferences`` is the run's number of evaluation preferences
    (:func:`evaluation_frame`).
    """
    frame = evaluation_frame(
        env=env, method=method, seed=seed, step=step, objectives=sweep.objective_names,
        preferences=sweep.preferences, returns=sweep.returns,
        episode_lengths=sweep.episode_lengths.mean(axis=1),
        terminated=sweep.terminated.mean(axis=1), utility_preferences=utility_preferences)
    row = {"env": env, "method": method, "seed": seed, "step": step,
           **score_sweep(frame, reference_point), "wall_time_s": wall_time_s}
    append_evaluation(run_dir, row, frame)
    return row


def ordered_columns(columns: Iterable[str], leading: Sequence[str]) -> list[str]:
    """``columns`` with ``leading`` first, in its order, then the others in theirs."""
    columns = list(columns)
    return [*leading, *(c for c in columns if c not in leading)]


def _replace_step(path: Path, new: pd.DataFrame, key: Mapping[str, Any], schema: CsvSchema,
                  sort_by: Sequence[str]) -> None:
    """Write ``path`` = its rows of other steps + ``new`` (re-evaluating a step replaces it)."""
    if path.is_file():
        old = read_results_csv(path, schema, key, "the rows being written")
        old = old[old["step"] != key["step"]]
        columns = [*old.columns, *(c for c in new.columns if c not in old.columns)]
        frames = [f for f in (old, new) if not f.empty]
        combined = pd.concat(frames, ignore_index=True) if len(frames) > 1 else new
        combined = combined.reindex(columns=columns)
    else:
        combined = new
    write_csv(path, combined.sort_values(list(sort_by), kind="stable"))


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
        ResultsFileError: a stored file is damaged or holds another run's rows.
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
    weights, returns = weight_and_return_columns(evaluation_rows)
    check_same_run(evaluation_rows, row, "evaluation_rows")
    if (evaluation_rows["step"] != step).any():
        raise ValueError(f"evaluation_rows hold step(s) {sorted(set(evaluation_rows['step']))}"
                         f", but metrics_row is step {step}")
    if evaluation_rows["pref_index"].duplicated().any():
        raise ValueError("evaluation_rows repeat a pref_index; one row per preference")

    leading = [*EVALUATION_KEY_COLUMNS, *weights, *returns, *EVALUATION_TAIL_COLUMNS]
    evaluations = evaluation_rows[ordered_columns(evaluation_rows.columns, leading)]
    metrics = pd.DataFrame([row], columns=ordered_columns(row, METRICS_COLUMNS))
    _replace_step(run_dir / EVALUATIONS_FILE, evaluations, row, EVALUATIONS_SCHEMA,
                  ("step", "pref_index"))
    _replace_step(run_dir / METRICS_FILE, metrics, row, METRICS_SCHEMA, ("step",))


def write_run_json(run_dir: str | os.PathLike, info: Mapping[str, Any]) -> None:
    """Write ``run.json`` (``info`` + ``completed_at``): the run is complete. Call it last."""
    document = dict(info)
    document.setdefault("completed_at", now())
    atomic_write_json(Path(run_dir) / RUN_FILE, document)
