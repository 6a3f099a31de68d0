"""The CANopen link to one CiA 402 drive: NMT, configuration, PDO transmit and receive.

Everything here is canopen's (RemoteNode, its SDO client, PdoMap, NmtMaster, EmcyConsumer);
this module adds the reset before configuration (:mod:`omniball_driver.drive.configuration` does
the SDO part), errors that name the node and the object, node guard requests, and decoding of the
received frames into plain numbers handed to callbacks. It holds no policy: what to do with
a lost drive or an EMCY is the controller's business.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Callable

from canopen import Network, RemoteNode
from canopen.emcy import EmcyError
from canopen.nmt import NMT_STATES
from canopen.objectdictionary import ObjectDictionary
from canopen.pdo import PdoMap
from canopen.sdo import SdoClient
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from omniball_common import cia301, cia402
from omniball_driver.drive.capabilities import DriveCapabilities, PdoLayout, capabilities
from omniball_driver.drive.configuration import (ConfigurationSettings, DriveConfiguration,
                                                 DriveSetup)
from omniball_driver.errors import IncompatibleDrive, SdoAbort, SdoFailure
from omniball_driver.fault_codes import EmcyReport

#: Node guarding: the request is a remote frame asking for the one-byte state.
GUARD_REQUEST_DLC = 1


@dataclass(frozen=True)
class LinkSettings:
    """How one drive is reached and configured.

    :param sdo_timeout: wait for each SDO answer [s].
    :param sdo_tries: times each SDO request is sent before the drive counts as absent.
    :param configuration: what the SDO configuration sets.
    """

    sdo_timeout: float
    sdo_tries: int
    configuration: ConfigurationSettings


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
    """A canopen RemoteNode on the drive's dictionary, with naming SDO errors."""

    def __init__(self, node_id: int, dictionary: ObjectDictionary) -> None:
        super().__init__(node_id, dictionary)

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
    """TPDO2: position actual 0x6064 [increments] and torque actual 0x6077 [‰].

    Each is None where the drive's TPDO2 does not carry it.
    """

    position: int | None
    torque: int | None


