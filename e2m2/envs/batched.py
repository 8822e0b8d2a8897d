"""The batched stepper: N copies of a MaMuJoCo scenario behind one array API (:mod:`.base`).

One ``MjModel`` and N ``MjData``. Each step writes the joint torques of every copy, runs
``mj_step`` (frame skip) and ``mj_rnePostConstraint`` exactly as Gymnasium's ``MujocoEnv`` does,
copies ``qpos``/``qvel``/``cfrc_ext``/torso ``xpos`` into preallocated arrays, and then builds
states, observations (precomputed gather indices from MaMuJoCo's ``observation_factorization``),
vector rewards, termination and truncation for all copies with a handful of array operations.
No PettingZoo or Gymnasium environment is stepped, so the Python overhead per copy is a few
microseconds on top of the physics.

The robot's reward terms, health check, state layout and reset noise come from its
:class:`~e2m2.envs.robots.RobotSpec` (data, checked against the Gymnasium robot at
construction); nothing here branches on a robot's name. Partition and observations come from
MaMuJoCo itself, through one reference environment.

Copy ``n`` reset with seed ``s + n`` reproduces, bit for bit, MaMuJoCo's environment reset with
seed ``s + n`` and fed the same actions (``tests/test_envs.py`` checks it), including the
automatic resets after termination or truncation, which draw from the copy's own generator as
``env.reset()`` without a seed would.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from e2m2.envs.base import BatchedEnvBase
from e2m2.envs.mamujoco import MultiObjectiveMaMuJoCo
from e2m2.envs.registry import Scenario
from e2m2.envs.robots import (
    GYMNASIUM_KEYWORDS,
    HEALTH_PLANAR,
    HEALTH_TORSO_Z,
    NOISE_UNIFORM,
    RobotSpec,
    get_robot,
)

_INTEGRATION_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_ABSENT = object()


def _plain(value: Any) -> Any:
    return tuple(value) if isinstance(value, list | tuple | np.ndarray) else value


def _check_spec(spec: RobotSpec, base: Any, scenario: Scenario) -> None:
    """The spec's Gymnasium parameters must be the built robot's (it stores each as ``_<name>``)."""
    for name in GYMNASIUM_KEYWORDS:
        ours = getattr(spec, name)
        theirs = getattr(base, "_" + name, _ABSENT)
        same = (theirs is _ABSENT if ours is None
                else theirs is not _ABSENT and _plain(ours) == _plain(theirs))
        if not same:
            raise ValueError(f"{scenario.name}: RobotSpec {spec.name}.{name}={ours!r} in "
                             f"e2m2.envs.robots disagrees with Gymnasium's {spec.name}-v5 "
                             f"({'no such parameter' if theirs is _ABSENT else repr(theirs)})")


class BatchedMaMuJoCo(BatchedEnvBase):
    """N copies of a MaMuJoCo scenario stepped together (see the module docstring)."""

    def __init__(self, scenario: Scenario, num_envs: int, autoreset: bool = True,
                 observations: str = "paper", **options: Any) -> None:
        self._init_batch(scenario, num_envs, autoreset)
        if not scenario.has_batched_stepper:
            raise ValueError(f"the batched stepper does not support {scenario.name} yet "
                             "(its registry entry has has_batched_stepper=False); use "
                             "e2m2.envs.make")
        robot = get_robot(scenario.robot)
        # One reference environment gives the model, the partition and the observation map.
        self.reference = MultiObjectiveMaMuJoCo(scenario, observations, **options)
        spec = robot.configured(self.reference.options)  # the scenario's options applied
        mamujoco = self.reference.mamujoco
        base = mamujoco.single_agent_env.unwrapped
        _check_spec(spec, base, scenario)
        missing = {t for o in scenario.objectives for t in o.terms} - set(spec.reward_terms)
        if missing:
            raise ValueError(f"{scenario.name}: objectives sum {sorted(missing)}, which "
                             f"{spec.name} does not pay (it pays {spec.reward_terms})")
        self.robot = spec
        self.model = base.model
        self.datas = [mujoco.MjData(self.model) for _ in range(num_envs)]
        self.frame_skip = int(base.frame_skip)
        self.dt = float(base.dt)
        self.max_episode_steps = int(mamujoco.single_agent_env.spec.max_episode_steps)
        self.n_objectives = scenario.n_objectives
        self.agents = list(mamujoco.possible_agents)
        self.n_agents = len(self.agents)

        # --- robot constants, from the spec ---
        self._forward_weight = float(spec.forward_reward_weight)
        self._ctrl_weight = float(spec.ctrl_cost_weight)
        self._noise = float(spec.reset_noise_scale)
        self._uniform_qvel_noise = spec.velocity_noise == NOISE_UNIFORM
        self._x_from_qpos = spec.main_body is None
        self._main_body = 0 if self._x_from_qpos else self.model.body(spec.main_body).id
        self._velocity_clip = spec.state_velocity_clip
        # the health check of the spec's kind (None: always healthy, never terminates)
        self._healthy = {None: None, HEALTH_TORSO_Z: self._healthy_torso_z,
                         HEALTH_PLANAR: self._healthy_planar}[spec.health]
        if spec.health is not None:
            self._healthy_reward = float(spec.healthy_reward)
            self._terminate_when_unhealthy = bool(spec.terminate_when_unhealthy)
            self._z_lo, self._z_hi = (float(z) for z in spec.healthy_z_range)
        if spec.health == HEALTH_PLANAR:
            self._angle_lo, self._angle_hi = (float(a) for a in spec.healthy_angle_range)
            self._state_range = (None if spec.healthy_state_range is None else
                                 tuple(float(r) for r in spec.healthy_state_range))
        self._planar = spec.health == HEALTH_PLANAR
        self._has_contact = spec.contact_cost_weight is not None
        if self._has_contact:
            self._contact_weight = float(spec.contact_cost_weight)
            self._force_lo, self._force_hi = (float(f) for f in spec.contact_force_range)
        self._skip_qpos = spec.skipped_qpos
        self._include_cfrc = bool(spec.include_cfrc_ext_in_observation)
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
        too); only the state clips the velocities to the spec's ``state_velocity_clip``, as
        the Gymnasium robot does, while MaMuJoCo's observations read them unclipped.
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
        if self._velocity_clip is not None:
            c = self._velocity_clip
            np.clip(state[:, nq: nq + nv], -c, c, out=state[:, nq: nq + nv])
        return self._obs.copy(), state

    def _reset_copy(self, n: int) -> None:
        d = self.datas[n]
        rng = self._rng(n)
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = self._init_qpos + rng.uniform(low=-self._noise, high=self._noise,
                                                  size=self.model.nq)
        if self._uniform_qvel_noise:
            d.qvel[:] = self._init_qvel + rng.uniform(low=-self._noise, high=self._noise,
                                                      size=self.model.nv)
        else:
            d.qvel[:] = self._init_qvel + self._noise * rng.standard_normal(self.model.nv)
        mujoco.mj_forward(self.model, d)
        self.elapsed[n] = 0
        self._read(n)

    def _healthy_torso_z(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """:data:`~e2m2.envs.robots.HEALTH_TORSO_Z`: finite state, ``qpos[2]`` in [lo, hi]."""
        z = qpos[:, 2]
        return (np.isfinite(qpos).all(axis=1) & np.isfinite(qvel).all(axis=1)
                & (self._z_lo <= z) & (z <= self._z_hi))

    def _healthy_planar(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """:data:`~e2m2.envs.robots.HEALTH_PLANAR`: height, angle (and state) in open ranges."""
        z, angle = qpos[:, 1], qpos[:, 2]
        healthy = ((self._z_lo < z) & (z < self._z_hi)
                   & (self._angle_lo < angle) & (angle < self._angle_hi))
        if self._state_range is not None:
            state = np.concatenate([qpos, qvel], axis=1)[:, 2:]
            lo, hi = self._state_range
            healthy &= ((lo < state) & (state < hi)).all(axis=1)
        return healthy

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
        terminated = np.zeros(self.num_envs, dtype=bool)
        if self._healthy is not None:
            healthy = self._healthy(self._qpos[rows], self._qvel[rows])
            terms["reward_survive"] = healthy * self._healthy_reward
            terminated[rows] = ~healthy & self._terminate_when_unhealthy
        if self._planar:
            terms["z_distance_from_origin"] = self._qpos[rows, 1] - self._init_qpos[1]
        if self._has_contact:
            forces = np.clip(self._cfrc[rows], self._force_lo, self._force_hi)
            terms["reward_contact"] = -(self._contact_weight * np.sum(
                np.square(forces).reshape(len(rows), -1), axis=1))
        rewards = np.zeros((self.num_envs, self.n_objectives))
        for k, objective in enumerate(self.scenario.objectives):
            rewards[rows, k] = objective.total(terms)  # the same sum as the ParallelEnv's
        truncated = np.zeros(self.num_envs, dtype=bool)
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
