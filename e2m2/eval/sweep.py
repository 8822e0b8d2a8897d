"""Deterministic evaluation of a preference-conditioned policy over a preference sweep.

Every (preference, episode) pair is one copy of the batched stepper; all copies run in
lockstep with ONE policy call per step on the copies still running, and finished episodes drop
out (their copies are no longer simulated). Copy ``c = k * n + j`` (preference ``j``, episode
``k``, ``n`` preferences) is reset with seed ``eval_seed + c``: evaluation starts depend on the
sweep's layout (preference, episode, number of preferences), never on training, so two
checkpoints are scored on exactly the same starts, and a comparison on "the same episodes"
takes a sweep of as many preferences (the zero-torque reference does,
:mod:`e2m2.launch.zero_torque`).

The same sweep run twice gives the same bytes. An episode is not a function of its policy,
preference and seed alone, though: its actions are computed in a batch of the copies still
running, and torch's CPU matmul rounds a batch of 1-3 rows differently from a larger one
(measured with torch 2.13, one thread), so once 3 or fewer episodes are left their actions can
differ in the last bit with the layout, which a 1,000-step rollout can amplify.

A *policy* is any callable ``policy(obs [B, agents, obs_dim], w [B, d]) -> actions
[B, agents, action_dim]``: a trained actor (``Learner.act``), or the reference policies
:func:`random_policy` and :func:`zero_policy`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from e2m2.envs import get_scenario, make_batched
from e2m2.eval.rollout import Policy, lockstep_rollout
from e2m2.preferences import validate_preferences
from e2m2.runs import objective_columns

__all__ = ["Policy", "SweepEvaluator", "SweepResult", "evaluate_sweep", "random_policy",
           "zero_policy"]


def random_policy(action_dim: int, seed: int = 0) -> Policy:
    """Uniform random torques in [-1, 1] (ignores the preference), from its own generator."""
    rng = np.random.default_rng(seed)

    def act(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        return rng.uniform(-1.0, 1.0, (obs.shape[0], obs.shape[1], action_dim))

    return act


def zero_policy(action_dim: int) -> Policy:
    """Zero torques everywhere: the Ant stands still (a lower bound on control cost)."""

    def act(obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        return np.zeros((obs.shape[0], obs.shape[1], action_dim))

    return act


@dataclass
class SweepResult:
    """The outcome of a sweep: ``n`` preferences x ``k`` episodes each."""

    preferences: np.ndarray
    """Preferences, shape (n, d)."""
    episode_returns: np.ndarray
    """Undiscounted vector return of every episode, shape (n, k, d)."""
    episode_lengths: np.ndarray
    """Steps of every episode, shape (n, k)."""
    terminated: np.ndarray
    """Whether each episode ended by termination (not the time limit), shape (n, k)."""
    objective_names: tuple[str, ...]
    """Names of the d objectives."""
    env_steps: int
    """Environment steps simulated in total."""

    @property
    def returns(self) -> np.ndarray:
        """Mean vector return per preference over its episodes, shape (n, d)."""
        return self.episode_returns.mean(axis=1)

    def to_frame(self) -> pd.DataFrame:
        """One row per preference: ``pref_index, w_<obj>..., return_<obj>..., episode_length,
        terminated`` (means over the preference's episodes)."""
        cols: dict[str, np.ndarray] = {"pref_index": np.arange(len(self.preferences))}
        cols.update(objective_columns(self.objective_names, self.preferences, self.returns))
        cols["episode_length"] = self.episode_lengths.mean(axis=1)
        cols["terminated"] = self.terminated.mean(axis=1)
        return pd.DataFrame(cols)


class SweepEvaluator:
    """Holds one batched environment sized for the sweep, reused across evaluations."""

    def __init__(self, env_name: str, preferences: np.ndarray, episodes_per_preference: int = 1,
                 eval_seed: int = 1_000_000, env_options: dict | None = None,
                 observations: str = "paper") -> None:
        if not (isinstance(episodes_per_preference, int) and episodes_per_preference >= 1):
            raise ValueError(f"episodes_per_preference={episodes_per_preference!r} is not "
                             "allowed: an integer >= 1")
        scenario = get_scenario(env_name)
        self.preferences = validate_preferences(preferences, scenario.n_objectives)
        self.episodes = episodes_per_preference
        copies = len(self.preferences) * episodes_per_preference
        self.env = make_batched(env_name, copies, autoreset=False, observations=observations,
                                **(env_options or {}))
        self.eval_seed = int(eval_seed)
        # env copy c runs preference c % n
        self._copy_preferences = np.tile(self.preferences, (episodes_per_preference, 1))

    def run(self, policy: Policy, progress: bool = False) -> SweepResult:
        """Run every (preference, episode) to its end; see the module docstring."""
        n, k, copies = len(self.preferences), self.episodes, self.env.num_envs
        with tqdm(total=copies, desc="sweep", unit="episode", leave=False,
                  disable=not progress) as bar:
            rollout = lockstep_rollout(
                self.env, policy, [self.eval_seed + c for c in range(copies)],
                self._copy_preferences, on_step=lambda t, ended: bar.update(ended))
        shape = (k, n)
        return SweepResult(
            preferences=self.preferences,
            episode_returns=rollout.returns.reshape(k, n, -1).transpose(1, 0, 2),
            episode_lengths=rollout.lengths.reshape(shape).T,
            terminated=rollout.terminated.reshape(shape).T,
            objective_names=tuple(self.env.objective_names),
            env_steps=rollout.env_steps)


def evaluate_sweep(env_name: str, policy: Policy, preferences: np.ndarray,
                   episodes_per_preference: int = 1, eval_seed: int = 1_000_000,
                   env_options: dict | None = None, progress: bool = False,
                   observations: str = "paper") -> SweepResult:
    """One-shot :class:`SweepEvaluator` run (builds the batched environment each call)."""
    evaluator = SweepEvaluator(env_name, preferences, episodes_per_preference, eval_seed,
                               env_options, observations)
    return evaluator.run(policy, progress=progress)
