"""Two CiA 402 drives in profile velocity mode on one CAN bus: boot, run, stop, recover.

:class:`DriveController` is the facade; each job is a collaborator in its own module, all
sharing one :class:`~omniball_driver.controller.drive_table.DriveTable` (a record per drive) and
its one lock:

- :mod:`~omniball_driver.controller.control_loop`: the control thread, SYNC timing, RPDOs, the
  master heartbeat;
- :mod:`~omniball_driver.controller.watchdogs`: a silent drive is lost, a stale setpoint is zero;
- :mod:`~omniball_driver.controller.stop_policy`: what stops the drives and when they may run;
- :mod:`~omniball_driver.controller.feedback_assembly`: one feedback set per SYNC from the TPDOs;
- :mod:`~omniball_driver.controller.bus_health`: frames, error frames, bus-off, bus failure;
- :mod:`~omniball_driver.controller.supervisor`: the supervisor thread: reconnection, NMT reset
  communication and SDO configuration of each drive, their boot-ups.

Threads: the bus notifier (python-can) runs canopen's dispatch, whose callbacks only store
decoded values under the lock and return; the control thread and the supervisor thread
are the collaborators' own. Callers (an executor) only store values and set events here,
never waiting for the bus; ``start`` and ``stop`` run on the caller's thread.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Callable, Sequence

import can

from omniball_driver.controller.bus_health import BusHealth
from omniball_driver.controller.control_loop import ControlLoop
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import ControllerStatus, Feedback
from omniball_driver.controller.supervisor import DriveSupervisor
from omniball_driver.drive.dictionary import drive_dictionary
from omniball_driver.drive.link import DriveLink
from omniball_driver.errors import DriverError
# UNWATCHED is what driver_node's diagnostics say of a drive that cannot watch the master.
from omniball_driver.bus.observed_network import ObservedNetwork
from omniball_driver.controller.drive_table import UNWATCHED, DriveRecord, DriveTable
from omniball_driver.controller.feedback_assembly import FeedbackAssembly
from omniball_driver.controller.stop_policy import StopPolicy
from omniball_driver.controller.watchdogs import Watchdogs

__all__ = ['UNWATCHED', 'DriveController', 'drive_controller']

logger = logging.getLogger(__name__)


class DriveController:
    """Owns a canopen Network on an injected bus and the drives on it (no ROS).

    :param bus: the opened bus, or None if it could not be opened yet (the supervisor then
        keeps trying ``reopen`` with back-off).
    :param reopen: opens a new bus after the old one failed (raises when it cannot).
    :param settings: see :class:`ControllerSettings`.
    :param on_feedback: called once per SYNC with the TPDO set (from a bus thread: it must
        return quickly, e.g. by triggering an executor guard condition).
    """

    def __init__(self, bus: can.BusABC | None, reopen: Callable[[], can.BusABC],
                 settings: ControllerSettings,
                 on_feedback: Callable[[Feedback], None] | None = None) -> None:
        self.settings = settings
        self._table = DriveTable()
        self._policy = StopPolicy(self._table, settings)
        self._health = BusHealth(self._table, settings, self._policy)
        self._network = ObservedNetwork(bus, self._health.frame_seen,
                                        self._health.receive_failed,
                                        settings.can_channel or None)
        self._watchdogs = Watchdogs(self._table, settings, self._policy)
        self._feedback = FeedbackAssembly(self._table, self._policy, on_feedback)
        self._supervisor = DriveSupervisor(self._table, settings, self._network, reopen,
                                           self._policy, self._health)
        self._loop = ControlLoop(self._table, settings, self._network, self._policy,
                                 self._watchdogs, self._feedback, self._health)
        link_settings = settings.link_settings()
        for position, node_id in enumerate(settings.node_ids):
            link = DriveLink(self._network, node_id,
                             drive_dictionary(settings.dictionary_file(position), node_id),
                             link_settings, self._feedback.velocity_received,
                             self._feedback.position_received, self._policy.emcy_received,
                             self._supervisor.heartbeat_received)
            self._table.add(DriveRecord(link, settings))
        self._started = False
        self._stopped = False

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        """Start receiving, configuring the drives and the control loop; returns at once."""
        if self._network.bus is not None:
            self._network.connect()
        with self._table.lock:
            if self._network.bus is not None:
                self._health.opened()
            self._started = True
        self._loop.start()
        self._supervisor.start()

    def stop(self) -> None:
        """Zero, disable (quick stop first), NMT pre-operational, bus shutdown. Idempotent."""
        with self._table.lock:
            if self._stopped:
                return
            self._stopped = True
            started = self._started
            self._policy.shut_down()
        if started:
            self._supervisor.stop()
            with self._table.changed:
                disabled = self._table.changed.wait_for(self._table.all_disabled,
                                                        self.settings.shutdown_timeout)
            if not disabled:
                logger.warning('shutdown: drives not all disabled after %.1f s: %s',
                               self.settings.shutdown_timeout, self._states_text())
            self._loop.stop()
            self._leave_operational()
        self._network.disconnect()
        self._health.close()
        logger.info('stopped: %s; bus closed', self._states_text())

    def _states_text(self) -> str:
        with self._table.lock:
            return self._table.states_text()

    def _leave_operational(self) -> None:
        """NMT pre-operational to every drive still started: it stops exchanging PDOs."""
        with self._table.lock:
            links = [drive.link for drive in self._table.operational()]
            connected = self._table.connected
        if not connected:
            return
        for link in links:
            try:
                link.enter_pre_operational()
            except (can.CanError, OSError, RuntimeError) as error:
                logger.warning('shutdown: NMT pre-operational to node 0x%02X failed: %s',
                               link.node_id, error)
                return

    # -- commands (any thread; never waits for the bus) ------------------------------------
    def set_velocity_setpoints(self, speeds: Sequence[float | None],
                               now: float | None = None, stamp: int | None = None) -> None:
        """Roller speeds [rad/s] in joint order (None: unchanged); sent at once.

        Speeds beyond a drive's INTEGER32 target velocity are scaled down together.

        :param now: when the setpoint was given (``time.monotonic``; now if None): its age
            counts from then.
        :param stamp: the setpoint's stamp [ns] (None: it had none), by which its
            feedforward torques name it.
        :raises ValueError: for a non-finite speed (nothing is changed then).
        """
        self._loop.set_setpoints(speeds, torque=False, now=now, stamp=stamp)

    def refuse_setpoints(self, now: float | None = None) -> None:
        """Handle a refused velocity setpoint.

        Zero velocity and torque at once, and no torque offset goes out until a velocity
        setpoint is accepted again (the feedforward was computed for the refused motion).
        """
        self._loop.refuse_setpoints(now)

    def set_torque_offsets(self, torques: Sequence[float | None],
                           now: float | None = None, stamp: int | None = None) -> None:
        """Feedforward roller torques [N·m] in joint order (None: unchanged); sent at once.

        Each is the torque of the line to the setpoint of ``stamp`` from the one before it
        (None: a torque of no setpoint, such as a zero).

        :raises ValueError: for a non-finite torque (nothing is changed then).
        """
        self._loop.set_setpoints(torques, torque=True, now=now, stamp=stamp)

    def set_hold_torques(self, torques: Sequence[float | None], stamp: int | None) -> None:
        """Roller torques [N·m] that hold the speeds of the setpoint of ``stamp``.

        With them the torque offset of a SYNC whose line is not the setpoint's own (a late
        setpoint) is composed (:mod:`~omniball_driver.controller.line_torques`).

        :raises ValueError: for a non-finite torque (nothing is changed then).
        """
        self._loop.set_hold_torques(torques, stamp)

    def request_enable(self, enable: bool) -> tuple[bool, str]:
        """Ask for OPERATION ENABLED (or to stop and disable); the steps follow cycle by cycle.

        :return: (accepted, why): refused while a drive is missing or faulted.
        """
        return self._policy.request_enable(enable)

    def reset_faults(self) -> tuple[bool, str]:
        """Fault reset of every drive in FAULT and acknowledgement of every EMCY."""
        return self._policy.reset_faults()

    # -- snapshots ------------------------------------------------------------------------
    def feedback(self) -> Feedback:
        """Return the last TPDO set delivered."""
        with self._table.lock:
            return self._feedback.last

    def status(self) -> ControllerStatus:
        """Everything diagnostics show, copied."""
        now = time.monotonic()
        with self._table.lock:
            return ControllerStatus(
                tuple(drive.status() for drive in self._table.drives),
                self._health.status(now), self._policy.enable_wanted,
                self._table.all_enabled(), self._policy.stop_reason,
                self._watchdogs.setpoint_timeouts, self._loop.priority)


def drive_controller(bus: can.BusABC | None, reopen: Callable[[], can.BusABC],
                     settings: ControllerSettings,
                     on_feedback: Callable[[Feedback], None] | None = None) -> DriveController:
    """Return a DriveController, without its CAN log if that cannot be opened (said why)."""
    try:
        return DriveController(bus, reopen, settings, on_feedback)
    except DriverError as error:
        # Only the CAN log can fail here: drive without it rather than not at all.
        logger.error('%s; running without a CAN log', error)
        return DriveController(bus, reopen, dataclasses.replace(settings, can_log_file=''),
                               on_feedback)
