"""The emulated robot on an in-process virtual CAN channel: the driver's fallback bus.

python-can's ``virtual`` interface connects every bus opened on one channel name within one
process; the emulated drives (``omniball_sim.robot.virtual_robot``) sit on one such bus and the
driver opens its own on the same channel, exactly as it would open SocketCAN. Each instance
takes a channel name of its own, so several drivers in one process never hear each other.

The one module of the driver's library that imports the simulator: it also resolves the
names of the drive dictionaries the simulator ships, which a ``drive_eds`` entry may give for
real drives too.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from typing import Sequence

import can

from omniball_sim.firmware.eds_files import GENERIC, resolve_drive_eds
from omniball_sim.physics.floor_features import FloorLayout
from omniball_sim.physics.simulator_records import GroundTruth, SimulatorConfig
from omniball_sim.robot.virtual_robot import VirtualRobot

_instances = itertools.count(1)
#: The ``drive_eds`` entry of the generic dictionary.
GENERIC_DICTIONARY = GENERIC
__all__ = ['GENERIC_DICTIONARY', 'EmbeddedSimulator', 'GroundTruth', 'Simulation',
           'drive_eds_file', 'master_dictionary_file']


def drive_eds_file(entry: str) -> str:
    """Return a ``drive_eds`` entry as an EDS file: a shipped dictionary's, or the path given.

    :raises ValueError: for a name that is neither (omniball_sim's DriveEdsError).
    """
    return resolve_drive_eds(entry)


def master_dictionary_file(entry: str) -> str:
    """Return a ``drive_eds`` entry as the master's dictionary file.

    '' for the generic one, which the driver builds in code (the emulated drives load its EDS
    form).
    """
    return '' if entry == GENERIC else resolve_drive_eds(entry)


class EmbeddedSimulator:
    """Two emulated drives and their physics on a private virtual channel.

    :param node_ids: the drives' node ids, in joint order.
    :param config: drive train and physics of the simulator.
    :param drive_eds: the emulated drives' EDS files: one for all, or one per node id.
    """

    def __init__(self, node_ids: Sequence[int], config: SimulatorConfig | None = None,
                 drive_eds: Sequence[str] = ()) -> None:
        self.channel = f'omniball-sim-{os.getpid()}-{next(_instances)}'
        self._bus = can.Bus(interface='virtual', channel=self.channel,
                            receive_own_messages=False)
        self.robot = VirtualRobot(self._bus, tuple(node_ids), config=config,
                                  drive_eds=tuple(drive_eds_file(e) for e in drive_eds))
        self._stopped = False

    def start(self) -> None:
        """Power the drives up (they send their boot-up frames)."""
        self.robot.start()

    def open_bus(self) -> can.BusABC:
        """Return a bus on the simulator's channel, for the driver (opened anew on reconnect)."""
        return can.Bus(interface='virtual', channel=self.channel, receive_own_messages=False)

    def stop(self) -> None:
        """Stop the emulated robot and close its bus; idempotent."""
        if self._stopped:
            return
        self._stopped = True
        self.robot.stop()
        self._bus.shutdown()


@dataclass(frozen=True)
class Simulation:
    """An embedded simulator to make elsewhere: in the control process (``control_process``).

    :param node_ids: the drives' node ids, in joint order.
    :param config: drive train and physics.
    :param drive_eds: the emulated drives' EDS entries.
    :param floor: the obstacle and the low-friction patch.
    """

    node_ids: tuple[int, ...]
    config: SimulatorConfig
    drive_eds: tuple[str, ...]
    floor: FloorLayout

    def make(self) -> EmbeddedSimulator:
        """Return the simulator, its floor laid, its drives not yet powered up."""
        simulator = EmbeddedSimulator(self.node_ids, self.config, self.drive_eds)
        simulator.robot.set_floor(self.floor)
        return simulator
