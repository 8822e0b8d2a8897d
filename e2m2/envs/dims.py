"""The sizes of a multi-objective multi-agent task, as every learner component sees them."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Dims:
    """Sizes of one multi-objective multi-agent task (replay, networks, algorithm)."""

    n_agents: int
    """Agents in the team (A)."""
    obs_dim: int
    """Per-agent observation length after zero padding to a common length (O)."""
    state_dim: int
    """Global state length, the centralised critic's input (S)."""
    action_dim: int
    """Per-agent action length, padded to the longest agent's (act); actions in [-1, 1]."""
    n_objectives: int
    """Objectives, i.e. length of the reward vector and of the preference w (d)."""

    def __post_init__(self) -> None:
        for name in ("n_agents", "obs_dim", "state_dim", "action_dim", "n_objectives"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"Dims.{name}={value!r} is not allowed: an integer >= 1")

    @property
    def joint_action_dim(self) -> int:
        """Length of the flattened joint action ``A * act``."""
        return self.n_agents * self.action_dim

    @classmethod
    def of(cls, env) -> Dims:
        """The sizes of a batched environment (:func:`e2m2.envs.make_batched`)."""
        return cls(n_agents=env.n_agents, obs_dim=env.obs_dim, state_dim=env.state_dim,
                   action_dim=env.action_dim, n_objectives=env.n_objectives)

    def as_list(self) -> list[int]:
        """``[n_agents, obs_dim, state_dim, action_dim, n_objectives]`` (checkpoints, policies)."""
        return [self.n_agents, self.obs_dim, self.state_dim, self.action_dim, self.n_objectives]
