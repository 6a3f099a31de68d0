"""The driver's pure parts, without CAN traffic or ROS: numbers derived by hand."""

from __future__ import annotations

import math

import can
import pytest
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from omniball_common.cia402 import State
from omniball_driver.bus.connection import Backoff, BusSettings, open_bus
from omniball_driver.bus.frame_check import FrameCheck, Problem
from omniball_driver.bus.frame_log import CanFrameLog
from omniball_driver.bus.statistics import (BusLoadMeter, PeriodJitterMeter, frame_bits,
                                            message_bits)
from omniball_driver.drive.cia402_stepper import Cia402Stepper, Target
from omniball_driver.drive.position_unwrapper import PositionUnwrapper
from omniball_driver.drive.units import DriveUnits
from omniball_driver.errors import BusUnavailable, DriverError, SdoAbort, SdoFailure
from omniball_driver.fault_codes import EmcyReport, describe_sdo_abort

UNITS = DriveUnits(encoder_increments_per_rev=4096, gear_ratio=4.0, rated_torque=0.12)


# -- unit conversions (DESIGN §4) -------------------------------------------------------------
def test_target_velocity_succeeds_with_hand_computed_increments():
    # 4 · 4096 = 16384 increments per roller turn → 16384 / 2π = 2607.5946 per rad.
    assert UNITS.increments_per_radian == pytest.approx(2607.5945876, abs=1e-6)
    assert UNITS.target_velocity(1.0) == 2608           # 2607.59 rounds up
    assert UNITS.target_velocity(2 * math.pi) == 16384  # one roller turn per second
    assert UNITS.target_velocity(-10.0) == -26076       # -26075.95
    assert UNITS.target_velocity(0.5) == 1304           # 1303.80
    assert UNITS.target_velocity(0.0) == 0


def test_target_velocity_succeeds_clamping_to_int32():
    # 1e7 rad/s would be 2.6e10 increments/s: the int32 field holds 2³¹ − 1 at most.
    assert UNITS.target_velocity(1e7) == 2 ** 31 - 1
    assert UNITS.target_velocity(-1e7) == -2 ** 31
    # 1e306 × 2607.59 overflows to inf in floating point: still the bound, no error.
    assert UNITS.target_velocity(1e306) == 2 ** 31 - 1


def test_target_velocity_fails_for_non_finite_speeds():
    for speed in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError, match='not finite'):
            UNITS.target_velocity(speed)


def test_feedback_conversions_succeed_back_to_roller_units():
    assert UNITS.roller_speed(16384) == pytest.approx(2 * math.pi)   # 1 turn/s
    assert UNITS.roller_angle(3 * 16384) == pytest.approx(6 * math.pi)
    assert UNITS.roller_angle(-4096) == pytest.approx(-math.pi / 2)  # a quarter turn back
    # 250 ‰ of 0.12 N·m at the motor, × 4 at the roller = 0.12 N·m.
    assert UNITS.roller_torque(250) == pytest.approx(0.12)
    assert UNITS.roller_torque(-1000) == pytest.approx(-0.48)


def test_torque_offset_succeeds_in_per_mille_of_rated_torque():
    # Roller rated torque = 4 × 0.12 = 0.48 N·m; 0x60B2 = 1000 τ / 0.48.
    assert UNITS.torque_offset(0.048) == 100
    assert UNITS.torque_offset(0.12) == 250
    assert UNITS.torque_offset(-0.3) == -625
    assert UNITS.torque_offset(0.0001) == 0             # 0.21 ‰ rounds to 0


def test_torque_offset_succeeds_clamping_to_the_peak_bound():
    # 5 N·m would be 10417 ‰; the bound is 2000 ‰ = 0.96 N·m at the roller.
    assert UNITS.torque_offset(5.0) == 2000
    assert UNITS.torque_offset(-5.0) == -2000
    assert UNITS.max_roller_torque() == pytest.approx(0.96)
    with pytest.raises(ValueError, match='not finite'):
        UNITS.torque_offset(math.nan)


