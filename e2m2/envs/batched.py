"""The batched stepper: N copies of a MaMuJoCo scenario behind one array API.

One ``MjModel`` and N ``MjData``. Each step writes the joint torques of every copy, runs
``mj_step`` (frame skip) and ``mj_rnePostConstraint`` exactly as Gymnasium's ``MujocoEnv`` does,
copies ``qpos``/``qvel``/``cfrc_ext``/torso ``xpos`` into preallocated arrays, and then builds
states, observations (precomputed gather indices from MaMuJoCo's ``observation_factorization``),
vector rewards, termination and truncation for all copies with a handful of array operations.
No PettingZoo or Gymnasium environment is stepped, so the Python overhead per copy is a few
microseconds on top of the physics.

Copy ``n`` reset with seed ``s + n`` reproduces, bit for bit, MaMuJoCo's environment reset with
seed ``s + n`` and fed the same actions (``tests/test_envs.py`` checks it), including the
automatic resets after termination or truncation, which draw from the copy's own generator as
``env.reset()`` without a seed would.

Array API (Gymnasium vector-env style, same-step autoreset)::

    obs, info = env.reset(seed=0)                       # obs [N, agents, obs_dim]
    obs, rewards, terminated, truncated, info = env.step(actions)   # actions [N, agents, act]
    info["state"]        [N, state_dim]  global state of the returned observation
    info["final_obs"]    [N, agents, obs_dim]  last observation of copies that just ended
    info["final_state"]  [N, state_dim]
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import seeding

from e2m2.envs.mamujoco import MultiObjectiveMaMuJoCo
from e2m2.envs.registry import Scenario

_INTEGRATION_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


class BatchedEnvBase:
    """Shared attributes and seeding of the batched environments."""

    scenario: Scenario
    num_envs: int
    n_agents: int
    obs_dim: int
    state_dim: int
    action_dim: int
    n_objectives: int
    objective_names: tuple[str, ...]
    max_episode_steps: int

    def _init_generators(self) -> None:
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self.elapsed = np.zeros(self.num_envs, dtype=np.int64)

    def _seed(self, seed: int | list[int] | None) -> None:
        if seed is None:
            return
        seeds = [seed + n for n in range(self.num_envs)] if isinstance(seed, int | np.integer) \
            else list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset(seed=...) got {len(seeds)} seeds for {self.num_envs} copies")
        for n, s in enumerate(seeds):
            self._rngs[n], _ = seeding.np_random(int(s))

    def _rng(self, n: int) -> np.random.Generator:
        if self._rngs[n] is None:  # as Gymnasium: never seeded -> a random seed
            self._rngs[n], _ = seeding.np_random()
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
                self._rngs[n], _ = seeding.np_random(0)
                self._rngs[n].bit_generator.state = st


class BatchedMaMuJoCo(BatchedEnvBase):
    """N copies of a MaMuJoCo scenario stepped together (see the module docstring)."""

    def __init__(self, scenario: Scenario, num_envs: int, autoreset: bool = True,
                 **options: Any) -> None:
        if not (isinstance(num_envs, int) and num_envs >= 1):
            raise ValueError(f"num_envs={num_envs!r} is not allowed: an integer >= 1")
        if not scenario.complete:
            raise ValueError(f"the batched stepper does not support {scenario.name} yet "
                             "(its registry entry is marked incomplete); use e2m2.envs.make")
        self.scenario = scenario
        self.num_envs = num_envs
        self.autoreset = autoreset
        # One reference environment gives the model, the partition and the observation map.
        self.reference = MultiObjectiveMaMuJoCo(scenario, **options)
        mamujoco = self.reference.mamujoco
        base = mamujoco.single_agent_env.unwrapped
        self._base = base
        self.model = base.model
        self.datas = [mujoco.MjData(self.model) for _ in range(num_envs)]
        self.frame_skip = int(base.frame_skip)
        self.dt = float(base.dt)
        self.max_episode_steps = int(mamujoco.single_agent_env.spec.max_episode_steps)
        self.objective_names = scenario.objective_names
        self.n_objectives = scenario.n_objectives
        self.agents = list(mamujoco.possible_agents)
        self.n_agents = len(self.agents)

        # --- robot constants (Gymnasium <robot>-v5's attribute names) ---
        # Ant: forward velocity of the main body's xpos, a healthy-z range that pays a survival
        # bonus and terminates, contact costs and cfrc_ext in the state. HalfCheetah: forward
        # velocity of qpos[0], none of the others. Robots beyond these two are marked
        # incomplete in the registry.
        self._forward_weight = float(base._forward_reward_weight)
        self._ctrl_weight = float(base._ctrl_cost_weight)
        self._noise = float(base._reset_noise_scale)
        self._has_health = hasattr(base, "_healthy_reward")
        self._has_contact = hasattr(base, "_contact_cost_weight")
        self._x_from_qpos = not hasattr(base, "_main_body")
        self._main_body = 0 if self._x_from_qpos else self.model.body(base._main_body).id
        # planar walkers (Walker2d, Hopper): health from the torso's height qpos[1] and angle
        # qpos[2] on open intervals (Hopper also bounds the whole state), velocities clipped to
        # [-10, 10] in the observation, uniform reset noise on the velocities too
        self._planar = hasattr(base, "_healthy_angle_range")
        if self._has_health:
            self._healthy_reward = float(base._healthy_reward)
            self._terminate_when_unhealthy = bool(base._terminate_when_unhealthy)
            self._z_lo, self._z_hi = (float(z) for z in base._healthy_z_range)
        if self._planar:
            self._angle_lo, self._angle_hi = (float(a) for a in base._healthy_angle_range)
            self._state_range = (tuple(float(r) for r in base._healthy_state_range)
                                 if hasattr(base, "_healthy_state_range") else None)
        if self._has_contact:
            self._contact_weight = float(base._contact_cost_weight)
            self._force_lo, self._force_hi = (float(f) for f in base._contact_force_range)
        self._skip_qpos = int(base.observation_structure["skipped_qpos"])
        self._include_cfrc = bool(getattr(base, "_include_cfrc_ext_in_observation", False))
        self._init_qpos = np.array(base.init_qpos)
        self._init_qvel = np.array(base.init_qvel)

        nq, nv, nb = self.model.nq, self.model.nv, self.model.nbody
        self.state_dim = nq - self._skip_qpos + nv + (nb - 1) * 6 * self._include_cfrc
        if self.state_dim != base.observation_space.shape[0]:
            raise ValueError(f"{scenario.name}: state layout not understood "
                             f"({self.state_dim} vs {base.observation_space.shape[0]})")

        # --- index arrays ---
        # actions [N, agents, act] -> ctrl [N, nu]: ctrl[:, j] = flat_actions[:, _ctrl_source[j]]
        partitions = mamujoco.agent_action_partitions
        self.action_dims = [len(p) for p in partitions]
        self.action_dim = max(self.action_dims)
        source = np.full(self.model.nu, -1)
        for i, part in enumerate(partitions):
            for k, node in enumerate(part):
                source[node.act_ids] = i * self.action_dim + k
        if (source < 0).any():
            raise ValueError(f"{scenario.name}: partition leaves actuators {np.where(source < 0)}")
        self._ctrl_source = source
        # state [N, S] (+ one zero column for padding) -> obs [N, agents, obs_dim]
        factor = mamujoco.observation_factorization
        if factor is None:
            raise ValueError(f"{scenario.name}: MaMuJoCo gives no observation factorization")
        self.obs_dims = [len(factor[a]) for a in self.agents]
        self.obs_dim = max(self.obs_dims)
        gather = np.full((self.n_agents, self.obs_dim), self.state_dim)  # pad -> zero column
        for i, a in enumerate(self.agents):
            gather[i, : len(factor[a])] = factor[a]
        self._obs_gather = gather

        # --- preallocated buffers ---
        n = num_envs
        self._qpos = np.zeros((n, nq))
        self._qvel = np.zeros((n, nv))
        self._cfrc = np.zeros((n, nb, 6))
        self._x_before = np.zeros(n)
        self._x_after = np.zeros(n)
        self._state_pad = np.zeros((n, self.state_dim + 1))  # last column stays 0
        self._obs = np.zeros((n, self.n_agents, self.obs_dim))
        self._init_generators()
        self._check_against_reference()

    # --- internals ------------------------------------------------------------------------
    def _read(self, n: int) -> None:
        d = self.datas[n]
        self._qpos[n] = d.qpos
        self._qvel[n] = d.qvel
        self._cfrc[n] = d.cfrc_ext
        self._x_after[n] = d.qpos[0] if self._x_from_qpos else d.xpos[self._main_body, 0]

    def _observe(self, rows: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every agent's observation and the global state (Gymnasium's ``_get_obs``),
        refreshed for ``rows`` (all copies if None); returns copies of the full arrays.

        Both clip cfrc_ext to the contact-force range (MaMuJoCo's Ant ``body_fn`` does it
        too); only the state clips Walker2d's and Hopper's velocities to [-10, 10], as the
        Gymnasium robot does, while MaMuJoCo's observations read them unclipped.
        """
        rows = slice(None) if rows is None else rows
        s = self._state_pad
        nq = self.model.nq - self._skip_qpos
        nv = self.model.nv
        s[rows, :nq] = self._qpos[rows, self._skip_qpos:]
        s[rows, nq: nq + nv] = self._qvel[rows]
        if self._include_cfrc:
            forces = np.clip(self._cfrc[rows, 1:], self._force_lo, self._force_hi)
            s[rows, nq + nv: self.state_dim] = forces.reshape(forces.shape[0], -1)
        self._obs[rows] = s[rows][:, self._obs_gather]
        state = s[:, : self.state_dim].copy()
        if self._planar:
            np.clip(state[:, nq: nq + nv], -10, 10, out=state[:, nq: nq + nv])
        return self._obs.copy(), state

    def _reset_copy(self, n: int) -> None:
        d = self.datas[n]
        rng = self._rng(n)
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = self._init_qpos + rng.uniform(low=-self._noise, high=self._noise,
                                                  size=self.model.nq)
        if self._planar:
            d.qvel[:] = self._init_qvel + rng.uniform(low=-self._noise, high=self._noise,
                                                      size=self.model.nv)
        else:
            d.qvel[:] = self._init_qvel + self._noise * rng.standard_normal(self.model.nv)
        mujoco.mj_forward(self.model, d)
        self.elapsed[n] = 0
        self._read(n)

    def _check_against_reference(self) -> None:
        """Our observation map must give MaMuJoCo's own observations (cheap, once)."""
        obs_ref, _ = self.reference.reset(seed=12345)
        self._seed([12345] + [0] * (self.num_envs - 1))
        self._reset_copy(0)
        obs, _ = self._observe()
        for i, a in enumerate(self.agents):
            if not np.array_equal(obs[0, i, : self.obs_dims[i]], obs_ref[a]):
                raise ValueError(f"{self.scenario.name}: these observation options are not "
                                 "supported by the batched stepper (observation map differs "
                                 "from MaMuJoCo's)")
        self._rngs = [None] * self.num_envs

    # --- public API -----------------------------------------------------------------------
    def reset(self, seed: int | list[int] | None = None) -> tuple[np.ndarray, dict]:
        """Reset every copy; ``seed`` int -> copy n gets ``seed + n``; a list gives each."""
        self._seed(seed)
        for n in range(self.num_envs):
            self._reset_copy(n)
        obs, state = self._observe()
        return obs, {"state": state}

    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        """Advance every copy (or only the ``active`` ones) by one environment step.

        Returns ``obs, rewards [N, d], terminated [N], truncated [N], info``. With
        ``autoreset`` (the default) copies that ended are reset at once and ``info`` holds
        their ``final_obs``/``final_state``; rows of inactive copies are left unchanged and
        their rewards are 0.
        """
        actions = self._check_actions(actions)
        # C order matters: numpy sums a strided row in another order (last-bit differences)
        ctrl = np.ascontiguousarray(actions.reshape(self.num_envs, -1)[:, self._ctrl_source])
        model, skip = self.model, self.frame_skip
        # only the active copies are simulated and recomputed (finished evaluation episodes
        # drop out at no cost)
        rows = np.arange(self.num_envs) if active is None else np.flatnonzero(active)
        for n in rows:
            d = self.datas[n]
            self._x_before[n] = self._x_after[n]  # the torso's x read after the last step
            d.ctrl[:] = ctrl[n]
            mujoco.mj_step(model, d, nstep=skip)
            mujoco.mj_rnePostConstraint(model, d)
            self._read(n)
        self.elapsed[rows] += 1

        # rewards of the stepped rows, exactly in Gymnasium's order of operations
        x_velocity = (self._x_after[rows] - self._x_before[rows]) / self.dt
        forward = x_velocity * self._forward_weight
        ctrl_cost = self._ctrl_weight * np.sum(np.square(ctrl[rows]), axis=1)
        terms = {"reward_forward": forward, "reward_ctrl": -ctrl_cost}
        healthy = np.ones(len(rows), dtype=bool)
        if self._has_health:
            qpos, qvel = self._qpos[rows], self._qvel[rows]
            if self._planar:
                z, angle = qpos[:, 1], qpos[:, 2]
                healthy = ((self._z_lo < z) & (z < self._z_hi)
                           & (self._angle_lo < angle) & (angle < self._angle_hi))
                if self._state_range is not None:
                    state = np.concatenate([qpos, qvel], axis=1)[:, 2:]
                    lo, hi = self._state_range
                    healthy &= ((lo < state) & (state < hi)).all(axis=1)
            else:
                z = qpos[:, 2]
                healthy = (np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1)
                           & (self._z_lo <= z) & (z <= self._z_hi))
            terms["reward_survive"] = healthy * self._healthy_reward
        if self._has_contact:
            forces = np.clip(self._cfrc[rows], self._force_lo, self._force_hi)
            terms["reward_contact"] = -(self._contact_weight * np.sum(
                np.square(forces).reshape(len(rows), -1), axis=1))
        rewards = np.zeros((self.num_envs, self.n_objectives))
        for k, objective in enumerate(self.scenario.objectives):
            total = terms[objective.terms[0]]
            for t in objective.terms[1:]:  # the same order as the ParallelEnv's sum
                total = total + terms[t]
            rewards[rows, k] = total
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        if self._has_health:
            terminated[rows] = ~healthy & self._terminate_when_unhealthy
        truncated[rows] = self.elapsed[rows] >= self.max_episode_steps

        obs, state = self._observe(rows)
        info: dict[str, Any] = {"state": state}
        done = terminated | truncated
        if self.autoreset:
            info["final_obs"] = obs
            info["final_state"] = state
            if done.any():
                ended = np.flatnonzero(done)
                for n in ended:
                    self._reset_copy(n)
                obs, state = self._observe(ended)
                info["state"] = state
        return obs, rewards, terminated, truncated, info

    # --- checkpointing ------------------------------------------------------------------
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit: physics, generators, step counters.

        MuJoCo's integration state determines the next ``mj_step``; the arrays read after the
        last step (``cfrc_ext`` and ``xpos`` lag the integrated ``qpos`` by one substep) are
        kept as they were, since recomputing them with ``mj_forward`` would differ.
        """
        size = mujoco.mj_stateSize(self.model, _INTEGRATION_STATE)
        physics = np.zeros((self.num_envs, size))
        for n, d in enumerate(self.datas):
            mujoco.mj_getState(self.model, d, physics[n], _INTEGRATION_STATE)
        return {"physics": physics, "elapsed": self.elapsed.copy(), "rngs": self.rng_states(),
                "qpos": self._qpos.copy(), "qvel": self._qvel.copy(),
                "cfrc_ext": self._cfrc.copy(), "torso_x": self._x_after.copy()}

    def set_state(self, state: dict[str, Any]) -> None:
        physics = np.asarray(state["physics"], dtype=np.float64)
        for n, d in enumerate(self.datas):
            mujoco.mj_setState(self.model, d, physics[n], _INTEGRATION_STATE)
        self._qpos[:] = np.asarray(state["qpos"])
        self._qvel[:] = np.asarray(state["qvel"])
        self._cfrc[:] = np.asarray(state["cfrc_ext"])
        self._x_after[:] = np.asarray(state["torso_x"])
        self.elapsed[:] = np.asarray(state["elapsed"])
        self.set_rng_states(list(state["rngs"]))

    def close(self) -> None:
        self.reference.close()
