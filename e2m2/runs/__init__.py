"""The run-folder layer: every file of a run, its schema, writing, reading and completeness.

One run lives in ``<set>/<env>/<method>/seed<k>/`` (a set's folder, e.g. ``results/quick``)::

    config.json      {"config": ..., "provenance": ..., <extra>..., "started_at": ...}
    metrics.csv      one row per evaluation: env, method, seed, step, hypervolume, eum,
                     cardinality, sparsity, wall_time_s
    evaluations.csv  one row per (evaluation, preference): env, method, seed, step,
                     pref_index, w_<objective>..., return_<objective>..., episode_length,
                     terminated; a coverage-set method's (``ma-td3``) also
                     utility_preferences (:data:`UTILITY_PREFERENCES_COLUMN`)
    train_log.csv    training statistics in long form: step, name, agent, expert, value
    episodes.csv     one row per finished training episode
    sweep.csv        the final policy's preference sweep (columns of evaluations.csv)
    eum_sweep.csv    a suite run's final policy on MOMA-AC's EUM grid of 50 weights (columns
                     of evaluations.csv, then swept_on: the processor of the rollouts;
                     ``python -m e2m2 moma-ac-eum``)
    shift.csv        the final policy under a preference that changes within the episode
                     (:mod:`e2m2.eval.shift`): one row per (episode, switch): env, method,
                     seed, step, episode, switch, schedule, switch_step, reached_step,
                     episode_seed, episode_length, fall_step, baseline_fall_step,
                     caused_by_switch, window, before_steps, after_steps,
                     baseline_after_steps, before_utility, after_utility,
                     baseline_after_utility, settle_window, settle_rtol, settling_steps, then
                     per objective from_w_<o>, to_w_<o>, before_return_<o>,
                     after_return_<o>, baseline_after_return_<o> (:data:`SHIFT_COLUMNS`)
    policy.pt        the final actor alone (no critics, replay or optimiser; shipped with
                     every committed set, so sweeps and notebooks run on a fresh clone)
    checkpoint/      what resuming needs (removed when the run completes)
    run.json         written last, when the run is complete (the Make target)

:class:`RunDir` is the one way to these files; every module outside this package goes through
it (their names are spelt out in :mod:`e2m2.runs.schema` alone).
Every file is replaced atomically (:mod:`e2m2.io`), so a process killed at any moment leaves
either the old or the new file, never a truncated one. The CSV files are plain:
``pd.read_csv(path)`` with no options reads them back. Every reader here checks what it reads
against the file's :class:`CsvSchema` (or, for JSON, that it is one object): a file that is
cut off, empty, lacking a column, holding a value that is not a number where one is due, or
holding another run's rows is a :class:`ResultsFileError`, one line naming the file, the line
or column, and what was expected. Statistics over runs are in :mod:`e2m2.analysis.stats`.

This package never imports torch; callers add torch threads / GPU to the provenance themselves.

One module per job; each imports only from those above it::

    schema.py   the files' names and columns: CsvSchema and each file's schema, RUN_KEY,
                METRIC_NAMES, the objective columns (preference_column, return_column,
                objectives_of, ...), the checkpoint names, and the errors (ResultsFileError,
                IncompleteRunError)
    migrate.py  the first release's wide train_log.csv as long form (train_log_from_wide)
    read.py     the checked readers: read_results_csv, read_results_json, read_config,
                is_complete
    score.py    score_sweep: the one scorer of a sweep's rows
    write.py    writing a run: write_config, evaluation_frame, record_sweep, append_evaluation,
                write_run_json
    rundir.py   RunDir: one run folder, every file by name, reading and writing it, completeness,
                whether a live process trains it now (flock_holder, from /proc/locks)
    load.py     runs as frames: read_run, load_results
    folders.py  where runs and sets live: shipped_sets, set_provenance, reader_copy, reader_run,
                check_profile, set_folder, fleet_dir, folder_seed

It re-exports every name its users import (``__all__``): ``from e2m2.runs import X`` needs no
module name. The helpers that only its own modules share (``weight_and_return_columns``,
``wide_train_log_header``, ``file_error``, ``check_same_run``, ``write_csv``,
``ordered_columns``) stay in their modules.
"""

from __future__ import annotations

