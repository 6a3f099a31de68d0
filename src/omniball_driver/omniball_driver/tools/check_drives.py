"""check_drives: can the driver run the drives on this bus? A report, nothing enabled.

    check_drives                                   # socketcan can0, nodes 1 and 2, generic
    check_drives --channel can1 --eds epos4.eds    # one EDS or DCF for every drive
    check_drives --eds left.eds right.eds          # one per node id
    check_drives --sim minimal                     # the embedded simulator's minimal drives
    check_drives --offline --eds vendor.eds        # the dictionary alone, no bus

A dictionary is a file, or one shipped with omniball_sim (generic, minimal, vendor); the
generic CiA 402 one is the default, as for driver_node's ``drive_eds``. Node ids are
CANopen's 1..127; the bit rate is in driver_node's ``can_bitrate`` range. Exit status: 0
when every drive can be driven, 1 when one cannot, 2 when the bus or a dictionary cannot be
opened (no such file, a directory, a file that does not parse or holds no object) or an
argument is refused. See :mod:`omniball_driver.tools.compatibility_report` for what is checked.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable

import can
import canopen
from canopen.objectdictionary import ObjectDictionary, eds

from omniball_common.parameter_spec import (CAN_BITRATE, CAN_CHANNEL, CAN_INTERFACE, NODE_IDS,
                                            ParameterSpec)
from omniball_driver.bus.connection import BusSettings, open_bus
from omniball_driver.bus.embedded_simulator import (GENERIC_DICTIONARY, EmbeddedSimulator,
                                                    drive_eds_file, master_dictionary_file)
from omniball_driver.controller.settings import CONTROLLER_PARAMETERS, ControllerSettings
from omniball_driver.drive.dictionary import drive_dictionary
from omniball_driver.drive.link import DriveNode
from omniball_driver.drive.units import DriveUnits
from omniball_driver.errors import DictionaryError, DriverError, SdoFailure
from omniball_driver.tools.compatibility_report import (DriveReport, check_dictionary, check_drive,
                                                        format_report)

MASTER_TIMEOUT = next(spec for spec in CONTROLLER_PARAMETERS if spec.name == 'master_timeout')

EXIT_NOT_DRIVABLE = 1
EXIT_CANNOT_OPEN = 2


def _integer_in(spec: ParameterSpec, what: str) -> Callable[[str], int]:
    """Return an argparse type.

    An integer within the bounds of ``spec`` (driver_node's parameter).
    """
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
        if not spec.minimum <= value <= spec.maximum:
            raise argparse.ArgumentTypeError(
                f'{value} is outside {spec.minimum:.0f}..{spec.maximum:.0f}, {what}')
        return value
    return parse


def _number_in(spec: ParameterSpec) -> Callable[[str], float]:
    """Return an argparse type.

    A finite number within the bounds of ``spec`` (driver_node's parameter), refused with the
    reason the node itself would give.
    """
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        reason = spec.reason_invalid(value)
        if reason:
            raise argparse.ArgumentTypeError(f'{reason} ({spec.name})')
        return value
    return parse


def _arguments(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='check_drives', description=__doc__.splitlines()[0],
        epilog='exit status: 0 every drive can be driven, 1 one cannot, 2 the bus or a '
        'dictionary cannot be opened, or an argument is refused')
    parser.add_argument('--interface', default=CAN_INTERFACE.default,
                        help='python-can interface')
    parser.add_argument('--channel', default=CAN_CHANNEL.default, help='python-can channel')
    # Any rate the driver takes, not only CiA 301's nine: check_drives must not refuse a bus
    # the driver runs on (interfaces offer 33.3 or 83.3 kbit/s too).
    parser.add_argument('--bitrate', type=_integer_in(CAN_BITRATE, "can_bitrate's range"),
                        default=CAN_BITRATE.default, help='bit rate [bit/s]')
    parser.add_argument('--node-ids', type=_integer_in(NODE_IDS, 'the CANopen node ids'),
                        nargs='+', default=list(NODE_IDS.default), metavar='ID')
    parser.add_argument('--eds', nargs='+', default=[GENERIC_DICTIONARY], metavar='EDS',
                        help='the drives\' dictionaries: one for all, or one per node id')
    parser.add_argument('--sim', nargs='+', metavar='EDS',
                        help='check the embedded simulator, its drives on these dictionaries')
    parser.add_argument('--offline', action='store_true',
                        help='check the dictionaries alone, without a bus')
    parser.add_argument('--master-timeout', type=_number_in(MASTER_TIMEOUT),
                        default=ControllerSettings.master_timeout, metavar='S',
                        help='how soon a drive must notice a dead master, as driver_node\'s '
                        'master_timeout')
    parser.add_argument('--no-require-master-watch', dest='require_master_watch',
                        action='store_false', help='as require_master_watch false')
    args = parser.parse_args(argv)
    repeated = sorted({n for n in args.node_ids if args.node_ids.count(n) > 1})
    if repeated:
        parser.error(f'--node-ids: {", ".join(map(str, repeated))} given more than once')
    for name, entries in (('--eds', args.eds), ('--sim', args.sim)):
        if entries is not None and len(entries) not in (1, len(args.node_ids)):
            parser.error(f'{name} takes one dictionary or one per node id')
    return args


def _per_drive(entries: list[str], position: int) -> str:
    return entries[0] if len(entries) == 1 else entries[position]


def _resolved(entry: str, resolve: Callable[[str], str]) -> str:
    """``resolve(entry)``, saying so when the entry is a directory (not 'no such file').

    :raises DictionaryError: for a directory.
    :raises ValueError: as ``resolve`` does, for another name or path that gives no EDS file.
    """
    try:
        return resolve(entry)
    except ValueError as error:
        if os.path.isdir(entry):
            raise DictionaryError(f'drive EDS {entry!r} is a directory, not an EDS or DCF '
                                  'file') from error
        raise


def _master_dictionary(entry: str, node_id: int) -> ObjectDictionary:
    """Return the master's dictionary of one drive from its ``--eds`` entry.

    :raises DictionaryError: for a directory, a file that does not parse, or one without a
        single object (canopen reads an empty file as an empty dictionary).
    :raises ValueError: for a name or path that gives no EDS file.
    """
    dictionary = drive_dictionary(_resolved(entry, master_dictionary_file), node_id)
    if not len(dictionary):
        raise DictionaryError(f'drive EDS {entry!r} holds no object: it is empty, or no EDS '
                              'or DCF')
    return dictionary


def _check_bus(args: argparse.Namespace, bus: can.BusABC,
               dictionaries: list[ObjectDictionary]) -> list[DriveReport]:
    settings = ControllerSettings(DriveUnits(), tuple(args.node_ids),
                                  master_timeout=args.master_timeout)
    link = settings.link_settings()
    network = canopen.Network(bus)
    network.connect()
    reports = []
    try:
        for position, node_id in enumerate(args.node_ids):
            entry = _per_drive(args.eds, position)
            node = DriveNode(node_id, dictionaries[position])
            network.add_node(node)
            node.sdo.RESPONSE_TIMEOUT = link.sdo_timeout
            node.sdo.MAX_RETRIES = link.sdo_tries
            try:
                reports.append(check_drive(node, entry, link.configuration,
                                           args.require_master_watch))
            except SdoFailure as error:
                report = DriveReport(node_id, entry)
                report.problems.append(f'does not answer: {error}')
                reports.append(report)
    finally:
        network.disconnect()
    return reports


def main(argv: list[str] | None = None) -> int:
    args = _arguments(argv)
    # What the configuration warns about is in the report; errors still show.
    logging.basicConfig(level=logging.ERROR, format='%(name)s: %(message)s')
    # The EDS import warns of the file's own faults (a DataType it does not know and reads as
    # DOMAIN, which names the number; no [DeviceInfo]): the user shall see them.
    logging.getLogger(eds.__name__).setLevel(logging.WARNING)
    try:
        # Every dictionary is read before a bus is opened: a bad file costs no bus traffic.
        dictionaries = [_master_dictionary(_per_drive(args.eds, position), node_id)
                        for position, node_id in enumerate(args.node_ids)]
        if args.offline:
            reports = [check_dictionary(dictionary, node_id, _per_drive(args.eds, position),
                                        args.require_master_watch)
                       for position, (node_id, dictionary)
                       in enumerate(zip(args.node_ids, dictionaries))]
        elif args.sim:
            for entry in args.sim:
                _resolved(entry, drive_eds_file)
            simulator = EmbeddedSimulator(args.node_ids, drive_eds=args.sim)
            simulator.start()
            try:
                reports = _check_bus(args, simulator.open_bus(), dictionaries)
            finally:
                simulator.stop()
        else:
            reports = _check_bus(args, open_bus(BusSettings(args.interface, args.channel,
                                                            args.bitrate)), dictionaries)
    except (DriverError, ValueError) as error:
        print(f'check_drives: {error}', file=sys.stderr)
        return EXIT_CANNOT_OPEN
    for report in reports:
        print(format_report(report))
    drivable = sum(report.drivable for report in reports)
    print(f'{drivable} of {len(reports)} drives can be driven')
    return 0 if drivable == len(reports) else EXIT_NOT_DRIVABLE


if __name__ == '__main__':
    sys.exit(main())
