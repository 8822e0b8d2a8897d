"""TensorBoard scalars of a fleet's runs as they train (``tensorboard=True``, off by default).

Each run of a fleet gets its own event files in ``<run_dir>/tensorboard/`` (:data:`FOLDER`),
written by :class:`torch.utils.tensorboard.SummaryWriter` (local files only, no network):

- ``eval/hypervolume``, ``eval/eum``, ``eval/cardinality``, ``eval/sparsity`` at every
  evaluation step (the values of that step's ``metrics.csv`` row);
- ``train/<name>`` for a team statistic of the training log (``critic_loss``, ``actor_loss``,
  ``q_scalarised``, grad norms), ``train/<name>/agent<i>`` for a per-agent one
  (``router_entropy``) and ``train/<name>/agent<i>/expert<m>`` for a per-expert one
  (``expert_utilisation``), at the step of that ``train_log.csv`` row.

The CSV files stay the record: nothing here is read back. A resumed run appends new event files
to the same folder, starting with a purge marker at the step after its checkpoint, so that
TensorBoard hides what the killed session logged beyond the checkpoint (it is logged again, the
same numbers on CPU); a fresh start removes the folder of an abandoned attempt.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from e2m2.config import ConfigError

FOLDER = "tensorboard"
"""The event files' folder inside a run folder."""
EVAL_SCALARS = ("hypervolume", "eum", "cardinality", "sparsity")
"""The ``metrics.csv`` columns logged as ``eval/<column>`` at each evaluation."""


def require_tensorboard() -> None:
    """Raise :class:`ConfigError` (one line) when ``torch.utils.tensorboard`` cannot load."""
    try:
        import torch.utils.tensorboard  # noqa: F401
    except ImportError as err:
        raise ConfigError(
            "tensorboard=True is not allowed: the tensorboard package is not installed "
            f"({' '.join(str(err).split())}); install it with pip install \"e2m2[tensorboard]\""
            " or leave tensorboard off") from None


def tag(name: str, agent: int | None = None, expert: int | None = None) -> str:
    """The scalar's tag of a training-log statistic: ``train/<name>[/agent<i>[/expert<m>]]``."""
    parts = ["train", name]
    if agent is not None:
        parts.append(f"agent{int(agent)}")
    if expert is not None:
        parts.append(f"expert{int(expert)}")
    return "/".join(parts)


class LiveLog:
    """One ``SummaryWriter`` per run of a fleet; close it (or use it as a context manager)."""

    def __init__(self, run_dirs: Sequence[str | Path], resumed_from: int | None = None):
        """``resumed_from``: the checkpoint's step of a resumed fleet, None for a fresh start
        (which removes the event files of an earlier, abandoned attempt)."""
        from torch.utils.tensorboard import SummaryWriter

        self.folders = [Path(d) / FOLDER for d in run_dirs]
        self.writers = []
        try:
            for folder in self.folders:
                if resumed_from is None:
                    shutil.rmtree(folder, ignore_errors=True)
                purge = None if resumed_from is None else resumed_from + 1
                self.writers.append(SummaryWriter(log_dir=str(folder), purge_step=purge))
        except BaseException:
            self.close()
            raise

    def train_rows(self, run: int, rows: Sequence[Mapping[str, Any]]) -> None:
        """Log run ``run``'s new ``train_log.csv`` rows (step, name, agent, expert, value)."""
        writer = self.writers[run]
        for row in rows:
            writer.add_scalar(tag(row["name"], row["agent"], row["expert"]), row["value"],
                              int(row["step"]))

    def evaluation(self, run: int, row: Mapping[str, Any]) -> None:
        """Log run ``run``'s ``metrics.csv`` row of one evaluation and flush its writer."""
        writer = self.writers[run]
        for column in EVAL_SCALARS:
            writer.add_scalar(f"eval/{column}", float(row[column]), int(row["step"]))
        writer.flush()

    def close(self) -> None:
        """Flush and close every writer (idempotent)."""
        writers, self.writers = self.writers, []
        for writer in writers:
            writer.close()

    def __enter__(self) -> LiveLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
