"""The one entry point that picks a method's learner: :func:`build_learner`, and
:data:`AnyLearner`, every learner it can return.

Downstream of :mod:`e2m2.learn.learner` (MOMA-TD3 / MOMA-DDPG / E2M2) and of the baselines
built on it, so that the import arrows stay one way.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from e2m2.config import AlgorithmConfig
from e2m2.learn.baselines import IndependentLearner, OuterLoopLearner
from e2m2.learn.learner import Learner
from e2m2.learn.networks import Dims

AnyLearner = Learner | IndependentLearner | OuterLoopLearner
"""Every learner the loop trains (they share :class:`Learner`'s interface)."""


def build_learner(cfg: AlgorithmConfig, dims: Dims, seeds: int | Sequence[int],
                  device: str | torch.device = "cpu") -> AnyLearner:
    """The learner of ``cfg.method``: :class:`OuterLoopLearner` for outer-loop methods
    (``MethodSpec.outer_loop``), :class:`IndependentLearner` for independent methods
    (``MethodSpec.actor == "independent"``), else :class:`Learner`."""
    if cfg.spec.outer_loop:
        return OuterLoopLearner(cfg, dims, seeds, device)
    if cfg.spec.actor == "independent":
        return IndependentLearner(cfg, dims, seeds, device)
    return Learner(cfg, dims, seeds, device)
