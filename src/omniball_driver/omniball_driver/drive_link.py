"""The CANopen link to one CiA 402 drive: SDO configuration, NMT, PDO transmit and receive.

Everything here is canopen's (RemoteNode, its SDO client, PdoMap, NmtMaster, EmcyConsumer);
this module adds the DESIGN §4 configuration sequence, errors that name the node and the
object, and decoding of the received frames into plain numbers handed to callbacks. It holds
no policy: what to do with a lost drive or an EMCY is the controller's business.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Callable

from canopen import Network, RemoteNode
from canopen.emcy import EmcyError
from canopen.nmt import NMT_STATES
from canopen.pdo import PdoMap
from canopen.sdo import SdoClient
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from omniball_driver.drive_dictionary import (ABORT_CONNECTION_QUICK_STOP, CIA402_PROFILE,
                                              DEVICE_TYPE, PDO_LAYOUTS, RPDO1, RPDO2, TPDO1,
                                              TPDO2, UNUSED_PDO_NUMBERS, PdoLayout,
                                              drive_object_dictionary)
from omniball_driver.errors import BootError, SdoAbort, SdoFailure
from omniball_driver.fault_codes import EmcyReport
from omniball_sim import cia402

logger = logging.getLogger(__name__)

#: Abort codes meaning "this drive does not have that object": optional settings are skipped.
ABSENT_OBJECT_ABORTS = frozenset({0x06020000, 0x06090011, 0x06010000})
READ_ONLY_ABORT = 0x06010002
#: Poll interval while waiting for 0x6061 to show the new mode.
MODE_POLL_INTERVAL = 0.01
NMT_BOOT_UP = 0x00


@dataclass(frozen=True)
class LinkSettings:
    """How one drive is configured.

    :param sdo_timeout: wait for each SDO answer [s].
    :param sdo_tries: times each SDO request is sent before the drive counts as absent.
    :param producer_heartbeat_ms: 0x1017 of the drive.
    :param master_node_id: node id of the master's own heartbeat.
    :param consumer_heartbeat_ms: 0x1016:01 of the drive, watching the master (0: off).
    :param mode_timeout: how long 0x6061 may take to show profile velocity mode [s].
    :param rated_torque_mnm: 0x6076 [mN·m], the base of every torque per mille.
    """

    sdo_timeout: float
    sdo_tries: int
    producer_heartbeat_ms: int
    master_node_id: int
    consumer_heartbeat_ms: int
    mode_timeout: float
    rated_torque_mnm: int


class _NoResponse(SdoCommunicationError):
    """canopen's read_response timed out (as opposed to a protocol error)."""


class _NamingSdoClient(SdoClient):
    """canopen's SDO client, raising errors that name the node, the object and the tries."""

    def __init__(self, rx_cobid: int, tx_cobid: int, od, node_id: int) -> None:
        super().__init__(rx_cobid, tx_cobid, od)
        self._node_id = node_id

    def read_response(self):
        # canopen raises SdoCommunicationError here only when no answer came in time.
        try:
            return super().read_response()
        except SdoCommunicationError as error:
            raise _NoResponse(str(error)) from None

    def _failure(self, operation: str, index: int, subindex: int,
                 error: Exception) -> Exception:
        if isinstance(error, SdoAbortedError):
            return SdoAbort(self._node_id, operation, index, subindex, error.code)
        if isinstance(error, _NoResponse):
            return SdoFailure(self._node_id, operation, index, subindex,
                              f'timed out after {self.MAX_RETRIES} tries')
        return SdoFailure(self._node_id, operation, index, subindex, f'failed: {error}')

    def upload(self, index: int, subindex: int) -> bytes:
        try:
            return super().upload(index, subindex)
        except (SdoAbortedError, SdoCommunicationError) as error:
            raise self._failure('read', index, subindex, error) from error

    def download(self, index: int, subindex: int, data: bytes,
                 force_segment: bool = False) -> None:
        try:
            super().download(index, subindex, data, force_segment)
        except (SdoAbortedError, SdoCommunicationError) as error:
            raise self._failure('write', index, subindex, error) from error


