"""Physics under the emulated drives, stepped without CAN (placeholder motor for step 1).

:class:`PlatformSimulator` is what the CAN-attached robot advances in real time and what
the validation report and benchmarks step as fast as they can. This first version moves
each motor with a first-order velocity response; the DC motor, velocity loop and platform
coupling replace it without changing this interface.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Velocity time constant of the placeholder motor [s].
PLACEHOLDER_TIME_CONSTANT = 0.02


@dataclass(frozen=True)
class SimulatorConfig:
    """Drive train seen by the drives (DESIGN §4 names; defaults match the driver's).

    :param gear_ratio: motor turns per roller turn.
    :param encoder_increments_per_rev: encoder increments per motor revolution.
    :param rated_torque: motor rated torque at the motor shaft [N·m] (0x6076 default).
    """

    gear_ratio: float = 4.0
    encoder_increments_per_rev: int = 4096
    rated_torque: float = 0.12


@dataclass(frozen=True)
class MotorState:
    """One motor after a step: shaft angle [rad], speed [rad/s], torque [N·m]."""

    angle: float
    velocity: float
    torque: float
    current_limited: bool


class PlatformSimulator:
    """Two motors under drive commands; stepping is explicit (``step(dt)``)."""

    def __init__(self, config: SimulatorConfig | None = None) -> None:
        self.config = config or SimulatorConfig()
        self.time = 0.0
        self._commands = [(False, 0.0, 0.0), (False, 0.0, 0.0)]
        self._angles = [0.0, 0.0]
        self._velocities = [0.0, 0.0]
        self._torques = [0.0, 0.0]

    def set_drive_command(self, axis: int, powered: bool, velocity: float,
                          feedforward_torque: float) -> None:
        """What drive ``axis`` (0 or 1) makes its motor do: speed [rad/s], torque [N·m]."""
        self._commands[axis] = (powered, velocity, feedforward_torque)

    def step(self, dt: float) -> None:
        """Advance by ``dt`` seconds."""
        decay = math.exp(-dt / PLACEHOLDER_TIME_CONSTANT)
        for axis, (powered, demand, feedforward) in enumerate(self._commands):
            old = self._velocities[axis]
            new = demand + (old - demand) * decay if powered else old * decay
            self._velocities[axis] = new
            self._angles[axis] += 0.5 * (old + new) * dt
            self._torques[axis] = feedforward if powered else 0.0
        self.time += dt

    def motor_state(self, axis: int) -> MotorState:
        return MotorState(self._angles[axis], self._velocities[axis], self._torques[axis],
                          False)
