"""The drive-side CiA 402 state machine and velocity demand, stepped by hand (no CAN)."""

from __future__ import annotations

import pytest

from omniball_common.cia402 import State, state_from_statusword
from omniball_sim.firmware.cia402_state_machine import (STANDSTILL_TIMEOUT, DeviceStateMachine,
                                                        QuickStopOption)

DT = 0.001


def enabled(target: float = 0.0) -> DeviceStateMachine:
    device = DeviceStateMachine()
    device.finish_initialisation()
    device.apply_mode(3)
    device.target_velocity = target
    for controlword in (0x06, 0x07, 0x0F):
        device.apply_controlword(controlword)
    assert device.state is State.OPERATION_ENABLED
    return device


def test_state_machine_succeeds_through_every_enable_step_with_its_statusword():
    device = DeviceStateMachine()
    assert device.state is State.NOT_READY_TO_SWITCH_ON
    device.finish_initialisation()
    # CiA 402 Table 30 statuswords (bits 0-6, voltage enabled bit 4) and bit 9 remote.
    expected = [(None, State.SWITCH_ON_DISABLED, 0x0240),
                (0x06, State.READY_TO_SWITCH_ON, 0x0231),
                (0x07, State.SWITCHED_ON, 0x0233),
                (0x0F, State.OPERATION_ENABLED, 0x0237)]
    for controlword, state, word in expected:
        if controlword is not None:
            device.apply_controlword(controlword)
        assert device.state is state
        # Bit 12 (speed = 0) at standstill; bit 10 (target reached) when enabled at target.
        status = device.statusword(0.0, current_limited=False)
        assert status & 0x02FF == word
        assert state_from_statusword(status) is state
    assert device.statusword(0.0, False) & 0x0400


def test_state_machine_fails_to_enable_out_of_order():
    device = DeviceStateMachine()
    device.finish_initialisation()
    device.apply_controlword(0x0F)        # enable straight from SWITCH ON DISABLED
    assert device.state is State.SWITCH_ON_DISABLED
    device.apply_controlword(0x07)        # switch on before shutdown
    assert device.state is State.SWITCH_ON_DISABLED


def test_demand_succeeds_following_target_only_in_profile_velocity_when_enabled():
    device = enabled(target=5000.0)
    command = device.update(DT, 0.0)
    assert command.powered and command.velocity_demand == 5000.0 and command.feedforward
    device.apply_mode(0)                  # no mode: hold zero
    assert device.update(DT, 0.0).velocity_demand == 0.0
    device.apply_controlword(0x07)        # disable operation: power stage off
    assert not device.update(DT, 0.0).powered


@pytest.mark.parametrize('option, deceleration_attr, final', [
    (QuickStopOption.QUICK_STOP_RAMP, 'quick_stop_deceleration', State.SWITCH_ON_DISABLED),
    (QuickStopOption.SLOW_DOWN_RAMP, 'profile_deceleration', State.SWITCH_ON_DISABLED),
    (QuickStopOption.QUICK_STOP_RAMP_STAY, 'quick_stop_deceleration', State.QUICK_STOP_ACTIVE),
    (QuickStopOption.SLOW_DOWN_RAMP_STAY, 'profile_deceleration', State.QUICK_STOP_ACTIVE),
])
def test_quick_stop_succeeds_ramping_with_its_option(option, deceleration_attr, final):
    device = enabled(target=10000.0)
    device.quick_stop_option = option
    device.profile_deceleration = 20000.0
    device.quick_stop_deceleration = 50000.0
    device.update(DT, 10000.0)
    device.apply_controlword(0x02)        # quick stop
    assert device.state is State.QUICK_STOP_ACTIVE
    deceleration = getattr(device, deceleration_attr)
    # 10000 increments/s at 50000 (20000) increments/s²: zero after 0.2 s (0.5 s); the
    # demand 0.1 s in is 10000 − 0.1 × deceleration.
    demand = 10000.0
    for _ in range(100):
        demand = device.update(DT, demand).velocity_demand
    assert demand == pytest.approx(10000.0 - 0.1 * deceleration, abs=1e-6)
    for _ in range(round(10000.0 / deceleration / DT) + 2):
        demand = device.update(DT, demand).velocity_demand
    assert demand == 0.0
    assert device.state is final


def test_quick_stop_option_0_succeeds_switching_off_at_once():
    device = enabled(target=10000.0)
    device.quick_stop_option = QuickStopOption.DISABLE
    device.apply_controlword(0x02)
    assert device.state is State.SWITCH_ON_DISABLED
    assert not device.update(DT, 10000.0).powered


def test_quick_stop_succeeds_re_enabling_only_for_the_staying_options():
    device = enabled()
    device.quick_stop_option = QuickStopOption.QUICK_STOP_RAMP_STAY
    device.apply_controlword(0x02)
    device.apply_controlword(0x0F)        # transition 16
    assert device.state is State.OPERATION_ENABLED
    device.quick_stop_option = QuickStopOption.QUICK_STOP_RAMP
    device.apply_controlword(0x02)
    device.apply_controlword(0x0F)
    assert device.state is State.QUICK_STOP_ACTIVE


def test_stop_ramp_succeeds_ending_even_when_the_motor_cannot_stop():
    device = enabled(target=1000.0)
    device.update(DT, 1000.0)
    device.apply_controlword(0x02)
    steps = 0
    while device.state is State.QUICK_STOP_ACTIVE:
        device.update(DT, 5000.0)         # pushed: the speed never comes down
        steps += 1
    # 1000 increments/s at 200000 increments/s² is 5 ms of ramp, then the 1 s timeout.
    assert steps * DT == pytest.approx(0.005 + STANDSTILL_TIMEOUT, abs=2 * DT)


