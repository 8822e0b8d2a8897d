"""The scenario registry: a scenario name -> robot, agent partition, observations, objectives.

A new partition or reward split of a supported robot is a new entry here, not a new code path:
the ParallelEnv (:mod:`e2m2.envs.mamujoco`) and the batched stepper (:mod:`e2m2.envs.batched`)
read everything they need from the entry. **A new robot** is a ``Scenario`` entry here plus a
:class:`~e2m2.envs.robots.RobotSpec` entry (its physics terms) in :mod:`e2m2.envs.robots`;
without the latter, mark the scenario ``has_batched_stepper=False`` (ParallelEnv only). This
module imports nothing heavy so that configs can validate names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

OBSERVATIONS = ("paper", "mamujoco")
"""Observation sets: ``paper`` (the E2M2 paper's: each agent's own joints' positions and
velocities plus the torso's, observation depth 0; a scenario's ``default_options``) and
``mamujoco`` (MaMuJoCo's defaults, as MOMA-AC used them: observation depth 1, the robot's
default categories)."""


@dataclass(frozen=True)
class Objective:
    """One objective of a scenario: a name and the reward terms (with signs) that it sums."""

    name: str
    """Column name in results files (``return_<name>``, ``w_<name>``)."""
    terms: tuple[str, ...]
    """Keys of the base Gymnasium environment's ``info`` dict summed into this objective."""
    description: str
    """What the objective rewards, for docs and figure captions."""
    weights: tuple[float, ...] = ()
    """A factor per term (() = all 1: a plain sum)."""

    def total(self, values: Mapping[str, Any]) -> Any:
        """The (weighted) sum of this objective's ``terms`` in ``values`` (numbers or arrays),
        in order.

        The ParallelEnv and the batched stepper both sum through here, so they add the same
        terms in the same order (floating-point sums depend on it).
        """
        weights = self.weights or (1.0,) * len(self.terms)
        total = None
        for term, weight in zip(self.terms, weights, strict=True):
            value = values[term] if weight == 1.0 else weight * values[term]
            total = value if total is None else total + value
        return total


@dataclass(frozen=True)
class Scenario:
    """A multi-objective MaMuJoCo task: a base robot, a partition and a reward split."""

    name: str
    """Registry key, e.g. ``Ant-2x4``."""
    kind: str
    """``mamujoco`` (a Gymnasium MuJoCo robot split by MaMuJoCo) or ``analytic``."""
    robot: str = ""
    """MaMuJoCo scenario (Gymnasium ``<robot>-v5``), e.g. ``Ant``."""
    agent_conf: str = ""
    """MaMuJoCo partition, e.g. ``2x4``."""
    objectives: tuple[Objective, ...] = ()
    """The reward vector, in order. Their sum is the base environment's scalar reward."""
    default_options: dict = field(default_factory=dict)
    """MaMuJoCo keyword arguments used unless the caller overrides them."""
    sums_to_reward: bool = True
    """Whether the objectives split the base robot's scalar reward exactly (each paid term in
    one objective, weight 1: ``sum(objectives) == reward``); False for reward vectors that
    count a term twice or add a measurement (Hopper's height objective)."""
    has_batched_stepper: bool = True
    """Whether the batched stepper (hence training and evaluation) can run this scenario: its
    robot has a :class:`~e2m2.envs.robots.RobotSpec`. False: ParallelEnv (``make``) only, e.g.
    for a robot such as Humanoid until its RobotSpec is written."""
    max_episode_steps: int = 1000
    """Truncation limit (Gymnasium's TimeLimit for MuJoCo robots)."""
    reference_point: tuple[float, ...] | None = None
    """A hypervolume reference point this scenario needs in place of its profile's (None: the
    profile's). :func:`e2m2.config.build_config` applies it unless the caller passes one."""

    def observation_options(self, observations: str = "paper") -> dict:
        """The MaMuJoCo options of an observation set (:data:`OBSERVATIONS`): ``paper``
        gives :attr:`default_options`, ``mamujoco`` none (MaMuJoCo's own defaults)."""
        if observations not in OBSERVATIONS:
            raise ValueError(f"observations={observations!r} is not allowed: one of "
                             f"{', '.join(OBSERVATIONS)}")
        return dict(self.default_options) if observations == "paper" else {}

    @property
    def n_objectives(self) -> int:
        return len(self.objectives)

    @property
    def objective_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.objectives)


_SPEED = Objective(
    "speed", ("reward_forward", "reward_survive", "reward_contact"),
    "forward velocity of the torso (x, m/s) + 1 per healthy step + the (small, <= 0) "
    "contact cost 5e-4 * sum(clip(cfrc_ext, -1, 1)^2)")
_EFFICIENCY = Objective(
    "efficiency", ("reward_ctrl",),
    "negative control cost -0.5 * sum(a^2) over all torques (<= 0)")
_FORWARD = Objective("speed", ("reward_forward",), "forward velocity of the torso (x)")
_EFFICIENCY_1E3 = Objective("efficiency", ("reward_ctrl",),
                            "negative control cost -1e-3 * sum(a^2) over all torques (<= 0)")
