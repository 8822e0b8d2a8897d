"""Evaluation: deterministic rollouts of any policy over a preference sweep, in lockstep.

``from e2m2.eval import evaluate_sweep, SweepEvaluator`` (see :mod:`e2m2.eval.sweep`).
"""

from e2m2.eval.sweep import SweepEvaluator, SweepResult, evaluate_sweep, random_policy, zero_policy

__all__ = ["SweepEvaluator", "SweepResult", "evaluate_sweep", "random_policy", "zero_policy"]
