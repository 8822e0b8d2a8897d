r"""A tiny two-objective, multi-agent task whose Pareto front is known in closed form.

For learning tests and teaching; pure numpy (the PettingZoo wrapper is
:mod:`e2m2.envs.analytic_parallel`). ``n`` agents (default 2) each choose one torque-like action
:math:`a_i \in [-1, 1]` at every one of :math:`T` steps (default 5; episodes are truncated,
never terminated). Let

.. math::
    u = \frac{1}{n}\sum_i a_i, \qquad
    \theta = \frac{\pi}{4}(1 + u) \in [0, \tfrac{\pi}{2}], \qquad
    g = 1 - \frac{1}{n}\sum_i (a_i - u)^2 \in [0, 1],

and the team's vector reward at every step is :math:`r = g\,(\cos\theta, \sin\theta)`.
The joint action trades objective ``x`` against ``y`` through :math:`\theta`, and the agents
must agree (:math:`g < 1` shrinks the reward whenever they disagree): a coordination task.
Each agent observes the elapsed fraction of the episode and a one-hot of its index; the
global state is the elapsed fraction.

**Optimal action for a preference** :math:`w = (w_0, w_1)`, :math:`w > 0`. A step's utility is
:math:`w\cdot r = g\,(w_0\cos\theta + w_1\sin\theta) = g\,\lVert w\rVert\cos(\theta - \theta^*)`
with :math:`\theta^* = \operatorname{atan2}(w_1, w_0) \in (0, \pi/2)`. It is maximised by
:math:`g = 1` (all agents equal) and :math:`\theta = \theta^*`, i.e.
:math:`a_i^* = u^* = 4\theta^*/\pi - 1` for every agent at every step (steps are independent,
so the optimal policy is stationary). The optimal return is
:math:`V^*(w) = T(\cos\theta^*, \sin\theta^*)`.

**Exact front.** Every achievable return is a sum of :math:`T` vectors of norm at most 1 in
the positive quadrant, so it lies in the quarter disc of radius :math:`T`, and every point of
the disc's arc is reached (constant :math:`\theta`). A point :math:`q` of the quadrant with
:math:`\lVert q\rVert < T` is strictly dominated by :math:`Tq/\lVert q\rVert`, so the Pareto
front is the arc :math:`\{T(\cos\theta, \sin\theta) : \theta \in [0, \pi/2]\}`; the set of
achievable returns (with mixtures) is the convex quarter disc, so linear preferences reach
every point of the front.

**Hypervolume.** With reference point :math:`(0, 0)` the whole front dominates
:math:`\pi T^2 / 4`. For the finite set of optimal returns on a preference sweep (angles
:math:`\theta_1 < \dots < \theta_m`, so :math:`x_1 > \dots > x_m` and :math:`y_1 < \dots < y_m`)
and a reference point :math:`(\rho_0, \rho_1)` below all of them,

.. math::
    HV = \sum_{k=1}^{m} (x_k - x_{k+1})(y_k - \rho_1), \qquad x_{m+1} := \rho_0,

which :func:`optimal_sweep_hypervolume` evaluates.
"""

from __future__ import annotations

import numpy as np

from e2m2.envs.base import BatchedEnvBase
from e2m2.envs.registry import Scenario


def optimal_action(preferences: np.ndarray) -> np.ndarray:
    """The optimal common action :math:`u^*(w) = 4\\,\\mathrm{atan2}(w_1, w_0)/\\pi - 1`."""
    w = np.atleast_2d(np.asarray(preferences, dtype=np.float64))
    return 4.0 * np.arctan2(w[:, 1], w[:, 0]) / np.pi - 1.0


