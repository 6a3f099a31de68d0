"""MotorCoupling on its own.

SI units at the motor shaft against increments and per mille of 0x6076 in the object dictionary.
"""

from __future__ import annotations

import math
import struct

import pytest

from omniball_sim.firmware.cia402_state_machine import DeviceStateMachine
from omniball_sim.firmware.motor_coupling import MotorCoupling

INCREMENTS_PER_REV = 4096
#: One motor revolution a second: 2π rad/s = 4096 increments/s.
ONE_REV_PER_SECOND = 2.0 * math.pi


def enabled(target_velocity: float) -> DeviceStateMachine:
    """Return an enabled state machine in profile velocity with 0x60FF = ``target_velocity``."""
    device = DeviceStateMachine()
    device.finish_initialisation()
    device.apply_mode(3)
    for controlword in (0x06, 0x07, 0x0F):
        device.apply_controlword(controlword)
    device.target_velocity = target_velocity
    return device


def coupling_for(objects, rated_torque: float = 0.12) -> MotorCoupling:
    coupling = MotorCoupling(objects, INCREMENTS_PER_REV, rated_torque)
    coupling.load_torque_settings()
    return coupling


def test_rated_torque_succeeds_commissioned_where_writable(make_objects):
    generic = make_objects('generic')
    MotorCoupling(generic, INCREMENTS_PER_REV, rated_torque=0.2)
    vendor = make_objects('vendor')
    MotorCoupling(vendor, INCREMENTS_PER_REV, rated_torque=0.2)
    # Defaults are read at each boot: boot again to see the commissioned one.
    for objects in (generic, vendor):
        objects.boot(keep_application=False, read_live=lambda **_: None)
    assert generic.value(0x6076) == 200               # 0.2 N·m in mN·m
    assert vendor.value(0x6076) == 150                # read-only: the EDS value


def test_torque_actual_succeeds_in_per_mille_of_0x6076(make_objects):
    generic, vendor = make_objects('generic'), make_objects('vendor')
    for objects, expected in ((generic, 500),         # 0.06 / 0.12 N·m = 500 ‰
                              (vendor, 400)):         # 0.06 / 0.15 N·m = 400 ‰
        coupling = coupling_for(objects)
        coupling.set_feedback(0.0, 0.0, 0.06, current_limited=False)
        assert coupling.torque_actual(objects.entry(0x6077)) == expected


def test_torque_actual_succeeds_saturating_to_its_type(make_objects):
    objects = make_objects()
    coupling = coupling_for(objects)
    coupling.set_feedback(0.0, 0.0, -10.0, current_limited=True)
    # -10 / 0.12 N·m = -83333 ‰, beyond INTEGER16: the symmetric limit -32767.
    assert coupling.torque_actual(objects.entry(0x6077)) == -32767


def test_rated_torque_write_succeeds_changing_the_base(make_objects):
    objects = make_objects()
    coupling = coupling_for(objects)
    objects.store(0x6076, 0, struct.pack('<I', 240))
    coupling.on_written(0x6076)
    coupling.set_feedback(0.0, 0.0, 0.06, current_limited=False)
    assert coupling.torque_actual(objects.entry(0x6077)) == 250   # 0.06 / 0.24 N·m


def test_velocity_succeeds_in_increments_both_ways(make_objects):
    objects = make_objects()
    coupling = coupling_for(objects)
    coupling.set_feedback(0.0, ONE_REV_PER_SECOND, 0.0, current_limited=False)
    assert coupling.velocity_actual(objects.entry(0x606C)) == 4096
    powered, demand, _ = coupling.power_stage(enabled(target_velocity=-2048.0), 0.001)
    assert powered and demand == pytest.approx(-ONE_REV_PER_SECOND / 2)


def test_feedforward_succeeds_only_while_enabled(make_objects):
    objects = make_objects()
    coupling = coupling_for(objects)
    objects.store(0x60B2, 0, struct.pack('<h', 250))
    coupling.on_written(0x60B2)
    device = enabled(target_velocity=0.0)
    assert coupling.power_stage(device, 0.001)[2] == pytest.approx(0.03)   # 250 ‰ × 0.12
    device.quick_stop()
    assert coupling.power_stage(device, 0.001)[2] == 0.0


def test_feedforward_fails_without_0x60b2(make_objects):
    coupling = coupling_for(make_objects('minimal'))
    assert coupling.power_stage(enabled(target_velocity=0.0), 0.001)[2] == 0.0


def angle_of(increments: float) -> float:
    """Return the shaft angle [rad] of ``increments``.

    The tests add half an increment to each count, since the counter floors a float.
    """
    return increments * 2.0 * math.pi / INCREMENTS_PER_REV


def test_preset_position_succeeds_from_the_present_angle(make_objects):
    coupling = coupling_for(make_objects())
    coupling.set_feedback(angle_of(4096.5), 0.0, 0.0, current_limited=False)
    coupling.preset_position(2 ** 31 - 1)
    assert coupling.position_actual() == 2 ** 31 - 1
    # A quarter revolution on: 1024 increments past the top wrap to -2**31 + 1023.
    coupling.set_feedback(angle_of(5120.5), 0.0, 0.0, current_limited=False)
    assert coupling.position_actual() == -2 ** 31 + 1023
