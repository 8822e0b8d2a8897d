"""Multi-objective MaMuJoCo as a PettingZoo ParallelEnv with vector rewards (as MOMAland does).

This is the thin, reference wrapper: it runs Gymnasium-Robotics' own ``mamujoco_v1``
environment and only splits its scalar reward into the scenario's objectives, read from the
base environment's ``info`` terms. The batched stepper (:mod:`e2m2.envs.batched`) is the fast
path and is tested to agree with this wrapper exactly.

Objectives of ``Ant-2x4`` (Gymnasium ``Ant-v5`` reward terms and default weights):

==============  =====================================================================
``speed``       ``reward_forward`` = 1.0 * x-velocity of the torso (m/s)
                + ``reward_survive`` = 1.0 per step while healthy
                + ``reward_contact`` = -5e-4 * sum(clip(cfrc_ext, -1, 1)^2)  (small, <= 0)
``efficiency``  ``reward_ctrl`` = -0.5 * sum over the 8 torques of a^2  (<= 0)
==============  =====================================================================

``speed + efficiency`` equals Ant-v5's scalar reward for the same step.

The MaMuJoCo suite with MOMA-AC's objectives (Callaghan, Mason and Mannion, 2025):

=====================  =========================================  ==========================
scenario               ``speed``                                  second objective
=====================  =========================================  ==========================
``HalfCheetah-2x3/6x1`` ``reward_forward`` (x-velocity)           ``efficiency`` =
                                                                  ``reward_ctrl`` = -0.1 sum a^2
``Walker2d-2x3``       x-velocity + ``reward_survive`` (1/step)    ``efficiency`` = -1e-3 sum a^2
``Hopper-3x1``         x-velocity - 1e-3 sum a^2 + 1/step          ``height`` = 10 (z - z_0)
                                                                  - 1e-3 sum a^2 + 1/step
=====================  =========================================  ==========================

The first two split the robot's reward exactly (their sum is it); Hopper's pair is
MO-Gymnasium's ``mo-hopper-2obj-v5`` and does not sum to Hopper-v5's reward
(``Scenario.sums_to_reward``). The episode
terminates when the torso is unhealthy (z outside [0.2, 1.0] or a non-finite state) and is
truncated (not terminated) at 1000 steps.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from typing import Any

import gymnasium
import numpy as np
from pettingzoo.utils.env import ParallelEnv

from e2m2.envs.registry import Scenario

OBSERVATION_CATEGORIES = ("qpos", "qvel", "cfrc_ext", "cvel", "cinert", "qfrc_actuator")
"""Observation categories MaMuJoCo knows for the Gymnasium robots."""


def _import_mamujoco():
    # gymnasium_robotics prints an Adroit notice on every import: keep the console clean.
    with contextlib.redirect_stderr(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from gymnasium_robotics import mamujoco_v1
    return mamujoco_v1


def validate_options(scenario: Scenario, options: dict[str, Any],
                     observations: str = "paper") -> dict[str, Any]:
    """Merge ``options`` over the observation set's options (:data:`OBSERVATIONS`) and check
    the MaMuJoCo ones.

    Raises ``ValueError`` naming the bad option and what is allowed. Keyword arguments that
    are not MaMuJoCo's own are passed to Gymnasium's ``<robot>-v5`` (e.g. ``ctrl_cost_weight``);
    Gymnasium rejects unknown ones, and that error is re-raised with the option's name.
    """
    merged = {**scenario.observation_options(observations), **options}
    obsk = merged.get("agent_obsk", 1)
    if obsk is not None and not (isinstance(obsk, int) and not isinstance(obsk, bool)
                                 and obsk >= 0):
        raise ValueError(f"agent_obsk={obsk!r} is not allowed: None or an integer >= 0")
    local = merged.get("local_categories")
    if local is not None:
        ok = isinstance(local, list | tuple) and all(
            isinstance(depth, list | tuple) and all(c in OBSERVATION_CATEGORIES for c in depth)
            for depth in local)
        if not ok:
            raise ValueError(f"local_categories={local!r} is not allowed: a list (one per "
                             f"observation depth) of lists of {OBSERVATION_CATEGORIES}")
        merged["local_categories"] = [list(depth) for depth in local]
    glob = merged.get("global_categories")
    if glob is not None:
        if isinstance(glob, str) or not all(c in OBSERVATION_CATEGORIES for c in glob):
            raise ValueError(f"global_categories={glob!r} is not allowed: a tuple of "
                             f"{OBSERVATION_CATEGORIES}")
        merged["global_categories"] = tuple(glob)
    if merged.get("render_mode") not in (None, "human", "rgb_array", "depth_array"):
        raise ValueError(f"render_mode={merged['render_mode']!r} is not allowed: None, "
                         "'human', 'rgb_array' or 'depth_array'")
    return merged


def build_mamujoco(scenario: Scenario, options: dict[str, Any]):
    """Gymnasium-Robotics' MaMuJoCo ParallelEnv for ``scenario`` (options already merged)."""
    mamujoco_v1 = _import_mamujoco()
    try:
        return mamujoco_v1.parallel_env(scenario.robot, scenario.agent_conf, **options)
    except TypeError as err:  # an unknown keyword reaches the Gymnasium robot's __init__
        raise ValueError(f"option not accepted by MaMuJoCo/{scenario.robot}-v5 for "
                         f"{scenario.name}: {err}") from None
    except (IndexError, KeyError, AssertionError) as err:
        raise ValueError(f"MaMuJoCo cannot build {scenario.name} with options "
                         f"{sorted(options)}: {type(err).__name__}: {err}") from None


