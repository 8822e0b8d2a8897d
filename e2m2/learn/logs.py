"""What an update reports: its logs (:class:`LogKey`, :class:`UpdateLogs`) and the error a
non-finite loss, gradient norm or parameter raises (:class:`NonFiniteError`).

Shared by every learner (:mod:`e2m2.learn.learner`, :mod:`e2m2.learn.baselines`), the
collector, the checkpoints and the loop that reads the logs.
"""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor


class LogKey(NamedTuple):
    """What one training-log value measures: a statistic, for the team or one agent / expert
    (the long-form columns ``name, agent, expert`` of ``train_log.csv``)."""

    name: str
    """``critic_loss``, ``q_scalarised``, ``critic_grad_norm``, ``actor_loss``,
    ``actor_grad_norm``, ``router_entropy`` or ``expert_utilisation``."""
    agent: int | None = None
    """The agent of a per-agent statistic, else None."""
    expert: int | None = None
    """The expert of a per-expert statistic, else None."""


class NonFiniteError(ValueError):
    """A loss, gradient norm or parameter is NaN / inf; the message names the tensor."""


class UpdateLogs(NamedTuple):
    """One update's logs, still on the learner's device (read them in bulk, rarely)."""

    keys: tuple[LogKey, ...]
    """What each column measures."""
    values: Tensor
    """``[runs, len(keys)]`` float32: row ``k`` is run ``k``'s values."""

    def floats(self, run: int = 0) -> dict[LogKey, float]:
        """Run ``run``'s logs as Python floats (one host transfer)."""
        return dict(zip(self.keys, self.values[run].tolist(), strict=True))