class DriveLink:
    """One drive on a canopen Network.

    Callbacks run on the bus notifier thread: they must only store and return.

    :param dictionary: the drive's object dictionary (its EDS, or the generic one).
    :param on_velocity: TPDO1 received, with a valid length.
    :param on_position: TPDO2 received, with a valid length.
    :param on_emcy: an EMCY received.
    :param on_heartbeat: a heartbeat or guard response: (node id, NMT state, whether it is
        a boot-up the drive sent by itself rather than one this link's reset asked for).
    """

    def __init__(self, network: Network, node_id: int, dictionary: ObjectDictionary,
                 settings: LinkSettings,
                 on_velocity: Callable[[int, VelocityFeedback], None],
                 on_position: Callable[[int, PositionFeedback], None],
                 on_emcy: Callable[[EmcyReport], None],
                 on_heartbeat: Callable[[int, int, bool], None]) -> None:
        self.node_id = node_id
        self._network = network
        self._settings = settings
        self.node = DriveNode(node_id, dictionary)
        network.add_node(self.node)
        self.node.sdo.RESPONSE_TIMEOUT = settings.sdo_timeout
        self.node.sdo.MAX_RETRIES = settings.sdo_tries
        self._on_velocity = on_velocity
        self._on_position = on_position
        self._on_emcy = on_emcy
        self._on_heartbeat = on_heartbeat
        self.node.emcy.add_callback(self._emcy_received)
        self.node.tpdo[1].add_callback(self._velocity_received)
        if 2 in self.node.tpdo.map:
            self.node.tpdo[2].add_callback(self._position_received)
        # canopen's NmtMaster reads any heartbeat length; this one ignores malformed frames.
        network.subscribe(cia301.HEARTBEAT_BASE + node_id, self._heartbeat_received)
        self._tx_lock = threading.Lock()
        self._configured = False
        #: Lost, not yet being configured again: only stop frames go out (guarded by the
        #: transmit lock, like ``_configured``).
        self._stopping = False
        #: What the last configuration set up (None before the first).
        self.setup: DriveSetup | None = None
        #: A boot-up came since the last configuration (power-up or our reset).
        self._booted = threading.Event()
        #: A reset was sent and its boot-up not heard yet: that boot-up is no news.
        self._own_boot_up_due = False

    def reset_communication(self) -> None:
        """NMT reset communication.

        0x1000–0x1FFF return to their power-on values (no heartbeat watch, default PDOs) and the
        drive boots into PRE-OPERATIONAL; its application, the CiA 402 state included, is
        untouched. Returns at once.
        """
        self._booted.clear()
        self._own_boot_up_due = True
        self.node.nmt.state = 'RESET COMMUNICATION'

    # -- configuration (blocking SDO: call from a worker thread, never a callback) --------
    def configure(self) -> DriveSetup:
        """Reset communication (at most once), then configure by SDO (DESIGN §4).

        This leaves the drive PRE-OPERATIONAL and disabled.

        :return: what the drive runs with (its warnings already logged).
        :raises SdoFailure: a drive that does not answer (names the object and tries).
        :raises IncompatibleDrive: a drive that lacks or refuses what motion needs.
        :raises BootError: a drive that does not show the mode in time.
        """
        with self._tx_lock:
            # From here the PDO maps change: nothing may be sent with them.
            self._configured = self._stopping = False
        try:
            offered: DriveCapabilities = capabilities(self.node.object_dictionary)
        except IncompatibleDrive as error:
            raise IncompatibleDrive(f'node 0x{self.node_id:02X}: {error}') from error
        # From the power-on communication settings, whatever an earlier master left (a
        # crashed driver's heartbeat watch, its PDOs): reset, unless the drive has just
        # booted or been reset. One that sends no boot-up is configured all the same; the
        # SDO below finds one that is absent.
        if not (self._booted.is_set() or self._own_boot_up_due):
            self.reset_communication()
        self._booted.wait(self._settings.sdo_timeout * self._settings.sdo_tries)
        self._booted.clear()
        self._own_boot_up_due = False
        setup = DriveConfiguration(self.node, offered, self._settings.configuration).run()
        self._prepare_pdos(setup)
        self.setup = setup
        return setup

    def _prepare_pdos(self, setup: DriveSetup) -> None:
        """Set canopen's PDO maps as the drive now has them.

        They encode what is sent and decode what comes in. A TPDO the drive no longer sends is
        no longer listened to.
        """
        for pdo_maps, layouts in ((self.node.rpdo, (setup.rpdo1, setup.rpdo2)),
                                  (self.node.tpdo, (setup.tpdo1, setup.tpdo2))):
            for number, layout in enumerate(layouts, start=1):
                pdo_map = pdo_maps.map.get(number)
                if pdo_map is None:
                    continue
                if pdo_map.on_message in self._network.subscribers.get(pdo_map.cob_id, ()):
                    self._network.unsubscribe(pdo_map.cob_id, pdo_map.on_message)
                pdo_map.clear()
                pdo_map.enabled = layout is not None
                if layout is None:
                    continue
                for entry in layout.entries:
                    pdo_map.add_variable(entry.index, 0, entry.bits)
                pdo_map.cob_id = layout.cob_id(self.node_id)
                pdo_map.trans_type = layout.transmission_type
                if not layout.receive:
                    # Only TPDOs are listened to: a foreign frame with an RPDO's COB-ID
                    # would become the buffer the next setpoints are written into.
                    pdo_map.subscribe()

    def start(self) -> None:
        """NMT start: PDOs flow. Setpoints may be transmitted from now on."""
        self.node.nmt.state = 'OPERATIONAL'
        with self._tx_lock:
            self._configured = True

    def suspend(self, stopping: bool = False) -> None:
        """Stop transmitting setpoints to this drive.

        It is lost or about to be configured again; with ``stopping``,
        :meth:`transmit_stop` still sends until then.
        """
        with self._tx_lock:
            self._configured = False
            self._stopping = stopping and self.setup is not None

    def enter_pre_operational(self) -> None:
        """NMT pre-operational: the drive stops exchanging PDOs (shutdown)."""
        self.suspend()
        self.node.nmt.state = 'PRE-OPERATIONAL'

    # -- transmit --------------------------------------------------------------------------
    def transmit(self, velocity: tuple[int, int] | None, torque_offset: int | None) -> bool:
        """Send RPDO1 (controlword, 0x60FF) and/or RPDO2 (0x60B2); False if not started.

        :param velocity: (controlword, target velocity) for RPDO1, or None to skip it.
        :param torque_offset: 0x60B2 for RPDO2, or None to skip it (also skipped for a
            drive without feedforward).
        :raises can.CanError: if the bus refuses the frames.
        """
        with self._tx_lock:
            if not self._configured:
                return False
            if velocity is not None:
                rpdo1 = self.node.rpdo[1]
                rpdo1[0].raw, rpdo1[1].raw = velocity
                rpdo1.transmit()
            if torque_offset is not None and self.setup.rpdo2 is not None:
                rpdo2 = self.node.rpdo[2]
                rpdo2[0].raw = torque_offset
                rpdo2.transmit()
        return True

    def transmit_stop(self) -> bool:
        """Send RPDO1 with quick stop and zero target velocity, and a zero torque offset.

        A lost drive may still listen. False unless :meth:`suspend` asked for it.

        :raises can.CanError: if the bus refuses the frames.
        """
        with self._tx_lock:
            if not self._stopping:
                return False
            rpdo1 = self.node.rpdo[1]
            rpdo1[0].raw = cia402.CONTROLWORDS[cia402.Command.QUICK_STOP]
            rpdo1[1].raw = 0
            rpdo1.transmit()
            if self.setup.rpdo2 is not None:
                rpdo2 = self.node.rpdo[2]
                rpdo2[0].raw = 0
                rpdo2.transmit()
        return True

    def send_guard_request(self) -> bool:
        """Node guarding (CiA 301): ask a life-guarded drive for its state.

        False if the drive is not started or not guarded.

        :raises can.CanError: if the bus refuses the frame.
        """
        with self._tx_lock:
            if not self._configured or not self.setup.guard_time:
                return False
        self._network.send_remote_request(cia301.HEARTBEAT_BASE + self.node_id,
                                          GUARD_REQUEST_DLC)
        return True

    # -- receive (bus notifier thread) -----------------------------------------------------
    def _velocity_received(self, pdo_map: PdoMap) -> None:
        layout = self.setup.tpdo1
        if _fits(pdo_map, layout):
            self._on_velocity(self.node_id, VelocityFeedback(pdo_map[0].raw, pdo_map[1].raw))

    def _position_received(self, pdo_map: PdoMap) -> None:
        layout = self.setup.tpdo2
        if layout is not None and _fits(pdo_map, layout):
            values = {variable.index: variable.raw for variable in pdo_map.map}
            self._on_position(self.node_id, PositionFeedback(
                values.get(cia402.POSITION_ACTUAL), values.get(cia402.TORQUE_ACTUAL)))

    def _emcy_received(self, error: EmcyError) -> None:
        self._on_emcy(EmcyReport(self.node_id, error.code, error.register, bytes(error.data)))

    def _heartbeat_received(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 1:
            return
        state = data[0] & cia301.NMT_STATE_MASK
        by_itself = False
        if state == cia301.NMT_BOOT_UP:
            by_itself = not self._own_boot_up_due
            self._own_boot_up_due = False
            self._booted.set()
        self._on_heartbeat(self.node_id, state, by_itself)


def _fits(pdo_map: PdoMap, layout: PdoLayout) -> bool:
    """Return whether the frame has the length of the mapping (canopen decodes whatever came)."""
    return len(pdo_map.data) == layout.size and len(pdo_map) == len(layout.entries)


def nmt_state_name(state: int | None) -> str:
    """Return canopen's name of an NMT state byte from a heartbeat ('unknown' before any)."""
    if state is None:
        return 'unknown'
    return NMT_STATES.get(state, f'0x{state:02X}')
