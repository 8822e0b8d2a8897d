"""One run folder, :class:`RunDir`: every file of it by name, its reading and writing, and
whether it is complete; the one way to a run's files outside :mod:`e2m2.runs`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from e2m2.config import flat_fields
from e2m2.io import PROC_LOCKS, flock_holders
from e2m2.runs.migrate import train_log_from_wide, wide_train_log_header
from e2m2.runs.read import (
    check_same_run,
    file_error,
    is_complete,
    read_config,
    read_results_csv,
    read_results_json,
)
from e2m2.runs.schema import (
    CHECKPOINT_DIR,
    CHECKPOINT_MANIFEST,
    CONFIG_FILE,
    EPISODES_FILE,
    EPISODES_SCHEMA,
    EUM_SWEEP_FILE,
    EVALUATIONS_FILE,
    EVALUATIONS_SCHEMA,
    FIELDS_ADDED_LATER,
    LOCK_FILE,
    METRICS_FILE,
    METRICS_SCHEMA,
    OUTPUT_FILES,
    POLICY_FILE,
    RUN_FILE,
    RUN_KEY,
    SEGMENTS_COLUMNS,
    SEGMENTS_FILE,
    SEGMENTS_SCHEMA,
    SHIFT_COLUMNS,
    SHIFT_FILE,
    SHIFT_OBJECTIVE_PREFIXES,
    SHIFT_SCHEMA,
    SWEEP_FILE,
    TRAIN_LOG_COLUMNS,
    TRAIN_LOG_FILE,
    TRAIN_LOG_SCHEMA,
    CsvSchema,
    IncompleteRunError,
    checkpoint_step,
    shift_objective_columns,
    shift_objectives,
)
from e2m2.runs.write import ordered_columns, record_sweep, write_config, write_csv, write_run_json


def flock_holder(table: str, device: int, inode: int, written_pid: int | None = None
                 ) -> int | None:
    """The pid that holds a ``flock`` on the file (``device``, ``inode``) in ``table``, the
    text of ``/proc/locks`` (:func:`e2m2.io.flock_holders`); None when none does. A run's lock
    is a ``flock``.

    On btrfs (a subvolume) and some overlay mounts ``/proc/locks`` names the superblock's
    device, which ``stat`` does not give (lsof issue #152, util-linux issue #2349): there a
    holder of the same inode on another device counts when it is ``written_pid``, the pid the
    holder wrote into the file (:func:`e2m2.learn.loop.run_lock` writes its own)."""
    holders = flock_holders(table)
    pid = holders.get((os.major(device), os.minor(device), inode))
    if pid is not None:
        return pid
    same_inode = {holder for (_, _, held), holder in holders.items() if held == inode}
    return written_pid if written_pid in same_inode else None


class RunDir:
    """One run folder: every file name, its reading and writing, and completeness.

    The one way to a run's files (their names are :mod:`e2m2.runs.schema`'s); training,
    evaluation, the command line, the notebooks, the plan and the figures all go through it::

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
    eum_sweep = property(lambda self: self.path / EUM_SWEEP_FILE, doc="``eum_sweep.csv``")
    shift = property(lambda self: self.path / SHIFT_FILE, doc="``shift.csv``")
    policy = property(lambda self: self.path / POLICY_FILE, doc="``policy.pt``")
    run_json = property(lambda self: self.path / RUN_FILE, doc="``run.json``")
    checkpoint_dir = property(lambda self: self.path / CHECKPOINT_DIR, doc="``checkpoint/``")
    lock = property(lambda self: self.path / LOCK_FILE, doc="``.lock``")
    segments = property(lambda self: self.path / SEGMENTS_FILE, doc="``segments.csv``")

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

    def has_eum_sweep(self) -> bool:
        """True when the final policy's sweep on MOMA-AC's EUM grid (``eum_sweep.csv``) is
        here."""
        return self.eum_sweep.is_file()

    def has_shift(self) -> bool:
        """True when the final policy's preference-shift evaluation (``shift.csv``) is here."""
        return self.shift.is_file()

    def has_checkpoint(self) -> bool:
        """True when ``checkpoint/`` holds a checkpoint, usable or not (a manifest or a
        ``step-<k>.pt`` file): training resumes from it, or stops naming what is damaged."""
        folder = self.checkpoint_dir
        return (folder / CHECKPOINT_MANIFEST).is_file() or any(
            checkpoint_step(p.name) is not None for p in folder.glob("step-*.pt"))

    def training_pid(self, table: str | None = None) -> int | None:
        """The pid of the live process that holds the run's ``.lock`` (training writes it
        now), read from ``/proc/locks`` (or ``table``, its text read once for many runs)
        without taking the lock (taking it, even for a moment, could make a fleet that is
        starting stop as locked); None when no process holds it or where there is no
        ``/proc/locks`` (not Linux)."""
        try:
            stat = os.stat(self.lock)
            if table is None:
                table = Path(PROC_LOCKS).read_text()
            written = self.lock.read_text(errors="replace").strip()
        except OSError:
            return None
        return flock_holder(table, stat.st_dev, stat.st_ino,
                            int(written) if written.isdigit() else None)

    def checkpoint_files(self) -> list[Path]:
        """The checkpoint files present, newest (largest step) first."""
        found = [(checkpoint_step(p.name), p) for p in self.checkpoint_dir.glob("step-*.pt")]
        return [p for step, p in sorted((x for x in found if x[0] is not None), reverse=True)]

    def require_complete(self, *, policy: bool = False, what: str = "run_dir") -> None:
        """Raise :class:`IncompleteRunError` unless this is a complete run folder and, with
        ``policy``, one whose final policy is present (a run trained here).

        The message names the folder as the caller's parameter ``what`` (``run_dir`` in a
        notebook, ``--run-dir`` on the command line): ``"<what>='<path>' is not a complete
        run: <why>"`` (``"... complete run with its policy ..."`` with ``policy``).
        """
        kind = "a complete run with its policy" if policy else "a complete run"
        head = f"{what}={str(self.path)!r} is not {kind}"
        if not self.path.is_dir():
            raise IncompleteRunError(f"{head}: no such folder")
        if not self.is_run():
            raise IncompleteRunError(f"{head}: not a run folder (no {CONFIG_FILE}); expected "
                                     "<set>/<env>/<method>/seed<k>")
        if not self.is_complete():
            raise IncompleteRunError(f"{head}: it has no {RUN_FILE} (its training is not "
                                     "finished; finish it first)")
        if policy and not self.has_policy():
            raise IncompleteRunError(f"{head}: it has no {POLICY_FILE} (every shipped run has "
                                     "its own: restore it with git, or retrain the run here)")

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
        """Write ``train_log.csv`` from long-form rows (:data:`TRAIN_LOG_COLUMNS`); agent and
        expert are whole numbers, empty for team-wide statistics."""
        if rows:
            frame = pd.DataFrame(list(rows), columns=list(TRAIN_LOG_COLUMNS))
            write_csv(self.train_log, frame.astype({"agent": "Int64", "expert": "Int64"}))

    def write_episodes(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write ``episodes.csv`` (one row per finished training episode)."""
        if rows:
            write_csv(self.episodes, pd.DataFrame(list(rows)))

    def write_segments(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write ``segments.csv`` (:data:`SEGMENTS_COLUMNS`, one row per training segment)."""
        frame = pd.DataFrame(list(rows), columns=list(SEGMENTS_COLUMNS))
        write_csv(self.segments, frame.astype({"start_step": "int64", "end_step": "int64",
                                               "threads": "Int64"}))

    def write_sweep(self, frame: pd.DataFrame) -> None:
        """Write ``sweep.csv`` (the final policy's preference sweep)."""
        write_csv(self.sweep, frame)

    def write_eum_sweep(self, frame: pd.DataFrame) -> None:
        """Write ``eum_sweep.csv`` (the final policy on MOMA-AC's EUM grid)."""
        write_csv(self.eum_sweep, frame)

    def write_shift(self, frame: pd.DataFrame) -> None:
        """Write ``shift.csv`` (:data:`SHIFT_COLUMNS`, then the per-objective columns, then any
        extra ones); replaces an earlier one. A ValueError when a column is missing or the
        rows are another run's."""
        missing = [c for c in SHIFT_COLUMNS if c not in frame.columns]
        if missing:
            raise ValueError(f"shift rows lack the column(s) {', '.join(missing)}; required: "
                             f"{', '.join(SHIFT_COLUMNS)} and the per-objective columns")
        per_objective = shift_objective_columns(shift_objectives(frame.columns))
        check_same_run(frame, self.run_key(), "the shift rows")
        frame = frame[ordered_columns(frame.columns, [*SHIFT_COLUMNS, *per_objective])]
        write_csv(self.shift, frame.sort_values(["episode", "switch"], kind="stable"))

    def write_run_json(self, info: Mapping[str, Any]) -> None:
        """:func:`write_run_json`: the run is complete. Call it last."""
        write_run_json(self.path, info)

    # --- reading ---
    def read(self) -> tuple[dict[str, Any], pd.DataFrame, pd.DataFrame]:
        """``(config.json document, metrics, evaluations)``: :meth:`read_config`,
        :meth:`read_metrics`, :meth:`read_evaluations` (:func:`e2m2.runs.load.read_run`)."""
        return self.read_config(), self.read_metrics(), self.read_evaluations()

    def read_config(self) -> dict[str, Any]:
        """The whole ``config.json`` document (the configuration is its ``"config"``)."""
        return read_config(self.path)

    def _config_scopes(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``config.json``'s configuration and its ``algorithm`` part (fields live in one)."""
        config = self.read_config()["config"]
        algorithm = config.get("algorithm")
        return config, algorithm if isinstance(algorithm, dict) else {}

    def run_key(self) -> dict[str, Any]:
        """The :data:`RUN_KEY` values that ``config.json`` names (top level or under
        ``algorithm``): the run that this folder's rows belong to; empty without a config."""
        key: dict[str, Any] = {}
        for scope in reversed(self._config_scopes() if self.is_run() else ()):
            key.update({col: scope[col] for col in RUN_KEY if scope.get(col) is not None})
        return key

    def config_field(self, name: str) -> Any:
        """One field of the configuration in ``config.json`` (top level or under
        ``algorithm``); for a field of :data:`FIELDS_ADDED_LATER` that a run of an earlier
        version does not record, the default it trained with; a ResultsFileError when it is
        in neither."""
        return self.config_fields((name,))[name]

    def config_fields(self, names: Sequence[str]) -> dict[str, Any]:
        """:meth:`config_field` of each of ``names``, ``config.json`` read once."""
        scopes = self._config_scopes()
        values = {}
        for name in names:
            scope = next((scope for scope in scopes if name in scope), None)
            if scope is not None:
                values[name] = scope[name]
            elif name in FIELDS_ADDED_LATER:
                values[name] = flat_fields()[name].default
            else:
                raise file_error(self.config, f"has no {name!r} in its \"config\"; expected "
                                              "every field of the run's configuration")
        return values

    def _read(self, path: Path, schema: CsvSchema) -> pd.DataFrame:
        return read_results_csv(path, schema, self.run_key() if schema.one_run else None,
                                str(self.config))

    def read_metrics(self) -> pd.DataFrame:
        """``metrics.csv`` (empty, with its columns, before the first evaluation); checked
        (:data:`METRICS_SCHEMA`, rows of this folder's run)."""
        return self._read(self.metrics, METRICS_SCHEMA)

    def read_evaluations(self) -> pd.DataFrame:
        """``evaluations.csv`` (empty, with its key columns, before the first evaluation);
        checked (:data:`EVALUATIONS_SCHEMA`, rows of this folder's run)."""
        return self._read(self.evaluations, EVALUATIONS_SCHEMA)

    def read_train_log(self) -> pd.DataFrame:
        """``train_log.csv`` in long form (empty before the first log row); checked
        (:data:`TRAIN_LOG_SCHEMA`). A log of the first release (wide form, one column per
        statistic, as in the shipped ``results/quick``) is read and returned in long form
        (:func:`train_log_from_wide`)."""
        header = wide_train_log_header(self.train_log)
        if header:  # every statistic column is a number
            return train_log_from_wide(self._read(self.train_log, CsvSchema(
                ("step",), numeric=tuple(header), filled=("step",))))
        return self._read(self.train_log, TRAIN_LOG_SCHEMA)

    def read_episodes(self) -> pd.DataFrame:
        """``episodes.csv`` (empty before the first finished episode); checked
        (:data:`EPISODES_SCHEMA`)."""
        return self._read(self.episodes, EPISODES_SCHEMA)

    def read_segments(self) -> pd.DataFrame:
        """``segments.csv`` (checked), or an empty frame of its columns for a run trained
        before segments were recorded."""
        return self._read(self.segments, SEGMENTS_SCHEMA)

    def read_sweep(self) -> pd.DataFrame:
        """``sweep.csv``; FileNotFoundError when the final policy was not swept yet. Checked
        (:data:`EVALUATIONS_SCHEMA`, rows of this folder's run)."""
        if not self.sweep.is_file():
            raise FileNotFoundError(f"{self.sweep} not found: the run's final sweep is not made")
        return self._read(self.sweep, EVALUATIONS_SCHEMA)

    def read_eum_sweep(self) -> pd.DataFrame:
        """``eum_sweep.csv``; FileNotFoundError when it is not made. Checked
        (:data:`EVALUATIONS_SCHEMA`, rows of this folder's run)."""
        if not self.eum_sweep.is_file():
            raise FileNotFoundError(f"{self.eum_sweep} not found: the run's final policy is not "
                                    "swept on MOMA-AC's EUM grid (python -m e2m2 moma-ac-eum)")
        return self._read(self.eum_sweep, EVALUATIONS_SCHEMA)

    def read_shift(self) -> pd.DataFrame:
        """``shift.csv``; FileNotFoundError when the final policy was not evaluated under a
        preference schedule yet. Checked (:data:`SHIFT_SCHEMA`, its per-objective columns as
        numbers, rows of this folder's run)."""
        if not self.shift.is_file():
            raise FileNotFoundError(f"{self.shift} not found: the run's preference-shift "
                                    "evaluation is not made (python -m e2m2 evaluate --run-dir "
                                    f"{self.path} --shift ...)")
        frame = self._read(self.shift, SHIFT_SCHEMA)
        try:
            per_objective = shift_objective_columns(shift_objectives(frame.columns))
        except ValueError:
            raise file_error(self.shift, "lacks its objective columns: expected one "
                                         + ", ".join(p + "<objective>" for p in
                                                     SHIFT_OBJECTIVE_PREFIXES)
                                         + " column per objective (its header: "
                                         f"{', '.join(map(str, frame.columns))})") from None
        return self._read(self.shift, CsvSchema(
            SHIFT_SCHEMA.required, numeric=(*SHIFT_SCHEMA.numeric, *per_objective),
            filled=SHIFT_SCHEMA.filled, one_run=True))

    def read_run_json(self) -> dict[str, Any]:
        """``run.json`` (what the finished run reported); checked (:func:`read_results_json`)."""
        return read_results_json(self.run_json)
