"""The control loop: one cycle per ``control_rate`` period against monotonic deadlines.

Each cycle runs the watchdogs, steps each drive's CiA 402 state machine by one transition,
sends RPDO1 / RPDO2 of every operational drive, then SYNC (and, at the heartbeat period,
the master heartbeat and a guard request to each life-guarded drive); the TPDOs the drives
send on that SYNC make up one feedback set. A new setpoint goes out between cycles, from
the thread that sets it, if it changes what the drive holds (a repeated value waits for
the cycle's refresh). Sent there rather than handed to the control thread, it skips that
thread's wake-up and its wait for the GIL while the caller (driver_node's executor) goes on
with the callbacks that follow (doc/benchmarks.md has the Twist → RPDO1 latency both ways). The
caller never waits for the bus: python-can's ``send`` without a timeout does not wait
(SocketCAN fails at once when the interface's queue is full), and a failed send marks the
bus failed as the cycle's does. The torque offset that goes with a target is the torque of
the line the drive draws to it from the target it took at the last SYNC
(:mod:`~omniball_driver.controller.line_torques`).

A cycle later than its period by more than :data:`STALL_TOLERANCE` means this process
stalled (a long garbage collection, a loaded machine), or only its control thread did: the
heartbeat watch does not count the part of that time in which no frame at all was received
(frames received show the process was listening), and one stall longer than
``master_timeout`` is logged as why the drives stopped. A drive the heartbeat watch declared
lost is still sent a zero target and a quick stop each cycle until the supervisor tries it
again. An unexpected exception in a cycle stops the drives with that exception as the
reason (a cycle that fails may fail again, and the drives would then stop for a lost
master, hiding why).

Threads: the control thread runs :meth:`ControlLoop.cycle`; :meth:`set_setpoints` and the
sends it makes run on the caller's thread. Each takes the table's lock to read and write
the records, and releases it before any frame goes out. The lock guards the loop's own
timing fields too. A send lock around deciding and sending RPDOs keeps a cycle's refresh,
decided before a new setpoint, from reaching the bus after it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Sequence

import can

from omniball_common import cia301
from omniball_common.cia301 import HEARTBEAT_BASE
from omniball_common.thread_names import show_to_os
from omniball_driver.bus.observed_network import ObservedNetwork
from omniball_driver.controller.bus_health import BusHealth
from omniball_driver.controller.drive_table import DriveTable, Link
from omniball_driver.controller.feedback_assembly import FeedbackAssembly
from omniball_driver.controller.realtime import request_for_this_thread
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import LinkState
from omniball_driver.controller.stop_policy import StopPolicy
from omniball_driver.controller.watchdogs import Watchdogs
from omniball_driver.drive.units import INT32_MAX
from omniball_driver.errors import UnexpectedErrors

logger = logging.getLogger(__name__)

#: How much later than its period a cycle may start before this process counts as stalled.
STALL_TOLERANCE = 0.05
#: What goes out to one drive: RPDO1 (controlword, 0x60FF) and RPDO2 (0x60B2), None to skip.
Frames = tuple[Link, tuple[int, int] | None, int | None]


def check_setpoints(values: Sequence[float | None], count: int) -> None:
    """Refuse setpoints of another count than the drives', or one not finite.

    :raises ValueError: naming what is wrong.
    """
    if len(values) != count:
        raise ValueError(f'expected {count} values, got {len(values)}')
    if any(value is not None and not math.isfinite(value) for value in values):
        raise ValueError(f'non-finite setpoint in {list(values)}')


class ControlLoop:
    """The control thread.

    :param table: the drives, the connected flag, and the lock.
    :param settings: control rate, heartbeat period, master node id and timeout, RPDO
        inhibit time, standstill speed.
    :param network: sends SYNC and the master heartbeat.
    :param policy: where the drives are to go.
    :param watchdogs: run once per cycle.
    :param feedback: counts each SYNC.
    :param health: told when sending fails; records the SYNC periods.
    """

    def __init__(self, table: DriveTable, settings: ControllerSettings,
                 network: ObservedNetwork, policy: StopPolicy, watchdogs: Watchdogs,
                 feedback: FeedbackAssembly, health: BusHealth) -> None:
        self._table = table
        self._settings = settings
        self._period = 1.0 / settings.control_rate
        self._network = network
        self._policy = policy
        self._watchdogs = watchdogs
        self._feedback = feedback
        self._health = health
        self._stop = threading.Event()
        #: Held from deciding RPDO contents until they are sent (cycle and setpoints alike).
        self._send_lock = threading.Lock()
        self._next_master_heartbeat = 0.0
        self._last_cycle: float | None = None
        self._errors = UnexpectedErrors('control loop', logger)
        self._setpoint_errors = UnexpectedErrors('setpoint send', logger)
        #: The last velocity setpoints were scaled into the drives' range (lock held).
        self._scaling = False
        #: What the system granted the thread (realtime.request_for_this_thread).
        self.priority = 'not started'
        self._thread = threading.Thread(target=self._run, name='control-loop', daemon=True)

    def start(self) -> None:
        self._thread.start()
        show_to_os(self._thread)

    def stop(self) -> None:
        """End the thread after its current cycle and wait for it."""
        self._stop.set()
        self._thread.join()

    # -- setpoints (any thread; never waits for the bus) ----------------------------------
    def set_setpoints(self, values: Sequence[float | None], torque: bool,
                      now: float | None = None, stamp: int | None = None) -> None:
        """Set roller speeds [rad/s] or line torques [N·m] in joint order (None: unchanged).

        They are sent at once where they change what a drive holds and the RPDO inhibit time
        allows (else the next cycle carries them).

        :param now: the monotonic time of the call (now if None).
        :param stamp: the velocity setpoint's stamp [ns], or that of the setpoint a torque
            is for; None if it had none (:mod:`~omniball_driver.controller.line_torques`).
        :raises ValueError: for a wrong count or a non-finite value (nothing is changed).
        """
        check_setpoints(values, len(self._table.drives))
        if now is None:
            now = time.monotonic()
        with self._table.lock:
            if not torque:
                values = self._within_drive_range(values)
            for drive, value in zip(self._table.drives, values):
                if value is None:
                    continue
                if torque:
                    drive.torque_setpoint, drive.torque_time = value, now
                    # A line torque can release a target held back for it.
                    drive.torque_pending = drive.velocity_pending = True
                    drive.lines.torque(stamp, line=value)
                else:
                    drive.velocity_setpoint, drive.velocity_time = value, now
                    drive.velocity_stamp = stamp
                    drive.lines.setpoint(stamp, value)
                    drive.velocity_pending = True
                    drive.setpoint_since_stop = True
                    if drive.velocity_refused:
                        drive.velocity_refused = False
                        drive.torque_fresh_from = now
        self._send_now(now)

    def set_hold_torques(self, values: Sequence[float | None], stamp: int | None) -> None:
        """Set the torques [N·m] that hold the speeds of the setpoint of ``stamp``.

        They change what goes out only through the lines they complete, and are not sent
        by themselves: the line torque that follows each (dynamics_node publishes both)
        sends the target and its torque together, and a SYNC that keeps its target gets
        its hold torque from the cycle. Sent at once, a hold torque would also use up the
        inhibit time the line torque's send needs.

        :raises ValueError: for a wrong count or a non-finite value (nothing is changed).
        """
        check_setpoints(values, len(self._table.drives))
        with self._table.lock:
            for drive, value in zip(self._table.drives, values):
                if value is not None:
                    drive.lines.torque(stamp, hold=value)

    def refuse_setpoints(self, now: float | None = None) -> None:
        """Handle a refused velocity setpoint.

        Zero velocity and torque, and no torque offset until a velocity setpoint is accepted
        again (any thread; never waits for the bus).
        """
        if now is None:
            now = time.monotonic()
        with self._table.lock:
            for drive in self._table.drives:
                drive.velocity_setpoint = drive.torque_setpoint = 0.0
                drive.velocity_time = drive.torque_time = now
                drive.forget_lines()
                drive.velocity_pending = drive.torque_pending = True
                drive.velocity_refused = True
        self._send_now(now)

    def _within_drive_range(self, speeds: Sequence[float | None]) -> list[float | None]:
        """Return the speeds scaled together so that each drive's 0x60FF fits INTEGER32.

        Lock held. Clamping one alone would change the direction of travel.
        """
        ratio = max((abs(speed) * drive.units.increments_per_radian / INT32_MAX
                     for drive, speed in zip(self._table.drives, speeds) if speed is not None),
                    default=0.0)
        if ratio <= 1.0:
            self._scaling = False
            return list(speeds)
        if not self._scaling:
            logger.warning('setpoints %s exceed the drives\' INTEGER32 target velocity: '
                           'both scaled by %.4f', list(speeds), 1.0 / ratio)
        self._scaling = True
        return [None if speed is None else speed / ratio for speed in speeds]

    def _send_now(self, now: float) -> None:
        try:
            self._send_changed_setpoints(now)
        except Exception as error:  # noqa: BLE001 - stored already: the next cycle sends it
            self._setpoint_errors.report(error)

    # -- the control thread ----------------------------------------------------------------
    def _run(self) -> None:
        requested = self._settings.control_thread_priority
        self.priority = request_for_this_thread(requested)
        if self.priority.startswith('refused'):
            logger.warning('control thread priority %d %s: it runs as an ordinary thread',
                           requested, self.priority)
        deadline = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= deadline:
                try:
                    self.cycle(now)
                except Exception as error:  # noqa: BLE001 - SYNC must go on; drives watch it
                    self._errors.report(error)
                    with self._table.lock:
                        if not self._policy.held:
                            self._policy.fault(f'control loop failed: {error!r}')
                deadline += self._period
                if deadline < now - self._period:
                    deadline = now + self._period  # fell behind (stalled): do not burst
            self._stop.wait(max(0.0, deadline - time.monotonic()))

    def cycle(self, now: float) -> None:
        """One control cycle at ``now``: watch, step, RPDOs, SYNC, master heartbeat."""
        with self._send_lock:
            with self._table.lock:
                self._excuse_stall(now)
                if not self._table.connected:
                    return
                self._watchdogs.watch_heartbeats(now)
                self._watchdogs.watch_setpoints(now)
                frames = self._frames(now, step=True)
                lost = [drive.link for drive in self._table.drives
                        if drive.state is LinkState.LOST]
                for drive in self._table.drives:
                    drive.velocity_pending = drive.torque_pending = False
                for link, velocity, torque_offset in frames:
                    drive = self._table.by_id(link.node_id)
                    drive.sent_rpdo1, drive.sent_rpdo2 = velocity, torque_offset
                    drive.held_back = drive.commanded_stamp is not None and \
                        drive.awaiting_torque
                    drive.taken_stamp = drive.commanded_stamp
                self._policy.note_cycle()
                partial = self._feedback.next_sync(now)
                heartbeat_due = now >= self._next_master_heartbeat
                if heartbeat_due:
                    self._next_master_heartbeat = now + self._settings.heartbeat_period
            # The set the last SYNC left incomplete goes out before the next SYNC does: once
            # that is sent, the set it completes on the bus thread could overtake this one.
            self._feedback.deliver(partial)
            # The SYNC goes out under the send lock too: a setpoint sent between this
            # cycle's RPDOs and its SYNC would be the target taken, not the one recorded.
            transmitted = self._transmit(frames, lost, sync=True)
        if transmitted:
            try:
                if heartbeat_due:
                    # The master is heard the same way by every drive: its heartbeat, and
                    # a guard request for each life-guarded one (guard time = this period).
                    self._network.send_message(HEARTBEAT_BASE + self._settings.master_node_id,
                                               bytes([cia301.NMT_OPERATIONAL]))
                    for drive in self._table.drives:
                        drive.link.send_guard_request()
            except (can.CanError, OSError, RuntimeError) as error:
                self._health.failed(f'send failed: {error}')

    def _excuse_stall(self, now: float) -> None:
        """Measure the time since the last cycle (lock held).

        Beyond one period and the tolerance this process stalled, and the heartbeat watch is
        told to skip it.
        """
        last, self._last_cycle = self._last_cycle, now
        # Read every cycle, so that a reading covers the time since the last cycle only.
        quiet = self._health.receive_gaps.take_longest(now)
        if last is None:
            return
        silent = now - last
        master_timeout = self._settings.master_timeout
        if master_timeout and silent > master_timeout:
            # The drives watching our heartbeat will have stopped; say why they did.
            logger.warning('control loop did not run for %.3f s (this process stalled), '
                           'longer than master_timeout %.3f s', silent, master_timeout)
        late = silent - self._period - STALL_TOLERANCE
        if late <= 0.0:
            return
        # Frames received meanwhile show that this process could receive: only the longest
        # stretch without any, less one heartbeat period (the quiet a live drive leaves
        # between its heartbeats), can have hidden a heartbeat. A control thread that is
        # only late, its bus still heard, excuses nothing.
        unobserved = min(late, quiet - self._settings.heartbeat_period)
        if unobserved > 0.0:
            self._watchdogs.excuse(unobserved, now)

    def _send_changed_setpoints(self, now: float) -> None:
        """Send the setpoints that changed, unless sent at once very recently.

        Those sent very recently are carried by the next cycle. A setpoint equal to what the
        drive last got needs no frame: the cycle refreshes it, and it does not use up the
        inhibit time.
        """
        inhibit = self._settings.rpdo_inhibit_time
        with self._send_lock:
            with self._table.lock:
                if not self._table.connected:
                    return
                frames = []
                for link, velocity, torque_offset in self._frames(now, step=False):
                    drive = self._table.by_id(link.node_id)
                    if velocity == drive.sent_rpdo1:
                        drive.velocity_pending = False
                    if torque_offset == drive.sent_rpdo2:
                        drive.torque_pending = False
                    send_velocity = (drive.velocity_pending
                                     and now - drive.velocity_sent >= inhibit)
                    send_torque = drive.torque_pending and now - drive.torque_sent >= inhibit
                    if drive.velocity_pending and drive.torque_pending \
                            and not (send_velocity and send_torque):
                        # A target and the torque of its line go out together (or with the
                        # cycle): a SYNC between the two would take one without the other.
                        send_velocity = send_torque = False
                    if send_velocity:
                        drive.velocity_pending, drive.velocity_sent = False, now
                        drive.sent_rpdo1 = velocity
                    if send_torque:
                        drive.torque_pending, drive.torque_sent = False, now
                        drive.sent_rpdo2 = torque_offset
                    if send_velocity or send_torque:
                        frames.append((link, velocity if send_velocity else None,
                                       torque_offset if send_torque else None))
            self._transmit(frames)

    def _frames(self, now: float, step: bool) -> list[Frames]:
        """RPDO contents per operational drive (lock held); ``step`` advances CiA 402."""
        target = self._policy.target()
        frames = []
        for drive in self._table.operational():
            if step:
                drive.stepper.target = target
                standstill = (abs(drive.units.roller_speed(drive.velocity))
                              <= self._settings.standstill_speed)
                controlword = drive.stepper.step(drive.cia402_state, standstill, now)
            else:
                controlword = drive.stepper.controlword
            drive.velocity_command, drive.torque_command = self._policy.commands(
                drive, target, now, at_sync=step)
            feedforward = drive.setup is not None and drive.setup.rpdo2 is not None
            frames.append((drive.link,
                           (controlword, drive.units.target_velocity(drive.velocity_command)),
                           drive.units.torque_offset(drive.torque_command) if feedforward
                           else None))
        return frames

    def _transmit(self, frames: list[Frames], stopping: Sequence[Link] = (),
                  sync: bool = False) -> bool:
        """Send the frames, the stop frames of each ``stopping`` (lost) drive, then SYNC.

        SYNC only with ``sync``; its period is recorded. Lock not held. Return False if the
        bus refused one (it failed); nothing after that frame goes out.
        """
        try:
            for link, velocity, torque in frames:
                link.transmit(velocity, torque)
            for link in stopping:
                link.transmit_stop()
            if sync:
                self._network.sync.transmit()
                self._health.sync_jitter.record(time.monotonic())
        except (can.CanError, OSError, RuntimeError) as error:
            self._health.failed(f'send failed: {error}')
            return False
        return True
