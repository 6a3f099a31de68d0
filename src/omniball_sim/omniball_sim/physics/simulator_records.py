"""What the platform simulator is built from and what it reports, as frozen records.

:class:`SimulatorConfig` gathers the drive train, the platform and the motors a
:class:`~omniball_sim.physics.platform_simulator.PlatformSimulator` is made of;
:class:`MotorState` and :class:`GroundTruth` are what it tells of a drive's motor and of the
platform after a step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from omniball_common.parameter_spec import (ENCODER_INCREMENTS_PER_REV, GEAR_RATIO, RATED_TORQUE,
                                            ROLLER_ANGLE, ROLLER_RADIUS)
from omniball_dynamics.platform_model import PlatformParameters

from omniball_sim.physics.dc_motor import MotorParameters
from omniball_sim.physics.velocity_loop import VelocityLoopParameters


@dataclass(frozen=True)
class SimulatorConfig:
    """Everything the simulator needs; the defaults are the parameters' (DESIGN §1).

    :param gear_ratio: motor turns per roller turn.
    :param encoder_increments_per_rev: encoder increments per motor revolution.
    :param rated_torque: motor rated torque at the motor shaft [N·m] (0x6076).
    :param roller_radius: R [m].
    :param roller_angle: α [rad].
    :param platform: masses, inertias, slope, friction (PLATFORM_PARAMETERS).
    :param motor: DC motor constants, the same for both drives.
    :param velocity_loop: the drives' velocity loop.
    :param initial_pose: (x, y, yaw) of base_link in odom at start [m, m, rad].
    """

    gear_ratio: float = GEAR_RATIO.default
    encoder_increments_per_rev: int = ENCODER_INCREMENTS_PER_REV.default
    rated_torque: float = RATED_TORQUE.default
    roller_radius: float = ROLLER_RADIUS.default
    roller_angle: float = ROLLER_ANGLE.default
    platform: PlatformParameters = field(default_factory=PlatformParameters)
    motor: MotorParameters = field(default_factory=MotorParameters)
    velocity_loop: VelocityLoopParameters = field(default_factory=VelocityLoopParameters)
    initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gear_ratio) and self.gear_ratio > 0.0):
            raise ValueError(f'gear_ratio must be positive, got {self.gear_ratio!r}')
        if self.encoder_increments_per_rev < 1:
            raise ValueError('encoder_increments_per_rev must be at least 1')
        if not (math.isfinite(self.rated_torque) and self.rated_torque > 0.0):
            raise ValueError(f'rated_torque must be positive, got {self.rated_torque!r}')


@dataclass(frozen=True)
class MotorState:
    """One motor after a step.

    Shaft angle [rad], speed [rad/s], torque k_t ī [N·m], current at the end of the step and
    mean current over it [A], terminal voltage [V], and whether the drive's output hit a limit.
    """

    angle: float
    velocity: float
    torque: float
    current: float
    mean_current: float
    voltage: float
    current_limited: bool


@dataclass(frozen=True)
class GroundTruth:
    """The true state: pose in odom, twist in base_link (REP 103/105), roller speeds."""

    time: float
    x: float
    y: float
    yaw: float
    vx: float
    vy: float
    yaw_rate: float
    roller_speeds: tuple[float, float]
    slipping: bool
    ball_stuck: bool
    traction_margin: float
