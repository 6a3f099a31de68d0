"""Where the drive meets the physics.

SI units at the motor shaft on one side, increments and per mille in the object dictionary on
the other.

Each physics step asks the drive's state machine what the power stage does
(:meth:`MotorCoupling.power_stage`) and returns the motor's angle, speed and torque
(:meth:`MotorCoupling.set_feedback`), from which the drive reports 0x606C velocity actual
[increments/s], 0x6064 position actual (:mod:`omniball_sim.firmware.position_counter`) and 0x6077
torque actual. Torques are per mille of the rated torque 0x6076 [mN·m]: 0x6077 and the
feedforward 0x60B2; a drive without 0x6076 (or with a read-only 0 there) takes the motor's
rated torque instead, and one without 0x60B2 has no feedforward.

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

import math

from canopen import objectdictionary

from omniball_common import cia402
from omniball_common.cia402 import State
from omniball_sim.firmware.cia402_state_machine import DeviceStateMachine
from omniball_sim.firmware.object_dictionary import DriveObjects
from omniball_sim.firmware.position_counter import PositionCounter

MILLI = 1000.0


def saturate(value: float, od: objectdictionary.ODVariable) -> int:
    """Return ``value`` rounded into the range of the signed integer object ``od``.

    The range is symmetric about zero.
    """
    limit = 2 ** (len(od) - 1) - 1
    return int(max(-limit, min(limit, round(value))))


class MotorCoupling:
    """The physics interface of one drive.

    :param objects: the drive's objects (0x6076 and 0x60B2).
    :param encoder_increments_per_rev: encoder increments per motor revolution.
    :param rated_torque: the motor's rated torque [N·m]: the default of a writable 0x6076
        [mN·m], the drive being commissioned for its motor; a read-only 0x6076 keeps the
        EDS value.
    """

    def __init__(self, objects: DriveObjects, encoder_increments_per_rev: int,
                 rated_torque: float) -> None:
        self._objects = objects
        self._motor_rated_torque_mnm = round(rated_torque * MILLI)
        if objects.has(cia402.RATED_TORQUE) and objects.entry(cia402.RATED_TORQUE).writable:
            # Commissioned for its motor: a writable 0x6076 powers up with the motor's value.
            objects.od[cia402.RATED_TORQUE].default = self._motor_rated_torque_mnm
        self.increments_per_radian = encoder_increments_per_rev / (2.0 * math.pi)
        self._position = PositionCounter(self.increments_per_radian)
        self._angle = 0.0
        self._velocity = 0.0
        self._torque = 0.0
        #: The motor current was at its limit in the last step (statusword bit 11).
        self.current_limited = False
        self._rated_torque = 0.0
        self._torque_offset = 0.0
        #: 0x60B2 as the last SYNC took it (cyclic synchronous velocity) [N·m].
        self._cycle_torque_offset = 0.0

    # -- settings from the object dictionary ----------------------------------------------
    def load_torque_settings(self) -> None:
        """Rated torque 0x6076 and feedforward 0x60B2 from the objects (each boot)."""
        # 0x6076 is in mN·m; without it (or with a read-only 0 that would divide by zero)
        # the per mille are of the motor's rated torque.
        motor = self._motor_rated_torque_mnm
        self._rated_torque = (self._objects.value_or(motor, cia402.RATED_TORQUE) or
                              motor) / MILLI
        self._torque_offset = self._torque_offset_from_objects()

    def on_written(self, index: int) -> None:
        """Act on a new value of ``index`` (any index; those not listed here are ignored)."""
        if index == cia402.TORQUE_OFFSET:
            # The feedforward (RPDO2, every SYNC period): only it changed.
            self._torque_offset = self._torque_offset_from_objects()
        elif index == cia402.RATED_TORQUE:
            self.load_torque_settings()

    def _torque_offset_from_objects(self) -> float:
        """0x60B2 at the motor [N·m] (per mille of the rated torque); 0 without 0x60B2."""
        return self._objects.value_or(0, cia402.TORQUE_OFFSET) / MILLI * self._rated_torque

    def on_sync(self, device: DeviceStateMachine) -> None:
        """SYNC: in cyclic synchronous velocity the torque offset of the coming period is taken.

        With the target its line goes to (:meth:`DeviceStateMachine.on_sync`), so each
        period's feedforward is the torque of its line.
        """
        if device.mode_display == cia402.CYCLIC_SYNC_VELOCITY_MODE:
            # Taken only while enabled: no torque of before goes live with an enable.
            self._cycle_torque_offset = self._torque_offset \
                if device.state is State.OPERATION_ENABLED else 0.0

    # -- physics step ---------------------------------------------------------------------
    def power_stage(self, device: DeviceStateMachine, dt: float) -> tuple[bool, float, float]:
        """Return (bridge on, velocity demand [rad/s], feedforward torque [N·m]) at the motor.

        For the next ``dt`` seconds, the state machine's ramps advanced by them.
        """
        command = device.update(dt, self.velocity_increments)
        offset = self._cycle_torque_offset \
            if device.mode_display == cia402.CYCLIC_SYNC_VELOCITY_MODE else self._torque_offset
        feedforward = offset if command.feedforward else 0.0
        return (command.powered, command.velocity_demand / self.increments_per_radian,
                feedforward)

    def set_feedback(self, angle: float, velocity: float, torque: float,
                     current_limited: bool) -> None:
        """Motor shaft angle [rad], speed [rad/s], torque [N·m] after a physics step."""
        self._angle = angle
        self._velocity = velocity
        self._torque = torque
        self.current_limited = current_limited

    def preset_position(self, increments: int) -> None:
        """Make 0x6064 read ``increments`` now (a homing offset)."""
        self._position.preset(self._angle, increments)

    # -- what the drive reports -----------------------------------------------------------
    @property
    def velocity_increments(self) -> float:
        """Motor speed [increments/s], unrounded (the state machine's velocity actual)."""
        return self._velocity * self.increments_per_radian

    def velocity_actual(self, od: objectdictionary.ODVariable) -> int:
        """0x606C [increments/s], saturated to the object's type."""
        return saturate(self.velocity_increments, od)

    def position_actual(self) -> int:
        """0x6064 [increments], wrapping at ±2³¹."""
        return self._position.read(self._angle)

    def torque_actual(self, od: objectdictionary.ODVariable) -> int:
        """0x6077 [‰ of 0x6076], saturated to the object's type."""
        return saturate(MILLI * self._torque / self._rated_torque, od)
