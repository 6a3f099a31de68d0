"""The CAN bus as the controller sees it: every frame, error frames, bus-off, failures.

Every frame sent or received passes :meth:`BusHealth.frame_seen` (from
:class:`~omniball_driver.bus.observed_network.ObservedNetwork`): it goes to the CAN log and the
load figure; received ones are checked against what the drives send (ignored ones are
counted by reason), and an error frame saying bus-off fails the bus. A failed bus (bus-off,
receive or send failure) stops both drives and leaves every drive to be configured again
once the supervisor has reopened it.

Threads: :meth:`frame_seen` runs on every thread that sends and on the bus notifier;
:meth:`failed` on any thread; both take the table's lock for what it guards (the counts
here, the connected flag, the records). The load and jitter meters and the CAN log have
their own locks, so recording a frame never waits for the table's lock.
"""

from __future__ import annotations

import logging
import time

import can

from omniball_driver.bus.frame_check import FrameCheck, Problem
from omniball_driver.bus.frame_log import CanFrameLog
from omniball_driver.bus.statistics import (BusLoadMeter, PeriodJitterMeter, ReceiveGapMeter,
                                            message_bits)
from omniball_driver.controller.drive_table import DriveTable
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import BusStatus
from omniball_driver.controller.stop_policy import StopPolicy
from omniball_driver.drive.configuration import DriveSetup

logger = logging.getLogger(__name__)

#: SocketCAN error class of a controller gone bus-off (linux/can/error.h CAN_ERR_BUSOFF).
CAN_ERR_BUSOFF = 0x40


class BusHealth:
    """Frame observation, the bus's statistics, and the decision that it failed.

    :param table: the drives, the connected flag, and the lock.
    :param settings: bit rate, control rate, CAN log file and channel, node ids.
    :param policy: told when the bus fails.
    """

    def __init__(self, table: DriveTable, settings: ControllerSettings,
                 policy: StopPolicy) -> None:
        self._table = table
        self._settings = settings
        self._policy = policy
        self._frame_log = (CanFrameLog(settings.can_log_file, settings.can_channel or None)
                           if settings.can_log_file else None)
        self._load = BusLoadMeter(settings.bitrate)
        #: The SYNC periods: recorded by the control loop, restarted at each reconnect.
        self.sync_jitter = PeriodJitterMeter(1.0 / settings.control_rate)
        #: How long this process went without receiving: read by the control loop.
        self.receive_gaps = ReceiveGapMeter()
        self._frame_check = FrameCheck(settings.node_ids)
        self._rejected = {problem.value: 0 for problem in Problem}
        self._last_rejected: str | None = None
        self._error_frames = 0
        self._reconnects = 0
        self._last_error: str | None = None
        self._ever_connected = False

    # -- frames (any thread) ---------------------------------------------------------------
    def frame_seen(self, msg: can.Message) -> None:
        """One frame sent (``msg.is_rx`` false) or received."""
        if self._frame_log is not None:
            self._frame_log.record(msg)
        now = time.monotonic()
        self._load.record(message_bits(msg), now)
        if not msg.is_rx:
            return
        self.receive_gaps.record(now)
        if msg.is_error_frame:
            with self._table.lock:
                self._error_frames += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self.failed('bus-off (error frame)')
            return
        rejection = self._frame_check.rejection(msg)
        if rejection is not None:
            with self._table.lock:
                self._rejected[rejection.problem.value] += 1
                self._last_rejected = rejection.detail
            logger.debug('ignored frame: %s', rejection.detail)

    def receive_failed(self, error: Exception) -> None:
        """Handle the bus notifier failing to receive (the interface vanished, …)."""
        self.failed(f'receive failed: {error}')

    def failed(self, reason: str) -> None:
        """Handle an unusable bus.

        Both drives stop, every drive is to be configured again after the supervisor reopened
        it. Once per failure; not while shutting down.
        """
        with self._table.lock:
            if not self._table.connected or self._policy.shutting_down:
                return
            self._table.connected = False
            self._last_error = reason
            for drive in self._table.drives:
                drive.bus_failed()
            self._policy.fault(f'CAN bus failed: {reason}')
            self._table.changed.notify_all()
        self._table.rescheduled.set()

    # -- the supervisor's and the controller's (lock held unless said) -------------------
    def opened(self) -> None:
        """Count a connected bus (lock held); each one after the first counts as a reconnect."""
        self._table.connected = True
        if self._ever_connected:
            self._reconnects += 1
            logger.warning('CAN bus reopened (reconnect %d)', self._reconnects)
        self._ever_connected = True

    def reopen_failed(self, error: Exception) -> None:
        """Handle a failed attempt to reopen the bus (takes the lock); logged once per reason."""
        with self._table.lock:
            if str(error) != self._last_error:
                logger.error('%s; retrying with back-off', error)
            self._last_error = str(error)

    def expect(self, node_id: int, setup: DriveSetup) -> None:
        """Expect the TPDOs a drive that was configured now sends."""
        self._frame_check.expect(node_id, setup.tpdo1, setup.tpdo2)

    def status(self, now: float) -> BusStatus:
        """Return the bus as diagnostics show it, copied."""
        return BusStatus(
            description=self._settings.bus_description, connected=self._table.connected,
            load_percent=self._load.load_percent(now), sync_jitter=self.sync_jitter.summary(),
            rejected_frames=dict(self._rejected), last_rejected=self._last_rejected,
            error_frames=self._error_frames, reconnects=self._reconnects,
            last_error=self._last_error,
            frames_logged=None if self._frame_log is None else self._frame_log.frames,
            log_error=None if self._frame_log is None else self._frame_log.error)

    def close(self) -> None:
        """Close the CAN log (lock not held; after the bus is disconnected)."""
        if self._frame_log is not None:
            self._frame_log.close()
