"""The drive's object dictionary as the master sees it.

The drive's own EDS/DCF, or the generic CiA 402 one.

A drive's EDS (or the DCF of its commissioning tool), given as ``drive_eds``, says which
objects exist and their types; it is read with canopen's own import. Without one, the
generic dictionary built here in code from CiA 301 / CiA 402 (the way canopen's own 402
tests build theirs) is used: only standard objects, with their standard types, so any
compliant drive (EPOS4, Roboteq, Nanotec, Faulhaber, the emulated one) works with it as
far as it follows the profile; where it deviates, its EDS says how.
"""

from __future__ import annotations

import configparser

import canopen
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.objectdictionary.datatypes import (INTEGER8, INTEGER16, INTEGER32, UNSIGNED8,
                                                UNSIGNED16, UNSIGNED32)

from omniball_common import cia301, cia402
from omniball_driver.errors import DictionaryError

#: Low 16 bits of 0x1000 of a drive that implements CiA 402.
CIA402_PROFILE = 402

IDENTITY_FIELDS = ('Vendor-ID', 'Product code', 'Revision number', 'Serial number')
#: Quick stop (3) when the drive loses its master: abort connection option 0x6007.
ABORT_CONNECTION_QUICK_STOP = 3
_MAPPING_ENTRIES = 8

#: Objects a PDO may carry (CiA 402 marks them mappable).
_MAPPABLE = frozenset({cia402.CONTROLWORD, cia402.STATUSWORD, cia402.POSITION_ACTUAL,
                       cia402.VELOCITY_ACTUAL, cia402.TORQUE_ACTUAL, cia402.TORQUE_OFFSET,
                       cia402.TARGET_VELOCITY, cia402.MODES_OF_OPERATION,
                       cia402.MODES_OF_OPERATION_DISPLAY})
# (index, name, data type, access) of the single-valued objects used.
_VARIABLES = (
    (cia301.DEVICE_TYPE, 'Device type', UNSIGNED32, 'ro'),
    (cia301.ERROR_REGISTER, 'Error register', UNSIGNED8, 'ro'),
    (cia301.GUARD_TIME, 'Guard time', UNSIGNED16, 'rw'),
    (cia301.LIFE_TIME_FACTOR, 'Life time factor', UNSIGNED8, 'rw'),
    (cia301.PRODUCER_HEARTBEAT_TIME, 'Producer heartbeat time', UNSIGNED16, 'rw'),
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
    variable.pdo_mappable = index in _MAPPABLE and subindex == 0
    return variable


def _record(name: str, index: int, members: list[tuple[str, int, str]]) -> ODRecord:
    record = ODRecord(name, index)
    record.add_member(_variable('Highest sub-index supported', index, 0, UNSIGNED8, 'ro'))
    for subindex, (member, data_type, access) in enumerate(members, start=1):
        record.add_member(_variable(member, index, subindex, data_type, access))
    return record


def generic_dictionary() -> ObjectDictionary:
    """Return a fresh generic dictionary (canopen keeps per-node state in it, so one per drive)."""
    dictionary = ObjectDictionary()
    for index, name, data_type, access in _VARIABLES:
        dictionary.add_object(_variable(name, index, 0, data_type, access))
    dictionary.add_object(_record('Consumer heartbeat time', cia301.CONSUMER_HEARTBEAT_TIME,
                                  [('Consumer heartbeat time 1', UNSIGNED32, 'rw')]))
    dictionary.add_object(_record('Interpolation time period', cia402.INTERPOLATION_TIME_PERIOD,
                                  [('Interpolation time period value', UNSIGNED8, 'rw'),
                                   ('Interpolation time index', INTEGER8, 'rw')]))
    dictionary.add_object(_record('Identity object', cia301.IDENTITY,
                                  [(name, UNSIGNED32, 'ro') for name in IDENTITY_FIELDS]))
    communication = [('COB-ID', UNSIGNED32, 'rw'), ('Transmission type', UNSIGNED8, 'rw')]
    mapping = [(f'Mapped object {n}', UNSIGNED32, 'rw') for n in range(1, _MAPPING_ENTRIES + 1)]
    for number in range(1, 5):
        for kind, receive in (('Receive', True), ('Transmit', False)):
            communication_index, mapping_index = cia301.pdo_records(receive, number)
            dictionary.add_object(_record(f'{kind} PDO {number} communication parameter',
                                          communication_index, communication))
            map_record = _record(f'{kind} PDO {number} mapping parameter', mapping_index,
                                 mapping)
            # The number of mapped objects is written (0 while re-mapping), unlike most sub 0.
            map_record[0].access_type = 'rw'
            dictionary.add_object(map_record)
    return dictionary


def drive_dictionary(eds: str, node_id: int) -> ObjectDictionary:
    """Return the dictionary of one drive: its EDS/DCF file, or the generic one for ``''``.

    :raises DictionaryError: naming the file and what is wrong with it.
    """
    if not eds:
        return generic_dictionary()
    try:
        return canopen.import_od(eds, node_id)
    except (OSError, ValueError, KeyError, configparser.Error) as error:
        raise DictionaryError(f'cannot read the drive dictionary {eds}: {error}') from error
