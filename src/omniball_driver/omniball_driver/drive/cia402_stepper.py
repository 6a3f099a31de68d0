"""Master side of the CiA 402 power state machine, one transition per control cycle.

canopen's ``BaseNode402.state`` setter blocks (up to 0.8 s) polling the statusword; here the
control loop calls :meth:`Cia402Stepper.step` once per cycle with the latest statusword and
sends the controlword it returns, so the loop never waits on a drive. Each command is held
until the drive reports the state it leads to; a transition not acknowledged within the
deadline is reported as stalled (and the command kept, so a slow drive still gets there).
The route comes from ``omniball_common.cia402`` so that master and emulated drive share it.
"""

from __future__ import annotations

from enum import Enum

from omniball_common.cia402 import (CONTROLWORDS, ROUTE_TO_OPERATION_ENABLED, TRANSITIONS, Command,
                                    State)


class Target(Enum):
    """Where the master wants a drive to be."""

    OPERATION_ENABLED = 'operation enabled'
    #: Powered down; a drive in OPERATION ENABLED goes there through QUICK STOP ACTIVE so
    #: that the motor is braked on the quick-stop ramp instead of left to coast.
    SWITCH_ON_DISABLED = 'switch on disabled'


class Cia402Stepper:
    """Chooses the controlword for one drive, cycle by cycle.

    :param transition_timeout: how long a transition may take before it is reported [s].
    """

    def __init__(self, transition_timeout: float) -> None:
        self._timeout = transition_timeout
        self.target = Target.SWITCH_ON_DISABLED
        self._command = Command.QUICK_STOP
        self._fault_reset_requested = False
        self._reset_edge_needed = False
        self._pending: tuple[State, Command] | None = None
        self._deadline = 0.0
        self._last_state: State | None = None
        #: Why the last transition did not happen in time; kept until the state changes.
        self.stalled: str | None = None

    @property
    def controlword(self) -> int:
        """The controlword chosen by the last step (quick stop before the first)."""
        return CONTROLWORDS[self._command]

    @property
    def holds_enabled(self) -> bool:
        """The last step asked the drive to stay in (or go to) OPERATION ENABLED.

        A drive leaving it then does so by itself.
        """
        return self._command is Command.ENABLE_OPERATION

    def reset(self) -> None:
        """Forget the drive's history (it was re-configured): disabled, nothing pending."""
        self.target = Target.SWITCH_ON_DISABLED
        self._command = Command.QUICK_STOP
        self._fault_reset_requested = False
        self._pending = None
        self._last_state = None
        self.stalled = None

    def request_fault_reset(self) -> None:
        """Reset a fault on the next steps (a rising edge of controlword bit 7)."""
        self._fault_reset_requested = True
        # Still holding bit 7 from a reset that did not take: it must fall before it rises.
        self._reset_edge_needed = self._command is Command.FAULT_RESET

    @property
    def fault_reset_pending(self) -> bool:
        return self._fault_reset_requested

    def step(self, state: State | None, at_standstill: bool, now: float) -> int:
        """Return the controlword to send this cycle.

        :param state: the state the drive's latest statusword reports; None if unknown.
        :param at_standstill: the motor is (nearly) at rest, so leaving QUICK STOP ACTIVE
            for SWITCH ON DISABLED no longer lets it coast.
        :param now: monotonic time [s].
        """
        command = self._choose(state, at_standstill)
        if state is not self._last_state:
            self._last_state = state
            self.stalled = None
        if state is not None and (state, command) in TRANSITIONS:
            if self._pending != (state, command):
                self._pending = (state, command)
                self._deadline = now + self._timeout
                self.stalled = None
            elif now > self._deadline and self.stalled is None:
                self.stalled = (f'{command.value} (controlword 0x{CONTROLWORDS[command]:02X}) '
                                f'not acknowledged in {state.value} within {self._timeout} s')
                if command is Command.FAULT_RESET:
                    # The fault persists; a new reset needs a new request (and a new edge).
                    self._fault_reset_requested = False
        else:
            self._pending = None
        self._command = command
        return CONTROLWORDS[command]

    def _choose(self, state: State | None, at_standstill: bool) -> Command:
        if state is None:
            # Unknown (just configured, no statusword yet): it may still be moving, so quick
            # stop, which brakes a moving drive and powers down any other; never let it coast.
            return Command.QUICK_STOP
        if state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
            # The drive moves on by itself: ask for nothing that powers it.
            return Command.DISABLE_VOLTAGE
        if state is State.FAULT:
            if self._fault_reset_requested and not self._reset_edge_needed:
                return Command.FAULT_RESET
            self._reset_edge_needed = False
            return Command.DISABLE_VOLTAGE
        # Out of FAULT: a reset request has been served.
        self._fault_reset_requested = False
        if state is State.QUICK_STOP_ACTIVE and not at_standstill:
            # Whatever the target, a quick stop runs to rest before the route goes on.
            return Command.QUICK_STOP
        if self.target is Target.OPERATION_ENABLED:
            if state is State.OPERATION_ENABLED:
                return Command.ENABLE_OPERATION
            return ROUTE_TO_OPERATION_ENABLED[state]
        if state is State.OPERATION_ENABLED:
            return Command.QUICK_STOP
        return Command.DISABLE_VOLTAGE