def test_drive_units_fail_for_impossible_factors():
    with pytest.raises(ValueError, match='gear_ratio'):
        DriveUnits(4096, 0.0, 0.12)
    with pytest.raises(ValueError, match='rated_torque'):
        DriveUnits(4096, 4.0, math.nan)
    with pytest.raises(ValueError, match='torque_offset_limit'):
        DriveUnits(4096, 4.0, 0.12, torque_offset_limit=40000)


# -- position wrap ------------------------------------------------------------------------
def test_unwrapper_succeeds_across_the_int32_wrap_both_ways():
    unwrap = PositionUnwrapper()
    assert unwrap.position is None
    assert unwrap.update(2 ** 31 - 100) == 2 ** 31 - 100
    # Forward 150 increments: the counter wraps to −2³¹ + 49.
    assert unwrap.update(-2 ** 31 + 49) == 2 ** 31 + 49
    assert unwrap.update(-2 ** 31 + 1049) == 2 ** 31 + 1049
    # And back across the wrap: 1200 increments backwards.
    assert unwrap.update(2 ** 31 - 152) == 2 ** 31 - 152
    assert unwrap.update(-5) == -5


def test_unwrapper_succeeds_continuing_after_a_drive_reboot():
    unwrap = PositionUnwrapper()
    unwrap.update(1_000_000)
    unwrap.update(1_000_500)
    unwrap.rebase()                     # the drive rebooted: its counter restarts at 0
    assert unwrap.update(0) == 1_000_500
    assert unwrap.update(300) == 1_000_800


def test_unwrapper_fails_for_values_outside_int32():
    with pytest.raises(ValueError, match='int32'):
        PositionUnwrapper().update(2 ** 31)


# -- CiA 402 master stepper -----------------------------------------------------------------
def steps(stepper: Cia402Stepper, states, standstill: bool = True, start: float = 0.0):
    """Controlwords for a sequence of reported states, one control cycle (10 ms) each."""
    return [stepper.step(state, standstill, start + 0.01 * i) for i, state in enumerate(states)]


def test_stepper_succeeds_enabling_one_transition_per_cycle():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    # CiA 402 Fig. 6.3: shutdown 0x06 (2), switch on 0x07 (3), enable operation 0x0F (4).
    assert steps(stepper, [State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON,
                           State.SWITCHED_ON, State.OPERATION_ENABLED,
                           State.OPERATION_ENABLED]) == [0x06, 0x07, 0x0F, 0x0F, 0x0F]
    assert stepper.stalled is None


def test_stepper_succeeds_holding_a_command_until_the_drive_acknowledges():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    # A slow drive still in SWITCH ON DISABLED three cycles later keeps getting shutdown.
    assert steps(stepper, [State.SWITCH_ON_DISABLED] * 3) == [0x06, 0x06, 0x06]
    assert stepper.stalled is None


def test_stepper_succeeds_disabling_through_quick_stop_while_moving():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    steps(stepper, [State.OPERATION_ENABLED])
    stepper.target = Target.SWITCH_ON_DISABLED
    # Moving: quick stop 0x02 (11) and hold it; at rest: disable voltage 0x00 (12).
    assert stepper.step(State.OPERATION_ENABLED, False, 1.0) == 0x02
    assert stepper.step(State.QUICK_STOP_ACTIVE, False, 1.01) == 0x02
    assert stepper.step(State.QUICK_STOP_ACTIVE, True, 1.02) == 0x00
    assert stepper.step(State.SWITCH_ON_DISABLED, True, 1.03) == 0x00


def test_stepper_succeeds_finishing_a_quick_stop_before_enabling_again():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    # Re-enable requested mid quick stop: keep braking, then go round SWITCH ON DISABLED.
    assert stepper.step(State.QUICK_STOP_ACTIVE, False, 0.0) == 0x02
    assert stepper.step(State.QUICK_STOP_ACTIVE, True, 0.01) == 0x00
    assert stepper.step(State.SWITCH_ON_DISABLED, True, 0.02) == 0x06


