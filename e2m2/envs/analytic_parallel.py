"""The analytic task (:mod:`e2m2.envs.analytic`) as a PettingZoo ParallelEnv with vector rewards.

Kept apart from the task itself because PettingZoo and Gymnasium (its spaces) are imports the
pure-numpy task does without; ``e2m2.envs.make("Analytic-2")`` returns this wrapper.
"""

from __future__ import annotations

import gymnasium
import numpy as np
from pettingzoo.utils.env import ParallelEnv

from e2m2.envs.analytic import BatchedAnalytic
from e2m2.envs.registry import Scenario


class AnalyticParallelEnv(ParallelEnv):
    """The analytic task as a PettingZoo ParallelEnv with vector rewards."""

    metadata = {"render_modes": [], "name": "mo_analytic", "is_parallelizable": True}

    def __init__(self, scenario: Scenario, n_agents: int = 2, horizon: int | None = None):
        self._batched = BatchedAnalytic(scenario, 1, autoreset=False, n_agents=n_agents,
                                        horizon=horizon)
        self.scenario = scenario
        self.possible_agents = list(self._batched.agents)
        self.agents = list(self.possible_agents)
        self.objective_names = scenario.objective_names
        box = gymnasium.spaces.Box
        self.observation_spaces = {a: box(0.0, 1.0, (self._batched.obs_dim,), np.float64)
                                   for a in self.possible_agents}
        self.action_spaces = {a: box(-1.0, 1.0, (1,), np.float32) for a in self.possible_agents}
        self.reward_spaces = {a: box(0.0, 1.0, (2,), np.float64) for a in self.possible_agents}
        self._obs = None

    def observation_space(self, agent):
        return self.observation_spaces[agent]

    def action_space(self, agent):
        return self.action_spaces[agent]

    def reward_space(self, agent):
        return self.reward_spaces[agent]

    def _split(self, arr):
        return {a: arr[0, i].copy() for i, a in enumerate(self.possible_agents)}

    def reset(self, seed=None, options=None):
        obs, _ = self._batched.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._obs = obs
        return self._split(obs), {a: {} for a in self.possible_agents}

    def step(self, actions):
        joint = np.array([[np.asarray(actions[a], dtype=np.float64).reshape(1)
                           for a in self.possible_agents]])
        obs, rew, term, trunc, _ = self._batched.step(joint)
        if term[0] or trunc[0]:
            self.agents = []
        agents = self.possible_agents
        return (self._split(obs), {a: rew[0].copy() for a in agents},
                {a: bool(term[0]) for a in agents}, {a: bool(trunc[0]) for a in agents},
                {a: {} for a in agents})

    def state(self):
        return self._batched._observe()[1][0]

    def close(self):
        pass