class DriveNode(RemoteNode):
    """A canopen RemoteNode on the built-in CiA 402 dictionary, with naming SDO errors."""

    def __init__(self, node_id: int) -> None:
        super().__init__(node_id, drive_object_dictionary())

    def add_sdo(self, rx_cobid: int, tx_cobid: int) -> SdoClient:
        client = _NamingSdoClient(rx_cobid, tx_cobid, self.object_dictionary, self.id)
        self.sdo_channels.append(client)
        if self.has_network():
            self.network.subscribe(client.tx_cobid, client.on_response)
        return client


@dataclass(frozen=True)
class VelocityFeedback:
    """TPDO1: statusword and velocity actual 0x606C [increments/s]."""

    statusword: int
    velocity: int


@dataclass(frozen=True)
class PositionFeedback:
    """TPDO2: position actual 0x6064 [increments] and torque actual 0x6077 [‰]."""

    position: int
    torque: int


class DriveLink:
    """One drive on a canopen Network.

    Callbacks run on the bus notifier thread: they must only store and return.

    :param on_velocity: TPDO1 received, with a valid length.
    :param on_position: TPDO2 received, with a valid length.
    :param on_emcy: an EMCY received.
    :param on_heartbeat: a heartbeat (NMT state; 0 = boot-up) received.
    """

    def __init__(self, network: Network, node_id: int, settings: LinkSettings,
                 on_velocity: Callable[[int, VelocityFeedback], None],
                 on_position: Callable[[int, PositionFeedback], None],
                 on_emcy: Callable[[EmcyReport], None],
                 on_heartbeat: Callable[[int, int], None]) -> None:
        self.node_id = node_id
        self._settings = settings
        self.node = DriveNode(node_id)
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = settings.sdo_timeout
        self.node.sdo.MAX_RETRIES = settings.sdo_tries
        self._on_velocity = on_velocity
        self._on_position = on_position
        self._on_emcy = on_emcy
        self._on_heartbeat = on_heartbeat
        self.node.tpdo[TPDO1.number].add_callback(self._velocity_received)
        self.node.tpdo[TPDO2.number].add_callback(self._position_received)
        self.node.emcy.add_callback(self._emcy_received)
        # canopen's NmtMaster reads any heartbeat length; this one ignores malformed frames.
        network.subscribe(cia402.HEARTBEAT_BASE + node_id, self._heartbeat_received)
        self._tx_lock = threading.Lock()
        self._configured = False
        #: A boot-up came since the last configuration (power-up or our reset).
        self._booted = threading.Event()
        self._reset_sent = False

    @property
    def reset_unconfigured(self) -> bool:
        """Reset by :meth:`reset_communication` and not configured since: a boot-up now is
        the one the reset asked for."""
        return self._reset_sent

    def reset_communication(self) -> None:
        """NMT reset communication: 0x1000–0x1FFF return to their power-on values (no
        heartbeat watch, default PDOs) and the drive boots into PRE-OPERATIONAL; its
        application, the CiA 402 state included, is untouched. Returns at once."""
        self._booted.clear()
        self._reset_sent = True
        self.node.nmt.state = 'RESET COMMUNICATION'

    # -- configuration (blocking SDO: call from a worker thread, never a callback) --------
    def configure(self) -> list[str]:
        """Reset communication, then SDO configuration (DESIGN §4), leaving the drive
        PRE-OPERATIONAL and disabled.

        :return: warnings (optional objects the drive lacks, a different rated torque).
        :raises SdoFailure: a drive that does not answer (names the object and tries).
        :raises SdoAbort: a drive that refuses a required setting.
        :raises BootError: a drive that is no CiA 402 drive or will not take the mode.
        """
        with self._tx_lock:
            self._configured = False
        # From the power-on communication settings, whatever an earlier master left (a
        # crashed driver's heartbeat watch, its PDOs): reset, unless the drive has just
        # booted or been reset. One that sends no boot-up is configured all the same; the
        # SDO below finds one that is absent.
        if not (self._booted.is_set() or self._reset_sent):
            self.reset_communication()
        self._booted.wait(self._settings.sdo_timeout * self._settings.sdo_tries)
        self._booted.clear()
        self._reset_sent = False
        node, sdo = self.node, self.node.sdo
        warnings: list[str] = []
        # PDOs stop while their mapping changes; SDO works in PRE-OPERATIONAL.
        node.nmt.state = 'PRE-OPERATIONAL'
        device_type = sdo[DEVICE_TYPE].raw
        if device_type & 0xFFFF != CIA402_PROFILE:
            raise BootError(f'node 0x{self.node_id:02X}: device type 0x{device_type:08X} is '
                            f'not a CiA {CIA402_PROFILE} drive')
        # Stopped before anything changes (a drive left by an earlier master, or still running
        # after a bus failure, may not be): quick stop ramps a moving drive to rest and takes
        # any other to SWITCH ON DISABLED, where disable voltage would let a moving one coast.
        sdo[cia402.CONTROLWORD].raw = cia402.CONTROLWORDS[cia402.Command.QUICK_STOP]
        sdo[cia402.MODES_OF_OPERATION].raw = cia402.PROFILE_VELOCITY_MODE
        self._verify_mode()
        warnings += self._set_rated_torque()
        for layout in PDO_LAYOUTS:
            self._map(layout)
        for number in UNUSED_PDO_NUMBERS:
            for maps in (node.rpdo, node.tpdo):
                # A drive without PDOs 3 and 4 has nothing to switch off: no warning.
                self._optional('', lambda m=maps[number]: self._disable(m))
        sdo[cia402.PRODUCER_HEARTBEAT_TIME].raw = self._settings.producer_heartbeat_ms
        # Written also when off (0), so that a watch set by an earlier run does not stay.
        consumer_ms = self._settings.consumer_heartbeat_ms
        entry = self._settings.master_node_id << 16 | consumer_ms if consumer_ms else 0
        warnings += self._optional(
            'watch the master heartbeat (0x1016)',
            lambda: setattr(sdo[cia402.CONSUMER_HEARTBEAT_TIME][1], 'raw', entry))
        warnings += self._optional(
            'quick stop on loss of the master (0x6007)',
            lambda: setattr(sdo[cia402.ABORT_CONNECTION_OPTION], 'raw',
                            ABORT_CONNECTION_QUICK_STOP))
        for warning in warnings:
            logger.warning('%s', warning)
        return warnings

    def _verify_mode(self) -> None:
        display = self.node.sdo[cia402.MODES_OF_OPERATION_DISPLAY]
        deadline = time.monotonic() + self._settings.mode_timeout
        while True:
            mode = display.raw
            if mode == cia402.PROFILE_VELOCITY_MODE:
                return
            if time.monotonic() > deadline:
                raise BootError(
                    f'node 0x{self.node_id:02X}: 0x6061 shows mode {mode}, not '
                    f'{cia402.PROFILE_VELOCITY_MODE} (profile velocity), '
                    f'{self._settings.mode_timeout} s after writing 0x6060')
            time.sleep(MODE_POLL_INTERVAL)

    def _set_rated_torque(self) -> list[str]:
        wanted = self._settings.rated_torque_mnm
        rated = self.node.sdo[cia402.RATED_TORQUE]
        try:
            rated.raw = wanted
            return []
        except SdoAbort as error:
            if error.code in ABSENT_OBJECT_ABORTS:
                return [f'node 0x{self.node_id:02X}: no rated torque 0x6076; torques assume '
                        f'{wanted} mN·m']
            if error.code != READ_ONLY_ABORT:
                raise
        actual = rated.raw
        if actual != wanted:
            return [f'node 0x{self.node_id:02X}: rated torque 0x6076 is {actual} mN·m '
                    f'(read-only), the rated_torque parameter says {wanted} mN·m']
        return []

    def _map(self, layout: PdoLayout) -> None:
        pdo_map = (self.node.rpdo if layout.receive else self.node.tpdo)[layout.number]
        pdo_map.clear()
        for index, bits in layout.entries:
            pdo_map.add_variable(index, 0, bits)
        pdo_map.cob_id = layout.cob_id(self.node_id)
        pdo_map.trans_type = layout.transmission_type
        pdo_map.enabled = True
        pdo_map.save()
        if layout.receive:
            # The master only sends an RPDO, but canopen subscribes it too: a foreign frame
            # with its COB-ID would become the buffer the next setpoints are written into
            # (a wrong length then makes the drive refuse every RPDO that follows).
            self.node.network.unsubscribe(pdo_map.cob_id, pdo_map.on_message)

    @staticmethod
    def _disable(pdo_map: PdoMap) -> None:
        pdo_map.clear()
        pdo_map.cob_id = pdo_map.predefined_cob_id
        pdo_map.enabled = False
        pdo_map.save()

    def _optional(self, what: str, write: Callable[[], None]) -> list[str]:
        """Run ``write``; a drive without the object gets a warning about ``what`` (if any)."""
        try:
            write()
        except SdoAbort as error:
            if error.code not in ABSENT_OBJECT_ABORTS:
                raise
            return [f'node 0x{self.node_id:02X}: cannot {what}: {error}'] if what else []
        return []

    def start(self) -> None:
        """NMT start: PDOs flow. Setpoints may be transmitted from now on."""
        self.node.nmt.state = 'OPERATIONAL'
        with self._tx_lock:
            self._configured = True

    def suspend(self) -> None:
        """Stop transmitting to this drive (it is lost or about to be re-configured)."""
        with self._tx_lock:
            self._configured = False

    def enter_pre_operational(self) -> None:
        """NMT pre-operational: the drive stops exchanging PDOs (shutdown)."""
        self.suspend()
        self.node.nmt.state = 'PRE-OPERATIONAL'

    # -- transmit --------------------------------------------------------------------------
    def transmit(self, velocity: tuple[int, int] | None, torque_offset: int | None) -> bool:
        """Send RPDO1 (controlword, 0x60FF) and/or RPDO2 (0x60B2); False if not started.

        :param velocity: (controlword, target velocity) for RPDO1, or None to skip it.
        :param torque_offset: 0x60B2 for RPDO2, or None to skip it.
        :raises can.CanError: if the bus refuses the frames.
        """
        with self._tx_lock:
            if not self._configured:
                return False
            if velocity is not None:
                rpdo1 = self.node.rpdo[RPDO1.number]
                rpdo1[0].raw, rpdo1[1].raw = velocity
                rpdo1.transmit()
            if torque_offset is not None:
                rpdo2 = self.node.rpdo[RPDO2.number]
                rpdo2[0].raw = torque_offset
                rpdo2.transmit()
        return True

    # -- receive (bus notifier thread) -----------------------------------------------------
    def _velocity_received(self, pdo_map: PdoMap) -> None:
        if len(pdo_map.data) == TPDO1.size and len(pdo_map) == len(TPDO1.entries):
            self._on_velocity(self.node_id, VelocityFeedback(pdo_map[0].raw, pdo_map[1].raw))

    def _position_received(self, pdo_map: PdoMap) -> None:
        if len(pdo_map.data) == TPDO2.size and len(pdo_map) == len(TPDO2.entries):
            self._on_position(self.node_id, PositionFeedback(pdo_map[0].raw, pdo_map[1].raw))

    def _emcy_received(self, error: EmcyError) -> None:
        self._on_emcy(EmcyReport(self.node_id, error.code, error.register, bytes(error.data)))

    def _heartbeat_received(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) == 1:
            if data[0] & 0x7F == NMT_BOOT_UP:
                self._booted.set()
            self._on_heartbeat(self.node_id, data[0] & 0x7F)


def nmt_state_name(state: int | None) -> str:
    """canopen's name of an NMT state byte from a heartbeat ('unknown' before any)."""
    if state is None:
        return 'unknown'
    return NMT_STATES.get(state, f'0x{state:02X}')
