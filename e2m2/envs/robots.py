"""The per-robot physics terms of the batched stepper, as plain data: one RobotSpec per robot.

The batched stepper (:mod:`e2m2.envs.batched`) reproduces Gymnasium's ``<robot>-v5`` reward,
health check, state layout and reset noise from the robot's :class:`RobotSpec` alone; it has
no robot-name branches. **A new robot is data**: a ``RobotSpec`` entry in :data:`ROBOTS` here
plus a :class:`~e2m2.envs.registry.Scenario` entry (its partition and objectives) in
:mod:`e2m2.envs.registry`. A robot whose terms fit none of the kinds below (e.g. Humanoid's
centre-of-mass velocity and extra costs) needs a new kind here and its few lines in the stepper.

The fields named like Gymnasium's keyword arguments hold that robot's v5 defaults; a scenario
option of the same name (``make_batched("Ant-2x4", 8, ctrl_cost_weight=0.1)``) overrides
them, as it overrides Gymnasium's (:meth:`RobotSpec.configured`). ``None`` means the robot has
no such term; the stepper checks every field against the Gymnasium robot it builds, so a spec
that disagrees with Gymnasium fails loudly instead of stepping differently.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

HEALTH_TORSO_Z = "torso_z"
"""Ant: healthy while the whole state is finite and the torso height ``qpos[2]`` lies in the
closed interval ``healthy_z_range``."""
HEALTH_PLANAR = "planar"
"""Walker2d, Hopper: healthy while the torso height ``qpos[1]`` and angle ``qpos[2]`` lie in the
open intervals ``healthy_z_range`` and ``healthy_angle_range`` and, where
``healthy_state_range`` is set (Hopper), every entry of ``concat(qpos, qvel)[2:]`` does too."""
HEALTH_KINDS = (HEALTH_TORSO_Z, HEALTH_PLANAR)

NOISE_NORMAL = "normal"
"""Reset velocities ``init_qvel + reset_noise_scale * standard_normal``."""
NOISE_UNIFORM = "uniform"
"""Reset velocities ``init_qvel + uniform(-reset_noise_scale, reset_noise_scale)``."""

GYMNASIUM_KEYWORDS = (
    "forward_reward_weight", "ctrl_cost_weight", "reset_noise_scale", "main_body",
    "exclude_current_positions_from_observation", "healthy_reward", "terminate_when_unhealthy",
    "healthy_z_range", "healthy_angle_range", "healthy_state_range", "contact_cost_weight",
    "contact_force_range", "include_cfrc_ext_in_observation")
"""The :class:`RobotSpec` fields that are Gymnasium ``<robot>-v5`` keyword arguments (the robot
stores each as ``_<name>``)."""


@dataclass(frozen=True)
class RobotSpec:
    """Everything the batched stepper needs to know about one Gymnasium ``<robot>-v5``.

    Every robot pays ``reward_forward = forward_reward_weight * x-velocity`` and
    ``reward_ctrl = -ctrl_cost_weight * sum(a^2)``; ``reward_survive`` exists when ``health``
    is set and ``reward_contact`` when ``contact_cost_weight`` is (:attr:`reward_terms`).
    """

    name: str
    """Gymnasium robot (``<name>-v5``) and MaMuJoCo scenario, e.g. ``Ant``."""
    position_dims: int
    """Leading ``qpos`` entries that are the torso's absolute position (Ant x, y: 2; the planar
    robots' x: 1), left out of the state when ``exclude_current_positions_from_observation``."""
    velocity_noise: str
    """Reset noise of ``qvel``: :data:`NOISE_NORMAL` or :data:`NOISE_UNIFORM` (``qpos`` always
    gets ``uniform(-reset_noise_scale, reset_noise_scale)``)."""
    health: str | None = None
    """Health check kind (:data:`HEALTH_KINDS`); None: always healthy, never terminates."""
    state_velocity_clip: float | None = None
    """The state (Gymnasium's observation) clips ``qvel`` to ``[-c, c]``; MaMuJoCo's agent
    observations read the velocities unclipped. None: no clipping."""

    # --- Gymnasium <robot>-v5 keyword arguments (GYMNASIUM_KEYWORDS), v5 defaults ---
    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 0.0
    reset_noise_scale: float = 0.0
    main_body: int | str | None = None
    """Body whose ``xpos`` x is the torso's x for the forward velocity; None: ``qpos[0]``."""
    exclude_current_positions_from_observation: bool = True
    healthy_reward: float | None = None
    terminate_when_unhealthy: bool | None = None
    healthy_z_range: tuple[float, float] | None = None
    healthy_angle_range: tuple[float, float] | None = None
    healthy_state_range: tuple[float, float] | None = None
    contact_cost_weight: float | None = None
    """Weight of ``reward_contact = -w * sum(clip(cfrc_ext, contact_force_range)^2)``."""
    contact_force_range: tuple[float, float] | None = None
    include_cfrc_ext_in_observation: bool | None = None
    """The state ends with the clipped ``cfrc_ext`` of every body but the world."""

    def __post_init__(self) -> None:
        def need(ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"RobotSpec {self.name}: {what}")

        need(self.velocity_noise in (NOISE_NORMAL, NOISE_UNIFORM),
             f"velocity_noise={self.velocity_noise!r}; one of {NOISE_NORMAL!r}, {NOISE_UNIFORM!r}")
        need(self.health is None or self.health in HEALTH_KINDS,
             f"health={self.health!r}; None or one of {HEALTH_KINDS}")
        has_health_terms = None not in (self.healthy_reward, self.terminate_when_unhealthy,
                                        self.healthy_z_range)
        need(has_health_terms == (self.health is not None),
             "health, healthy_reward, terminate_when_unhealthy and healthy_z_range go together")
        need((self.healthy_angle_range is not None) == (self.health == HEALTH_PLANAR),
             "healthy_angle_range is the planar health check's (and only its)")
        need(self.healthy_state_range is None or self.health == HEALTH_PLANAR,
             "healthy_state_range belongs to the planar health check")
        need((self.contact_cost_weight is None) == (self.contact_force_range is None),
             "contact_cost_weight and contact_force_range go together")
        need(not self.include_cfrc_ext_in_observation or self.contact_force_range is not None,
             "a state with cfrc_ext needs contact_force_range (the forces are clipped)")

    @property
    def reward_terms(self) -> tuple[str, ...]:
        """The Gymnasium ``info`` terms objectives may sum: the reward terms this robot pays,
        and for planar robots ``z_distance_from_origin`` (the torso's height change since
        reset, ``qpos[1] - init_qpos[1]``, which Gymnasium's info reports but pays nothing)."""
        terms = ("reward_forward", "reward_ctrl")
        if self.health is not None:
            terms += ("reward_survive",)
        if self.health == HEALTH_PLANAR:
            terms += ("z_distance_from_origin",)
        if self.contact_cost_weight is not None:
            terms += ("reward_contact",)
        return terms

    @property
    def skipped_qpos(self) -> int:
        """Leading ``qpos`` entries the state leaves out."""
        return self.position_dims * bool(self.exclude_current_positions_from_observation)

    def configured(self, options: Mapping[str, Any]) -> RobotSpec:
        """This spec with the Gymnasium keyword arguments among ``options`` applied.

        Other options (MaMuJoCo's, or Gymnasium's that change no term, e.g. ``frame_skip``)
        are ignored here.
        """
        return dataclasses.replace(
            self, **{k: v for k, v in options.items() if k in GYMNASIUM_KEYWORDS})

    def gymnasium_parameters(self) -> dict[str, Any]:
        """The Gymnasium keyword arguments this robot has (fields that are not None)."""
        values = {k: getattr(self, k) for k in GYMNASIUM_KEYWORDS}
        return {k: v for k, v in values.items() if v is not None}


