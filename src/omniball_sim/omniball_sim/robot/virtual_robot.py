"""The robot as the driver sees it over CAN: two emulated CiA 402 drives over the physics.

    bus = can.Bus(interface='virtual', channel='test-x', receive_own_messages=False)
    robot = VirtualRobot(bus, node_ids=(1, 2), drive_eds=('generic', 'vendor'))
    robot.start()   # both drives boot: boot-up frame, PRE-OPERATIONAL, heartbeat
    ...             # a master on another bus of the same channel talks to them
    robot.stop()    # joins every thread it started; idempotent

Thread: one reads the bus and, every ``service_period``, lets time pass for the drives
(ramps, master-loss deadlines, event timers) when nothing is left to read. Each frame and
each tick advance the physics in fixed ``physics_step`` steps under one lock: a tick to the
present, a frame to the time it was on the bus (its timestamp), so that it meets the drives
in the state of that instant however late this thread reads it, as a drive's receive
hardware latches it on the wire (a SYNC read 2 ms late would otherwise sample the feedback
and start the period's line 2 ms late). Frames come first, as a
drive's receive interrupt does: while the frames being read are older than
``RECEIVE_LAG_TOLERANCE`` (this process fell behind the bus), no deadline is judged, since
the master's frames of that time are still in the queue.

Frame checking: :mod:`omniball_sim.robot.frame_routing` checks the broadcasts and hands the
rest to the drives, which check their own (:meth:`VirtualRobot.rejected_frames` adds both
counts up).

The bus belongs to the caller: :meth:`stop` leaves it open.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import Counter
from typing import Iterable, Sequence

import can
import canopen

from omniball_common.cia402 import State
from omniball_common.parameter_spec import NODE_IDS
from omniball_common.thread_names import show_to_os
from omniball_dynamics.platform_model import PlatformParameters
from omniball_sim.firmware.eds_files import eds_paths_for
from omniball_sim.firmware.emulated_drive import EmulatedDrive
from omniball_sim.firmware.frame_faults import FrameFault
from omniball_sim.physics.floor_features import Floor, FloorLayout
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.physics.simulator_records import GroundTruth, SimulatorConfig
from omniball_sim.robot.frame_routing import route_frame
from omniball_sim.robot.malformed_frames import MalformedFrame, frames_towards_master

logger = logging.getLogger(__name__)

#: Longest stretch of physics one advance integrates [s]; a longer stall (a debugger, a
#: suspended process) is skipped rather than replayed in one burst.
MAX_CATCH_UP = 0.5
#: [s] a SYNC closer than this to the step grid is met on the grid (no step of nothing).
SHORTEST_STEP = 1e-6
#: A frame read this long after it was sent means the reader is behind the bus [s].
RECEIVE_LAG_TOLERANCE = 0.02
#: Pause after a receive error before reading again [s].
RECEIVE_ERROR_PAUSE = 0.1
#: A gap longer than this between two runs of the drives is a stall of their process: the
#: drives were not running, so their master-loss deadlines do not count it (beyond this).
RUN_GAP_TOLERANCE = 0.05


class VirtualRobot:
    """Two emulated drives (rollers 1 and 2, in ``node_ids`` order) and their physics.

    :param bus: an open python-can bus no other Notifier reads.
    :param node_ids: CANopen node ids of the roller 1 and roller 2 drives.
    :param config: drive train and physics; defaults match the driver's defaults.
    :param physics_step: fixed integration step [s].
    :param service_period: how often time advances without bus traffic [s].
    :param drive_eds: each drive's EDS, a shipped name or a path: one for both, or one per
        node id in ``node_ids`` order; empty: the generic one
        (:func:`omniball_sim.firmware.eds_files.eds_paths_for`).
    :raises omniball_sim.firmware.eds_files.DriveEdsError: a ``drive_eds`` that names no EDS the
        emulated drives can run.
    """

    def __init__(self, bus: can.BusABC, node_ids: Sequence[int] = tuple(NODE_IDS.default), *,
                 config: SimulatorConfig | None = None, physics_step: float = 0.001,
                 service_period: float = 0.01,
                 drive_eds: str | os.PathLike | Sequence[str | os.PathLike] = ()) -> None:
        ids = tuple(int(node_id) for node_id in node_ids)
        if len(ids) != 2 or len(set(ids)) != 2:
            raise ValueError(f'node_ids must be two different node ids, got {node_ids!r}')
        if not 0.0 < physics_step <= service_period:
            raise ValueError('need 0 < physics_step <= service_period')
        self.node_ids = ids
        self.config = config or SimulatorConfig()
        self.simulator = PlatformSimulator(self.config)
        self._bus = bus
        self._network = canopen.Network(bus)
        self._drives = {node_id: EmulatedDrive(node_id, self._network, eds,
                                               self.config.encoder_increments_per_rev,
                                               self.config.rated_torque)
                        for node_id, eds in zip(ids, eds_paths_for(drive_eds, len(ids)))}
        self._physics_step = physics_step
        self._service_period = service_period
        self._floor = Floor()
        self._lock = threading.RLock()
        self._rejected: Counter[str] = Counter()
        self._physics_time = 0.0
        #: When the drives last ran (any frame, service tick or injected fault).
        self._last_run = 0.0
        self._running = False
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    # -- life cycle -----------------------------------------------------------------------
    def start(self) -> None:
        """Power both drives up and start listening; idempotent."""
        with self._lock:
            if self._running:
                return
            self._running = True
            self._stopping.clear()
            self._physics_time = self._last_run = time.monotonic()
            for drive in self._drives.values():
                drive.power_on()
        self._thread = threading.Thread(target=self._run, daemon=True, name='emulated-drives')
        self._thread.start()
        show_to_os(self._thread)

    def stop(self) -> None:
        """Power everything down and join every thread started; idempotent."""
        with self._lock:
            if not self._running:
                return
            self._running = False
            self._stopping.set()
            for drive in self._drives.values():
                drive.power_off()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        for drive in self._drives.values():
            drive.join_threads()

    def __enter__(self) -> VirtualRobot:
        self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    # -- fault injection ------------------------------------------------------------------
    def power_off(self, node_id: int) -> None:
        """Cut the drive's power: it goes silent and its motor coasts."""
        with self._lock:
            self._advance(time.monotonic())
            self._drive(node_id).power_off()

    def power_on(self, node_id: int) -> None:
        """Power returns: boot-up message, PRE-OPERATIONAL, default object dictionary."""
        with self._lock:
            now = time.monotonic()
            self._advance(now)
            if self._running:
                self._drive(node_id).power_on()

    def inject_fault(self, node_id: int, code: int = 0x5000, persistent: bool = False) -> None:
        """Inject a drive fault with EMCY ``code``: fault reaction, FAULT, EMCY frame, 0x603F.

        :param persistent: the cause stays until :meth:`clear_fault`; a fault reset before
            that leaves the drive in FAULT.
        """
        if not 0 < code <= 0xFFFF:
            raise ValueError(f'EMCY code must be 0x0001..0xFFFF, got {code!r}')
        with self._lock:
            self._advance(time.monotonic())
            self._drive(node_id).inject_fault(code, persistent)

    def set_quick_stop_input(self, node_id: int, asserted: bool) -> None:
        """Assert or release a drive's quick-stop input.

        Asserted, it leaves OPERATION ENABLED by itself (no fault, no EMCY) and refuses to be
        enabled until released.
        """
        with self._lock:
            self._advance(time.monotonic())
            self._drive(node_id).set_quick_stop_input(asserted)

    def clear_fault(self, node_id: int) -> None:
        """Clear the cause of a persistent fault: the next fault reset succeeds."""
        with self._lock:
            self._drive(node_id).clear_fault_condition()

    def set_ball_stuck(self, stuck: bool) -> None:
        """Block the rollers (a jammed ball) or free them again."""
        with self._lock:
            self._advance(time.monotonic())
            self.simulator.set_ball_stuck(stuck)

    def set_floor_traction(self, traction_coefficient: float | None) -> None:
        """Override the floor's μ_T; None restores the configured value.

        E.g. 0.05: the ball slips under normal accelerations; 0: no grip at all.
        """
        with self._lock:
            self._advance(time.monotonic())
            self.simulator.set_traction_coefficient(traction_coefficient)

    def set_platform(self, platform: PlatformParameters) -> None:
        """Set new physical parameters (slope, masses, friction) from now on; motion kept."""
        with self._lock:
            self._advance(time.monotonic())
            self.simulator.set_platform(platform)

    def set_floor(self, layout: FloorLayout) -> None:
        """Set an obstacle and a low-friction patch on the floor from now on.

        See :mod:`omniball_sim.physics.floor_features`; ``FloorLayout()``: neither.
        """
        with self._lock:
            if self._running:
                self._advance(time.monotonic())
            self._floor.release(self.simulator)
            self._floor = Floor(layout)
            self._floor.after_step(self.simulator)

    def send_frames(self, frames: Iterable[can.Message]) -> None:
        """Send frames from the robot's side of the bus (e.g. malformed ones at a master)."""
        for frame in frames:
            self._bus.send(frame)

    def send_malformed_frames(self) -> list[MalformedFrame]:
        """Send :func:`frames_towards_master` for these drives; returns what was sent."""
        frames = frames_towards_master(self.node_ids)
        self.send_frames(frame.message for frame in frames)
        return frames

    def preset_position(self, node_id: int, increments: int) -> None:
        """Make the drive's 0x6064 read ``increments`` now (e.g. just below the int32 wrap)."""
        with self._lock:
            self._advance(time.monotonic())
            self._drive(node_id).preset_position(increments)

    # -- inspection -----------------------------------------------------------------------
    def drive(self, node_id: int) -> EmulatedDrive:
        """Return the emulated drive.

        Read its state under :meth:`locked` if it must be consistent.
        """
        return self._drive(node_id)

    def locked(self) -> threading.RLock:
        """Return the lock every frame and step takes: hold it to read several values at once."""
        return self._lock

    def ground_truth(self) -> GroundTruth:
        """Pose in odom, twist in base_link, roller speeds, contact state, brought up to now."""
        with self._lock:
            if self._running:
                self._advance(time.monotonic())
            return self.simulator.ground_truth()

    def imu_truth(self) -> tuple[GroundTruth, float, float, float] | None:
        """Return what an IMU on the platform measures from, brought up to now.

        The ground truth, the slope angle and the slope's uphill heading [rad], and when
        (time.monotonic()) the physics reached that state (it advances in whole steps); None
        while powered down.
        """
        with self._lock:
            if not self._running:
                return None
            self._advance(time.monotonic())
            platform = self.simulator.model.parameters
            return (self.simulator.ground_truth(), platform.slope_angle,
                    platform.slope_direction, self._physics_time)

    def nmt_state(self, node_id: int) -> str:
        with self._lock:
            return self._drive(node_id).nmt_state

    def cia402_state(self, node_id: int) -> State:
        with self._lock:
            return self._drive(node_id).device.state

    def rejected_frames(self) -> dict[str, int]:
        """Ignored frames by reason (:class:`FrameFault` values), robot and drives together."""
        with self._lock:
            total = Counter(self._rejected)
            for drive in self._drives.values():
                total.update(drive.rejected)
            return dict(total)

    def _drive(self, node_id: int) -> EmulatedDrive:
        try:
            return self._drives[node_id]
        except KeyError:
            raise ValueError(f'no drive with node id {node_id}; have {self.node_ids}') from None

    # -- time -----------------------------------------------------------------------------
    def _advance(self, now: float, check_deadlines: bool = False, exact: bool = False,
                 until: float | None = None) -> None:
        """Integrate the physics up to ``until`` (default ``now``) in fixed steps.

        Physics already past ``until`` (a tick ran while the frame waited to be read) stays
        where it is: time never runs back.

        ``exact``: and a last, shorter step to ``until`` itself, for a SYNC. The drives sample
        their feedback and start each period's line to the target at the SYNC, and their
        periods are measured from it: on the step grid, a SYNC 9.9 ms after the last would
        meet the drives 9 steps on, the line cut a tenth short of its target, an error of
        ẇ × 1 ms at that sample that no model can take away.

        Then, if asked, the drives' deadlines and event timers (only the reading thread
        asks, having read the bus).

        When the drives have not run for a while (their process stalled: a long garbage
        collection, a loaded machine), they could not have heard the master meanwhile, and
        a master in the same process was stalled as well: the unobserved time is taken off
        their master-loss deadlines, which a real drive, never stalled, would not need.
        """
        unobserved = now - self._last_run - RUN_GAP_TOLERANCE
        self._last_run = now
        drives = [self._drives[node_id] for node_id in self.node_ids]
        if unobserved > 0.0:
            logger.debug('drives not scheduled for %.3f s: deadlines extended', unobserved)
            for drive in drives:
                drive.skip_unobserved(unobserved, now)
        dt = self._physics_step
        until = now if until is None else until
        if until - self._physics_time > MAX_CATCH_UP:
            logger.warning('simulation fell %.3f s behind; skipping ahead',
                           until - self._physics_time)
            self._physics_time = until - MAX_CATCH_UP
        while self._physics_time + dt <= until:
            self._step(drives, dt)
        if exact and until - self._physics_time > SHORTEST_STEP:
            self._step(drives, until - self._physics_time)
        if check_deadlines:
            for drive in drives:
                drive.service(now)

    def _step(self, drives: list[EmulatedDrive], dt: float) -> None:
        simulator = self.simulator
        for axis, drive in enumerate(drives):
            simulator.set_drive_command(axis, *drive.power_stage(dt))
        simulator.step(dt)
        self._floor.after_step(simulator)
        for axis, drive in enumerate(drives):
            state = simulator.motor_state(axis)
            drive.set_feedback(state.angle, state.velocity, state.torque, state.current_limited)
        self._physics_time += dt

    def _run(self) -> None:
        next_tick = time.monotonic()
        while not self._stopping.is_set():
            try:
                msg = self._bus.recv(max(0.0, next_tick - time.monotonic()))
            except can.CanError as error:
                logger.error('CAN receive error: %s', error)
                self._stopping.wait(RECEIVE_ERROR_PAUSE)
                continue
            if msg is not None:
                self._on_message(msg)
                if msg.timestamp and time.time() - msg.timestamp > RECEIVE_LAG_TOLERANCE:
                    continue     # behind the bus: read on before judging any deadline
            now = time.monotonic()
            if now >= next_tick:
                with self._lock:
                    if self._running:
                        self._advance(now, check_deadlines=True)
                next_tick = now + self._service_period

    # -- frames ---------------------------------------------------------------------------
    def _on_message(self, msg: can.Message) -> None:
        with self._lock:
            if not self._running:
                return
            try:
                now = time.monotonic()
                self._advance(now, exact=any(msg.arbitration_id == drive.sync_cob_id
                                             for drive in self._drives.values()),
                              until=_on_the_wire(msg, now))
                route_frame(msg, self._drives, self._rejected, now)
            except Exception:  # noqa: BLE001 - the emulated drives must never stop listening
                logger.exception('frame 0x%03X %s broke the simulation', msg.arbitration_id,
                                 bytes(msg.data).hex())
                self._rejected[FrameFault.INVALID_CONTENT.value] += 1


def _on_the_wire(msg: can.Message, now: float) -> float:
    """Return when ``msg`` was on the bus, on the monotonic clock of ``now``.

    python-can stamps frames with the wall clock (a virtual bus at its send, SocketCAN in
    the kernel); one without a stamp, or stamped after ``now`` (the wall clock stepped),
    counts as on the wire now.
    """
    if not msg.timestamp:
        return now
    return min(now, msg.timestamp - (time.time() - time.monotonic()))