def test_stepper_succeeds_resetting_a_fault_only_on_request():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    assert steps(stepper, [State.FAULT, State.FAULT]) == [0x00, 0x00]
    stepper.request_fault_reset()
    # Bit 7 rises from 0 (0x00 → 0x80): fault reset (15); then the route to enabled.
    assert steps(stepper, [State.FAULT, State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON],
                 start=1.0) == [0x80, 0x06, 0x07]
    assert not stepper.fault_reset_pending


def test_stepper_fails_reporting_a_transition_the_drive_does_not_make():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    stepper.step(State.SWITCH_ON_DISABLED, True, 0.0)
    stepper.step(State.SWITCH_ON_DISABLED, True, 0.4)
    assert stepper.stalled is None
    assert stepper.step(State.SWITCH_ON_DISABLED, True, 0.6) == 0x06
    assert stepper.stalled == ('shutdown (controlword 0x06) not acknowledged in '
                               'SWITCH ON DISABLED within 0.5 s')
    stepper.step(State.READY_TO_SWITCH_ON, True, 0.61)   # it got there after all
    assert stepper.stalled is None


def test_stepper_fails_a_fault_reset_that_does_not_clear_and_needs_a_new_request():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.request_fault_reset()
    assert stepper.step(State.FAULT, True, 0.0) == 0x80
    assert stepper.step(State.FAULT, True, 0.6) == 0x80
    assert 'fault reset' in stepper.stalled
    # The request is dropped: bit 7 falls, so a new request makes a new rising edge.
    assert stepper.step(State.FAULT, True, 0.7) == 0x00
    stepper.request_fault_reset()
    assert stepper.step(State.FAULT, True, 0.8) == 0x80


def test_stepper_succeeds_making_a_new_edge_for_a_reset_requested_right_after_a_stall():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.request_fault_reset()
    stepper.step(State.FAULT, True, 0.0)
    assert stepper.step(State.FAULT, True, 0.6) == 0x80    # stalled, bit 7 still high
    stepper.request_fault_reset()
    # One cycle with bit 7 low, then high again: the drive sees a new rising edge.
    assert steps(stepper, [State.FAULT, State.FAULT], start=0.61) == [0x00, 0x80]


def test_stepper_succeeds_asking_nothing_of_an_unknown_or_self_moving_drive():
    stepper = Cia402Stepper(transition_timeout=0.5)
    stepper.target = Target.OPERATION_ENABLED
    # Unknown: quick stop 0x02 (a drive that may still move is braked, never left to coast).
    assert steps(stepper, [None, State.NOT_READY_TO_SWITCH_ON,
                           State.FAULT_REACTION_ACTIVE]) == [0x02, 0x00, 0x00]


# -- EMCY and SDO abort decoding --------------------------------------------------------------
def test_emcy_report_succeeds_decoding_code_and_register():
    report = EmcyReport(node_id=2, code=0x2310, error_register=0x03, vendor_data=bytes(5))
    assert report.description == 'continuous over-current'
    assert str(report) == ('node 0x02: EMCY 0x2310 continuous over-current '
                           '(error register 0x03)')
    assert not report.is_error_reset
    # 0x2311 is not in the table: its class 0x2310 is.
    assert EmcyReport(1, 0x2311, 0, bytes(5)).description == \
        'continuous over-current (0x2311)'
    assert EmcyReport(1, 0x0000, 0, bytes(5)).is_error_reset


def test_sdo_abort_succeeds_decoding_known_and_unknown_codes():
    assert describe_sdo_abort(0x06020000) == '0x06020000 Object does not exist'
    assert describe_sdo_abort(0x12345678) == '0x12345678 (unknown abort code)'