ROBOTS: dict[str, RobotSpec] = {
    "Ant": RobotSpec(
        "Ant", position_dims=2, velocity_noise=NOISE_NORMAL, health=HEALTH_TORSO_Z,
        forward_reward_weight=1.0, ctrl_cost_weight=0.5, reset_noise_scale=0.1, main_body=1,
        healthy_reward=1.0, terminate_when_unhealthy=True, healthy_z_range=(0.2, 1.0),
        contact_cost_weight=5e-4, contact_force_range=(-1.0, 1.0),
        include_cfrc_ext_in_observation=True),
    "HalfCheetah": RobotSpec(
        "HalfCheetah", position_dims=1, velocity_noise=NOISE_NORMAL,
        forward_reward_weight=1.0, ctrl_cost_weight=0.1, reset_noise_scale=0.1),
    "Walker2d": RobotSpec(
        "Walker2d", position_dims=1, velocity_noise=NOISE_UNIFORM, health=HEALTH_PLANAR,
        state_velocity_clip=10.0, forward_reward_weight=1.0, ctrl_cost_weight=1e-3,
        reset_noise_scale=5e-3, healthy_reward=1.0, terminate_when_unhealthy=True,
        healthy_z_range=(0.8, 2.0), healthy_angle_range=(-1.0, 1.0)),
    "Hopper": RobotSpec(
        "Hopper", position_dims=1, velocity_noise=NOISE_UNIFORM, health=HEALTH_PLANAR,
        state_velocity_clip=10.0, forward_reward_weight=1.0, ctrl_cost_weight=1e-3,
        reset_noise_scale=5e-3, healthy_reward=1.0, terminate_when_unhealthy=True,
        healthy_z_range=(0.7, float("inf")), healthy_angle_range=(-0.2, 0.2),
        healthy_state_range=(-100.0, 100.0)),
}
"""Every robot the batched stepper supports, by Gymnasium/MaMuJoCo name."""


def get_robot(name: str) -> RobotSpec:
    """The spec of robot ``name``; a ``ValueError`` naming the known ones if there is none."""
    if name not in ROBOTS:
        raise ValueError(f"no RobotSpec for robot {name!r} in e2m2.envs.robots (known: "
                         f"{', '.join(ROBOTS)}); the batched stepper cannot run it")
    return ROBOTS[name]
