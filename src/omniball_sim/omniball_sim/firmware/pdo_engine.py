"""The PDOs of one emulated drive.

Channels as the master configures them over SDO, RPDO reception and its deadline, TPDO
transmission on SYNC or on the event timer.

The channels are PDOs 1-4 as far as the EDS has their records: RPDOs from 0x1400-0x1403
(communication) and 0x1600-0x1603 (mapping), TPDOs from 0x1800-0x1803 and 0x1A00-0x1A03
(CiA 301 §7.5.2.35-38). PDOs are processed only in NMT OPERATIONAL:

- RPDOs of transmission type 0-240 take effect on the next SYNC, 254/255 on reception; a
  frame of another length than the mapping is refused (CiA 301 would allow a longer one;
  a drive in a robot refuses both), and so is a value the object's rules refuse;
- the RPDO deadline (event timer 0x140x:05) is armed by the RPDO's first arrival in
  OPERATIONAL and restarted by the RPDO or by SYNC, so that a master that sends setpoints
  only when they change stays alive through its SYNC; a missed deadline is a lost master
  (EMCY 0x8250), cleared when the RPDO comes again;
- TPDOs of type 1-240 go out on every n-th SYNC, type 0 on SYNC when their data changed,
  254/255 on their event timer (0x180x:05).

The SYNC is taken on the COB-ID of 0x1005. Values go in and out through the object
dictionary (:mod:`omniball_sim.firmware.object_dictionary`), so a TPDO carries the live values of
the moment it is sent.

Not thread-safe by itself, like the rest of the drive: its owner serialises every call.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Callable

import canopen
from canopen.sdo import SdoAbortedError

from omniball_common import cia301
from omniball_common.cia402 import EMCY_RPDO_TIMEOUT
from omniball_sim.firmware.frame_faults import FrameFault, RejectedFrames
from omniball_sim.firmware.nmt_protocol import OPERATIONAL
from omniball_sim.firmware.object_dictionary import DriveObjects

logger = logging.getLogger(__name__)

#: A SYNC carries nothing or its 1-byte counter.
SYNC_MAX_LENGTH = 1
#: Sub-index of a PDO communication record holding its event timer (RPDO: deadline) [ms].
EVENT_TIMER_SUBINDEX = 5
#: Objects whose write rebuilds the channels or changes the SYNC id.
CONFIGURATION_OBJECTS = frozenset(cia301.RPDO_COMMUNICATION + cia301.RPDO_MAPPING +
                                  cia301.TPDO_COMMUNICATION + cia301.TPDO_MAPPING +
                                  (cia301.SYNC_COB_ID_OBJECT,))


@dataclass
class PdoChannel:
    """One PDO as configured in its communication and mapping records."""

    number: int
    cob_id: int
    valid: bool
    transmission_type: int
    #: [s]; 0: none.
    event_timer: float
    #: (index, subindex, length in bytes) of each mapped object, in frame order.
    entries: list[tuple[int, int, int]] = field(default_factory=list)

    @property
    def length(self) -> int:
        return sum(entry[2] for entry in self.entries)

    @property
    def synchronous(self) -> bool:
        return self.transmission_type <= cia301.LAST_SYNCHRONOUS_TRANSMISSION


@dataclass
class RpdoState:
    """Reception bookkeeping of one RPDO."""

    channel: PdoChannel
    pending: bytes | None = None
    #: When the master was last heard for this RPDO (the RPDO itself or a SYNC); None
    #: until the RPDO first arrives in OPERATIONAL, which arms the deadline (CiA 301).
    last_heard: float | None = None
    timed_out: bool = False


@dataclass
class TpdoState:
    """Transmission bookkeeping of one TPDO."""

    channel: PdoChannel
    sync_count: int = 0
    last_data: bytes | None = None
    last_sent: float = 0.0


def read_channel(objects: DriveObjects, number: int, communication: int,
                 mapping: int) -> PdoChannel:
    """PDO ``number`` as its records ``communication`` and ``mapping`` hold it now."""
    cob_id = objects.value(communication, 1)
    count = objects.value(mapping, 0)
    entries = []
    for subindex in range(1, count + 1):
        entry = objects.value(mapping, subindex)
        entries.append((entry >> 16, (entry >> 8) & 0xFF, (entry & 0xFF) // 8))
    return PdoChannel(number=number, cob_id=cob_id & cia301.COB_ID_MASK,
                      valid=not cob_id & cia301.PDO_INVALID and count > 0,
                      transmission_type=objects.value(communication, 2),
                      event_timer=objects.value_or(0, communication,
                                                   EVENT_TIMER_SUBINDEX) / 1000.0,
                      entries=entries)


class PdoEngine:
    """RPDOs and TPDOs of one drive.

    :param objects: the drive's objects: PDO records, 0x1005, mapped values, NMT state.
    :param network: where TPDOs go.
    :param rejected: where ignored frames are counted.
    :param master_lost: called with EMCY 0x8250 when an RPDO deadline is missed.
    :param master_heard: called with EMCY 0x8250 when a late RPDO comes again.
    :param act_on_written: called after an RPDO's values are stored, to act on them.
    """

    def __init__(self, objects: DriveObjects, network: canopen.Network,
                 rejected: RejectedFrames, master_lost: Callable[[int], None],
                 master_heard: Callable[[int], None],
                 act_on_written: Callable[[], None]) -> None:
        self._objects = objects
        self._network = network
        self._rejected = rejected
        self._master_lost = master_lost
        self._master_heard = master_heard
        self._act_on_written = act_on_written
        self._rpdos: dict[int, RpdoState] = {}
        self._tpdos: list[TpdoState] = []
        #: COB-ID this drive takes as SYNC (0x1005).
        self.sync_cob_id = cia301.SYNC_COB_ID

    # -- configuration --------------------------------------------------------------------
    def configure(self, fresh: bool = False) -> None:
        """Rebuild the channels and the SYNC id from the objects.

        Unless ``fresh``, a channel whose configuration is unchanged keeps its bookkeeping
        (deadline, SYNC count).
        """
        old_rpdos = {} if fresh else self._rpdos
        self._rpdos = {}
        for number, channel in self._channels(cia301.RPDO_COMMUNICATION, cia301.RPDO_MAPPING):
            old = old_rpdos.get(number)
            self._rpdos[number] = old if old is not None and old.channel == channel \
                else RpdoState(channel)
        old_tpdos = {} if fresh else {state.channel.number: state for state in self._tpdos}
        self._tpdos = []
        for number, channel in self._channels(cia301.TPDO_COMMUNICATION, cia301.TPDO_MAPPING):
            old = old_tpdos.get(number)
            self._tpdos.append(old if old is not None and old.channel == channel
                               else TpdoState(channel))
        self.sync_cob_id = self._objects.value_or(cia301.SYNC_COB_ID,
                                                  cia301.SYNC_COB_ID_OBJECT) & cia301.COB_ID_MASK

    def _channels(self, communication: tuple[int, ...],
                  mapping: tuple[int, ...]) -> list[tuple[int, PdoChannel]]:
        """Return (number, channel) of each PDO whose two records the EDS has."""
        return [(number, read_channel(self._objects, number, comm, mapped))
                for number, (comm, mapped) in enumerate(zip(communication, mapping), start=1)
                if self._objects.has(comm) and self._objects.has(mapped)]

    @property
    def rpdo_ids(self) -> frozenset[int]:
        """COB-IDs of the valid RPDOs."""
        return frozenset(state.channel.cob_id for state in self._rpdos.values()
                         if state.channel.valid)

    # -- frames ---------------------------------------------------------------------------
    def on_sync(self, data: bytes, now: float) -> None:
        """SYNC: sample and send the synchronous TPDOs, then apply the synchronous RPDOs.

        The RPDOs applied are those received since the last SYNC.
        """
        if len(data) > SYNC_MAX_LENGTH or not self._operational():
            return
        for state in self._tpdos:
            self._on_sync_tpdo(state)
        for state in self._rpdos.values():
            if state.last_heard is not None and not state.timed_out:
                state.last_heard = now
            if state.pending is not None:
                pending, state.pending = state.pending, None
                self._apply_rpdo(state, pending)

    def on_rpdo(self, can_id: int, data: bytes, now: float) -> None:
        """Handle a frame on one of :attr:`rpdo_ids`."""
        for state in self._rpdos.values():
            if state.channel.valid and state.channel.cob_id == can_id:
                self._on_rpdo(state, bytes(data), now)
                return

    def _on_rpdo(self, state: RpdoState, data: bytes, now: float) -> None:
        if len(data) != state.channel.length:
            # CiA 301 would allow a longer frame; a drive in a robot refuses both.
            self._rejected[FrameFault.WRONG_LENGTH.value] += 1
            return
        if not self._operational():
            return
        state.last_heard = now
        if state.timed_out:
            state.timed_out = False
            self._master_heard(EMCY_RPDO_TIMEOUT)
        if state.channel.synchronous:
            state.pending = data
        else:
            self._apply_rpdo(state, data)

    def _apply_rpdo(self, state: RpdoState, data: bytes) -> None:
        offset = 0
        try:
            for index, subindex, length in state.channel.entries:
                self._objects.store(index, subindex, data[offset:offset + length])
                offset += length
        except SdoAbortedError as error:
            logger.debug('drive 0x%02X: RPDO%d value refused (%s)', self._objects.node_id,
                         state.channel.number, error)
            self._rejected[FrameFault.INVALID_CONTENT.value] += 1
        self._act_on_written()

    def _on_sync_tpdo(self, state: TpdoState) -> None:
        channel = state.channel
        if not channel.valid or not channel.synchronous:
            return
        if channel.transmission_type == 0:
            data = self._tpdo_data(channel)
            if data != state.last_data:
                self._send_tpdo(state, data)
            return
        state.sync_count += 1
        if state.sync_count >= channel.transmission_type:
            state.sync_count = 0
            self._send_tpdo(state, self._tpdo_data(channel))

    def _tpdo_data(self, channel: PdoChannel) -> bytes:
        return b''.join(self._objects.encoded(index, subindex)
                        for index, subindex, _ in channel.entries)

    def _send_tpdo(self, state: TpdoState, data: bytes) -> None:
        state.last_data = data
        self._network.send_message(state.channel.cob_id, data)

    # -- time -----------------------------------------------------------------------------
    def service(self, now: float) -> None:
        """Judge the RPDO deadlines and send the TPDOs whose event timer ran out."""
        if not self._operational():
            return
        for state in self._rpdos.values():
            timer = state.channel.event_timer
            if timer > 0.0 and state.last_heard is not None and not state.timed_out and \
                    now - state.last_heard > timer:
                state.timed_out = True
                logger.warning('drive 0x%02X: RPDO%d deadline of %.0f ms missed',
                               self._objects.node_id, state.channel.number, timer * 1000.0)
                self._master_lost(EMCY_RPDO_TIMEOUT)
        for state in self._tpdos:
            timer = state.channel.event_timer
            if state.channel.valid and not state.channel.synchronous and timer > 0.0 and \
                    now - state.last_sent >= timer:
                state.last_sent = now
                self._send_tpdo(state, self._tpdo_data(state.channel))

    def skip_unobserved(self, seconds: float, now: float) -> None:
        """Skip ``seconds`` up to ``now`` in which the drive did not run.

        That time does not count towards the RPDO deadlines.
        """
        for state in self._rpdos.values():
            if state.last_heard is not None:
                state.last_heard = min(now, state.last_heard + seconds)

    def disarm(self) -> None:
        """Disarm: the node left OPERATIONAL.

        Pending RPDOs are dropped, deadlines disarmed until each RPDO arrives again.
        """
        for state in self._rpdos.values():
            state.pending = None
            state.last_heard = None

    def _operational(self) -> bool:
        return self._objects.nmt_state == OPERATIONAL
