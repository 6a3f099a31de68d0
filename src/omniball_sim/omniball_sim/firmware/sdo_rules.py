"""The SDO requests the emulated drive refuses, as CiA 301 firmware enforces them.

canopen's :class:`~canopen.LocalNode` already aborts an access to an object that does not
exist (0x06020000) or a sub-index that does not exist (0x06090011), a read of a write-only
object (0x06010001), a write of a read-only one (0x06010002) and an expedited download
whose length does not match a number's size (0x06070010). Its SDO server checks a segmented
download only when the last segment has come; a firmware checks the initiate at once, so
:meth:`SdoRules.check_request` refuses before any segment is taken:

- a download to an object or sub-index that does not exist, or that is read-only;
- a segmented download announcing more bytes than the object has (0x06070012, too high)
  or fewer (0x06070013, too low).

:meth:`SdoRules.check_write` then judges the value (canopen's write callback):

- integers outside the EDS ``LowLimit`` / ``HighLimit`` (0x06090032 / 0x06090031); modes
  other than profile velocity and quick stop options the drive lacks (0x06090030);
- PDO communication (0x1400-0x1403, 0x1800-0x1803): no extended COB-ID, no new CAN id for
  a valid PDO, known transmission types only (0x06090030), and the COB-ID bits the EDS's
  ``[OmniballEmulation]`` section declares read-only kept as they are (0x06090030: the
  value is outside what the firmware takes, the object itself is writable);
- PDO mapping (0x1600-0x1603, 0x1A00-0x1A03), CiA 301 §7.5.2.36: only in NMT
  PRE-OPERATIONAL and only while the PDO is invalid (COB-ID bit 31), entries only while
  sub-index 0 is 0 (0x08000022 each); each entry an existing mappable object readable (TPDO)
  or writable (RPDO) with its exact bit length (0x06040041); at most 8 entries
  (0x06090031) and 64 bits (0x06040042) when sub-index 0 is set.
"""

from __future__ import annotations

import struct
from typing import Callable

from canopen import objectdictionary
from canopen.sdo import SdoAbortedError

from omniball_common import cia301, cia402
from omniball_sim.firmware.cia402_state_machine import SUPPORTED_MODES, QuickStopOption
from omniball_sim.firmware.eds_files import EmulationQuirks
from omniball_sim.firmware.nmt_protocol import PRE_OPERATIONAL

RPDO_TRANSMISSION_TYPES = frozenset(range(241)) | {254, 255}
TPDO_TRANSMISSION_TYPES = frozenset(range(241)) | {254, 255}

#: SDO initiate download (client command specifier 1), its expedited and size bits.
INITIATE_DOWNLOAD = 0x20
EXPEDITED = 0x02
SIZE_INDICATED = 0x01

Read = Callable[[int, int], int]


def find_entry(od: objectdictionary.ObjectDictionary, index: int,
               subindex: int) -> objectdictionary.ODVariable:
    """Return the OD variable at ``index``:``subindex``; aborts as canopen's server would."""
    if index not in od:
        raise SdoAbortedError(cia301.SDO_ABORT_NO_OBJECT)
    entry = od[index]
    if isinstance(entry, objectdictionary.ODVariable):
        return entry
    if subindex not in entry:
        raise SdoAbortedError(cia301.SDO_ABORT_NO_SUBINDEX)
    return entry[subindex]


