"""LiveObjects on its own.

The values an emulated drive computes when read, wired to its parts as the drive wires them and
read through canopen's node.
"""

from __future__ import annotations

import math
import struct

import pytest

from omniball_sim.firmware.device_control import DeviceControl
from omniball_sim.firmware.error_handling import DriveErrors
from omniball_sim.firmware.live_objects import LiveObjects
from omniball_sim.firmware.motor_coupling import MotorCoupling


class Drive:
    """The parts behind the live objects, on booted generic objects."""

    def __init__(self, objects) -> None:
        self.objects = objects
        self.errors = DriveErrors(objects)
        self.control = DeviceControl(objects, fault_reset=self.errors.clear)
        self.coupling = MotorCoupling(objects, 4096, 0.12)
        self.live = LiveObjects(self.control, self.coupling, self.errors)
        objects.boot(keep_application=False, read_live=self.live.read)
        self.control.load_settings()
        self.coupling.load_torque_settings()
        self.control.device.finish_initialisation()


@pytest.fixture
def drive(make_objects):
    return Drive(make_objects())


def test_statusword_succeeds_from_state_and_motion(drive):
    # SWITCH ON DISABLED 0x0040 | remote 0x0200 | speed zero (at standstill) 0x1000.
    assert drive.objects.value(0x6041) == 0x1240
    drive.coupling.set_feedback(0.0, 1.0, 0.0, current_limited=False)   # 652 increments/s
    assert drive.objects.value(0x6041) == 0x0240                        # no longer zero
    assert drive.live.statusword() == 0x0240


def test_motion_objects_succeed_from_the_physics(drive):
    # One revolution and half an increment (the counter floors: a margin for the float).
    angle = 2.0 * math.pi * 4096.5 / 4096
    drive.coupling.set_feedback(angle, -math.pi, 0.03, current_limited=False)
    assert drive.objects.value(0x6064) == 4096
    assert drive.objects.value(0x606C) == -2048       # half a revolution a second, back
    assert drive.objects.value(0x6077) == 250         # 0.03 / 0.12 N·m
    assert drive.objects.encoded(0x6064, 0) == struct.pack('<i', 4096)


def test_mode_display_succeeds_following_the_mode(drive):
    drive.objects.store(0x6060, 0, struct.pack('<b', 3))
    drive.control.on_written(0x6060)
    assert drive.objects.value(0x6061) == 3


def test_error_objects_succeed_from_the_errors(drive):
    drive.errors.report(0x8130)
    assert (drive.objects.value(0x1001), drive.objects.value(0x603F)) == (0x11, 0x8130)
    drive.control.device.raise_fault(0x5000)
    assert drive.objects.value(0x603F) == 0x5000      # the fault being handled


def test_read_succeeds_leaving_stored_objects_to_the_store(drive):
    assert drive.live.read(0x6040, 0, drive.objects.entry(0x6040)) is None
