"""Lockstep rollouts: every copy of a batched environment runs one evaluation episode at once.

The preference sweep (:mod:`e2m2.eval.sweep`) and the preference shift (:mod:`e2m2.eval.shift`)
both run N deterministic episodes on one batched environment built with ``autoreset=False``:
each step the policy acts for the copies still running, finished copies drop out (the stepper
skips them at no cost) and the loop ends when every episode has ended. They differ only in the
preference each copy sees at a step (held for the whole episode, or switched on a schedule)
and in what they keep (summed returns, or every step's reward vector), so both are this one
function with those two choices as arguments.
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""``policy(obs [B, agents, obs_dim], w [B, d]) -> actions [B, agents, action_dim]``."""


@contextlib.contextmanager
def rollout_threads(threads: int = 1) -> Iterator[None]:
    """Torch intra-op threads while a policy is rolled out (the previous count is restored).

    A rollout's policy batches are tiny (one row per env copy and agent): extra intra-op
    threads only synchronise, and next to other work on a 2-core machine a 21-preference Ant
    sweep measured 6x slower with torch's default 2 threads than with 1 (36.4 s against 6.2 s).
    Training already uses ``torch_threads`` (default 1); every rollout of a trained policy
    (sweeps, ablations, preference shifts, renders) goes through here. torch is imported when
    the context is entered, so this module stays free of it.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@dataclass(frozen=True)
class Rollout:
    """What :func:`lockstep_rollout` measured, one row per env copy."""

    returns: np.ndarray
    """``[N, d]`` summed reward vectors (undiscounted episode returns)."""
    lengths: np.ndarray
    """``[N]`` steps each episode lasted."""
    terminated: np.ndarray
    """``[N]`` True where the episode ended by termination (the robot fell), not truncation."""
    rewards: np.ndarray | None
    """``[N, T, d]`` every step's reward vector (``T`` = the env's episode horizon, zeros after an
    episode's end) when ``keep_rewards``, else None."""
    env_steps: int
    """Environment steps simulated over all copies."""


def lockstep_rollout(env, policy: Policy, seeds: list[int],
                     preferences: np.ndarray | Callable[[int], np.ndarray], *,
                     keep_rewards: bool = False,
                     on_step: Callable[[int, int], None] | None = None,
                     on_reset: Callable[[], None] | None = None,
                     max_steps: int | None = None) -> Rollout:
    """Run one episode in each of ``env``'s copies, all in lockstep, to its end.

    ``env`` is a batched environment built with ``autoreset=False`` (``make_batched``), reset
    with ``seeds`` (one per copy). ``preferences`` is the ``[N, d]`` weights each copy's policy
    sees throughout, or a function of the step ``t`` returning them (a schedule). ``on_step(t,
    ended)`` is called after each step with the number of episodes that ended at it (for
    progress bars, or the renderer's frames), ``on_reset()`` once after the reset (the
    renderer's first frame). Episodes never outlive ``env.max_episode_steps``,
    nor ``max_steps`` steps when given (an episode cut there is neither terminated nor counted
    as ended by ``on_step``).
    """
    copies, d, horizon = env.num_envs, env.n_objectives, env.max_episode_steps
    if max_steps is not None:
        horizon = min(horizon, int(max_steps))
    held = None if callable(preferences) else np.asarray(preferences, dtype=float)
    obs, _ = env.reset(seed=seeds)
    if on_reset is not None:
        on_reset()
    returns = np.zeros((copies, d))
    rewards = np.zeros((copies, env.max_episode_steps, d)) if keep_rewards else None
    lengths = np.zeros(copies, dtype=np.int64)
    terminated = np.zeros(copies, dtype=bool)
    active = np.ones(copies, dtype=bool)
    actions = np.zeros((copies, env.n_agents, env.action_dim))
    steps = t = 0
    while active.any() and t < horizon:
        idx = np.flatnonzero(active)
        w = held if held is not None else preferences(t)
        actions[:] = 0.0
        actions[idx] = policy(obs[idx], w[idx])
        obs, reward, term, trunc, _ = env.step(actions, active=active)
        returns[idx] += reward[idx]
        if rewards is not None:
            rewards[idx, t] = reward[idx]
        lengths[idx] += 1
        steps += len(idx)
        terminated |= term & active
        ended = (term | trunc) & active
        active &= ~ended
        t += 1
        if on_step is not None:
            on_step(t, int(ended.sum()))
    return Rollout(returns=returns, lengths=lengths, terminated=terminated, rewards=rewards,
                   env_steps=steps)
