"""Runs read as frames: :func:`read_run` (one folder's config, metrics and evaluations) and
:func:`load_results` (every run under a folder as two tidy frames, for the figures and the
statistics).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.runs.read import file_error
from e2m2.runs.rundir import RunDir
from e2m2.runs.schema import EVALUATIONS_SCHEMA, METRICS_COLUMNS, METRICS_FILE, RUN_FILE


def read_run(run_dir: str | os.PathLike) -> tuple[dict[str, Any], pd.DataFrame, pd.DataFrame]:
    """Read one run folder.

    Returns:
        ``(document, metrics, evaluations)``: ``document`` is the whole of ``config.json``
        (:func:`read_config`); the two frames are empty (with the required columns) before the
        first evaluation.

    Raises:
        FileNotFoundError: when ``config.json`` is missing (not a run folder).
        ResultsFileError: a damaged file, or another run's rows (:func:`read_results_csv`).
    """
    return RunDir(run_dir).read()


def load_results(results_dir: str | os.PathLike,
                 complete_only: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
    """All runs under ``results_dir`` (any depth) as two tidy frames: metrics, evaluations.

    Every folder holding a ``metrics.csv`` (or a ``run.json``) is a run; its
    ``evaluations.csv`` is read when present. Both frames get a ``run_dir`` column (the
    folder, as a path usable with :func:`read_run`). Pass one set's folder
    (``results/<set>``) so that runs of different profiles are not mixed
    (:func:`e2m2.analysis.stats.aggregate` rejects such mixtures).

    Args:
        complete_only: keep only runs whose ``run.json`` exists (finished runs).

    Raises:
        FileNotFoundError: no such folder.
        ResultsFileError: a damaged file of a run read (a ``run.json`` included), a complete
            run without ``metrics.csv``, or another run's rows.
    """
    root = Path(results_dir)
    if not root.is_dir():
        raise FileNotFoundError(f"results folder {root} not found")
    metric_frames, evaluation_frames = [], []
    folders = {p.parent for name in (METRICS_FILE, RUN_FILE) for p in root.rglob(name)}
    for run_dir in sorted(folders):
        run = RunDir(run_dir)
        if complete_only:
            if not run.run_json.is_file():
                continue
            run.read_run_json()
        if not run.metrics.is_file():
            raise file_error(run.metrics, f"not found, but {run.run_json.name} is there; expected "
                                          "the run's evaluations (is the folder damaged?)")
        metric_frames.append(run.read_metrics().assign(run_dir=str(run_dir)))
        if run.evaluations.is_file():
            evaluation_frames.append(run.read_evaluations().assign(run_dir=str(run_dir)))
    metrics = (pd.concat(metric_frames, ignore_index=True) if metric_frames else
               pd.DataFrame(columns=[*METRICS_COLUMNS, "run_dir"]))
    evaluations = (pd.concat(evaluation_frames, ignore_index=True) if evaluation_frames else
                   pd.DataFrame(columns=[*EVALUATIONS_SCHEMA.required, "run_dir"]))
    return metrics, evaluations
