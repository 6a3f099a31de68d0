"""Stand-ins for what the drive controller's collaborators talk to, and a table to test on.

The collaborators' boundaries are a DriveLink per drive (NMT, SDO configuration, PDO
transmit) and the canopen network (SYNC, the master heartbeat, reconnection). The fakes
here note each call, in one journal shared by all of them, so a test can read the order
frames would have gone out in. Nothing here opens a bus or starts a thread.

Units throughout: 4096 increments per motor turn and gear ratio 4, so one roller radian is
16384 / 2π = 2607.5946 increments; the roller's rated torque is 4 × 0.12 = 0.48 N·m.
"""

from __future__ import annotations

import dataclasses
import math

from omniball_common.cia402 import State, statusword_for
from omniball_driver.controller.drive_table import DriveRecord, DriveTable
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.stop_policy import StopPolicy
from omniball_driver.drive.capabilities import MasterWatch, capabilities
from omniball_driver.drive.configuration import DriveSetup
from omniball_driver.drive.dictionary import drive_dictionary
from omniball_driver.drive.units import DriveUnits

UNITS = DriveUnits(encoder_increments_per_rev=4096, gear_ratio=4.0, rated_torque=0.12)
INCREMENTS_PER_RADIAN = 16384 / (2 * math.pi)
#: The generic CiA 402 drive's PDOs: TPDO1 statusword + 0x606C, TPDO2 0x6064 + 0x6077,
#: RPDO1 controlword + 0x60FF, RPDO2 0x60B2.
GENERIC = capabilities(drive_dictionary('', 1))


def settings(**changes: object) -> ControllerSettings:
    """Return the controller's defaults (100 Hz, heartbeat timeout 0.35 s, …) with ``changes``."""
    return ControllerSettings(**{'units': UNITS, **changes})


def drive_setup(**changes: object) -> DriveSetup:
    """Return what configuring the generic drive sets up, with ``changes``."""
    setup = DriveSetup(rpdo1=GENERIC.rpdo1, tpdo1=GENERIC.tpdo1, rpdo2=GENERIC.rpdo2,
                       tpdo2=GENERIC.tpdo2, rated_torque_mnm=120,
                       master_watch=MasterWatch.HEARTBEAT, guard_time=0.0, heartbeat=True,
                       features={'master watch': MasterWatch.HEARTBEAT.value}, warnings=(),
                       degraded=())
    return dataclasses.replace(setup, **changes)


class FakeLink:
    """A DriveLink stand-in: notes each call in ``journal``.

    :param configured: what :meth:`configure` returns, or the exception it raises.
    :param transmit_error: raised by :meth:`transmit` (a bus that refuses frames).
    """

    def __init__(self, node_id: int, journal: list[tuple]) -> None:
        self.node_id = node_id
        self.journal = journal
        self.configured: DriveSetup | Exception = drive_setup()
        self.transmit_error: Exception | None = None
        #: Suspended with stop frames still to go out (a lost drive).
        self.stopping = False

    def reset_communication(self) -> None:
        self.journal.append(('reset communication', self.node_id))

    def configure(self) -> DriveSetup:
        self.journal.append(('configure', self.node_id))
        if isinstance(self.configured, Exception):
            raise self.configured
        return self.configured

    def start(self) -> None:
        self.journal.append(('start', self.node_id))

    def suspend(self, stopping: bool = False) -> None:
        self.journal.append(('suspend', self.node_id) + (('stopping',) if stopping else ()))
        self.stopping = stopping

    def enter_pre_operational(self) -> None:
        self.journal.append(('pre-operational', self.node_id))

    def transmit(self, velocity: tuple[int, int] | None, torque_offset: int | None) -> bool:
        if self.transmit_error is not None:
            raise self.transmit_error
        self.journal.append(('RPDO', self.node_id, velocity, torque_offset))
        return True

    def transmit_stop(self) -> bool:
        if not self.stopping:
            return False
        self.journal.append(('stop', self.node_id))
        return True

    def send_guard_request(self) -> bool:
        self.journal.append(('guard request', self.node_id))
        return True


class FakeSync:
    """canopen's SYNC producer: notes each SYNC, or raises ``error``."""

    def __init__(self, journal: list[tuple]) -> None:
        self.journal = journal
        self.error: Exception | None = None

    def transmit(self) -> None:
        if self.error is not None:
            raise self.error
        self.journal.append(('SYNC',))


class FakeNetwork:
    """The part of canopen's Network the control loop and the supervisor use."""

    def __init__(self, journal: list[tuple]) -> None:
        self.journal = journal
        self.sync = FakeSync(journal)

    def send_message(self, can_id: int, data: bytes) -> None:
        self.journal.append(('frame', can_id, bytes(data)))

    def disconnect(self) -> None:
        self.journal.append(('disconnect',))

    def reconnect(self, bus: object) -> None:
        self.journal.append(('reconnect', bus))


def drive_table(journal: list[tuple], controller_settings: ControllerSettings,
                node_ids: tuple[int, ...] = (1, 2)) -> DriveTable:
    """Return a table of drives on fake links, none configured yet, the bus connected."""
    table = DriveTable()
    for node_id in node_ids:
        table.add(DriveRecord(FakeLink(node_id, journal), controller_settings))
    table.connected = True
    return table


def make_operational(drive: DriveRecord, now: float, state: State | None = None,
                     setup: DriveSetup | None = None) -> None:
    """Make the drive configured at ``now`` (with ``setup``), and reporting ``state`` if given."""
    drive.take_setup(setup or drive_setup(), now)
    if state is not None:
        drive.statusword = statusword_for(state)


class PolicyRig:
    """What every controller part under test is built on.

    The settings (defaults with ``changes``), a journal of what the fake links did, two drives
    in one table, and the stop policy over them.
    """

    def __init__(self, **changes: object) -> None:
        self.settings = settings(**changes)
        self.journal: list[tuple] = []
        self.table = drive_table(self.journal, self.settings)
        self.policy = StopPolicy(self.table, self.settings)
        self.first, self.second = self.table.drives
