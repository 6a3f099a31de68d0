"""The drive controller's table: one record per drive, and the one lock that guards it.

Every collaborator of :class:`~omniball_driver.controller.drive_controller.DriveController`
(control loop, watchdogs, stop policy, feedback assembly, bus health, supervisor) keeps its state
in these records or in itself, and reads or writes any of it only while holding
:attr:`DriveTable.lock`. One lock for all of it is the point: one acquisition sees a
statusword, the stop reason and the setpoints of the same moment, and no two locks of the
controller can be taken in opposite orders. Code that holds it never waits for the bus:
it may only take a DriveLink's transmit lock (``suspend``), never the other way round.

Threads that take it: the bus notifier (TPDO, EMCY and heartbeat callbacks, received
frames), the control loop, the supervisor, and the callers of the controller's public
methods (an executor).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Protocol

from omniball_common.cia402 import State, state_from_statusword
from omniball_driver.bus.connection import Backoff
from omniball_driver.controller.line_torques import LineTorques
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import DriveStatus, LinkState
from omniball_driver.drive.capabilities import MasterWatch
from omniball_driver.drive.cia402_stepper import Cia402Stepper
from omniball_driver.drive.configuration import DriveSetup
from omniball_driver.drive.link import nmt_state_name
from omniball_driver.drive.position_unwrapper import PositionUnwrapper
from omniball_driver.fault_codes import EmcyReport

FAULT_STATES = (State.FAULT, State.FAULT_REACTION_ACTIVE)
UNWATCHED = ('cannot notice a dead master (neither heartbeat consumer 0x1016 nor life '
             'guarding 0x100C/0x100D): a crash of this computer would leave it running; '
             'set require_master_watch false to drive it anyway')


class Link(Protocol):
    """What the controller uses of :class:`~omniball_driver.drive.link.DriveLink`."""

    node_id: int

    def reset_communication(self) -> None: ...

    def configure(self) -> DriveSetup: ...

    def start(self) -> None: ...

    def suspend(self, stopping: bool = False) -> None: ...

    def enter_pre_operational(self) -> None: ...

    def transmit(self, velocity: tuple[int, int] | None, torque_offset: int | None) -> bool:
        ...

    def transmit_stop(self) -> bool: ...

    def send_guard_request(self) -> bool: ...


class DriveRecord:
    """What the controller knows of one drive; every field is guarded by the table's lock.

    :param link: the drive's CANopen link.
    :param settings: the controller's settings (units, timeouts, retry delays).
    """

    def __init__(self, link: Link, settings: ControllerSettings) -> None:
        self.link = link
        self.node_id = link.node_id
        # -- its link: written by the supervisor, the watchdogs, bus health, reset_faults.
        #: What its last configuration set up, and the units of its own rated torque.
        self.setup: DriveSetup | None = None
        self.units = settings.units
        self.backoff = Backoff(settings.retry_delay, settings.max_retry_delay)
        #: Changed only by the transitions below (the link-state machine).
        self.state = LinkState.UNCONFIGURED
        #: The table's "look again" event for the supervisor (set by :meth:`DriveTable.add`).
        self.rescheduled: threading.Event | None = None
        self.next_attempt = 0.0
        self.started_at = 0.0
        self.problem: str | None = None
        #: Why the drive was lost (None unless it is): kept while recovery attempts fail.
        self.lost_reason: str | None = None
        self.warnings: tuple[str, ...] = ()
        self.configurations = 0
        # -- what it measures: written by the feedback assembly (bus notifier thread).
        self.statusword: int | None = None
        self.velocity = 0
        self.position: float | None = None
        self.torque: int | None = 0
        self.unwrapper = PositionUnwrapper()
        #: Without 0x6064, the position integrated from 0x606C [increments] and the SYNC
        #: instant it was last advanced to.
        self.integrated_at: float | None = None
        #: The SYNC count its last TPDO1 and TPDO2 came for.
        self.velocity_sync = -1
        self.position_sync = -1
        # -- whether it is alive: heartbeats (supervisor's callback), the heartbeat watch.
        self.nmt_state: int | None = None
        #: When the heartbeat watch last counted it heard (moved on over stalls of this
        #: process, :meth:`~omniball_driver.controller.watchdogs.Watchdogs.excuse`).
        self.last_heartbeat = 0.0
        #: When it was really last heard: what a log line about its silence quotes.
        self.heard_at = 0.0
        # -- what stopped it: the stop policy.
        self.last_emcy: EmcyReport | None = None
        self.emcy_latched = False
        self.fault_reported = False
        #: Seen in OPERATION ENABLED since it was last configured.
        self.enabled_since_configured = False
        # -- what it is told: setpoints from the callers, commands from the control loop.
        self.stepper = Cia402Stepper(settings.transition_timeout)
        self.velocity_setpoint = 0.0
        self.velocity_time = 0.0
        self.torque_setpoint = 0.0
        self.torque_time = 0.0
        self.velocity_command = 0.0
        self.torque_command = 0.0
        #: The stamp [ns] of the velocity setpoint (None: it had none); of the one commanded
        #: now (None: zero commanded); of the one the drive took at the last SYNC.
        self.velocity_stamp: int | None = None
        self.commanded_stamp: int | None = None
        self.taken_stamp: int | None = None
        #: Each recent setpoint's feedforward, of which the torque of a SYNC's line is made.
        self.lines = LineTorques()
        #: The setpoint commanded now is an earlier one than due, as the feedforward of
        #: that one is on its way (:meth:`commanded_setpoint`).
        self.awaiting_torque = False
        #: The last SYNC took such a target: the next one waits no more.
        self.held_back = False
        self.velocity_sent = -math.inf
        self.torque_sent = -math.inf
        self.velocity_pending = False
        self.torque_pending = False
        #: A velocity setpoint was refused, and none accepted since: no torque offset goes
        #: out (a feedforward for a motion that was refused must not move the roller).
        self.velocity_refused = False
        #: When a velocity setpoint was accepted after a refusal: a torque from before
        #: then was computed for the refused motion, and waits for a newer one.
        self.torque_fresh_from = -math.inf
        #: A setpoint arrived since the drives were last stopped (``auto_enable`` waits for
        #: one before it enables them again).
        self.setpoint_since_stop = False
        #: The RPDO1 (controlword, 0x60FF) and RPDO2 (0x60B2) contents last sent, if known.
        self.sent_rpdo1: tuple[int, int] | None = None
        self.sent_rpdo2: int | None = None

    @property
    def name(self) -> str:
        return f'node 0x{self.node_id:02X}'

    @property
    def cia402_state(self) -> State | None:
        return None if self.statusword is None else state_from_statusword(self.statusword)

    @property
    def in_fault(self) -> bool:
        """Its last statusword says FAULT or FAULT REACTION ACTIVE."""
        return self.cia402_state in FAULT_STATES

    @property
    def unwatched(self) -> bool:
        """Configured without any way to notice a dead master."""
        return self.setup is not None and self.setup.master_watch is MasterWatch.NONE

    def commanded_setpoint(self, at_sync: bool) -> tuple[float, int | None]:
        """Return the velocity setpoint [rad/s] to command now, and its stamp (lock held).

        The newest; but an interpolating drive is given one setpoint a SYNC
        (:meth:`LineTorques.due`), and takes no target before the torque of its line
        (:meth:`LineTorques.held_back`), for one SYNC at most (``at_sync``: for the SYNC
        about to go out): a feedforward that does not come by then costs a period, not the
        stream. Between SYNCs it is waited for, as the next SYNC decides anyway.
        """
        self.awaiting_torque = False
        speed, stamp = self.velocity_setpoint, self.velocity_stamp
        if self.setup is None or not self.setup.interpolating:
            return speed, stamp
        due = self.lines.due(self.taken_stamp, stamp)
        if due is not None:
            stamp, speed = due
        if not (at_sync and self.held_back):
            earlier = self.lines.held_back(self.taken_stamp, stamp)
            if earlier is not None:
                self.awaiting_torque = True
                stamp, speed = earlier
        return speed, stamp

    def line_torque(self) -> float:
        """Return the torque offset [N·m] for the target commanded now (lock held).

        An interpolating drive's is that of the line from the target it took at the last
        SYNC (:mod:`~omniball_driver.controller.line_torques`); otherwise, or where a part
        of that is unknown, the newest torque setpoint.
        """
        if self.setup is not None and self.setup.interpolating:
            composed = self.lines.offset(self.taken_stamp, self.commanded_stamp)
            if composed is not None:
                return composed
        return self.torque_setpoint

    def forget_lines(self) -> None:
        """Compose no line until new setpoints come (lock held).

        Called where a setpoint is replaced by zero: the zero is no setpoint's, and a hold
        torque of the one it replaced must not go out with it.
        """
        self.velocity_stamp = None
        self.lines.clear()

    def heard(self, now: float) -> None:
        """Record that the drive was heard from at ``now``.

        By a heartbeat, a guard response, or the TPDOs of a drive with neither.
        """
        self.last_heartbeat = self.heard_at = now

    def _reschedule(self) -> None:
        """Have the supervisor look at the table again: an attempt is due sooner."""
        if self.rescheduled is not None:
            self.rescheduled.set()

    def forget_link(self) -> None:
        """Forget the link: the drive is (about to be) out of contact; nothing measured or sent."""
        self.statusword = None
        self.integrated_at = None
        self.velocity_sync = self.position_sync = -1
        self.unwrapper.rebase()
        self.velocity_command = self.torque_command = 0.0
        self.sent_rpdo1 = self.sent_rpdo2 = None
        self.taken_stamp = None

    # -- the link-state machine: every change of ``state`` goes through these (lock held).
    # UNCONFIGURED / LOST --start_configuring--> CONFIGURING --take_setup--> OPERATIONAL;
    # a failed attempt goes back (INCOMPATIBLE when retrying cannot help); a silent drive is
    # lost, a failed bus unconfigures all, a boot-up or a return configures at once.
    def start_configuring(self) -> None:
        """Take the drive for a configuration attempt (UNCONFIGURED or LOST → CONFIGURING)."""
        self.state = LinkState.CONFIGURING

    def lose(self, reason: str, now: float) -> None:
        """Declare the operational drive lost: stop talking to it, retry after the back-off.

        Its link keeps its stop frames going out (a drive whose transmitter died may still
        listen); what was measured and sent is forgotten.
        """
        self.state = LinkState.LOST
        self.problem = self.lost_reason = reason
        self.link.suspend(stopping=True)
        self.next_attempt = now + self.backoff.next_delay()
        self.forget_link()
        self._reschedule()

    def configure_now(self, why: str, now: float) -> None:
        """Have the drive configured at once, the back-off restarted (a boot-up, a return)."""
        self.state = LinkState.UNCONFIGURED
        self.link.suspend()
        self.forget_link()
        self.problem = f'{why}; configuring it'
        self.lost_reason = None
        self.backoff.reset()
        self.next_attempt = now
        self._reschedule()

    def bus_failed(self) -> None:
        """Take the failure of the bus: configure the drive again once the bus is reopened."""
        if self.state in (LinkState.OPERATIONAL, LinkState.CONFIGURING):
            self.state = LinkState.UNCONFIGURED
            self.problem = 'bus failed'
        self.link.suspend()
        self.forget_link()

    def configuration_failed(self, error: str, incompatible: bool, now: float) -> str:
        """Record a failed attempt; return the problem as the user is told it.

        An incompatible drive waits for a boot-up or ``reset_faults``; a lost one stays lost
        with what the attempt met; either way the next try comes after the back-off.
        """
        self.link.suspend()
        if incompatible:
            self.state = LinkState.INCOMPATIBLE
            self.next_attempt = math.inf
            error += '; not retried until it boots again or ~/reset_faults is called'
        else:
            if self.lost_reason is not None:
                self.state = LinkState.LOST
                error = f'{self.lost_reason}; {error}'
            else:
                self.state = LinkState.UNCONFIGURED
            self.next_attempt = now + self.backoff.next_delay()
        self.problem = error
        return error

    def retry_incompatible(self, now: float) -> bool:
        """Try an incompatible drive again at once (``reset_faults``); whether it was one."""
        if self.state is not LinkState.INCOMPATIBLE:
            return False
        self.state = LinkState.UNCONFIGURED
        self.next_attempt = now
        self._reschedule()
        return True

    def take_setup(self, setup: DriveSetup, now: float) -> None:
        """Record a configuration that succeeded at ``now``.

        The drive runs with ``setup``, its history (CiA 402 steps, reported faults, enabling,
        silence) starts afresh.
        """
        self.state = LinkState.OPERATIONAL
        self.problem = self.lost_reason = None
        self.setup = setup
        self.warnings = setup.warnings
        self.units = dataclasses.replace(self.units, rated_torque=setup.rated_torque_mnm / 1000.0)
        self.stepper.reset()
        self.forget_link()
        self.fault_reported = False
        self.enabled_since_configured = False
        self.started_at = now
        self.heard(now)
        self.configurations += 1
        self.backoff.reset()

    def status(self) -> DriveStatus:
        """Return the record as diagnostics show it, copied."""
        fresh = self.state is LinkState.OPERATIONAL and self.statusword is not None
        actual = self.units.roller_speed(self.velocity) if fresh else None
        state = self.cia402_state
        return DriveStatus(
            node_id=self.node_id, link=self.state, nmt_state=nmt_state_name(self.nmt_state),
            cia402_state=state.value if state else 'unknown',
            last_emcy=str(self.last_emcy) if self.last_emcy else 'none',
            fault_latched=self.emcy_latched, problem=self.problem,
            stalled=self.stepper.stalled, warnings=self.warnings,
            velocity_command=self.velocity_command, velocity_actual=actual,
            velocity_error=None if actual is None else self.velocity_command - actual,
            torque_command=self.torque_command, configurations=self.configurations,
            features=tuple(self.setup.features.items()) if self.setup else (),
            degraded=self.setup.degraded if self.setup else (),
            unwatched=self.unwatched)


class DriveTable:
    """The drives in joint order, whether their bus is connected, and the one lock.

    Filled by :meth:`add` before any thread of the controller runs; from then on the
    records are fixed and only their fields change.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        #: Notified when a statusword arrives or the bus fails (shutdown waits on it).
        self.changed = threading.Condition(self.lock)
        #: Set when a drive's next configuration attempt comes earlier, the bus fails or
        #: the controller stops: the supervisor looks at the table again.
        self.rescheduled = threading.Event()
        #: The bus is open and believed to work (guarded by the lock).
        self.connected = False
        self.drives: tuple[DriveRecord, ...] = ()
        self._by_id: dict[int, DriveRecord] = {}

    def add(self, record: DriveRecord) -> None:
        """Add the next drive in joint order (before the controller starts)."""
        self.drives += (record,)
        self._by_id[record.node_id] = record
        record.rescheduled = self.rescheduled

    def by_id(self, node_id: int) -> DriveRecord:
        return self._by_id[node_id]

    def operational(self) -> list[DriveRecord]:
        """Return the drives configured and started (lock held)."""
        return [drive for drive in self.drives if drive.state is LinkState.OPERATIONAL]

    def all_enabled(self) -> bool:
        """Every drive OPERATIONAL and in OPERATION ENABLED (lock held)."""
        return all(drive.state is LinkState.OPERATIONAL
                   and drive.cia402_state is State.OPERATION_ENABLED for drive in self.drives)

    def all_disabled(self) -> bool:
        """No drive can move any more.

        Each one out of contact, disabled or in FAULT, or the bus gone (lock held).
        """
        return not self.connected or all(
            drive.state is not LinkState.OPERATIONAL
            or drive.cia402_state is State.SWITCH_ON_DISABLED or drive.in_fault
            for drive in self.drives)

    def states_text(self) -> str:
        """Each drive's CiA 402 state, for the log (lock held)."""
        return ', '.join(f'{drive.name} '
                         f'{drive.cia402_state.value if drive.cia402_state else "state unknown"}'
                         for drive in self.drives)