def test_sdo_errors_succeed_naming_node_object_and_tries():
    timeout = SdoFailure(2, 'write', 0x6060, 0, 'timed out after 3 tries')
    assert str(timeout) == 'node 0x02: SDO write 0x6060:00 timed out after 3 tries'
    assert isinstance(timeout, SdoCommunicationError) and isinstance(timeout, DriverError)
    abort = SdoAbort(1, 'read', 0x1016, 1, 0x06090011)
    assert str(abort) == ('node 0x01: SDO read 0x1016:01 aborted: '
                          '0x06090011 Subindex does not exist')
    # canopen's PDO code catches SdoAbortedError and reads .code: both must work.
    assert isinstance(abort, SdoAbortedError) and abort.code == 0x06090011


# -- bus load and SYNC jitter ---------------------------------------------------------------
def test_frame_bits_succeed_with_worst_case_stuffing():
    # g + 8n + 13 + ⌊(g + 8n − 1)/4⌋ with g = 34 (11-bit id):
    assert frame_bits(0) == 55    # 34 + 13 + 8
    assert frame_bits(1) == 65    # 42 + 13 + 10
    assert frame_bits(2) == 75    # 50 + 13 + 12
    assert frame_bits(6) == 115   # 82 + 13 + 20
    assert frame_bits(8) == 135   # 98 + 13 + 24
    assert frame_bits(8, extended_id=True) == 160   # 118 + 13 + 29 (g = 54)
    remote = can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=8,
                         is_extended_id=False)
    assert message_bits(remote) == 55   # a remote frame carries no data bytes
    assert message_bits(can.Message(is_error_frame=True)) == 0
    with pytest.raises(ValueError):
        frame_bits(9)


def test_bus_load_succeeds_for_one_second_of_the_drive_traffic():
    meter = BusLoadMeter(bitrate=1_000_000, window=1.0)
    # Per 10 ms cycle: SYNC (0 bytes) + 2 × RPDO1 (6) + 2 × RPDO2 (2) + 2 × TPDO1 (6)
    # + 2 × TPDO2 (6) = 55 + 230 + 150 + 230 + 230 = 895 bits.
    cycle = [0] + [6, 6] + [2, 2] + [6, 6] + [6, 6]
    for k in range(100):
        for data_bytes in cycle:
            meter.record(frame_bits(data_bytes), 0.01 * k)
    # 100 cycles = 89 500 bits in 1 s of 1 Mbit/s: 8.95 %.
    assert meter.load_percent(0.995) == pytest.approx(8.95)
    # Window (0.505, 1.505]: the 49 cycles at 0.51 … 0.99 s remain: 43 855 bits.
    assert meter.load_percent(1.505) == pytest.approx(4.3855)
    assert meter.load_percent(3.0) == 0.0


def test_sync_jitter_succeeds_with_hand_computed_statistics():
    meter = PeriodJitterMeter(nominal_period=0.010)
    for t in (0.0, 0.010, 0.021, 0.030):
        meter.record(t)
    summary = meter.summary()
    # Periods 10, 11, 9 ms: deviations 0, +1, −1 ms; σ = √(2/3) ms = 0.8165 ms.
    assert summary.count == 3
    assert summary.mean_period == pytest.approx(0.010)
    assert summary.std == pytest.approx(math.sqrt(2 / 3) * 1e-3)
    assert summary.max_deviation == pytest.approx(0.001)
    meter.restart()            # a pause (reconnect) is no period
    meter.record(5.0)
    assert meter.summary().count == 3


# -- received-frame checks ------------------------------------------------------------------
def frame(can_id: int, length: int, **kwargs) -> can.Message:
    return can.Message(arbitration_id=can_id, data=bytes(length), is_extended_id=False,
                       **kwargs)


def test_frame_check_succeeds_accepting_what_the_drives_send():
    check = FrameCheck((1, 2))
    for can_id, length in ((0x181, 6), (0x282, 6), (0x081, 8), (0x582, 8), (0x701, 1)):
        assert check.rejection(frame(can_id, length)) is None, hex(can_id)