class SdoRules:
    """The refusals of one drive.

    :param od: the drive's object dictionary (from its EDS).
    :param read: the value the drive holds at (index, subindex) now.
    :param quirks: the EDS's ``[OmniballEmulation]`` section.
    """

    def __init__(self, od: objectdictionary.ObjectDictionary, read: Read,
                 quirks: EmulationQuirks) -> None:
        self._od = od
        self._read = read
        self._quirks = quirks

    def check_request(self, request: bytes) -> None:
        """Check an 8-byte SDO request before canopen's server sees it (raises SdoAbortedError)."""
        command, index, subindex = struct.unpack_from('<BHB', request)
        if command & 0xE0 != INITIATE_DOWNLOAD:
            return
        target = find_entry(self._od, index, subindex)
        if not target.writable:
            raise SdoAbortedError(cia301.SDO_ABORT_READ_ONLY)
        if command & EXPEDITED or not command & SIZE_INDICATED or not target.fixed_size:
            return
        announced = struct.unpack_from('<L', request, 4)[0]
        size = len(target) // 8
        if announced > size:
            raise SdoAbortedError(cia301.SDO_ABORT_LENGTH_TOO_HIGH)
        if announced < size:
            raise SdoAbortedError(cia301.SDO_ABORT_LENGTH_TOO_LOW)

    def check_write(self, index: int, subindex: int, od: objectdictionary.ODVariable,
                    data: bytes, nmt_state: str) -> None:
        """Check a value about to be stored by SDO or RPDO (raises SdoAbortedError)."""
        value = od.decode_raw(data) if od.data_type in objectdictionary.INTEGER_TYPES else None
        if value is not None:
            if od.min is not None and value < od.min:
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_TOO_LOW)
            if od.max is not None and value > od.max:
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_TOO_HIGH)
        if index == cia402.MODES_OF_OPERATION and (
                value not in SUPPORTED_MODES or value == cia402.CYCLIC_SYNC_VELOCITY_MODE and
                cia402.INTERPOLATION_TIME_PERIOD not in self._od):
            raise SdoAbortedError(cia301.SDO_ABORT_VALUE_RANGE)
        if index == cia402.QUICK_STOP_OPTION and \
                value not in {option.value for option in QuickStopOption}:
            raise SdoAbortedError(cia301.SDO_ABORT_VALUE_RANGE)
        if index in cia301.RPDO_COMMUNICATION or index in cia301.TPDO_COMMUNICATION:
            self._check_communication(index, subindex, value)
        if index in cia301.RPDO_MAPPING or index in cia301.TPDO_MAPPING:
            self._check_mapping(index, subindex, value, nmt_state)

    def _check_communication(self, index: int, subindex: int, value: int) -> None:
        receive = index in cia301.RPDO_COMMUNICATION
        if subindex == 1:
            if value & cia301.COB_ID_EXTENDED:
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_RANGE)
            current = self._read(index, 1)
            if not current & cia301.PDO_INVALID and not value & cia301.PDO_INVALID and \
                    (current ^ value) & cia301.COB_ID_MASK:
                # CiA 301: the COB-ID of a valid PDO cannot change.
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_RANGE)
            fixed = self._quirks.read_only_rpdo_cob_id_bits if receive else \
                self._quirks.read_only_tpdo_cob_id_bits
            if (current ^ value) & fixed:
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_RANGE)
        elif subindex == 2:
            allowed = RPDO_TRANSMISSION_TYPES if receive else TPDO_TRANSMISSION_TYPES
            if value not in allowed:
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_RANGE)

    def _check_mapping(self, index: int, subindex: int, value: int, nmt_state: str) -> None:
        if nmt_state != PRE_OPERATIONAL:
            raise SdoAbortedError(cia301.SDO_ABORT_DEVICE_STATE)
        if not self._read(index - cia301.MAPPING_TO_COMMUNICATION, 1) & cia301.PDO_INVALID:
            raise SdoAbortedError(cia301.SDO_ABORT_DEVICE_STATE)
        if subindex == 0:
            if value > cia301.MAX_MAPPED_OBJECTS:
                raise SdoAbortedError(cia301.SDO_ABORT_VALUE_TOO_HIGH)
            entries = [self._read(index, sub) for sub in range(1, value + 1)]
            if any(entry == 0 for entry in entries):
                raise SdoAbortedError(cia301.SDO_ABORT_CANNOT_MAP)
            if sum(entry & 0xFF for entry in entries) > cia301.MAX_PDO_BITS:
                raise SdoAbortedError(cia301.SDO_ABORT_PDO_LENGTH)
            return
        if self._read(index, 0) != 0:
            raise SdoAbortedError(cia301.SDO_ABORT_DEVICE_STATE)
        if value != 0:
            self._check_mappable(value, receive=index in cia301.RPDO_MAPPING)

    def _check_mappable(self, entry: int, receive: bool) -> None:
        index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        try:
            target = find_entry(self._od, index, subindex)
        except SdoAbortedError:
            raise SdoAbortedError(cia301.SDO_ABORT_CANNOT_MAP) from None
        direction_ok = target.writable if receive else target.readable
        if not (target.pdo_mappable and direction_ok and bits == len(target)):
            raise SdoAbortedError(cia301.SDO_ABORT_CANNOT_MAP)
