"""When the drives may run, and what stops them: the controller's safety policy.

A lost drive, a rebooted drive, an EMCY, a drive in FAULT, a bus failure, or a drive that
leaves OPERATION ENABLED without being asked (its own quick-stop or enable input, STO, an
internal reaction) stops both drives (zero velocity, quick stop, switch on disabled:
:meth:`StopPolicy.target`), and the stop holds: the drives run again only once every one is
configured, fault-free and watching the master, and either ``~/enable`` is asked, or, with
``auto_enable``, the stop has run its course (every drive disabled), nothing blocks, and a
setpoint newer than the stop has come for every drive. The one EMCY that stops nothing is
a drive's master watchdog firing before any drive has been enabled since its configuration:
it is logged, not latched.

What reaches a running drive (:meth:`StopPolicy.commands`): a setpoint or torque only if it
is newer than the moment the drives were last enabled, only while every drive is in
OPERATION ENABLED (the robot never moves on one roller), and a torque offset only while the
velocity setpoint was not refused, and only one newer than the velocity accepted after a
refusal.

Threads: :meth:`StopPolicy.emcy_received` runs on the bus notifier; :meth:`request_enable`
and :meth:`reset_faults` on the caller's thread; both take the table's lock. Every other
method is called with that lock held, by the control loop, the watchdogs, the feedback
assembly, bus health or the supervisor. The lock guards the policy's own fields too.
"""

from __future__ import annotations

import logging
import math
import time

from omniball_common.cia402 import State
from omniball_driver.controller.drive_table import UNWATCHED, DriveRecord, DriveTable
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import LinkState
from omniball_driver.drive.cia402_stepper import Target
from omniball_driver.fault_codes import EmcyReport

logger = logging.getLogger(__name__)


