"""The real DriveController against the emulated drives on a python-can virtual bus.

The rig the CAN tests share (test_driver_can.py, test_reliability_stop_paths.py).

Each rig has a fresh in-process virtual channel: the VirtualRobot (two emulated CiA 402
drives) on one bus, the controller on its own bus of the same channel (opened through a
factory the test controls, so it can make the interface vanish), and where a test needs to
see the wire, a recording bus. With 4096 increments per motor turn and gear ratio 4, one
roller radian is 16384/2π = 2607.5946 increments; the roller's rated torque is 4 × 0.12 =
0.48 N·m.
"""

from __future__ import annotations

import math
import threading
import time
import uuid

import can
import pytest
from can.interfaces.virtual import VirtualBus
from support import FrameRecorder, wait_for

from omniball_driver.controller.drive_controller import DriveController
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.controller.status import Feedback, LinkState
from omniball_driver.drive.units import DriveUnits
from omniball_driver.errors import BusUnavailable
from omniball_sim.robot.virtual_robot import VirtualRobot

UNITS = DriveUnits(encoder_increments_per_rev=4096, gear_ratio=4.0, rated_torque=0.12)
INCREMENTS_PER_RADIAN = 16384 / (2 * math.pi)
BOOT_TIMEOUT = 5.0
MOTION_TIMEOUT = 5.0


class TappedBus(VirtualBus):
    """The driver's virtual bus, noting each frame it sends or receives with the time it did.

    The monotonic time: the moment the driver's load meter stamps the frame, give or take the
    one frame each driver thread has between the two.
    """

    def __init__(self, channel: str, seen: list[tuple[float, can.Message]]) -> None:
        super().__init__(channel=channel)
        self._seen = seen

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        super().send(msg, timeout)
        self._seen.append((time.monotonic(), msg))

    def _recv_internal(self, timeout: float | None):
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None:
            self._seen.append((time.monotonic(), msg))
        return msg, filtered


class Rig:
    """Robot, controller and the buses between them on one fresh virtual channel."""

    def __init__(self, name: str, node_ids: tuple[int, int] = (1, 2), record: bool = False,
                 powered_off: tuple[int, ...] = (), tap: bool = False,
                 drive_eds: str = '', units: DriveUnits = UNITS,
                 **settings: object) -> None:
        self.powered_off = powered_off
        # These tests drive the enable requests themselves; start-up enabling has its own.
        settings.setdefault('enable_on_start', False)
        self.channel = f'driver-{name}-{uuid.uuid4().hex[:8]}'
        self.robot_bus = can.Bus(interface='virtual', channel=self.channel)
        self.robot = VirtualRobot(self.robot_bus, (1, 2), drive_eds=drive_eds or ())
        self.reopen_allowed = True
        #: (monotonic time, frame) of every frame the driver's buses sent or received.
        self.tapped: list[tuple[float, can.Message]] | None = [] if tap else None
        self.driver_buses: list[can.BusABC] = []
        self.feedback: list[Feedback] = []
        self.arrived = threading.Event()
        self.recorder = FrameRecorder(self.channel) if record else None
        self.controller = DriveController(
            self.open_bus(), self.open_bus,
            ControllerSettings(units, node_ids=node_ids, can_channel=self.channel, **settings),
            self._on_feedback)

    def open_bus(self) -> can.BusABC:
        if not self.reopen_allowed:
            raise BusUnavailable(f'virtual {self.channel}: interface gone (test)')
        bus = (can.Bus(interface='virtual', channel=self.channel) if self.tapped is None
               else TappedBus(self.channel, self.tapped))
        self.driver_buses.append(bus)
        return bus

    def _on_feedback(self, feedback: Feedback) -> None:
        self.feedback.append(feedback)
        self.arrived.set()

    def start(self) -> None:
        self.robot.start()
        for node_id in self.powered_off:
            self.robot.power_off(node_id)
        self.controller.start()

    def close(self) -> None:
        self.controller.stop()
        self.robot.stop()
        self.robot_bus.shutdown()
        for bus in self.driver_buses:
            bus.shutdown()
        if self.recorder is not None:
            self.recorder.close()

    # -- waits ------------------------------------------------------------------------------
    def wait(self, condition, what: str, timeout: float = MOTION_TIMEOUT) -> None:
        wait_for(condition, timeout, what, self.arrived)

    def drive_status(self, index: int):
        return self.controller.status().drives[index]

    def wait_operational(self, indices=(0, 1)) -> None:
        self.wait(lambda: all(self.drive_status(i).link is LinkState.OPERATIONAL
                              for i in indices), 'drives configured', BOOT_TIMEOUT)

    def enable(self) -> None:
        self.wait_operational()
        accepted, message = self.controller.request_enable(True)
        assert accepted, message
        self.wait(lambda: self.controller.status().enabled, 'both drives enabled')

    def joint(self, index: int):
        joints = self.feedback[-1].joints if self.feedback else ()
        return joints[index] if joints else None

    def speed_near(self, index: int, speed: float, tolerance: float) -> bool:
        joint = self.joint(index)
        return joint is not None and abs(joint.velocity - speed) <= tolerance

    def drive_value(self, node_id: int, index: int, subindex: int = 0):
        with self.robot.locked():
            return self.robot.drive(node_id).value(index, subindex)

    def motor_speed(self, axis: int) -> float:
        """Ground truth: the simulated motor's speed [rad/s at the motor shaft]."""
        with self.robot.locked():
            return self.robot.simulator.motor_state(axis).velocity

    def steady(self, condition, what: str, agree=lambda a, b: True, count: int = 5):
        """Return the joints of the last feedback once ``count`` sets in a row are steady.

        Steady: ``count`` sets in a row delivered from now on, both joints measured, meet
        ``condition`` and ``agree`` with the first of them.
        """
        seen = len(self.feedback)
        found = []

        def met() -> bool:
            last = self.feedback[seen:][-count:]
            if len(last) == count and all(None not in f.joints and condition(f)
                                          and agree(last[0], f) for f in last):
                found.append(last[-1])
            return bool(found)
        self.wait(met, what)
        return found[0].joints

    def run(self, speeds: tuple[float, float], tolerance: float = 0.05) -> None:
        """Command roller speeds and keep them fresh until the feedback shows them."""
        def reached() -> bool:
            self.controller.set_velocity_setpoints(list(speeds))
            return all(self.speed_near(i, s, tolerance) for i, s in enumerate(speeds))
        self.wait(reached, f'roller speeds {speeds}')


@pytest.fixture
def rig(request):
    rigs: list[Rig] = []

    def make(**options) -> Rig:
        made = Rig(request.node.name[:40], **options)
        rigs.append(made)
        made.start()
        return made
    yield make
    for made in rigs:
        made.close()
