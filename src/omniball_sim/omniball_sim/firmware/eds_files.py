"""The electronic data sheets (EDS) of the emulated drives.

Which ship, how a ``drive_eds`` value names them, and what the emulator reads from one beyond
canopen's import.

Three dictionaries ship as package data, written for this project (no vendor's file):

=========  ============================  ==================================================
name       file                          what drive it describes
=========  ============================  ==================================================
generic    omniball_drive.eds            every object DESIGN §4 uses, PDOs 1-4 (3, 4 off)
minimal    omniball_drive_minimal.eds    an older drive: no 0x60B2, 0x6077, 0x1016, 0x6007,
                                         0x1017; node and life guarding (0x100C, 0x100D)
vendor     omniball_drive_vendor.eds     vendor deviations: 0x60B2 INTEGER32, 0x6076
                                         read-only 150 mN·m, no PDOs 3 and 4, TPDO COB-IDs
                                         with bit 30 (no RTR) fixed, RPDO1 deadline
                                         0x1400:05 0 (not used) at power-on
=========  ============================  ==================================================

A ``drive_eds`` value (sim_node's parameter, VirtualRobot's argument) is a list: empty, every
drive is generic; one entry, every drive has it; otherwise one entry per node id. Each entry
is a shipped name or a path.

Firmware behaviour that no EDS keyword describes is given in a section of the emulator's
own, ``[OmniballEmulation]``, which canopen's import (and any other tool) ignores:

- ``ReadOnlyRpdoCobIdBits``, ``ReadOnlyTpdoCobIdBits``: bits of the RPDO / TPDO COB-IDs
  (sub-index 1 of 0x1400-0x1403 / 0x1800-0x1803) the firmware keeps at their default; a
  write that changes one is aborted (:mod:`omniball_sim.firmware.sdo_rules`).
"""

from __future__ import annotations

import configparser
import os
from dataclasses import dataclass
from importlib import resources
from typing import Sequence

import canopen
from canopen.objectdictionary import ObjectDictionary, ObjectDictionaryError, ODVariable

from omniball_common import cia301, cia402

#: Shipped dictionaries by short name.
SHIPPED_DICTIONARIES = {
    'generic': 'omniball_drive.eds',
    'minimal': 'omniball_drive_minimal.eds',
    'vendor': 'omniball_drive_vendor.eds',
}
GENERIC = 'generic'
EMULATION_SECTION = 'OmniballEmulation'

#: Objects without which the emulated drive cannot run profile velocity: the DESIGN §4
#: objects required for motion, and the stop settings its state machine ramps with.
REQUIRED_OBJECTS = (cia402.CONTROLWORD, cia402.STATUSWORD, cia402.MODES_OF_OPERATION,
                    cia402.MODES_OF_OPERATION_DISPLAY, cia402.TARGET_VELOCITY,
                    cia402.VELOCITY_ACTUAL, cia402.QUICK_STOP_OPTION,
                    cia402.PROFILE_DECELERATION, cia402.QUICK_STOP_DECELERATION)


class DriveEdsError(ValueError):
    """A ``drive_eds`` value that names no usable dictionary (the message says why)."""


@dataclass(frozen=True)
class EmulationQuirks:
    """What ``[OmniballEmulation]`` says about the firmware (all off when absent)."""

    read_only_rpdo_cob_id_bits: int = 0
    read_only_tpdo_cob_id_bits: int = 0


_QUIRK_KEYS = {'ReadOnlyRpdoCobIdBits': 'read_only_rpdo_cob_id_bits',
               'ReadOnlyTpdoCobIdBits': 'read_only_tpdo_cob_id_bits'}


@dataclass(frozen=True)
class DriveDictionary:
    """A drive's object dictionary as canopen imported it, and the emulator's section."""

    path: str
    od: ObjectDictionary
    quirks: EmulationQuirks


def eds_path(name: str = GENERIC) -> str:
    """Absolute path of a shipped EDS (usable by canopen's LocalNode and RemoteNode)."""
    try:
        file_name = SHIPPED_DICTIONARIES[name]
    except KeyError:
        raise DriveEdsError(f'no shipped drive dictionary {name!r}; have '
                            f'{", ".join(SHIPPED_DICTIONARIES)}') from None
    return str(resources.files('omniball_sim').joinpath('data', file_name))


