"""The supervisor: everything that blocks, on its own thread, so the control loop never does.

On each (re)connection it resets the communication of every drive (CiA 302 start-up), then
configures each by SDO (bounded tries, retried with back-off while the drive is absent;
not retried for an INCOMPATIBLE drive until it boots again or ``reset_faults`` asks), and
it reopens a failed bus with back-off. The drives' heartbeats tell it when one rebooted,
left OPERATIONAL or came back: such a drive is configured again (and, if it was running,
both stop).

Threads: the supervisor thread runs :meth:`DriveSupervisor.supervise_once` in a loop; the
heartbeat callback runs on the bus notifier. Both take the table's lock for the records
and never hold it across an SDO, NMT or reopen call. The pending reset is the supervisor
thread's alone.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

import can
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from omniball_common import cia301
from omniball_common.thread_names import show_to_os
from omniball_driver.bus.connection import Backoff
from omniball_driver.bus.observed_network import ObservedNetwork
from omniball_driver.controller.bus_health import BusHealth
from omniball_driver.controller.drive_table import UNWATCHED, DriveRecord, DriveTable
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import LinkState
from omniball_driver.controller.stop_policy import StopPolicy
from omniball_driver.drive.configuration import DriveSetup
from omniball_driver.drive.link import nmt_state_name
from omniball_driver.errors import DriverError, IncompatibleDrive, UnexpectedErrors

logger = logging.getLogger(__name__)


class DriveSupervisor:
    """Connects the bus and configures the drives, for as long as the controller runs.

    :param table: the drives, the connected flag, and the lock.
    :param settings: heartbeat period, retry delays, ``require_master_watch``.
    :param network: the canopen network, reconnected here to each bus ``reopen`` opens.
    :param reopen: opens a new bus after the old one failed (raises when it cannot).
    :param policy: told when a running drive rebooted or left OPERATIONAL.
    :param health: the bus's state: failures met while configuring, reconnects.
    """

    def __init__(self, table: DriveTable, settings: ControllerSettings,
                 network: ObservedNetwork, reopen: Callable[[], can.BusABC],
                 policy: StopPolicy, health: BusHealth) -> None:
        self._table = table
        self._settings = settings
        self._network = network
        self._reopen = reopen
        self._policy = policy
        self._health = health
        self._backoff = Backoff(settings.retry_delay, settings.max_retry_delay)
        self._stopping = threading.Event()
        #: Connected, the drives' communication not reset yet (supervisor thread only).
        #: Every connection starts with the reset: the bus given at start, each one reopened.
        self._reset_pending = True
        self._errors = UnexpectedErrors('supervisor', logger)
        self._thread = threading.Thread(target=self._run, name='supervisor', daemon=True)

    def start(self) -> None:
        self._thread.start()
        show_to_os(self._thread)

    def stop(self) -> None:
        """End the thread (an SDO under way finishes first) and wait for it."""
        self._stopping.set()
        self._table.rescheduled.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                self.supervise_once()
            except Exception as error:  # noqa: BLE001 - keep recovering whatever happened
                self._errors.report(error)
                self._stopping.wait(self._settings.max_retry_delay)

    def supervise_once(self) -> None:
        """Reopen the bus, or configure the drive that is due, or wait for a reason to."""
        self._table.rescheduled.clear()
        with self._table.lock:
            connected = self._table.connected
        if not connected:
            self._reconnect()
            return
        if self._reset_pending:
            self._reset_communication()
        drive, wait = self._next_to_configure(time.monotonic())
        if drive is not None:
            self._configure(drive)
        else:
            self._table.rescheduled.wait(wait)

    # -- heartbeats (bus notifier thread) --------------------------------------------------
    def heartbeat_received(self, node_id: int, nmt_state: int, by_itself: bool) -> None:
        """Handle a heartbeat or guard response.

        (node id, NMT state, whether it is a boot-up the drive sent by itself rather than one a
        reset of ours asked for).
        """
        now = time.monotonic()
        with self._table.lock:
            drive = self._table.by_id(node_id)
            drive.heard(now)
            drive.nmt_state = nmt_state
            if self._policy.shutting_down:
                return
            if drive.state is LinkState.OPERATIONAL:
                # A heartbeat sent just before our NMT start may still say PRE-OPERATIONAL.
                settled = now - drive.started_at > 2 * self._settings.heartbeat_period
                if nmt_state == cia301.NMT_BOOT_UP or (
                        nmt_state != cia301.NMT_OPERATIONAL and settled):
                    what = ('rebooted' if nmt_state == cia301.NMT_BOOT_UP
                            else f'left OPERATIONAL for {nmt_state_name(nmt_state)}')
                    self._needs_configuration(drive, what, now)
                    self._policy.fault(f'{drive.name} {what}')
            elif drive.state is LinkState.LOST:
                self._needs_configuration(drive, 'is back', now)
            elif nmt_state != cia301.NMT_BOOT_UP or not by_itself:
                # The boot-up a reset of ours asked for is no news: it must not restart the
                # back-off, or a drive that keeps failing would be reset without pause.
                return
            elif drive.state in (LinkState.UNCONFIGURED, LinkState.INCOMPATIBLE):
                self._needs_configuration(drive, 'booted', now)
            elif drive.state is LinkState.CONFIGURING:
                # It booted during an attempt that may fail for it: retry without delay.
                drive.backoff.reset()

    def _needs_configuration(self, drive: DriveRecord, why: str, now: float) -> None:
        """Have the drive configured at once (lock held)."""
        log = logger.warning if drive.configurations else logger.info
        log('node 0x%02X %s: configuring it', drive.node_id, why)
        drive.configure_now(why, now)

    # -- configuration (supervisor thread) -------------------------------------------------
    def _reset_communication(self) -> None:
        """Start up as CiA 302 does, once per (re)connection.

        Every drive's communication goes back to its power-on values before any of them is
        configured. Drives left by an earlier
        master (this driver, crashed and restarted) still watch its heartbeat and send their
        PDOs on our SYNC, so a stall of this process while it starts would fault those not
        yet configured. Reset, they wait in PRE-OPERATIONAL as after power-up.
        """
        self._reset_pending = False
        try:
            for drive in self._table.drives:
                drive.link.reset_communication()
        except (can.CanError, OSError, RuntimeError) as error:
            self._health.failed(f'send failed: {error}')

    def _next_to_configure(self, now: float) -> tuple[DriveRecord | None, float]:
        """Return the drive due first, now CONFIGURING; else how long until one is due [s]."""
        with self._table.lock:
            waiting = [d for d in self._table.drives
                       if d.state in (LinkState.UNCONFIGURED, LinkState.LOST)]
            due = [d for d in waiting if d.next_attempt <= now]
            if due:
                drive = min(due, key=lambda d: d.next_attempt)
                drive.start_configuring()
                return drive, 0.0
            if waiting:
                return None, min(d.next_attempt for d in waiting) - now
            return None, 1.0

    def _configure(self, drive: DriveRecord) -> None:
        """One configuration attempt; on failure, when (and whether) to try again."""
        setup: DriveSetup | None = None
        error: str | None = None
        incompatible = False
        unexpected: Exception | None = None
        try:
            setup = drive.link.configure()
            drive.link.start()
        except IncompatibleDrive as failure:
            error, incompatible = str(failure), True
        except (DriverError, SdoAbortedError, SdoCommunicationError) as failure:
            error = str(failure)
        except (can.CanError, OSError, RuntimeError) as failure:
            error = f'{drive.name}: bus failed while configuring: {failure}'
            self._health.failed(str(failure))
        except Exception as failure:  # noqa: BLE001 - a garbled answer must not end the thread
            error = f'{drive.name}: configuration failed: {failure!r}'
            unexpected = failure
        now = time.monotonic()
        with self._table.lock:
            if drive.state is not LinkState.CONFIGURING:
                return  # the bus failed meanwhile; it is configured again after reconnecting
            if error is None:
                self._configured(drive, setup, now)
                return
            before = drive.problem
            # An incompatible drive: trying again cannot help until it boots or the user asks.
            error = drive.configuration_failed(error, incompatible, now)
            if error != before:
                logger.error('%s', error, exc_info=unexpected)

    def _configured(self, drive: DriveRecord, setup: DriveSetup, now: float) -> None:
        """Record a configuration that succeeded (lock held): the drive runs with ``setup``."""
        if drive.lost_reason is not None:
            # Back during a retry rather than by a boot-up heard while lost.
            logger.warning('node 0x%02X is back: configured again', drive.node_id)
        drive.take_setup(setup, now)
        self._health.expect(drive.node_id, setup)
        if drive.unwatched:
            required = self._settings.require_master_watch
            log = logger.error if required else logger.warning
            log('node 0x%02X %s', drive.node_id, UNWATCHED if required
                else 'cannot notice a dead master: a crash of this computer would leave it '
                'running (require_master_watch is false)')
        logger.info('node 0x%02X configured and started (%s)', drive.node_id,
                    setup.features.get('master watch', ''))

    def _reconnect(self) -> None:
        """Reopen the bus, with back-off, until it opens or the controller stops."""
        self._network.disconnect()
        self._health.sync_jitter.restart()
        while not self._stopping.is_set():
            try:
                bus = self._reopen()
            except (DriverError, can.CanError, OSError, ValueError) as error:
                self._health.reopen_failed(error)
                self._stopping.wait(self._backoff.next_delay())
                continue
            self._network.reconnect(bus)
            now = time.monotonic()
            self._reset_pending = True
            with self._table.lock:
                self._health.opened()
                for drive in self._table.drives:
                    drive.next_attempt = now
            self._backoff.reset()
            return
