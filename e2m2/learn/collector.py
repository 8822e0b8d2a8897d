"""Data collection: N env copies stepped together, each owned by a run with its own preference.

Copy ``i`` belongs to run ``run_of[i]`` and draws everything random that collection needs
(its episode preferences, its warm-up actions, its exploration noise) from that run's
generator, in copy order. Each copy holds its preference ``w`` for the whole episode and keeps
its own episode return and length (MOMA-AC samples a new ``w`` uniformly on the simplex at
every episode start). A single run on one copy is the case ``N = 1``; nothing else changes.
With ``fixed_preferences`` (an outer loop's grid, one row per copy) every episode of copy ``i``
uses row ``i`` instead, and no preference is drawn from any generator.

The whole collector (env physics, observations, preferences, episode bookkeeping and every
generator) round-trips through :meth:`Collector.state_dict` / :meth:`Collector.load_state_dict`,
which is what makes a resumed run equal an uninterrupted one bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from e2m2.learn.logs import NonFiniteError
from e2m2.preferences import sample_simplex, validate_preferences

Policy = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Deterministic actions ``[N, A, act]`` from observations ``[N, A, O]`` and preferences
``[N, d]``."""


@dataclass(frozen=True)
class Transitions:
    """One env step of every copy: the replay rows, in :meth:`ReplayBuffer.add` order."""

    obs: np.ndarray
    """``[N, A, O]`` observations the actions were chosen from."""
    state: np.ndarray
    """``[N, S]`` global states (the centralised critic's input)."""
    actions: np.ndarray
    """``[N, A, act]`` actions taken (noise included), in [-1, 1]."""
    rewards: np.ndarray
    """``[N, d]`` reward vectors."""
    next_obs: np.ndarray
    """``[N, A, O]`` next observations (the final ones where an episode ended)."""
    next_state: np.ndarray
    """``[N, S]`` next states (the final ones where an episode ended)."""
    terminated: np.ndarray
    """``[N]`` 1.0 for a true termination; a time-limit truncation is 0 (keeps bootstrapping)."""
    preferences: np.ndarray
    """``[N, d]`` the preference each copy acted under."""

    def replay_rows(self, rows: Any = slice(None)) -> tuple[np.ndarray, ...]:
        """The arguments of :meth:`e2m2.learn.replay.ReplayBuffer.add` for ``rows``."""
        return (self.obs[rows], self.state[rows], self.actions[rows], self.rewards[rows],
                self.next_obs[rows], self.next_state[rows], self.terminated[rows],
                self.preferences[rows])


@dataclass(frozen=True)
class Episode:
    """A training episode that just ended."""

    copy: int
    """The env copy it ran on."""
    run: int
    """The run that copy belongs to."""
    length: int
    """Env steps of the episode."""
    terminated: bool
    """True when it ended by termination (a fall), False at the time limit."""
    preference: np.ndarray
    """``[d]`` the preference it was collected under."""
    returns: np.ndarray
    """``[d]`` undiscounted return per objective."""


def _check_finite(**arrays: np.ndarray) -> None:
    """Raise :class:`NonFiniteError` naming the first non-finite array and its env copy (a NaN
    that reached the replay would poison every later update)."""
    for name, array in arrays.items():
        if not np.isfinite(array).all():
            copies = np.flatnonzero(~np.isfinite(array.reshape(len(array), -1)).all(axis=1))
            raise NonFiniteError(f"{name} from the environment is not finite (env copy "
                                 f"{int(copies[0])})")