class MultiObjectiveMaMuJoCo(ParallelEnv):
    """A MaMuJoCo scenario with the reward split into the scenario's objectives.

    ``rewards[agent]`` is an array of shape ``(d,)`` (the same team reward for every agent),
    ``reward_space(agent)`` a ``Box`` of that shape, ``state()`` the base robot's full
    observation (the centralised critic's input).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "name": "mo_mamujoco",
                "is_parallelizable": True}

    def __init__(self, scenario: Scenario, observations: str = "paper", **options: Any) -> None:
        self.scenario = scenario
        self.observations = observations
        self.options = validate_options(scenario, options, observations)
        self.mamujoco = build_mamujoco(scenario, self.options)
        self.possible_agents = list(self.mamujoco.possible_agents)
        self.agents = list(self.possible_agents)
        self.objective_names = scenario.objective_names
        self.render_mode = self.options.get("render_mode")
        d = scenario.n_objectives
        self.reward_spaces = {a: gymnasium.spaces.Box(-np.inf, np.inf, (d,), np.float64)
                              for a in self.possible_agents}

    # --- PettingZoo API -----------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.mamujoco.observation_space(agent)

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self.mamujoco.action_space(agent)

    def reward_space(self, agent: str) -> gymnasium.spaces.Box:
        """The vector reward's space: ``Box(-inf, inf, (d,))``."""
        return self.reward_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.mamujoco.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return obs, infos

    def step(self, actions: dict[str, np.ndarray]):
        obs, scalar, terminated, truncated, infos = self.mamujoco.step(actions)
        info = infos[self.possible_agents[0]]
        vector = self.vector_reward(info)
        rewards = {a: vector.copy() for a in self.possible_agents}
        for a in self.possible_agents:
            infos[a] = {**infos[a], "scalar_reward": scalar[a]}
        if any(terminated.values()) or any(truncated.values()):
            self.agents = []
        return obs, rewards, terminated, truncated, infos

    def vector_reward(self, info: dict[str, float]) -> np.ndarray:
        """Sum the base environment's reward terms into the objectives, in order."""
        out = np.empty(self.scenario.n_objectives)
        for k, objective in enumerate(self.scenario.objectives):
            out[k] = objective.total(info)
        return out

    def state(self) -> np.ndarray:
        return self.mamujoco.state()

    def render(self):
        return self.mamujoco.render()

    def close(self) -> None:
        self.mamujoco.close()