def resolve_drive_eds(entry: str | os.PathLike) -> str:
    """Return the EDS path of one ``drive_eds`` entry: a shipped name or the path of a file."""
    text = os.fspath(entry)
    if text in SHIPPED_DICTIONARIES:
        return eds_path(text)
    if os.sep not in text and '.' not in text:
        # Neither a file name nor a path: a misspelt shipped name.
        raise DriveEdsError(f'{text!r} is no shipped drive dictionary (have '
                            f'{", ".join(SHIPPED_DICTIONARIES)}) nor an EDS path')
    if not os.path.isfile(text):
        raise DriveEdsError(f'drive EDS {text!r}: no such file')
    return os.path.abspath(text)


def eds_paths_for(drive_eds: str | os.PathLike | Sequence[str | os.PathLike],
                  node_count: int) -> tuple[str, ...]:
    """One EDS path per drive from a ``drive_eds`` value (see the module docstring)."""
    entries = [drive_eds] if isinstance(drive_eds, (str, os.PathLike)) else list(drive_eds)
    if not entries:
        entries = [GENERIC]
    if len(entries) == 1:
        entries = entries * node_count
    if len(entries) != node_count:
        raise DriveEdsError(f'{len(entries)} entries for {node_count} drives: give none, one '
                            f'for all, or one per node id')
    return tuple(resolve_drive_eds(entry) for entry in entries)


def load_drive_dictionary(path: str, node_id: int) -> DriveDictionary:
    """Import ``path`` for node ``node_id`` and check that the emulator can run it.

    :raises DriveEdsError: the file does not parse, lacks a required object or has a bad
        ``[OmniballEmulation]`` section.
    """
    try:
        od = canopen.import_od(path, node_id)
    except (OSError, configparser.Error, ObjectDictionaryError, KeyError,
            ValueError) as error:
        raise DriveEdsError(f'drive EDS {path}: cannot import it '
                            f'({type(error).__name__}: {error})') from error
    missing = [f'0x{index:04X}' for index in REQUIRED_OBJECTS if index not in od]
    if missing:
        raise DriveEdsError(f'drive EDS {path}: the emulated drive needs '
                            f'{", ".join(missing)}, which it lacks')
    problem = _pdo_record_problem(od)
    if problem:
        raise DriveEdsError(f'drive EDS {path}: {problem}')
    return DriveDictionary(path, od, _emulation_quirks(path))


def _pdo_record_problem(od: ObjectDictionary) -> str | None:
    """Return what in the PDO records present keeps the drive from reading them, if anything."""
    for communication, mapping in zip(cia301.RPDO_COMMUNICATION + cia301.TPDO_COMMUNICATION,
                                      cia301.RPDO_MAPPING + cia301.TPDO_MAPPING):
        if communication not in od or mapping not in od:
            continue
        if isinstance(od[communication], ODVariable) or isinstance(od[mapping], ODVariable):
            return f'0x{communication:04X} and 0x{mapping:04X} must be records'
        if not (1 in od[communication] and 2 in od[communication]):
            return f'0x{communication:04X} lacks its COB-ID (1) or transmission type (2)'
        entries = od[mapping][0].default if 0 in od[mapping] else None
        if entries is None or any(sub not in od[mapping] for sub in range(1, entries + 1)):
            return f'0x{mapping:04X}: sub-index 0 does not count defined entries'
    return None


def _emulation_quirks(path: str) -> EmulationQuirks:
    # Parsed as canopen parses the file, so that both read the same text.
    eds = configparser.RawConfigParser(inline_comment_prefixes=(';',))
    eds.optionxform = str
    eds.read(path)
    if not eds.has_section(EMULATION_SECTION):
        return EmulationQuirks()
    values = {}
    for key, text in eds.items(EMULATION_SECTION):
        if key not in _QUIRK_KEYS:
            raise DriveEdsError(f'drive EDS {path}: [{EMULATION_SECTION}] has no key {key!r} '
                                f'(known: {", ".join(_QUIRK_KEYS)})')
        try:
            values[_QUIRK_KEYS[key]] = int(text, 0)
        except ValueError:
            raise DriveEdsError(f'drive EDS {path}: [{EMULATION_SECTION}] {key}={text!r} is '
                                f'not an integer') from None
    return EmulationQuirks(**values)
