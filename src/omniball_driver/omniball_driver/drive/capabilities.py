"""What one drive's object dictionary lets the driver do, before a frame is sent.

From the drive's dictionary (its EDS or DCF, or the generic CiA 402 one): the PDO layout,
each entry with the length the dictionary gives its object; which optional features the
drive has; how it can watch the master. The configuration
(:mod:`omniball_driver.drive.configuration`) then learns by SDO what the drive itself refuses, and
narrows the same picture further.

Required for motion (DESIGN §4): controlword, statusword, modes of operation and its
display, target velocity, velocity actual, one RPDO and one TPDO. Everything else is
optional and, where absent, costs one feature with a reason the diagnostics show.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import Enum

from canopen.objectdictionary import ODArray, ObjectDictionary, ODRecord, ODVariable

from omniball_common import cia301, cia402
from omniball_driver.errors import IncompatibleDrive

#: PDOs 1 and 2 are used; 3 and 4, where the drive has them, are switched off so that no
#: vendor default mapping keeps transmitting unasked.
UNUSED_PDO_NUMBERS = (3, 4)

REQUIRED_OBJECTS = {
    cia402.CONTROLWORD: 'controlword',
    cia402.STATUSWORD: 'statusword',
    cia402.MODES_OF_OPERATION: 'modes of operation',
    cia402.MODES_OF_OPERATION_DISPLAY: 'modes of operation display',
    cia402.TARGET_VELOCITY: 'target velocity',
    cia402.VELOCITY_ACTUAL: 'velocity actual',
}


class MasterWatch(Enum):
    """How a drive notices that the master (this computer) has died."""

    HEARTBEAT = 'heartbeat consumer 0x1016'
    LIFE_GUARDING = 'life guarding 0x100C/0x100D'
    RPDO_DEADLINE = 'RPDO deadline only (master_timeout 0)'
    NONE = 'none'


@dataclass(frozen=True)
class PdoEntry:
    """One mapped object (sub-index 0) with its length in the drive's dictionary."""

    index: int
    bits: int

    @property
    def mapping(self) -> int:
        """The mapping record entry (CiA 301: index << 16 | sub-index << 8 | bits)."""
        return self.index << 16 | self.bits


@dataclass(frozen=True)
class PdoLayout:
    """One PDO as the driver maps it.

    :param receive: True for an RPDO (master → drive), False for a TPDO.
    :param number: 1-based PDO number.
    :param cob_base: predefined COB-ID without the node id.
    :param entries: the mapped objects, in frame order.
    :param transmission_type: 0x1400/0x1800 sub-index 2.
    """

    receive: bool
    number: int
    cob_base: int
    entries: tuple[PdoEntry, ...]
    transmission_type: int

    @property
    def size(self) -> int:
        """Payload length [bytes]."""
        return sum(entry.bits for entry in self.entries) // 8

    @property
    def communication(self) -> int:
        return cia301.pdo_records(self.receive, self.number)[0]

    @property
    def mapping(self) -> int:
        return cia301.pdo_records(self.receive, self.number)[1]

    @property
    def name(self) -> str:
        return f'{"RPDO" if self.receive else "TPDO"}{self.number}'

    def cob_id(self, node_id: int) -> int:
        return self.cob_base + node_id

    def indices(self) -> tuple[int, ...]:
        return tuple(entry.index for entry in self.entries)

    def without(self, index: int) -> PdoLayout | None:
        """Return the layout less one object; None when nothing is left to map."""
        entries = tuple(entry for entry in self.entries if entry.index != index)
        return replace(self, entries=entries) if entries else None


@dataclass(frozen=True)
class DriveCapabilities:
    """What a drive's dictionary offers.

    :param rpdo1: controlword and target velocity.
    :param tpdo1: statusword and velocity actual.
    :param rpdo2: torque offset 0x60B2 (the feedforward), or None.
    :param tpdo2: position actual 0x6064 and/or torque actual 0x6077, or None.
    :param unused_pdos: (receive, number) of the PDOs 3 and 4 the dictionary has.
    :param master_watches: the ways the drive can watch the master, best first.
    :param missing: feature → why the dictionary does not offer it.
    :param has: every object index in the dictionary.
    """

    rpdo1: PdoLayout
    tpdo1: PdoLayout
    rpdo2: PdoLayout | None
    tpdo2: PdoLayout | None
    unused_pdos: tuple[tuple[bool, int], ...]
    master_watches: tuple[MasterWatch, ...]
    missing: dict[str, str]
    has: frozenset[int]

    def layouts(self) -> tuple[PdoLayout, ...]:
        return tuple(layout for layout in (self.rpdo1, self.rpdo2, self.tpdo1, self.tpdo2)
                     if layout is not None)


def object_bits(dictionary: ObjectDictionary, index: int) -> int | None:
    """Length of a single-valued object [bits], or None if the dictionary lacks it."""
    entry = dictionary.get(index)
    if not isinstance(entry, ODVariable):
        return None
    return len(entry)


def _mappable(dictionary: ObjectDictionary, index: int, receive: bool) -> str | None:
    """Why ``index`` cannot go into a PDO of that direction, or None when it can."""
    entry = dictionary.get(index)
    if entry is None:
        return f'no 0x{index:04X} in the dictionary'
    if not isinstance(entry, ODVariable):
        return f'0x{index:04X} is not a single value'
    if not entry.pdo_mappable:
        return f'0x{index:04X} is not PDO-mappable'
    if not (entry.writable if receive else entry.readable):
        return f'0x{index:04X} is {"read" if receive else "write"}-only'
    return None