from e2m2.runs.folders import (
    FLEET_PREFIX,
    READER_DIR,
    READER_DIR_VARIABLE,
    REPOSITORY_ROOT,
    SET_PROTOCOL_FIELDS,
    SET_REPORT,
    check_joins_set,
    check_profile,
    fleet_dir,
    folder_seed,
    reader_copy,
    reader_run,
    set_folder,
    set_provenance,
    shipped_sets,
)
from e2m2.runs.load import load_results, read_run
from e2m2.runs.migrate import train_log_from_wide
from e2m2.runs.read import is_complete, read_config, read_results_csv, read_results_json
from e2m2.runs.rundir import PROC_LOCKS, RunDir, flock_holder
from e2m2.runs.schema import (
    CHECKPOINT_DIR,
    CHECKPOINT_MANIFEST,
    CONFIG_FILE,
    EPISODES_COLUMNS,
    EPISODES_FILE,
    EPISODES_SCHEMA,
    EUM_SWEEP_FILE,
    EVALUATION_KEY_COLUMNS,
    EVALUATION_TAIL_COLUMNS,
    EVALUATIONS_FILE,
    EVALUATIONS_SCHEMA,
    FIELDS_ADDED_LATER,
    LOCK_FILE,
    METRIC_NAMES,
    METRICS_COLUMNS,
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
    SHIFT_KEY_COLUMNS,
    SHIFT_OBJECTIVE_PREFIXES,
    SHIFT_SCHEMA,
    SWEEP_FILE,
    SWEPT_ON_COLUMN,
    TRAIN_LOG_COLUMNS,
    TRAIN_LOG_FILE,
    TRAIN_LOG_SCHEMA,
    UTILITY_PREFERENCES_COLUMN,
    CsvSchema,
    IncompleteRunError,
    ResultsFileError,
    checkpoint_name,
    checkpoint_step,
    objective_columns,
    objectives_of,
    preference_column,
    return_column,
    shift_objective_columns,
    shift_objectives,
)
from e2m2.runs.score import score_sweep
from e2m2.runs.write import (
    append_evaluation,
    evaluation_frame,
    record_sweep,
    write_config,
    write_run_json,
)

__all__ = [
    "CONFIG_FILE", "METRICS_FILE", "EVALUATIONS_FILE", "RUN_FILE", "SWEEP_FILE", "EUM_SWEEP_FILE",
    "SWEPT_ON_COLUMN", "POLICY_FILE",
    "CsvSchema", "RUN_KEY", "METRIC_NAMES", "METRICS_COLUMNS", "EVALUATION_KEY_COLUMNS",
    "EVALUATION_TAIL_COLUMNS", "METRICS_SCHEMA", "EVALUATIONS_SCHEMA", "FIELDS_ADDED_LATER",
    "UTILITY_PREFERENCES_COLUMN",
    "SHIFT_FILE", "SHIFT_KEY_COLUMNS", "SHIFT_COLUMNS", "SHIFT_OBJECTIVE_PREFIXES", "SHIFT_SCHEMA",
    "shift_objective_columns", "shift_objectives", "TRAIN_LOG_FILE", "TRAIN_LOG_COLUMNS",
    "TRAIN_LOG_SCHEMA", "train_log_from_wide", "EPISODES_FILE", "EPISODES_COLUMNS",
    "EPISODES_SCHEMA", "CHECKPOINT_DIR", "CHECKPOINT_MANIFEST", "checkpoint_name",
    "checkpoint_step", "LOCK_FILE", "SEGMENTS_FILE", "SEGMENTS_COLUMNS", "SEGMENTS_SCHEMA",
    "OUTPUT_FILES", "IncompleteRunError", "ResultsFileError", "preference_column", "return_column",
    "objective_columns", "objectives_of", "write_config", "evaluation_frame", "score_sweep",
    "record_sweep", "append_evaluation", "write_run_json", "is_complete", "read_results_csv",
    "read_results_json", "read_config", "read_run", "load_results", "SET_REPORT", "shipped_sets",
    "set_provenance", "READER_DIR", "READER_DIR_VARIABLE", "REPOSITORY_ROOT", "reader_copy",
    "reader_run", "check_profile", "set_folder", "SET_PROTOCOL_FIELDS", "check_joins_set",
    "FLEET_PREFIX", "fleet_dir", "folder_seed", "RunDir", "PROC_LOCKS", "flock_holder",
]