def test_fault_succeeds_reacting_then_resetting_on_the_rising_edge_only():
    device = enabled(target=2000.0)
    device.apply_controlword(0x8F)        # bit 7 already high before the fault
    device.raise_fault(0x2310)
    assert device.state is State.FAULT_REACTION_ACTIVE
    assert device.update(DT, 2000.0).powered   # the reaction still brakes the motor
    while device.state is State.FAULT_REACTION_ACTIVE:
        device.update(DT, 0.0)
    assert device.state is State.FAULT and device.fault_code == 0x2310
    device.apply_controlword(0x8F)        # still high: no edge, no reset
    assert device.state is State.FAULT
    device.apply_controlword(0x0F)
    device.apply_controlword(0x80)        # rising edge
    assert device.state is State.SWITCH_ON_DISABLED and device.fault_code == 0


def test_fault_reset_fails_while_the_fault_is_present():
    device = enabled()
    device.raise_fault(0x4210, present=True)
    while device.state is State.FAULT_REACTION_ACTIVE:
        device.update(DT, 0.0)
    device.apply_controlword(0x00)
    device.apply_controlword(0x80)
    assert device.state is State.FAULT
    device.clear_fault_condition()
    device.apply_controlword(0x00)
    device.apply_controlword(0x80)
    assert device.state is State.SWITCH_ON_DISABLED


def test_halt_succeeds_decelerating_with_profile_deceleration_and_resuming():
    device = enabled(target=3000.0)
    device.profile_deceleration = 10000.0
    device.update(DT, 3000.0)
    device.apply_controlword(0x010F)      # bit 8 halt
    demand = 3000.0
    for _ in range(100):
        demand = device.update(DT, demand).velocity_demand
    assert demand == pytest.approx(2000.0, abs=1e-6)   # 3000 − 0.1 s × 10000
    for _ in range(300):
        demand = device.update(DT, demand).velocity_demand
    assert demand == 0.0 and device.state is State.OPERATION_ENABLED
    device.apply_controlword(0x0F)
    assert device.update(DT, 0.0).velocity_demand == 3000.0


def interpolating(period: float) -> DeviceStateMachine:
    """Return an enabled drive in cyclic synchronous velocity, ``period`` [s] in 0x60C2."""
    device = enabled()
    device.apply_mode(9)
    device.interpolation_period = period
    return device


def test_cyclic_sync_velocity_succeeds_reaching_each_target_in_a_line_over_the_period():
    device = interpolating(0.01)
    device.target_velocity = 1000.0
    assert device.update(DT, 0.0).velocity_demand == 0.0   # taken at the SYNC, not before
    device.on_sync()
    demands = [device.update(DT, 0.0).velocity_demand for _ in range(12)]
    # Ten 1 ms steps from 0 to 1000: 100 increments/s per step, the target from the 11th.
    assert demands == pytest.approx([0.0, 100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0,
                                     800.0, 900.0, 1000.0, 1000.0])
    # The next SYNC's target: its line starts at the one before, so the demand is continuous.
    device.target_velocity = 2000.0
    device.on_sync()
    assert device.update(DT, 0.0).velocity_demand == pytest.approx(1000.0)
    assert device.update(DT, 0.0).velocity_demand == pytest.approx(1100.0)


def test_cyclic_sync_velocity_succeeds_starting_a_new_line_where_the_last_one_is():
    device = interpolating(0.01)
    device.target_velocity = 1000.0
    device.on_sync()
    for _ in range(5):
        device.update(DT, 0.0)              # half way: 500 at the start of the next step
    device.target_velocity = 0.0
    device.on_sync()
    # From 500 back to 0 over the period: 50 increments/s per step.
    demands = [device.update(DT, 0.0).velocity_demand for _ in range(3)]
    assert demands == pytest.approx([500.0, 450.0, 400.0])


def test_cyclic_sync_velocity_succeeds_from_the_halted_demand_when_the_halt_ends():
    device = interpolating(0.01)
    device.target_velocity = 1000.0
    device.on_sync()
    for _ in range(20):
        device.update(DT, 0.0)
    device.apply_controlword(0x010F)        # halt: the slow-down ramp 0x6084
    halted = [device.update(DT, 0.0).velocity_demand for _ in range(3)][-1]
    assert halted == pytest.approx(1000.0 - 3 * device.profile_deceleration * DT)
    device.apply_controlword(0x000F)        # halt ends: a line from there, not a jump
    resumed = device.update(DT, 0.0).velocity_demand
    assert resumed == pytest.approx(halted)
    assert device.update(DT, 0.0).velocity_demand == pytest.approx(
        halted + (1000.0 - halted) / 10)


def test_cyclic_sync_velocity_succeeds_taking_the_target_at_once_without_a_period():
    device = interpolating(0.0)
    device.target_velocity = 1000.0
    device.on_sync()
    assert device.update(DT, 0.0).velocity_demand == 1000.0


def test_cyclic_sync_velocity_fails_to_take_a_target_written_while_disabled():
    device = interpolating(0.01)
    device.apply_controlword(0x07)          # disable operation: SWITCHED ON
    device.target_velocity = 1000.0         # a stale target, and SYNCs while disabled
    device.on_sync()
    device.apply_controlword(0x0F)          # enabled again: nothing moves before a SYNC
    assert [device.update(DT, 0.0).velocity_demand for _ in range(3)] == [0.0, 0.0, 0.0]
    device.target_velocity = 0.0            # the master's zero, taken at the next SYNC
    device.on_sync()
    assert device.update(DT, 0.0).velocity_demand == 0.0