def _has_pdo(dictionary: ObjectDictionary, receive: bool, number: int, entries: int) -> bool:
    """Return whether the PDO's records exist and its mapping takes ``entries`` objects.

    Many EDS files list only the first entries of a mapping record, so sub 0's limit is what
    counts.
    """
    communication, mapping = cia301.pdo_records(receive, number)
    record = dictionary.get(mapping)
    if communication not in dictionary or not isinstance(record, ODRecord | ODArray) or \
            0 not in record:
        return False
    limit = record[0].max
    return entries <= (limit if limit is not None else len(record) - 1)


def _layout(dictionary: ObjectDictionary, receive: bool, number: int, cob_base: int,
            indices: tuple[int, ...], transmission_type: int) -> PdoLayout:
    entries = tuple(PdoEntry(index, object_bits(dictionary, index)) for index in indices)
    return PdoLayout(receive, number, cob_base, entries, transmission_type)


#: Optional feedback in TPDO2: object → (feature, what replaces it without the object).
OPTIONAL_FEEDBACK = {
    cia402.POSITION_ACTUAL: ('position', 'integrated from velocity actual 0x606C'),
    cia402.TORQUE_ACTUAL: ('effort', 'unknown (NaN in joint_states)'),
}


def master_watches(dictionary: ObjectDictionary) -> tuple[MasterWatch, ...]:
    """How the drive can watch the master, as far as its dictionary tells; best first."""
    watches = []
    if cia301.CONSUMER_HEARTBEAT_TIME in dictionary:
        watches.append(MasterWatch.HEARTBEAT)
    if cia301.GUARD_TIME in dictionary and cia301.LIFE_TIME_FACTOR in dictionary:
        watches.append(MasterWatch.LIFE_GUARDING)
    return tuple(watches)


def capabilities(dictionary: ObjectDictionary) -> DriveCapabilities:
    """Read what the drive offers off its dictionary.

    :raises IncompatibleDrive: naming every required object or PDO the dictionary lacks.
    """
    problems = [f'no {name} 0x{index:04X}' for index, name in REQUIRED_OBJECTS.items()
                if index not in dictionary]
    # Setpoints go out as soon as they change (asynchronous RPDOs); feedback on SYNC.
    rpdo1 = _layout(dictionary, True, 1, cia301.RPDO1_BASE,
                    (cia402.CONTROLWORD, cia402.TARGET_VELOCITY), cia301.TRANSMISSION_ASYNCHRONOUS)
    tpdo1 = _layout(dictionary, False, 1, cia301.TPDO1_BASE,
                    (cia402.STATUSWORD, cia402.VELOCITY_ACTUAL), cia301.TRANSMISSION_EVERY_SYNC)
    if not problems:
        for layout in (rpdo1, tpdo1):
            problems += [reason for reason in (_mappable(dictionary, index, layout.receive)
                                               for index in layout.indices()) if reason]
            if not _has_pdo(dictionary, layout.receive, 1, len(layout.entries)):
                problems.append(f'no {layout.name} (0x{layout.communication:04X} and '
                                f'0x{layout.mapping:04X} with {len(layout.entries)} entries)')
            elif 8 * layout.size > cia301.MAX_PDO_BITS:
                problems.append(f'{layout.name} would exceed {cia301.MAX_PDO_BITS} bits')
    if problems:
        raise IncompatibleDrive('cannot run in profile velocity mode: ' + '; '.join(problems))
    missing: dict[str, str] = {}
    reason = _mappable(dictionary, cia402.TORQUE_OFFSET, receive=True)
    if reason is None and not _has_pdo(dictionary, True, 2, 1):
        reason = 'no RPDO2'
    rpdo2 = None
    if reason is None:
        rpdo2 = _layout(dictionary, True, 2, cia301.RPDO2_BASE, (cia402.TORQUE_OFFSET,),
                        cia301.TRANSMISSION_ASYNCHRONOUS)
    else:
        missing['feedforward'] = f'unavailable (torque offset 0x60B2: {reason})'
    feedback = []
    for index, (feature, without) in OPTIONAL_FEEDBACK.items():
        reason = _mappable(dictionary, index, receive=False)
        if reason is None:
            feedback.append(index)
        else:
            missing[feature] = f'{without} ({reason})'
    tpdo2 = None
    if feedback and _has_pdo(dictionary, False, 2, len(feedback)):
        tpdo2 = _layout(dictionary, False, 2, cia301.TPDO2_BASE, tuple(feedback),
                        cia301.TRANSMISSION_EVERY_SYNC)
    else:
        for index in feedback:
            feature, without = OPTIONAL_FEEDBACK[index]
            missing[feature] = f'{without} (no TPDO2)'
    if cia402.RATED_TORQUE not in dictionary:
        missing['torque unit'] = 'the rated_torque parameter (no 0x6076 in the dictionary)'
    unused = tuple((receive, number) for number in UNUSED_PDO_NUMBERS
                   for receive in (True, False) if _has_pdo(dictionary, receive, number, 0))
    return DriveCapabilities(rpdo1, tpdo1, rpdo2, tpdo2, unused, master_watches(dictionary),
                             missing, frozenset(dictionary.indices))