def optimal_returns(preferences: np.ndarray, horizon: int = 5) -> np.ndarray:
    """:math:`V^*(w) = T(\\cos\\theta^*, \\sin\\theta^*)` for each preference, shape (m, 2)."""
    w = np.atleast_2d(np.asarray(preferences, dtype=np.float64))
    theta = np.arctan2(w[:, 1], w[:, 0])
    return horizon * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def optimal_sweep_hypervolume(preferences: np.ndarray, reference_point=(0.0, 0.0),
                              horizon: int = 5) -> float:
    """The closed-form hypervolume of the optimal returns on a sweep (module docstring)."""
    pts = optimal_returns(preferences, horizon)
    pts = pts[np.argsort(-pts[:, 0])]
    x_next = np.append(pts[1:, 0], reference_point[0])
    return float(np.sum((pts[:, 0] - x_next) * (pts[:, 1] - reference_point[1])))


def front_hypervolume(horizon: int = 5) -> float:
    """Hypervolume of the whole (continuous) front with reference point (0, 0): pi T^2 / 4."""
    return np.pi * horizon**2 / 4.0


def _reward(actions: np.ndarray) -> np.ndarray:
    """Vector reward for joint actions of shape (..., n_agents) -> (..., 2)."""
    a = np.clip(actions, -1.0, 1.0)
    u = a.mean(axis=-1)
    g = 1.0 - np.mean((a - u[..., None]) ** 2, axis=-1)
    theta = 0.25 * np.pi * (1.0 + u)
    return np.stack([g * np.cos(theta), g * np.sin(theta)], axis=-1)


class BatchedAnalytic(BatchedEnvBase):
    """N copies of the analytic task behind the batched-stepper API."""

    def __init__(self, scenario: Scenario, num_envs: int, autoreset: bool = True,
                 n_agents: int = 2, horizon: int | None = None) -> None:
        if not (isinstance(n_agents, int) and n_agents >= 2):
            raise ValueError(f"n_agents={n_agents!r} is not allowed: an integer >= 2")
        horizon = scenario.max_episode_steps if horizon is None else horizon
        if not (isinstance(horizon, int) and horizon >= 1):
            raise ValueError(f"horizon={horizon!r} is not allowed: an integer >= 1")
        self._init_batch(scenario, num_envs, autoreset)
        self.n_agents = n_agents
        self.agents = [f"agent_{i}" for i in range(n_agents)]
        self.obs_dim = 1 + n_agents
        self.state_dim = 1
        self.action_dim = 1
        self.obs_dims = [self.obs_dim] * n_agents
        self.action_dims = [1] * n_agents
        self.n_objectives = 2
        self.max_episode_steps = horizon

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        t = (self.elapsed / self.max_episode_steps)[:, None]
        obs = np.zeros((self.num_envs, self.n_agents, self.obs_dim))
        obs[:, :, 0] = t
        obs[:, np.arange(self.n_agents), 1 + np.arange(self.n_agents)] = 1.0
        return obs, t.copy()

    def reset(self, seed: int | list[int] | None = None):
        self._seed(seed)  # the task is deterministic; seeds are accepted for API parity
        self.elapsed[:] = 0
        obs, state = self._observe()
        return obs, {"state": state}

    def step(self, actions: np.ndarray, active: np.ndarray | None = None):
        actions = self._check_actions(actions)
        stepped = np.ones(self.num_envs, bool) if active is None else np.asarray(active, bool)
        rewards = _reward(actions[..., 0])
        rewards[~stepped] = 0.0
        self.elapsed[stepped] += 1
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = stepped & (self.elapsed >= self.max_episode_steps)
        obs, state = self._observe()
        info = {"state": state}
        if self.autoreset:
            info["final_obs"], info["final_state"] = obs.copy(), state.copy()
            self.elapsed[truncated] = 0
            obs, state = self._observe()
            info["state"] = state
        return obs, rewards, terminated, truncated, info

    def get_state(self) -> dict:
        return {"elapsed": self.elapsed.copy(), "rngs": self.rng_states()}

    def set_state(self, state: dict) -> None:
        self.elapsed[:] = np.asarray(state["elapsed"])
        self.set_rng_states(list(state["rngs"]))

    def close(self) -> None:
        pass
