"""The master's view of a CiA 402 drive: the standard objects it uses and the PDO layout.

The object dictionary is built in code from CiA 301 / CiA 402 (the way canopen's own 402
tests do), so any compliant drive (EPOS4, Roboteq, Nanotec, Faulhaber, the emulated one)
works without its vendor EDS: only standard objects are read, written or mapped.
"""

from __future__ import annotations

from dataclasses import dataclass

from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.objectdictionary.datatypes import (INTEGER8, INTEGER16, INTEGER32, UNSIGNED8,
                                                UNSIGNED16, UNSIGNED32)

from omniball_sim import cia402

DEVICE_TYPE = 0x1000
#: Low 16 bits of 0x1000 of a drive that implements CiA 402.
CIA402_PROFILE = 402

#: Transmission types (CiA 301 §7.5.2.35): on every SYNC, and event-driven (asynchronous).
TRANSMISSION_EVERY_SYNC = 1
TRANSMISSION_ASYNCHRONOUS = 255

#: Quick stop (3) when the drive loses its master: abort connection option 0x6007.
ABORT_CONNECTION_QUICK_STOP = 3


@dataclass(frozen=True)
class PdoLayout:
    """One PDO as DESIGN §4 maps it.

    :param receive: True for an RPDO (master → drive), False for a TPDO.
    :param number: 1-based PDO number.
    :param cob_base: predefined COB-ID without the node id.
    :param entries: (index, bits) of the mapped objects, sub-index 0 each.
    :param transmission_type: 0x1400/0x1800 sub-index 2.
    """

    receive: bool
    number: int
    cob_base: int
    entries: tuple[tuple[int, int], ...]
    transmission_type: int

    @property
    def size(self) -> int:
        """Payload length [bytes]."""
        return sum(bits for _, bits in self.entries) // 8

    def cob_id(self, node_id: int) -> int:
        return self.cob_base + node_id

    @property
    def name(self) -> str:
        return f'{"RPDO" if self.receive else "TPDO"}{self.number}'


#: Setpoints go out as soon as they change (asynchronous RPDOs); feedback is sampled on SYNC.
RPDO1 = PdoLayout(True, 1, cia402.RPDO1_BASE,
                  ((cia402.CONTROLWORD, 16), (cia402.TARGET_VELOCITY, 32)),
                  TRANSMISSION_ASYNCHRONOUS)
RPDO2 = PdoLayout(True, 2, cia402.RPDO2_BASE, ((cia402.TORQUE_OFFSET, 16),),
                  TRANSMISSION_ASYNCHRONOUS)
TPDO1 = PdoLayout(False, 1, cia402.TPDO1_BASE,
                  ((cia402.STATUSWORD, 16), (cia402.VELOCITY_ACTUAL, 32)),
                  TRANSMISSION_EVERY_SYNC)
TPDO2 = PdoLayout(False, 2, cia402.TPDO2_BASE,
                  ((cia402.POSITION_ACTUAL, 32), (cia402.TORQUE_ACTUAL, 16)),
                  TRANSMISSION_EVERY_SYNC)
PDO_LAYOUTS = (RPDO1, RPDO2, TPDO1, TPDO2)
#: PDOs 3 and 4 are switched off where the drive has them, so that no default mapping of a
#: vendor keeps transmitting unasked.
UNUSED_PDO_NUMBERS = (3, 4)

_RECEIVE_COMMUNICATION = 0x1400
_RECEIVE_MAPPING = 0x1600
_TRANSMIT_COMMUNICATION = 0x1800
_TRANSMIT_MAPPING = 0x1A00
_MAPPING_ENTRIES = 8

# (index, name, data type, access) of the single-valued objects used.
_VARIABLES = (
    (DEVICE_TYPE, 'Device type', UNSIGNED32, 'ro'),
    (cia402.ERROR_REGISTER, 'Error register', UNSIGNED8, 'ro'),
    (cia402.PRODUCER_HEARTBEAT_TIME, 'Producer heartbeat time', UNSIGNED16, 'rw'),
    (cia402.ABORT_CONNECTION_OPTION, 'Abort connection option code', INTEGER16, 'rw'),
    (cia402.ERROR_CODE, 'Error code', UNSIGNED16, 'ro'),
    (cia402.CONTROLWORD, 'Controlword', UNSIGNED16, 'rw'),
    (cia402.STATUSWORD, 'Statusword', UNSIGNED16, 'ro'),
    (cia402.MODES_OF_OPERATION, 'Modes of operation', INTEGER8, 'rw'),
    (cia402.MODES_OF_OPERATION_DISPLAY, 'Modes of operation display', INTEGER8, 'ro'),
    (cia402.POSITION_ACTUAL, 'Position actual value', INTEGER32, 'ro'),
    (cia402.VELOCITY_ACTUAL, 'Velocity actual value', INTEGER32, 'ro'),
    (cia402.RATED_TORQUE, 'Motor rated torque', UNSIGNED32, 'rw'),
    (cia402.TORQUE_ACTUAL, 'Torque actual value', INTEGER16, 'ro'),
    (cia402.TORQUE_OFFSET, 'Torque offset', INTEGER16, 'rw'),
    (cia402.TARGET_VELOCITY, 'Target velocity', INTEGER32, 'rw'),
)


def _variable(name: str, index: int, subindex: int, data_type: int,
              access: str) -> ODVariable:
    variable = ODVariable(name, index, subindex)
    variable.data_type = data_type
    variable.access_type = access
    return variable


def _record(name: str, index: int, members: list[tuple[str, int, str]]) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(_variable('Highest sub-index supported', index, 0, UNSIGNED8, 'ro'))
    for subindex, (member, data_type, access) in enumerate(members, start=1):
        record.add_member(_variable(member, index, subindex, data_type, access))
    return record


def drive_object_dictionary() -> ObjectDictionary:
    """A fresh object dictionary (canopen keeps per-node state in it, so one per drive)."""
    dictionary = ObjectDictionary()
    for index, name, data_type, access in _VARIABLES:
        dictionary.add_object(_variable(name, index, 0, data_type, access))
    dictionary.add_object(_record('Consumer heartbeat time', cia402.CONSUMER_HEARTBEAT_TIME,
                                  [('Consumer heartbeat time 1', UNSIGNED32, 'rw')]))
    communication = [('COB-ID', UNSIGNED32, 'rw'), ('Transmission type', UNSIGNED8, 'rw')]
    mapping = [(f'Mapped object {n}', UNSIGNED32, 'rw') for n in range(1, _MAPPING_ENTRIES + 1)]
    for number in range(1, 5):
        for kind, com_base, map_base in (('Receive', _RECEIVE_COMMUNICATION, _RECEIVE_MAPPING),
                                         ('Transmit', _TRANSMIT_COMMUNICATION,
                                          _TRANSMIT_MAPPING)):
            dictionary.add_object(_record(f'{kind} PDO {number} communication parameter',
                                          com_base + number - 1, communication))
            map_record = _record(f'{kind} PDO {number} mapping parameter',
                                 map_base + number - 1, mapping)
            # The number of mapped objects is written (0 while re-mapping), unlike most sub 0.
            map_record[0].access_type = 'rw'
            dictionary.add_object(map_record)
    return dictionary