class StopPolicy:
    """The enable request, the stop reason, and the faults that latch.

    :param table: the drives, and the lock this policy's state is guarded by.
    :param settings: ``auto_enable``, ``enable_on_start``, ``require_master_watch``.
    """

    def __init__(self, table: DriveTable, settings: ControllerSettings) -> None:
        self._table = table
        self._settings = settings
        #: The drives are wanted in OPERATION ENABLED.
        self.enable_wanted = settings.auto_enable or settings.enable_on_start
        #: The controller is stopping: nothing enables the drives any more.
        self.shutting_down = False
        #: Why the drives were last stopped, kept until they run again.
        self.stop_reason: str | None = None
        #: Stopped, and not released since (``~/enable``, or ``auto_enable``'s conditions).
        self.held = False
        #: When :meth:`target` last turned to OPERATION ENABLED (monotonic) [s]: what came
        #: before it never reaches a drive.
        self.enabled_at = -math.inf
        self._last_target = Target.SWITCH_ON_DISABLED

    def fault(self, reason: str) -> None:
        """Stop both drives (lock held): the next cycles quick-stop and disable them.

        The first cause is kept as the stop reason until the drives run again, so that its
        consequences (the other drive stopping, FAULT in a statusword) do not hide it.
        """
        logger.error('stopping the drives: %s', reason)
        if self.stop_reason is None:
            self.stop_reason = reason
        self.held = True
        for drive in self._table.drives:
            drive.setpoint_since_stop = False
        if not self._settings.auto_enable:
            self.enable_wanted = False

    def target(self) -> Target:
        """Return where every drive is to go this cycle (lock held).

        The same rule as :meth:`request_enable`'s: no path enables a drive that it would
        refuse.
        """
        if not self.enable_wanted or self.shutting_down or self.held or self.blockers():
            return Target.SWITCH_ON_DISABLED
        return Target.OPERATION_ENABLED

    def commands(self, drive: DriveRecord, target: Target, now: float,
                 at_sync: bool = False) -> tuple[float, float]:
        """Return the (velocity [rad/s], torque [N·m]) a drive is commanded this moment.

        Lock held. ``target`` is this moment's :meth:`target`, whose turn to OPERATION
        ENABLED at ``now`` is noted here; so is the stamp of the setpoint commanded, in
        ``drive.commanded_stamp``. ``at_sync``: for the cycle's RPDOs, which the SYNC
        after them takes (:meth:`DriveRecord.commanded_setpoint`).
        """
        if target is Target.OPERATION_ENABLED and self._last_target is not target:
            self.enabled_at = now
        self._last_target = target
        drive.commanded_stamp = None
        if target is not Target.OPERATION_ENABLED or not self._table.all_enabled():
            return 0.0, 0.0
        velocity = 0.0
        if drive.velocity_time >= self.enabled_at:
            velocity, drive.commanded_stamp = drive.commanded_setpoint(at_sync)
        fresh_torque = drive.torque_time >= max(self.enabled_at, drive.torque_fresh_from)
        if not fresh_torque or drive.velocity_refused:
            return velocity, 0.0
        return velocity, drive.line_torque()

    def note_cycle(self) -> None:
        """Once every drive runs as wanted again, the stop reason is history.

        With ``auto_enable``, a stop is released once it has run its course (lock held).
        """
        if self.target() is Target.OPERATION_ENABLED and self._table.all_enabled():
            self.stop_reason = None
        if self.held and self._settings.auto_enable and self._stop_over():
            logger.info('auto_enable: enabling again (%s is over; fresh setpoints came)',
                        self.stop_reason or 'the stop')
            self.held = False

    def _stop_over(self) -> bool:
        """Check that the stop is over (lock held).

        Every drive disabled (the stop ran its course), nothing blocks enabling, and a
        setpoint newer than the stop came for each drive.
        """
        return (not self.blockers() and not self.shutting_down and all(
            drive.cia402_state is State.SWITCH_ON_DISABLED and drive.setpoint_since_stop
            for drive in self._table.drives))

    def shut_down(self) -> None:
        """Stop the controller (lock held): zero setpoints, the drives to be disabled."""
        self.shutting_down = True
        self.enable_wanted = False
        for drive in self._table.drives:
            drive.velocity_setpoint = drive.torque_setpoint = 0.0
            drive.forget_lines()

    def state_reported(self, drive: DriveRecord, previous: State | None) -> None:
        """Handle an operational drive's new statusword (lock held), after ``previous``.

        FAULT stops both, once per time the drive enters it; so does leaving OPERATION ENABLED
        while the master holds it there (the drive stopped by itself). OPERATION ENABLED counts
        for the master-loss rule.
        """
        state = drive.cia402_state
        if state is State.OPERATION_ENABLED:
            drive.enabled_since_configured = True
        if drive.in_fault and not drive.fault_reported:
            drive.fault_reported = True
            self.fault(f'{drive.name} reports {state.value}')
        elif not drive.in_fault:
            drive.fault_reported = False
            # Not while a stop is under way: that stop is why (its reason is kept).
            if (previous is State.OPERATION_ENABLED and state is not State.OPERATION_ENABLED
                    and drive.stepper.holds_enabled and not self.held):
                self.fault(f'{drive.name} left OPERATION ENABLED by itself for '
                           f'{state.value} (its quick-stop or enable input, STO, or its own '
                           'reaction; no EMCY)')

    def emcy_received(self, report: EmcyReport) -> None:
        """Latch an EMCY of one drive (bus notifier thread) until :meth:`reset_faults`."""
        with self._table.lock:
            drive = self._table.by_id(report.node_id)
            if report.is_error_reset:
                logger.info('%s', report)
                # A latched fault stays what diagnostics and ~/enable name until reset_faults.
                if not drive.emcy_latched:
                    drive.last_emcy = report
                return
            drive.last_emcy = report
            if report.is_master_loss and not any(d.enabled_since_configured
                                                 for d in self._table.drives):
                # A watchdog that fired before any drive was enabled (this process stalled
                # while starting) stopped nothing: nothing to acknowledge, start-up goes on.
                logger.warning('%s before any drive was enabled: nothing stopped', report)
                return
            drive.emcy_latched = True
            self.fault(str(report))

    def request_enable(self, enable: bool) -> tuple[bool, str]:
        """Ask for OPERATION ENABLED (or to stop and disable); the steps follow cycle by cycle.

        :return: (accepted, why): refused while a drive is missing or faulted.
        """
        with self._table.lock:
            if not enable:
                self.enable_wanted = False
                return True, 'disabling: quick stop, then switch on disabled'
            if self.shutting_down:
                return False, 'cannot enable: shutting down'
            blockers = self.blockers()
            if blockers:
                return False, 'cannot enable: ' + '; '.join(blockers)
            self.enable_wanted = True
            self.held = False
            self.stop_reason = None
            return True, 'enabling ' + ', '.join(d.name for d in self._table.drives)

    def blockers(self) -> list[str]:
        """Why each drive that cannot be enabled cannot (lock held)."""
        blockers = []
        for drive in self._table.drives:
            if drive.state is not LinkState.OPERATIONAL:
                detail = f': {drive.problem}' if drive.problem else ''
                # A lost drive being tried again is still lost until an attempt succeeds.
                state = (LinkState.LOST if drive.lost_reason is not None
                         and drive.state is LinkState.CONFIGURING else drive.state)
                blockers.append(f'{drive.name} {state.value}{detail}')
            elif drive.in_fault:
                blockers.append(f'{drive.name} in FAULT (call reset_faults)')
            elif drive.emcy_latched:
                blockers.append(f'{drive.name} EMCY 0x{drive.last_emcy.code:04X} not reset '
                                '(call reset_faults)')
            elif drive.unwatched and self._settings.require_master_watch:
                blockers.append(f'{drive.name} {UNWATCHED}')
        return blockers

    def reset_faults(self) -> tuple[bool, str]:
        """Reset faults, acknowledge EMCYs, and try configuring INCOMPATIBLE drives once more.

        Fault reset of every drive in FAULT, acknowledgement of every EMCY, and one more
        configuration attempt of every INCOMPATIBLE drive (its settings may have changed).
        """
        with self._table.lock:
            if not self._table.connected:
                return False, 'bus not connected'
            reset, again = [], []
            for drive in self._table.drives:
                if drive.emcy_latched or drive.in_fault:
                    reset.append(drive.name)
                drive.emcy_latched = False
                if drive.in_fault:
                    drive.stepper.request_fault_reset()
                if drive.retry_incompatible(time.monotonic()):
                    again.append(drive.name)
            answers = ([f'fault reset: {", ".join(reset)}'] if reset else []) + (
                [f'configuring {", ".join(again)} again'] if again else [])
            return True, '; '.join(answers) or 'no drive in fault'
