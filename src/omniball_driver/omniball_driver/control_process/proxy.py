"""driver_node's side of the control process: the drive controller's interface, one process away.

:class:`ControlProcess` is what driver_node holds in place of a
:class:`~omniball_driver.controller.drive_controller.DriveController` when
``control_process`` is true. The controller runs in a process of its own
(:mod:`~omniball_driver.control_process.main`), so that no executor callback, garbage
collection or second node of this process holds the interpreter lock its control thread
waits for.

Setpoints go into a shared ring and a byte down a pipe wakes the control process's intake;
feedback sets come back through the other ring, a byte up the other pipe waking this side's
relay thread (:class:`~omniball_driver.control_process.channel.ControlChannel`), which
hands each set to ``on_feedback``. Status and the enable and fault
reset commands are requests on a command connection, answered within
:data:`ANSWER_TIMEOUT`. Nothing here waits on a lock the control process can hold.

A control process that ends without being told to (a crash, a kill) is reported: every
drive's status says why and is ERROR, and it is started again with the controller's
back-off (``retry_delay`` doubling to ``max_retry_delay``). Its successor enables the drives
only where ``auto_enable`` says a recovery may. Meanwhile setpoints are dropped: the
successor starts from zero.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import threading
import time
from typing import Callable, Sequence

from omniball_driver.bus.connection import Backoff, BusSettings
from omniball_driver.bus.embedded_simulator import GroundTruth, Simulation
from omniball_driver.bus.statistics import JitterSummary
from omniball_driver.control_process.channel import ANSWER_TIMEOUT, ControlChannel
from omniball_driver.control_process.shared_rings import SetpointKind
from omniball_driver.controller.control_loop import check_setpoints
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import (BusStatus, ControllerStatus, DriveStatus,
                                               Feedback, LinkState)

logger = logging.getLogger(__name__)

#: A control process that ran this long before it ended is restarted after the shortest
#: back-off again.
STEADY_RUN = 10.0


def ended_why(returncode: int) -> str:
    """Return how a process ended, as diagnostics say it."""
    if returncode < 0:
        try:
            return f'killed by {signal.Signals(-returncode).name}'
        except ValueError:
            return f'killed by signal {-returncode}'
    return f'exited with code {returncode}'


class ControlProcess:
    """The drive controller in a process of its own, restarted when it ends unasked.

    :param settings: what the controller is told.
    :param bus: the bus the control process opens, or None on the embedded simulator.
    :param simulation: the embedded simulator the control process runs, or None on a bus.
        It lives and ends with each control process: the next one starts a new one.
    :param on_feedback: called with each TPDO set, on this side's relay thread. Their
        SYNC numbers go on across restarts (each control process counts from 0).
    :param on_change: called when a control process ends unasked and when the next one
        starts (from the watch thread), so that diagnostics can say so at once.
    """

    def __init__(self, settings: ControllerSettings, bus: BusSettings | None,
                 simulation: Simulation | None,
                 on_feedback: Callable[[Feedback], None] | None = None,
                 on_change: Callable[[], None] | None = None) -> None:
        if (bus is None) == (simulation is None):
            raise ValueError('give either the bus or the simulation')
        self.settings = settings
        self._bus = bus
        self._simulation = simulation
        self._on_feedback = on_feedback
        self._on_change = on_change
        #: Added to the SYNC numbers of the running control process's feedback.
        self._sync_base = 0
        self._last_sync = -1
        self._joints = len(settings.node_ids)
        #: One command at a time on the connection; the child pointer changes under it too.
        self._command_lock = threading.Lock()
        #: One writer of the setpoint ring at a time (executor threads).
        self._setpoint_lock = threading.Lock()
        self._child: ControlChannel | None = None
        self._backoff = Backoff(settings.retry_delay, settings.max_retry_delay)
        self._stopping = threading.Event()
        self._watch = threading.Thread(target=self._supervise, name='control-process-watch',
                                       daemon=True)
        #: Why no control process runs now (None while one does).
        self.down_reason: str | None = 'not started'
        #: Control processes that ended unasked, and how the last one did.
        self.restarts = 0
        self.last_end: str | None = None
        self._last_status: ControllerStatus | None = None
        #: The embedded simulator's ground truth at the last SYNC (None before the first).
        self.ground_truth: GroundTruth | None = None
        self._stopped = False

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Start the control process and the watch that restarts it; returns at once."""
        with self._command_lock:
            self._child = self._spawn(self.settings)
            self.down_reason = None
        self._watch.start()

    def stop(self) -> None:
        """Have the control process stop the drives and end; then free everything. Idempotent."""
        if self._stopped:
            return
        self._stopped = True
        self._stopping.set()
        with self._command_lock:
            with self._setpoint_lock:
                child, self._child = self._child, None
            self.down_reason = 'stopped'
        if child is not None:
            child.stop(self.settings.shutdown_timeout + ANSWER_TIMEOUT)
        if self._watch.is_alive():
            self._watch.join()
        logger.info('control process stopped')

    def _spawn(self, settings: ControllerSettings) -> ControlChannel:
        return ControlChannel.spawn(settings, self._bus, self._simulation, self._deliver,
                                    self._keep_truth)

    def _keep_truth(self, truth: GroundTruth) -> None:
        self.ground_truth = truth

    def _deliver(self, feedback: Feedback) -> None:
        feedback = dataclasses.replace(feedback, sync=feedback.sync + self._sync_base)
        self._last_sync = feedback.sync
        if self._on_feedback is not None:
            self._on_feedback(feedback)

    @property
    def pid(self) -> int | None:
        """The running control process's pid, or None."""
        child = self._child
        return None if child is None else child.process.pid

    def _changed(self) -> None:
        if self._on_change is not None:
            self._on_change()

    def _supervise(self) -> None:
        """Wait for the control process to end; unasked, report it and start another."""
        while not self._stopping.is_set():
            child = self._child
            if child is None:
                return
            returncode = child.process.wait()
            with self._command_lock:
                if self._stopping.is_set():
                    return
                with self._setpoint_lock:
                    self._child = None
                self.restarts += 1
                if time.monotonic() - child.started >= STEADY_RUN:
                    self._backoff.reset()
                delay = self._backoff.next_delay()
                self.last_end = f'control process {ended_why(returncode)}'
                self.down_reason = f'{self.last_end}; restarting in {delay:.1f} s'
            logger.error('%s (the drives stop: they no longer hear the master)',
                         self.down_reason)
            child.close(0.0)
            # The reader has ended: the next process's SYNCs count on from the last one.
            self._sync_base = self._last_sync + 1
            self._changed()
            if self._stopping.wait(delay):
                return
            with self._command_lock:
                if self._stopping.is_set():
                    return
                # Enabled again only where a recovery may be (auto_enable).
                self._child = self._spawn(dataclasses.replace(
                    self.settings, enable_on_start=self.settings.auto_enable))
                self.down_reason = None
            self._changed()

    # -- setpoints (any thread; never waits for the control process) ----------------------
    def set_velocity_setpoints(self, speeds: Sequence[float | None],
                               stamp: int | None = None) -> None:
        """Roller speeds [rad/s] in joint order (None: unchanged); see DriveController's."""
        self._put(SetpointKind.VELOCITY, speeds, stamp)

    def set_torque_offsets(self, torques: Sequence[float | None],
                           stamp: int | None = None) -> None:
        """Feedforward roller torques [N·m] in joint order (None: unchanged)."""
        self._put(SetpointKind.TORQUE, torques, stamp)

    def set_hold_torques(self, torques: Sequence[float | None], stamp: int | None) -> None:
        """Torques [N·m] that hold the setpoint of ``stamp``; see DriveController's."""
        self._put(SetpointKind.HOLD_TORQUE, torques, stamp)

    def refuse_setpoints(self) -> None:
        """Zero velocity and torque, and no torque offset until a velocity setpoint comes."""
        self._put(SetpointKind.REFUSED, [None] * self._joints)

    def _put(self, kind: SetpointKind, values: Sequence[float | None],
             stamp: int | None = None) -> None:
        check_setpoints(values, self._joints)
        with self._setpoint_lock:
            if self._child is not None:     # else none runs: its successor starts from zero
                self._child.put(kind, values, stamp)

    # -- commands -----------------------------------------------------------------------
    def _ask(self, *command: object) -> object:
        """Return the control process's answer, or raise RuntimeError with why there is none."""
        with self._command_lock:
            if self._child is None:
                raise RuntimeError(self.down_reason or 'no control process')
            return self._child.ask(*command)

    def keep_for_the_next(self, floor: object | None = None,
                          platform: object | None = None) -> None:
        """Have the next control process's simulator start with this floor or platform."""
        if floor is not None:
            self._simulation = dataclasses.replace(self._simulation, floor=floor)
        if platform is not None:
            self._simulation = dataclasses.replace(self._simulation, config=dataclasses.replace(
                self._simulation.config, platform=platform))

    def ask_simulator(self, command: str, *arguments: object) -> object:
        """Return what the emulated robot in the control process answers to ``command``.

        One of ``imu_truth``, ``set_floor``, ``set_platform``.

        :raises RuntimeError: why there is no answer.
        """
        return self._ask(command, *arguments)

    def request_enable(self, enable: bool) -> tuple[bool, str]:
        """Ask for OPERATION ENABLED (or to stop and disable); see DriveController's."""
        try:
            return self._ask('enable', enable)
        except RuntimeError as error:
            return False, str(error)

    def reset_faults(self) -> tuple[bool, str]:
        """Fault reset of every drive in FAULT and acknowledgement of every EMCY."""
        try:
            return self._ask('reset_faults')
        except RuntimeError as error:
            return False, str(error)

    def status(self) -> ControllerStatus:
        """Return the control process's status, or, while none answers, why."""
        try:
            status = self._ask('status')
        except RuntimeError as error:
            return self._down_status(str(error))
        self._last_status = status
        return status

    def _down_status(self, reason: str) -> ControllerStatus:
        """Every drive LOST and the bus not connected, ``reason`` the error."""
        last = self._last_status
        if last is None:
            drives = tuple(_unknown_drive(node_id, reason) for node_id in self.settings.node_ids)
            nothing = JitterSummary(0, math.nan, math.nan, math.nan)
            bus = BusStatus(self.settings.bus_description, False, 0.0, nothing, {}, None, 0, 0,
                            reason, None, None)
            return ControllerStatus(drives, bus, False, False, reason, 0)
        drives = tuple(dataclasses.replace(drive, link=LinkState.LOST, problem=reason,
                                           velocity_actual=None, velocity_error=None)
                       for drive in last.drives)
        return dataclasses.replace(last, drives=drives, enabled=False, stop_reason=reason,
                                   bus=dataclasses.replace(last.bus, connected=False,
                                                           last_error=reason))


def _unknown_drive(node_id: int, reason: str) -> DriveStatus:
    return DriveStatus(node_id, LinkState.LOST, 'unknown', 'unknown', 'none', False, reason,
                       None, (), 0.0, None, None, 0.0, 0, (), (), False)
