"""Scoring one sweep's rows: :func:`score_sweep`, the one scorer of training, of a trained
run's sweep and of the report (the metrics :data:`e2m2.runs.schema.METRIC_NAMES`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from e2m2.methods import eum_of
from e2m2.runs.schema import (
    RUN_KEY,
    UTILITY_PREFERENCES_COLUMN,
    objectives_of,
    preference_column,
    return_column,
)


def score_sweep(rows: pd.DataFrame, reference_point: Sequence[float]) -> dict[str, float | int]:
    """The four metrics (:data:`METRIC_NAMES`) of one sweep's rows (one run, one step: its
    ``evaluations.csv`` rows of that step, or its ``sweep.csv``): the one scorer of training,
    of a trained run's sweep and of the report.

    Hypervolume, cardinality and sparsity are those of the rows' returns; the EUM is chosen by
    the method's :attr:`e2m2.methods.MethodSpec.eum`: ``conditioned``, each row's return under
    its own preference (:func:`e2m2.metrics.sweep_metrics`); ``coverage_set``, the rows are a
    set of policies and the EUM is over the linear sweep of the rows'
    :data:`UTILITY_PREFERENCES_COLUMN` preferences (:func:`e2m2.metrics.outer_loop_metrics`).
    A ValueError for rows of several runs or steps.
    """
    from e2m2.metrics import outer_loop_metrics, sweep_metrics
    from e2m2.preferences import evaluation_sweep

    several = [col for col in (*RUN_KEY, "step") if rows[col].nunique() != 1]
    if several:
        raise ValueError(f"the rows to score hold several values of {', '.join(several)}: "
                         "one run's rows of one step are scored at a time")
    objectives = objectives_of(rows)
    returns = rows[[return_column(o) for o in objectives]].to_numpy(dtype=np.float64)
    preferences = rows[[preference_column(o) for o in objectives]].to_numpy(dtype=np.float64)
    method = str(rows["method"].iloc[0])
    if eum_of(method) == "conditioned":
        return sweep_metrics(returns, preferences, reference_point)
    counts = (rows[UTILITY_PREFERENCES_COLUMN].unique().tolist()
              if UTILITY_PREFERENCES_COLUMN in rows else [])
    if len(counts) != 1 or pd.isna(counts[0]):
        raise ValueError(f"the {method} rows need one {UTILITY_PREFERENCES_COLUMN} value (the "
                         f"sweep's number of preferences for its coverage-set EUM); got "
                         f"{counts}")
    utility = evaluation_sweep(int(counts[0]), len(objectives))
    return outer_loop_metrics(returns, utility, reference_point)
