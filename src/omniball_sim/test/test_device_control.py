"""DeviceControl on its own.

The CiA 402 state machine fed from 0x6040, 0x60FF, 0x6060 and the stop settings as they are
stored.
"""

from __future__ import annotations

import struct

import pytest

from omniball_common.cia402 import State
from omniball_sim.firmware.cia402_state_machine import QuickStopOption
from omniball_sim.firmware.device_control import DeviceControl


@pytest.fixture
def objects(make_objects):
    return make_objects()


@pytest.fixture
def resets():
    """Error codes whose fault a controlword reset."""
    return []


@pytest.fixture
def control(objects, resets):
    control = DeviceControl(objects, fault_reset=resets.append)
    control.load_settings()
    control.device.finish_initialisation()
    return control


def write(objects, control, index, fmt, value):
    """Store a value as an SDO download or RPDO would, then act on it."""
    objects.store(index, 0, struct.pack('<' + fmt, value))
    control.on_written(index)


def test_controlword_succeeds_through_the_enable_sequence(objects, control):
    states = []
    for controlword in (0x06, 0x07, 0x0F):
        write(objects, control, 0x6040, 'H', controlword)
        states.append(control.device.state)
    assert states == [State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED]


def test_fault_reset_succeeds_clearing_the_fault_code(objects, control, resets):
    control.device.raise_fault(0x5000)
    write(objects, control, 0x6040, 'H', 0x80)        # bit 7 rises: fault reset
    assert control.device.state is State.SWITCH_ON_DISABLED and resets == [0x5000]


def test_fault_reset_fails_while_the_fault_is_present(objects, control, resets):
    control.device.raise_fault(0x5000, present=True)
    write(objects, control, 0x6040, 'H', 0x80)
    assert control.device.state is State.FAULT and resets == []


def test_target_velocity_and_mode_succeed_at_once(objects, control):
    write(objects, control, 0x60FF, 'i', -4096)
    write(objects, control, 0x6060, 'b', 3)
    assert control.device.target_velocity == -4096.0
    assert control.device.mode_display == 3           # no mode-change delay


def test_stop_settings_succeed_from_the_eds_then_from_each_write(objects, control):
    device = control.device
    # EDS defaults: 0x605A = 2, 0x6084 = 100000, 0x6085 = 200000.
    assert device.quick_stop_option is QuickStopOption.QUICK_STOP_RAMP
    assert (device.profile_deceleration, device.quick_stop_deceleration) == (100000, 200000)
    write(objects, control, 0x605A, 'h', 6)
    write(objects, control, 0x6084, 'I', 5000)
    assert device.quick_stop_option is QuickStopOption.QUICK_STOP_RAMP_STAY
    assert device.profile_deceleration == 5000.0


def test_on_written_succeeds_ignoring_other_objects(objects, control):
    objects.store(0x6085, 0, struct.pack('<I', 1))
    control.on_written(0x1017)                        # not a CiA 402 object: no reload …
    assert control.device.quick_stop_deceleration == 200000.0
    control.on_written(0x6085)                        # … until the stop setting's own
    assert control.device.quick_stop_deceleration == 1.0


def test_reset_succeeds_with_a_new_state_machine(control):
    control.device.raise_fault(0x5000)
    control.reset()
    assert control.device.state is State.NOT_READY_TO_SWITCH_ON
    assert control.device.fault_code == 0


def test_interpolation_period_succeeds_from_0x60c2_digits_and_power(objects, control):
    objects.store(0x60C2, 1, struct.pack('<B', 25))
    objects.store(0x60C2, 2, struct.pack('<b', -4))
    control.on_written(0x60C2)
    assert control.device.interpolation_period == pytest.approx(0.0025)