_EFFICIENCY_CHEETAH = Objective("efficiency", ("reward_ctrl",),
                                "negative control cost -0.1 * sum(a^2) over all torques (<= 0)")
_FORWARD_SURVIVE = Objective("speed", ("reward_forward", "reward_survive"),
                             "forward velocity of the torso (x) + 1 per healthy step")
# Hopper's (forward velocity, height) pair as MO-Gymnasium's mo-hopper-2obj-v5 defines it
# (Felten et al., 2023): the control cost and the healthy reward are added to both objectives,
# so their sum is not Hopper-v5's reward.
_HOPPER_SPEED = Objective("speed", ("reward_forward", "reward_ctrl", "reward_survive"),
                          "forward velocity of the torso (x) - 1e-3 * sum(a^2) + 1 per "
                          "healthy step")
_HOPPER_HEIGHT = Objective("height", ("z_distance_from_origin", "reward_ctrl", "reward_survive"),
                           "10 * (torso height - its height at reset) - 1e-3 * sum(a^2) + 1 "
                           "per healthy step", weights=(10.0, 1.0, 1.0))

# Forward against backward running (the paper's future work: objectives whose optima are
# topologically distinct gaits). Both carry HalfCheetah-v5's control cost, so their sum is
# -2 x the control cost, never positive: the utility (w_f - w_b) x velocity - control cost is
# maximised by a forward gait when w_f > w_b, a backward one when w_f < w_b, and by standing
# still at w_f = w_b. "forward" alone is HalfCheetah-v5's reward exactly.
_CHEETAH_FORWARD = Objective("forward", ("reward_forward", "reward_ctrl"),
                             "forward velocity of the torso (x) - 0.1 * sum(a^2) (HalfCheetah-v5's "
                             "reward)")
_CHEETAH_BACKWARD = Objective("backward", ("reward_forward", "reward_ctrl"),
                              "backward velocity of the torso (-x) - 0.1 * sum(a^2)",
                              weights=(-1.0, 1.0))
# A runner at v m/s scores about (1000 v - c, -1000 v - c) over 1000 steps: MOMA-AC's
# (-1000, -1000) would drop every policy faster than about 1 m/s from the hypervolume, so this
# scenario's reference point admits speeds up to about 15 m/s either way (HalfCheetah-v5's best
# published returns stay below 15,000).
_FORWARD_BACKWARD_REFERENCE = (-15_000.0, -15_000.0)

# The paper's observations: each agent sees its own joints' positions and velocities, plus
# the torso (MaMuJoCo's globals) position and velocity; observation depth 0.
_LOCAL_QPOS_QVEL = dict(agent_obsk=0, local_categories=[["qpos", "qvel"]],
                        global_categories=("qpos", "qvel"))

SCENARIOS: dict[str, Scenario] = {
    "Ant-2x4": Scenario("Ant-2x4", "mamujoco", "Ant", "2x4", (_SPEED, _EFFICIENCY),
                        _LOCAL_QPOS_QVEL),
    "Ant-4x2": Scenario("Ant-4x2", "mamujoco", "Ant", "4x2", (_SPEED, _EFFICIENCY),
                        _LOCAL_QPOS_QVEL),
    "HalfCheetah-2x3": Scenario("HalfCheetah-2x3", "mamujoco", "HalfCheetah", "2x3",
                                (_FORWARD, _EFFICIENCY_CHEETAH), _LOCAL_QPOS_QVEL),
    "HalfCheetah-6x1": Scenario("HalfCheetah-6x1", "mamujoco", "HalfCheetah", "6x1",
                                (_FORWARD, _EFFICIENCY_CHEETAH), _LOCAL_QPOS_QVEL),
    "HalfCheetah-2x3-FwdBwd": Scenario(
        "HalfCheetah-2x3-FwdBwd", "mamujoco", "HalfCheetah", "2x3",
        (_CHEETAH_FORWARD, _CHEETAH_BACKWARD), _LOCAL_QPOS_QVEL, sums_to_reward=False,
        reference_point=_FORWARD_BACKWARD_REFERENCE),
    "Walker2d-2x3": Scenario("Walker2d-2x3", "mamujoco", "Walker2d", "2x3",
                             (_FORWARD_SURVIVE, _EFFICIENCY_1E3), _LOCAL_QPOS_QVEL),
    "Hopper-3x1": Scenario("Hopper-3x1", "mamujoco", "Hopper", "3x1",
                           (_HOPPER_SPEED, _HOPPER_HEIGHT), _LOCAL_QPOS_QVEL,
                           sums_to_reward=False),
    "Analytic-2": Scenario(
        "Analytic-2", "analytic",
        objectives=(Objective("x", (), "cos(theta) per step"),
                    Objective("y", (), "sin(theta) per step")),
        max_episode_steps=5),
}
"""Every scenario by name. ``Analytic-2`` is the closed-form task of :mod:`e2m2.envs.analytic`."""


def get_scenario(name: str) -> Scenario:
    """The registry entry of ``name``; a ``ValueError`` naming it and the valid ones if unknown."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]
