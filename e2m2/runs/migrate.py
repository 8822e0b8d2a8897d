"""The first release's training log in today's form: its ``train_log.csv`` was wide (one
column per statistic, as in the shipped ``results/quick``); :func:`train_log_from_wide` turns
its rows into the long form (:data:`e2m2.runs.schema.TRAIN_LOG_COLUMNS`) that
:meth:`e2m2.runs.RunDir.read_train_log` returns for either form.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from e2m2.runs.schema import TRAIN_LOG_COLUMNS

_WIDE_STATISTIC = re.compile(r"(router_entropy)_agent(\d+)|expert_util_agent(\d+)_expert(\d+)")


def wide_train_log_header(path: Path) -> list[str]:
    """The header of a first-release (wide) training log, else ``[]``: a wide header starts
    with ``step`` and has no ``name`` / ``value`` column."""
    try:
        with open(path, encoding="utf-8") as handle:
            header = handle.readline().strip().split(",")
    except (OSError, UnicodeDecodeError):
        return []
    wide = header[:1] == ["step"] and "name" not in header and "value" not in header
    return header if wide else []


def train_log_from_wide(wide: pd.DataFrame) -> pd.DataFrame:
    """The first release's wide training log as long-form rows (:data:`TRAIN_LOG_COLUMNS`), in
    the order the training loop writes them: ``router_entropy_agent<i>`` becomes
    ``(router_entropy, i, -)``, ``expert_util_agent<i>_expert<m>`` ``(expert_utilisation, i,
    m)``, any other column ``(column, -, -)``; empty cells (no value that interval) are
    dropped."""
    rows = []
    for record in wide.to_dict("records"):
        for column, value in record.items():
            if column == "step" or pd.isna(value):
                continue
            match = _WIDE_STATISTIC.fullmatch(column)
            if match and match[1]:
                key = ("router_entropy", int(match[2]), np.nan)
            elif match:
                key = ("expert_utilisation", int(match[3]), int(match[4]))
            else:
                key = (column, np.nan, np.nan)
            rows.append({"step": record["step"], "name": key[0], "agent": key[1],
                         "expert": key[2], "value": float(value)})
    return pd.DataFrame(rows, columns=list(TRAIN_LOG_COLUMNS))