def test_frame_check_fails_wrong_lengths_unknown_ids_and_remote_frames():
    check = FrameCheck((1, 2))
    short = check.rejection(frame(0x181, 3))
    assert short.problem is Problem.WRONG_LENGTH
    assert short.detail == 'TPDO1 of node 0x01 with 3 bytes (expects 6)'
    assert check.rejection(frame(0x702, 0)).problem is Problem.WRONG_LENGTH
    assert check.rejection(frame(0x123, 8)).detail == 'unknown id 0x123'
    assert check.rejection(frame(0x183, 6)).problem is Problem.UNKNOWN_ID   # node 3
    assert check.rejection(frame(0x201, 6)).problem is Problem.UNKNOWN_ID   # another master
    remote = can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=6,
                         is_extended_id=False)
    assert check.rejection(remote).problem is Problem.REMOTE_FRAME
    extended = can.Message(arbitration_id=0x181, data=bytes(6), is_extended_id=True)
    assert check.rejection(extended).problem is Problem.EXTENDED_ID


# -- bus opening and back-off ---------------------------------------------------------------
def test_open_bus_fails_with_the_reason_for_an_unknown_interface():
    with pytest.raises(BusUnavailable, match='cannot open nosuch can0 at 500000 bit/s: '
                                             '.*Unknown interface type'):
        open_bus(BusSettings('nosuch', 'can0', 500000))


def test_backoff_succeeds_doubling_up_to_the_maximum_and_resetting():
    backoff = Backoff(0.2, 5.0)
    assert [backoff.next_delay() for _ in range(7)] == pytest.approx(
        [0.2, 0.4, 0.8, 1.6, 3.2, 5.0, 5.0])
    backoff.reset()
    assert backoff.next_delay() == 0.2


# -- CAN frame log --------------------------------------------------------------------------
@pytest.mark.parametrize('extension', ['.log', '.asc', '.blf', '.csv'])
def test_frame_log_succeeds_round_trip_in_each_format(tmp_path, extension):
    path = tmp_path / f'frames{extension}'
    log = CanFrameLog(str(path))
    sent = [
        can.Message(timestamp=100.0, arbitration_id=0x080, data=b'', is_rx=False,
                    is_extended_id=False),
        can.Message(timestamp=100.001, arbitration_id=0x201,
                    data=bytes.fromhex('0f00300a0000'), is_rx=False, is_extended_id=False),
        can.Message(timestamp=100.002, arbitration_id=0x181,
                    data=bytes.fromhex('2702300a0000'), is_rx=True, is_extended_id=False),
    ]
    for msg in sent:
        log.record(msg)
    log.close()
    log.close()                    # idempotent
    log.record(sent[0])            # dropped after close
    read = list(can.LogReader(str(path)))
    assert [(m.arbitration_id, bytes(m.data)) for m in read] == \
        [(0x080, b''), (0x201, bytes.fromhex('0f00300a0000')),
         (0x181, bytes.fromhex('2702300a0000'))]
    if extension != '.csv':        # the CSV format has no direction column
        assert [m.is_rx for m in read] == [False, False, True]


def test_frame_log_succeeds_with_a_channel_name_blf_cannot_number(tmp_path):
    # The trailing 123456 would overflow the 16-bit BLF channel: logged on the default.
    path = tmp_path / 'frames.blf'
    log = CanFrameLog(str(path), channel='test-123456')
    log.record(can.Message(arbitration_id=0x701, data=b'\x05', is_extended_id=False,
                           channel='test-123456'))
    log.close()
    assert [bytes(m.data) for m in can.LogReader(str(path))] == [b'\x05']


def test_frame_log_fails_for_an_unknown_extension(tmp_path):
    with pytest.raises(DriverError, match='cannot log CAN frames'):
        CanFrameLog(str(tmp_path / 'frames.xyz'))
