"""Will this drive run? The compatibility report of ``check_drives``.

Three levels, each adding to the one before:

- the dictionary alone (``--offline``): which required objects it has, which optional ones,
  and what is lost without each; and whether each has a data type the driver can use;
- the drive by SDO: its identity (0x1000, 0x1018), and for every object the driver uses,
  whether the drive has it and how long it says it is (a drive whose answer is longer or
  shorter than its dictionary says needs its own EDS);
- a trial configuration, exactly as the driver would make it, leaving the drive
  PRE-OPERATIONAL and disabled; its communication is then reset to its power-on values.
  Nothing is enabled, nothing moves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from canopen import RemoteNode
from canopen.objectdictionary import ObjectDictionary, ODVariable, datatypes
from canopen.objectdictionary.datatypes import (DOMAIN, INTEGER8, INTEGER16, INTEGER32,
                                                UNSIGNED8, UNSIGNED16, UNSIGNED32)
from canopen.sdo.exceptions import SdoAbortedError

from omniball_common import cia301, cia402
from omniball_driver.drive.capabilities import (REQUIRED_OBJECTS, MasterWatch, capabilities,
                                                master_watches)
from omniball_driver.drive.configuration import ConfigurationSettings, DriveConfiguration
from omniball_driver.drive.dictionary import CIA402_PROFILE, IDENTITY_FIELDS
from omniball_driver.errors import DriverError, IncompatibleDrive
from omniball_driver.fault_codes import describe_sdo_abort

#: Optional objects: what the driver does with each, and what is lost without it.
OPTIONAL_OBJECTS = {
    cia402.TORQUE_OFFSET: ('torque offset', 'feedforward torque',
                           'no feedforward (dynamics_node\'s torques are still published)'),
    cia402.POSITION_ACTUAL: ('position actual', 'roller angles for odometry',
                             'odometry integrates velocity actual 0x606C'),
    cia402.TORQUE_ACTUAL: ('torque actual', 'effort in joint_states', 'effort is NaN'),
    cia402.RATED_TORQUE: ('motor rated torque', 'the unit of every torque per mille',
                          'the rated_torque parameter is the unit'),
    cia301.CONSUMER_HEARTBEAT_TIME: ('consumer heartbeat time', 'watching the master',
                                     'life guarding watches the master, if the drive has it'),
    cia301.GUARD_TIME: ('guard time', 'life guarding', 'no life guarding'),
    cia301.LIFE_TIME_FACTOR: ('life time factor', 'life guarding', 'no life guarding'),
    cia301.PRODUCER_HEARTBEAT_TIME: ('producer heartbeat time', 'noticing a lost drive',
                                     'its guard responses or TPDOs show it is there'),
    cia402.ABORT_CONNECTION_OPTION: ('abort connection option', 'quick stop on a lost '
                                     'master', 'the drive reacts in its own way'),
}
#: The data types the driver can use for each single-valued object it checks: CiA 402's
#: (CiA 301's for 0x100C, 0x100D and 0x1017). canopen packs every PDO and SDO value by the
#: dictionary's type, so a negative velocity in an UNSIGNED32 0x60FF cannot be sent, and a
#: type it does not know (its EDS import reads it as DOMAIN, 8 bits long) cannot be packed at
#: all. 0x60B2 and 0x6077 are INTEGER16 in CiA 402 and INTEGER32 on some drives; the driver
#: maps either. (0x1016 is an array, its entries are not checked.)
USABLE_TYPES = {
    cia402.CONTROLWORD: (UNSIGNED16,),
    cia402.STATUSWORD: (UNSIGNED16,),
    cia402.MODES_OF_OPERATION: (INTEGER8,),
    cia402.MODES_OF_OPERATION_DISPLAY: (INTEGER8,),
    cia402.TARGET_VELOCITY: (INTEGER32,),
    cia402.VELOCITY_ACTUAL: (INTEGER32,),
    cia402.TORQUE_OFFSET: (INTEGER16, INTEGER32),
    cia402.POSITION_ACTUAL: (INTEGER32,),
    cia402.TORQUE_ACTUAL: (INTEGER16, INTEGER32),
    cia402.RATED_TORQUE: (UNSIGNED32,),
    cia301.GUARD_TIME: (UNSIGNED16,),
    cia301.LIFE_TIME_FACTOR: (UNSIGNED8,),
    cia301.PRODUCER_HEARTBEAT_TIME: (UNSIGNED16,),
    cia402.ABORT_CONNECTION_OPTION: (INTEGER16,),
}
#: CiA 301's name of each data type canopen knows (0x0004 → INTEGER32).
_TYPE_NAMES = {value: name for name, value in vars(datatypes).items()
               if name.isupper() and isinstance(value, int)}


@dataclass
class ObjectCheck:
    """One object: what the dictionary says and what the drive answered (if asked)."""

    index: int
    name: str
    required: bool
    in_dictionary: bool
    #: None when absent, not a single value, or of a type canopen knows no length for.
    bits: int | None
    #: 'ok', 'absent', 'read-only', '<n> bits on the drive', an abort, or '' if not asked.
    drive: str = ''
    #: Why the dictionary's data type is not one the driver can use; '' when it is.
    type_problem: str = ''


@dataclass
class DriveReport:
    """Everything ``check_drives`` found out about one drive."""

    node_id: int
    dictionary: str
    identity: dict[str, str] = field(default_factory=dict)
    objects: list[ObjectCheck] = field(default_factory=list)
    #: feature → what replaces it, as far as the dictionary tells.
    lost: dict[str, str] = field(default_factory=dict)
    #: feature → how it works, from the trial configuration.
    features: dict[str, str] = field(default_factory=dict)
    master_watch: str = ''
    problems: list[str] = field(default_factory=list)

    @property
    def drivable(self) -> bool:
        return not self.problems


def _bits(dictionary: ObjectDictionary, index: int) -> int | None:
    entry = dictionary.get(index)
    # canopen's length of a type it cannot pack is a guess (8 bits): not shown as a length.
    if not isinstance(entry, ODVariable) or entry.data_type not in ODVariable.STRUCT_TYPES:
        return None
    return len(entry)


def _type_problem(dictionary: ObjectDictionary, index: int) -> str:
    """Why the dictionary's data type of ``index`` is not one the driver can use.

    '' when it is, or when the object is absent or not a single value (``capabilities`` says
    so).
    """
    entry = dictionary.get(index)
    usable = USABLE_TYPES.get(index)
    if usable is None or not isinstance(entry, ODVariable) or entry.data_type in usable:
        return ''
    given = _TYPE_NAMES.get(entry.data_type,
                            f'0x{entry.data_type:04X}, which is no CiA 301 data type')
    if entry.data_type == DOMAIN:
        # canopen's EDS import turns a DataType above 0x1B that it cannot resolve into DOMAIN.
        given += ' (or one canopen does not know)'
    needed = ' or '.join(_TYPE_NAMES[data_type] for data_type in usable)
    return f'data type {given}; the driver needs {needed}'


def check_dictionary(dictionary: ObjectDictionary, node_id: int, source: str,
                     require_master_watch: bool = True) -> DriveReport:
    """Return what the dictionary alone promises.

    An object of a type the driver cannot use is a problem, required or not: the driver would
    map or write it with that type.
    """
    report = DriveReport(node_id, source)
    named = [(index, name, True) for index, name in REQUIRED_OBJECTS.items()] + \
        [(index, name, False) for index, (name, _, _) in OPTIONAL_OBJECTS.items()]
    for index, name, required in named:
        check = ObjectCheck(index, name, required, index in dictionary, _bits(dictionary, index),
                            type_problem=_type_problem(dictionary, index))
        report.objects.append(check)
        if check.type_problem:
            report.problems.append(f'0x{index:04X} {name}: {check.type_problem}')
    watches = master_watches(dictionary)
    try:
        report.lost = dict(capabilities(dictionary).missing)
    except IncompatibleDrive as error:
        report.problems.append(str(error))
    device_type = dictionary.get(cia301.DEVICE_TYPE)
    default = getattr(device_type, 'default', None)
    if isinstance(default, int) and default & 0xFFFF != CIA402_PROFILE:
        report.lost['device type'] = (f'0x{default:08X} names no CiA {CIA402_PROFILE} drive; '
                                      'the driver goes by its CiA 402 objects')
    report.master_watch = watches[0].value if watches else MasterWatch.NONE.value
    if not watches and require_master_watch:
        report.problems.append('no way to notice a dead master (neither 0x1016 nor '
                               '0x100C/0x100D): not enabled unless require_master_watch '
                               'is false')
    return report


def check_drive(node: RemoteNode, source: str, settings: ConfigurationSettings,
                require_master_watch: bool = True) -> DriveReport:
    """Check the dictionary, then the drive by SDO, then a trial configuration (no enabling).

    :raises SdoFailure: when the drive does not answer at all.
    """
    dictionary = node.object_dictionary
    report = check_dictionary(dictionary, node.id, source, require_master_watch)
    report.identity = _identity(node)
    for check in report.objects:
        check.drive = _probe(node, check)
        if check.required and check.drive not in ('ok', 'read-only'):
            report.problems.append(f'0x{check.index:04X} {check.name}: {check.drive}')
    if report.problems:
        return report
    try:
        setup = DriveConfiguration(node, capabilities(dictionary), settings).run()
    except (IncompatibleDrive, DriverError) as error:
        report.problems.append(f'configuration: {error}')
        return report
    finally:
        node.nmt.state = 'RESET COMMUNICATION'   # back to its power-on communication
    report.features = dict(setup.features)
    report.master_watch = setup.features.get('master watch', '')
    if setup.master_watch is MasterWatch.NONE and require_master_watch:
        report.problems.append(f'master watch: {report.master_watch}: not enabled unless '
                               'require_master_watch is false')
    return report


def _identity(node: RemoteNode) -> dict[str, str]:
    identity = {'device type': _hex(node, cia301.DEVICE_TYPE, 0)}
    for subindex, name in enumerate(IDENTITY_FIELDS, start=1):
        identity[name] = _hex(node, cia301.IDENTITY, subindex)
    return identity


def _hex(node: RemoteNode, index: int, subindex: int) -> str:
    try:
        data = node.sdo.upload(index, subindex)
    except SdoAbortedError as error:
        return describe_sdo_abort(error.code)
    return f'0x{int.from_bytes(data[:4], "little"):08X}'


def _probe(node: RemoteNode, check: ObjectCheck) -> str:
    """Read the object (sub-index 0) raw, to see whether the drive has it and its size."""
    try:
        with node.sdo.open(check.index, 0, buffering=0) as stream:
            size = stream.size
            data = stream.read()
    except SdoAbortedError as error:
        if error.code in cia301.SDO_ABSENT_OBJECT_ABORTS:
            return 'absent'
        if error.code == cia301.SDO_ABORT_WRITE_ONLY:   # it exists
            return 'ok'
        return describe_sdo_abort(error.code)
    # Records answer with their number of entries; only single values have a length.
    if check.bits is not None:
        answered = 8 * (size if size is not None else len(data))
        if answered != check.bits:
            return f'{answered} bits on the drive, {check.bits} in the dictionary'
    return 'ok'


def format_report(report: DriveReport) -> str:
    """Return the report as the console shows it."""
    lines = [f'node 0x{report.node_id:02X}, dictionary: {report.dictionary}']
    if report.identity:
        lines.append('  identity: ' + ', '.join(f'{key} {value}'
                                                for key, value in report.identity.items()))
    for required in (True, False):
        lines.append('  required for motion:' if required else '  optional:')
        for check in (c for c in report.objects if c.required == required):
            where = ('in the dictionary' + (f' ({check.bits} bits)' if check.bits else '')
                     + (f', {check.type_problem}' if check.type_problem else '')
                     if check.in_dictionary else 'not in the dictionary')
            drive = f'; drive: {check.drive}' if check.drive else ''
            lost = '' if required or check.in_dictionary and check.drive in ('', 'ok') \
                else f' → {OPTIONAL_OBJECTS[check.index][2]}'
            lines.append(f'    0x{check.index:04X} {check.name}: {where}{drive}{lost}')
    if report.features:
        lines.append('  as the driver configured it (then reset):')
        lines += [f'    {feature}: {how}' for feature, how in report.features.items()]
    else:
        lines += [f'  lost: {feature}: {how}' for feature, how in report.lost.items()]
        lines.append(f'  master watch: {report.master_watch or "unknown"}')
    verdict = 'can be driven' if report.drivable else 'CANNOT BE DRIVEN: ' + '; '.join(
        report.problems)
    lines.append(f'  verdict: {verdict}')
    return '\n'.join(lines)
