"""The drive side of CiA 402 in the velocity modes: power state machine and velocity demand.

Pure logic, no CAN and no physics: the emulated drive feeds it controlwords, faults and
communication events, and each physics step asks it what the power stage should do
(:meth:`DeviceStateMachine.update`). The tables come from :mod:`omniball_common.cia402`, the
same ones the master uses, so the two sides cannot disagree.

Velocities are in encoder increments/s at the motor shaft and decelerations in
increments/s², the units of the object dictionary.

Behaviour chosen where CiA 402 leaves it to the device, as common drives do:

- in profile velocity mode the velocity demand follows 0x60FF without a profile ramp (the
  master limits acceleration);
- in cyclic synchronous velocity mode 0x60FF is taken at each SYNC (:meth:`DeviceStateMachine.
  on_sync`), whenever it came, and the demand goes from where it is to it in a straight
  line over the interpolation period 0x60C2, as drives interpolate the master's cyclic
  targets: with a target each SYNC period, the velocity loop follows a ramp, not a
  staircase, and the torque offset taken at the same SYNC is the torque of that ramp.
  Without a period (0x60C2 zero) the target is the demand from its SYNC on;
- the slow-down ramp 0x6084 serves halt (controlword bit 8) and quick-stop
  options 1 and 5, the quick-stop ramp 0x6085 serves options 2 and 6 and the fault reaction;
- a ramp to standstill ends when |velocity actual| ≤ :data:`STANDSTILL_VELOCITY`, or
  :data:`STANDSTILL_TIMEOUT` after the demand reached zero (a motor that cannot stop, e.g.
  pushed downhill beyond its current limit, still ends up disabled);
- in any other mode the enabled drive holds zero velocity;
- a quick-stop input (a digital input wired to the drive, as STO or an emergency-stop
  chain is): asserted, it acts as the quick stop command, with no fault and no EMCY, and
  while it stays asserted the drive refuses every transition towards OPERATION ENABLED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from omniball_common.cia402 import (CYCLIC_SYNC_VELOCITY_MODE, PROFILE_VELOCITY_MODE,
                                    STATUSWORD_REMOTE, VELOCITY_MODES,
                                    STATUSWORD_TARGET_REACHED, TRANSITIONS, Command, State,
                                    command_from_controlword, statusword_for)

#: |velocity| [increments/s] at or below which the motor counts as stopped (statusword
#: bit 12 in profile velocity mode; end of a stop ramp): 0.15 rad/s at 4096 increments/rev.
STANDSTILL_VELOCITY = 100.0
#: A stop ramp that reached zero demand disables the drive after this long [s] at most.
STANDSTILL_TIMEOUT = 1.0
#: |velocity actual − target| [increments/s] within which the target counts as reached
#: (statusword bit 10; the role of the velocity window 0x606D).
VELOCITY_WINDOW = 1000.0

CONTROLWORD_HALT = 1 << 8
CONTROLWORD_FAULT_RESET = 1 << 7
STATUSWORD_INTERNAL_LIMIT = 1 << 11
STATUSWORD_SPEED_ZERO = 1 << 12

#: The states on the way to OPERATION ENABLED, which an asserted quick-stop input bars.
POWERING_STATES = frozenset({State.READY_TO_SWITCH_ON, State.SWITCHED_ON,
                             State.OPERATION_ENABLED})

NO_MODE = 0
SUPPORTED_MODES = frozenset({NO_MODE, *VELOCITY_MODES.values()})


class QuickStopOption(IntEnum):
    """Quick stop option code 0x605A values this drive supports."""

    DISABLE = 0               #: power stage off at once, motor coasts
    SLOW_DOWN_RAMP = 1        #: ramp with 0x6084, then SWITCH ON DISABLED
    QUICK_STOP_RAMP = 2       #: ramp with 0x6085, then SWITCH ON DISABLED
    SLOW_DOWN_RAMP_STAY = 5   #: ramp with 0x6084, stay in QUICK STOP ACTIVE
    QUICK_STOP_RAMP_STAY = 6  #: ramp with 0x6085, stay in QUICK STOP ACTIVE


class AbortConnectionOption(IntEnum):
    """Abort connection option code 0x6007: the reaction to losing the master."""

    NO_ACTION = 0
    FAULT = 1
    DISABLE_VOLTAGE = 2
    QUICK_STOP = 3


@dataclass
class PowerStageCommand:
    """What the power stage does during the next physics step.

    :param powered: the bridge drives the motor (False: terminals open, the motor coasts).
    :param velocity_demand: setpoint of the velocity loop [increments/s].
    :param feedforward: whether the torque offset 0x60B2 is added to the loop output.
    """

    powered: bool
    velocity_demand: float
    feedforward: bool


class DeviceStateMachine:
    """CiA 402 power state machine plus the profile-velocity demand of one drive."""

    def __init__(self) -> None:
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.mode_of_operation = NO_MODE
        self.mode_display = NO_MODE
        self.target_velocity = 0.0
        self.quick_stop_option = QuickStopOption.QUICK_STOP_RAMP
        self.profile_deceleration = 100000.0
        self.quick_stop_deceleration = 200000.0
        self.fault_code = 0
        #: A fault that is still present refuses fault reset (an injected persistent fault).
        self.fault_present = False
        #: The quick-stop input is asserted: no way back to OPERATION ENABLED.
        self.quick_stop_input = False
        self._controlword = 0
        self._demand = 0.0
        self._zero_demand_time = 0.0
        #: [s] 0x60C2 in cyclic synchronous velocity mode; 0 takes each target at once.
        self.interpolation_period = 0.0
        self._ramp = TargetRamp()
        #: 0x60FF as the last SYNC took it (cyclic synchronous velocity).
        self._cycle_target = 0.0

    # -- inputs ---------------------------------------------------------------------------
    def finish_initialisation(self) -> None:
        """Transition 1: self-test done, the drive waits in SWITCH ON DISABLED."""
        if self.state is State.NOT_READY_TO_SWITCH_ON:
            self.state = State.SWITCH_ON_DISABLED

    def apply_controlword(self, controlword: int) -> None:
        """Decode a controlword and take the transition it commands, if any."""
        rising_reset = bool(controlword & CONTROLWORD_FAULT_RESET) and \
            not self._controlword & CONTROLWORD_FAULT_RESET
        self._controlword = controlword
        command = command_from_controlword(controlword)
        if command is None:
            return
        if command is Command.FAULT_RESET:
            if rising_reset and self.state is State.FAULT and not self.fault_present:
                self.fault_code = 0
                self.state = State.SWITCH_ON_DISABLED
            return
        self._take(command)

    def apply_mode(self, mode: int) -> None:
        """Apply a write of 0x6060 (the caller has checked it is in :data:`SUPPORTED_MODES`)."""
        self.mode_of_operation = mode
        # Switching takes effect at once: this drive has no mode-change delay.
        self.mode_display = mode

    def on_sync(self) -> None:
        """SYNC: in cyclic synchronous velocity the target of the coming period is taken.

        Only while enabled: a target written while disabled does not go live on enabling
        (the demand starts at zero and waits for the next SYNC).
        """
        if self.mode_display == CYCLIC_SYNC_VELOCITY_MODE:
            self._cycle_target = self.target_velocity \
                if self.state is State.OPERATION_ENABLED else 0.0

    def quick_stop(self) -> None:
        """Quick-stop the drive by itself (as if commanded), e.g. on losing its master."""
        self._take(Command.QUICK_STOP)

    def set_quick_stop_input(self, asserted: bool) -> None:
        """Set the drive's quick-stop input: asserting it quick-stops the drive by itself."""
        self.quick_stop_input = asserted
        if asserted:
            self._take(Command.QUICK_STOP)

    def disable_voltage(self) -> None:
        """Switch the power stage off, as the drive does by itself (motor coasts)."""
        self._take(Command.DISABLE_VOLTAGE)

    def raise_fault(self, code: int, present: bool = False) -> None:
        """Raise a fault: fault reaction (quick-stop ramp), then FAULT.

        ``present`` blocks reset.
        """
        self.fault_code = code
        self.fault_present = present
        if self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE):
            return
        if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            self.state = State.FAULT_REACTION_ACTIVE
            self._zero_demand_time = 0.0
        else:
            self.state = State.FAULT

    def clear_fault_condition(self) -> None:
        """Clear the fault condition: the cause of a persistent fault went away.

        A fault reset may now succeed.
        """
        self.fault_present = False

    def _take(self, command: Command) -> None:
        new_state = TRANSITIONS.get((self.state, command))
        if new_state is None:
            return
        if self.quick_stop_input and new_state in POWERING_STATES:
            return
        if self.state is State.QUICK_STOP_ACTIVE and new_state is State.OPERATION_ENABLED \
                and self.quick_stop_option < QuickStopOption.SLOW_DOWN_RAMP_STAY:
            # Transition 16 exists only for the options that stay in QUICK STOP ACTIVE.
            return
        if new_state is State.QUICK_STOP_ACTIVE:
            self._zero_demand_time = 0.0
            if self.quick_stop_option is QuickStopOption.DISABLE:
                new_state = State.SWITCH_ON_DISABLED
        if new_state is State.OPERATION_ENABLED and self.state is not State.QUICK_STOP_ACTIVE:
            self._demand = 0.0
            self._cycle_target = 0.0
        self.state = new_state

    # -- per physics step -----------------------------------------------------------------
    def update(self, dt: float, velocity_actual: float) -> PowerStageCommand:
        """Advance ramps by ``dt`` seconds and return the power stage command for the step."""
        state = self.state
        if state is State.OPERATION_ENABLED:
            if self._controlword & CONTROLWORD_HALT:
                self._ramp_to_zero(self.profile_deceleration, dt)
            elif self.mode_display == PROFILE_VELOCITY_MODE:
                self._demand = self.target_velocity
            elif self.mode_display == CYCLIC_SYNC_VELOCITY_MODE:
                self._demand = self._ramp.demand(self._demand, self._cycle_target,
                                                 self.interpolation_period, dt)
            else:
                self._demand = 0.0
            return PowerStageCommand(True, self._demand, feedforward=True)
        if state is State.QUICK_STOP_ACTIVE:
            slow = self.quick_stop_option in (QuickStopOption.SLOW_DOWN_RAMP,
                                              QuickStopOption.SLOW_DOWN_RAMP_STAY)
            deceleration = self.profile_deceleration if slow else self.quick_stop_deceleration
            stopped = self._ramp_to_zero(deceleration, dt, velocity_actual)
            if stopped and self.quick_stop_option in (QuickStopOption.SLOW_DOWN_RAMP,
                                                      QuickStopOption.QUICK_STOP_RAMP):
                self.state = State.SWITCH_ON_DISABLED
                return PowerStageCommand(False, 0.0, feedforward=False)
            return PowerStageCommand(True, self._demand, feedforward=False)
        if state is State.FAULT_REACTION_ACTIVE:
            if self._ramp_to_zero(self.quick_stop_deceleration, dt, velocity_actual):
                self.state = State.FAULT
                return PowerStageCommand(False, 0.0, feedforward=False)
            return PowerStageCommand(True, self._demand, feedforward=False)
        self._demand = 0.0
        return PowerStageCommand(False, 0.0, feedforward=False)

    def _ramp_to_zero(self, deceleration: float, dt: float,
                      velocity_actual: float | None = None) -> bool:
        """Move the demand towards zero; True once the motor counts as stopped."""
        step = deceleration * dt
        self._demand = math.copysign(max(abs(self._demand) - step, 0.0), self._demand)
        if velocity_actual is None or self._demand != 0.0:
            return False
        self._zero_demand_time += dt
        return (abs(velocity_actual) <= STANDSTILL_VELOCITY or
                self._zero_demand_time >= STANDSTILL_TIMEOUT)

    # -- outputs --------------------------------------------------------------------------
    @property
    def powered(self) -> bool:
        """Whether the power stage is on in the current state."""
        return self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE,
                              State.FAULT_REACTION_ACTIVE)

    def statusword(self, velocity_actual: float, current_limited: bool) -> int:
        """Statusword 0x6041 for the current state and motion."""
        word = statusword_for(self.state) | STATUSWORD_REMOTE
        if abs(velocity_actual) <= STANDSTILL_VELOCITY:
            word |= STATUSWORD_SPEED_ZERO
        if self.state is State.OPERATION_ENABLED:
            halted = bool(self._controlword & CONTROLWORD_HALT)
            target = 0.0 if halted or self.mode_display not in VELOCITY_MODES.values() \
                else self.target_velocity
            if abs(velocity_actual - target) <= VELOCITY_WINDOW:
                word |= STATUSWORD_TARGET_REACHED
            if current_limited:
                word |= STATUSWORD_INTERNAL_LIMIT
        elif self.state is State.QUICK_STOP_ACTIVE and self._demand == 0.0 and \
                abs(velocity_actual) <= STANDSTILL_VELOCITY:
            word |= STATUSWORD_TARGET_REACHED
        return word


class TargetRamp:
    """The line to each new target, over one period, from where the line before it was.

    A target that comes as the period of the one before ends (the next SYNC) starts its line
    from that target: the demand is continuous and reaches each target when the next one
    comes. A demand something else moved (a halt, a stop, an enable) starts it from there.
    """

    def __init__(self) -> None:
        self._target = 0.0
        self._start = 0.0
        self._elapsed = 0.0
        self._returned: float | None = None

    def demand(self, demand: float, target: float, period: float, dt: float) -> float:
        """Return the demand for the next ``dt`` [s]: where the line is at its start.

        The loop holds each step's demand for the step, so this is the line's value at the
        step's start.
        """
        if demand != self._returned:
            self._target, self._start, self._elapsed = demand, demand, period
        if target != self._target:
            self._target, self._start, self._elapsed = target, self._value(period), 0.0
        value = self._value(period)
        self._elapsed += dt
        self._returned = value
        return value

    def _value(self, period: float) -> float:
        if period <= 0.0 or self._elapsed >= period:
            return self._target
        return self._start + (self._target - self._start) * (self._elapsed / period)
