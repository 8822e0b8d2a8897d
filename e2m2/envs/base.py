"""The batched-environment API shared by every batched env: seeding, action checks, checkpoints.

Pure numpy: this module imports neither MuJoCo nor Gymnasium, so the analytic task
(:mod:`e2m2.envs.analytic`) runs without them. The MaMuJoCo stepper (:mod:`e2m2.envs.batched`)
builds on the same base.

Array API (Gymnasium vector-env style, same-step autoreset)::

    obs, info = env.reset(seed=0)                       # obs [N, agents, obs_dim]
    obs, rewards, terminated, truncated, info = env.step(actions)   # actions [N, agents, act]
    info["state"]        [N, state_dim]  global state of the returned observation
    info["final_obs"]    [N, agents, obs_dim]  last observation of copies that just ended
    info["final_state"]  [N, state_dim]

``reset(seed=s)`` seeds copy ``n`` with ``s + n`` (a list gives each copy its own seed);
``step(actions, active=mask)`` advances only the copies where ``mask`` is true (the others'
rows are left unchanged and their rewards are 0). ``get_state``/``set_state`` save and restore
everything needed to continue bit for bit; ``rng_states``/``set_rng_states`` the generators.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from e2m2.envs.registry import Scenario


def np_random(seed: int | None = None) -> np.random.Generator:
    """The generator Gymnasium's ``seeding.np_random(seed)`` gives (PCG64 of a SeedSequence).

    ``None`` draws fresh entropy, as Gymnasium does for an environment that was never seeded.
    """
    if seed is not None and not (isinstance(seed, int) and seed >= 0):
        raise ValueError(f"seed={seed!r} is not allowed: None or an integer >= 0")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))


class BatchedEnvBase:
    """Shared attributes, seeding, action checks and generator checkpoints of the batched envs.

    Subclasses call :meth:`_init_batch` first in ``__init__``, set the sizes below, and
    implement ``reset``, ``step``, ``get_state``, ``set_state`` and ``close``.
    """

    scenario: Scenario
    num_envs: int
    autoreset: bool
    n_agents: int
    obs_dim: int
    state_dim: int
    action_dim: int
    n_objectives: int
    objective_names: tuple[str, ...]
    max_episode_steps: int

    def _init_batch(self, scenario: Scenario, num_envs: int, autoreset: bool) -> None:
        """Check ``num_envs`` and set up the copies' step counters and (unseeded) generators."""
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs={num_envs!r} is not allowed: an integer >= 1")
        self.scenario = scenario
        self.num_envs = num_envs
        self.autoreset = autoreset
        self.objective_names = scenario.objective_names
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self.elapsed = np.zeros(num_envs, dtype=np.int64)

    def _seed(self, seed: int | list[int] | None) -> None:
        if seed is None:
            return
        seeds = [seed + n for n in range(self.num_envs)] if isinstance(seed, int | np.integer) \
            else list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset(seed=...) got {len(seeds)} seeds for {self.num_envs} copies")
        for n, s in enumerate(seeds):
            self._rngs[n] = np_random(int(s))

    def _rng(self, n: int) -> np.random.Generator:
        if self._rngs[n] is None:  # as Gymnasium: never seeded -> a random seed
            self._rngs[n] = np_random()
        return self._rngs[n]

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        actions = np.asarray(actions, dtype=np.float64)
        expected = (self.num_envs, self.n_agents, self.action_dim)
        if actions.shape != expected:
            raise ValueError(f"actions have shape {actions.shape}; expected {expected} "
                             "(copies, agents, action_dim)")
        if not np.isfinite(actions).all():
            bad = np.argwhere(~np.isfinite(actions))[0]
            raise ValueError(f"non-finite action {actions[tuple(bad)]} at (copy, agent, joint)="
                             f"{tuple(int(i) for i in bad)}")
        return actions

    def rng_states(self) -> list[dict | None]:
        """Bit-generator states of every copy (for checkpoints)."""
        return [None if r is None else r.bit_generator.state for r in self._rngs]

    def set_rng_states(self, states: list[dict | None]) -> None:
        for n, st in enumerate(states):
            if st is None:
                self._rngs[n] = None
            else:
                self._rngs[n] = np_random(0)
                self._rngs[n].bit_generator.state = st

    # --- the API every batched env implements (module docstring) ----------------------------
    def reset(self, seed: int | list[int] | None = None) -> tuple[np.ndarray, dict]:
        raise NotImplementedError

    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        raise NotImplementedError

    def get_state(self) -> dict[str, Any]:
        raise NotImplementedError

    def set_state(self, state: dict[str, Any]) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError
