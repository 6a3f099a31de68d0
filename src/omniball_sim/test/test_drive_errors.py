"""DriveErrors on its own.

0x1001, 0x603F, the EMCY frames and the abort-connection reaction, with canopen's EMCY producer
on a virtual bus.
"""

from __future__ import annotations

import struct

import pytest

from omniball_common.cia402 import State
from omniball_sim.firmware.cia402_state_machine import DeviceStateMachine
from omniball_sim.firmware.error_handling import DriveErrors, error_register_for

EMCY = 0x080 + 1
OVERCURRENT = 0x2310         # class 0x2: current
HEARTBEAT_LOST = 0x8130      # class 0x8: communication
HARDWARE = 0x5000            # class 0x5: no bit of its own


def emcy(code: int, register: int) -> tuple[int, bytes]:
    """Return an EMCY frame (CiA 301): code, error register, 5 manufacturer bytes (0 here)."""
    return EMCY, struct.pack('<HB5x', code, register)


def enabled_device() -> DeviceStateMachine:
    device = DeviceStateMachine()
    device.finish_initialisation()
    for controlword in (0x06, 0x07, 0x0F):
        device.apply_controlword(controlword)
    assert device.state is State.OPERATION_ENABLED
    return device


@pytest.fixture
def pre_operational(make_objects):
    return make_objects(nmt_state='PRE-OPERATIONAL')


@pytest.mark.parametrize('codes, register', [
    (set(), 0x00),
    ({OVERCURRENT, HEARTBEAT_LOST}, 0x01 | 0x02 | 0x10),   # generic, current, communication
    ({0x3210}, 0x01 | 0x04),                               # voltage
    ({0x4310}, 0x01 | 0x08),                               # temperature
    ({HARDWARE}, 0x01),                                    # the generic bit alone
])
def test_error_register_succeeds_from_the_code_classes(codes, register):
    assert error_register_for(codes) == register


def test_report_and_clear_succeed_with_emcy_frames(bus, pre_operational):
    errors = DriveErrors(pre_operational)
    errors.report(OVERCURRENT)
    errors.report(HEARTBEAT_LOST)
    assert errors.error_register == 0x13
    errors.clear(OVERCURRENT)                 # 0x8130 still active: no error reset yet
    assert errors.error_register == 0x11
    errors.clear(HEARTBEAT_LOST)
    assert bus.sent() == [emcy(OVERCURRENT, 0x03), emcy(HEARTBEAT_LOST, 0x13),
                          emcy(0x0000, 0x00)]
    assert errors.error_register == 0


def test_report_succeeds_without_emcy_while_stopped(bus, pre_operational):
    pre_operational.node.nmt.state = 'STOPPED'
    errors = DriveErrors(pre_operational)
    errors.report(HEARTBEAT_LOST)
    assert bus.sent() == []                   # no EMCY in STOPPED …
    assert errors.error_register == 0x11      # … but the register says it


def test_error_code_succeeds_with_the_fault_first_then_the_last_active(pre_operational):
    errors, device = DriveErrors(pre_operational), enabled_device()
    assert errors.error_code(device) == 0
    errors.report(HEARTBEAT_LOST)
    errors.report(OVERCURRENT)
    assert errors.error_code(device) == OVERCURRENT
    device.raise_fault(HARDWARE)              # a fault being handled comes first
    assert errors.error_code(device) == HARDWARE
    errors.reset()
    assert errors.error_register == 0


def test_raise_fault_succeeds_with_fault_reaction_and_emcy(bus, pre_operational):
    errors, device = DriveErrors(pre_operational), enabled_device()
    errors.raise_fault(device, HARDWARE, persistent=True)
    assert device.state is State.FAULT_REACTION_ACTIVE and device.fault_present
    assert bus.sent() == [emcy(HARDWARE, 0x01)]


@pytest.mark.parametrize('option, report, state', [
    (0, HEARTBEAT_LOST, State.OPERATION_ENABLED),          # no action
    (1, HEARTBEAT_LOST, State.FAULT_REACTION_ACTIVE),      # fault
    (1, None, State.QUICK_STOP_ACTIVE),                    # fault, nothing to report: stop
    (2, HEARTBEAT_LOST, State.SWITCH_ON_DISABLED),         # disable voltage
    (3, HEARTBEAT_LOST, State.QUICK_STOP_ACTIVE),          # quick stop
])
def test_abort_connection_succeeds_as_0x6007_prescribes(pre_operational, option, report,
                                                        state):
    pre_operational.store(0x6007, 0, struct.pack('<h', option))
    device = enabled_device()
    DriveErrors(pre_operational).abort_connection(device, report)
    assert device.state is state


def test_abort_connection_succeeds_quick_stopping_without_0x6007(make_objects):
    device = enabled_device()
    DriveErrors(make_objects('minimal')).abort_connection(device, HEARTBEAT_LOST)
    assert device.state is State.QUICK_STOP_ACTIVE


def test_communication_lost_succeeds_reporting_and_reacting(bus, pre_operational):
    errors, device = DriveErrors(pre_operational), enabled_device()
    errors.communication_lost(device, HEARTBEAT_LOST)
    assert device.state is State.QUICK_STOP_ACTIVE        # EDS default 0x6007 = 3
    assert bus.sent() == [emcy(HEARTBEAT_LOST, 0x11)]