class Collector:
    """Steps the copies of a batched env; see the module docstring.

    Args:
        env: a batched env (:func:`e2m2.envs.make_batched`) of ``N`` copies with autoreset.
        rngs: one generator per run.
        run_of: the run of every copy (``N`` indices into ``rngs``); default: all copies
            belong to run 0.
        exploration_noise: std of the Gaussian noise added to the policy's actions.
        run_names: how errors name each run (default ``run <k>``).
        fixed_preferences: ``[N, d]``, or None (the default: a preference drawn uniformly on
            the simplex at every episode start). When given, every episode of copy ``i`` is
            collected under row ``i`` and the copies' generators draw no preference (outer-loop
            methods: sub-policy ``p`` is only ever trained on its own ``w_p``).
    """

    def __init__(self, env: Any, rngs: Sequence[np.random.Generator],
                 run_of: Sequence[int] | None = None, exploration_noise: float = 0.1,
                 run_names: Sequence[str] | None = None,
                 fixed_preferences: np.ndarray | None = None):
        n = env.num_envs
        self.env = env
        self.rngs = list(rngs)
        self.run_of = np.zeros(n, dtype=np.int64) if run_of is None else np.asarray(run_of)
        if self.run_of.shape != (n,) or not all(0 <= r < len(self.rngs) for r in self.run_of):
            raise ValueError(f"run_of={list(self.run_of)} must give each of the {n} env copies "
                             f"a run in [0, {len(self.rngs)})")
        self.exploration_noise = float(exploration_noise)
        self.run_names = (list(run_names) if run_names is not None
                          else [f"run {k}" for k in range(len(self.rngs))])
        d = env.n_objectives
        self._action_shape = (env.n_agents, env.action_dim)
        self.obs = self.state = None
        self.preferences = np.zeros((n, d))
        self.fixed_preferences = None
        if fixed_preferences is not None:
            fixed = validate_preferences(fixed_preferences, d)
            if fixed.shape != (n, d):
                raise ValueError(f"fixed_preferences has shape {fixed.shape}; one preference "
                                 f"per env copy, shape ({n}, {d}), is needed")
            self.fixed_preferences = fixed.copy()
        self.episode_returns = np.zeros((n, d))
        self.episode_lengths = np.zeros(n, dtype=np.int64)

    @property
    def num_copies(self) -> int:
        """N, the env copies stepped per call of :meth:`step`."""
        return len(self.run_of)

    def reset(self, seed: int | list[int]) -> None:
        """Reset every copy (``env.reset(seed=seed)``), then draw each copy's first preference."""
        self.obs, info = self.env.reset(seed=seed)
        self.state = info["state"]
        for i in range(self.num_copies):
            self.preferences[i] = self._new_preference(i)

    def _rng(self, copy: int) -> np.random.Generator:
        return self.rngs[self.run_of[copy]]

    def _new_preference(self, copy: int) -> np.ndarray:
        if self.fixed_preferences is not None:  # no draw: the copy's generator is untouched
            return self.fixed_preferences[copy].copy()
        return sample_simplex(self._rng(copy), 1, self.preferences.shape[1])[0]

    def _actions(self, policy: Policy | None) -> np.ndarray:
        """Uniform random actions (``policy=None``, the warm-up), else the policy's actions
        plus clipped Gaussian exploration noise."""
        n = self.num_copies
        if policy is None:
            low = -np.ones(self._action_shape)
            return np.stack([self._rng(i).uniform(low, 1.0) for i in range(n)])
        actions = policy(self.obs, self.preferences).astype(np.float64)
        if not np.isfinite(actions).all():
            copy = int(np.flatnonzero(~np.isfinite(actions.reshape(len(actions), -1)).all(
                axis=1))[0])
            raise NonFiniteError(f"actor output (action) is not finite (env copy {copy}, "
                                 f"{self.run_names[int(self.run_of[copy])]})")
        noise = np.stack([self._rng(i).normal(0.0, self.exploration_noise, self._action_shape)
                          for i in range(n)])
        return np.clip(actions + noise, -1.0, 1.0)

    def step(self, policy: Policy | None) -> tuple[Transitions, list[Episode]]:
        """One env step of every copy; returns its transitions and the episodes that ended
        (whose copies have been reset by the env and drew a new preference)."""
        actions = self._actions(policy)
        next_obs, rewards, terminated, truncated, info = self.env.step(actions)
        done = np.logical_or(terminated, truncated)
        real_next_obs, real_next_state = next_obs, info["state"]
        if done.any():
            real_next_obs = np.where(done[:, None, None], info["final_obs"], next_obs)
            real_next_state = np.where(done[:, None], info["final_state"], info["state"])
        _check_finite(observation=next_obs, final_observation=real_next_obs,
                      state=info["state"], final_state=real_next_state, reward=rewards)
        batch = Transitions(self.obs, self.state, actions, rewards, real_next_obs,
                            real_next_state, terminated.astype(np.float32),
                            self.preferences.copy())
        self.episode_returns = self.episode_returns + rewards
        self.episode_lengths += 1
        self.obs, self.state = next_obs, info["state"]
        finished = []
        for i in np.flatnonzero(done):
            finished.append(Episode(int(i), int(self.run_of[i]), int(self.episode_lengths[i]),
                                    bool(terminated[i]), self.preferences[i].copy(),
                                    self.episode_returns[i].copy()))
            self.episode_returns[i] = 0.0
            self.episode_lengths[i] = 0
            self.preferences[i] = self._new_preference(i)
        return batch, finished

    # --- checkpointing ----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Env physics and generators, observations, preferences and episode bookkeeping (numpy
        arrays and plain values; :mod:`e2m2.learn.checkpoint` stores them as tensors)."""
        return {"env": self.env.get_state(), "obs": self.obs, "state": self.state,
                "preferences": self.preferences, "episode_returns": self.episode_returns,
                "episode_lengths": self.episode_lengths, "run_of": self.run_of,
                "rngs": [rng.bit_generator.state for rng in self.rngs]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (same number of copies and runs required)."""
        if list(state["run_of"]) != list(self.run_of) or len(state["rngs"]) != len(self.rngs):
            raise ValueError(f"collector state is for copies of runs {list(state['run_of'])}, "
                             f"this collector has {list(self.run_of)}")
        self.env.set_state(state["env"])
        self.obs, self.state = state["obs"], state["state"]
        self.preferences = np.array(state["preferences"], dtype=np.float64)
        self.episode_returns = np.array(state["episode_returns"], dtype=np.float64)
        self.episode_lengths = np.array(state["episode_lengths"], dtype=np.int64)
        for rng, rng_state in zip(self.rngs, state["rngs"], strict=True):
            rng.bit_generator.state = rng_state
