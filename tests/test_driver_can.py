"""The real DriveController against the emulated drives on a python-can virtual bus.

The bus is the rig of controller_rig.py. Expected values are derived by hand in the
comments: with 4096 increments per motor turn and gear ratio 4, one roller radian is
16384/2π = 2607.5946 increments; the roller's rated torque is 4 × 0.12 = 0.48 N·m.
"""

from __future__ import annotations

import math
import os
import struct
import sys
import time

import can
import pytest
from controller_rig import BOOT_TIMEOUT, INCREMENTS_PER_RADIAN, MOTION_TIMEOUT, Rig
from support import FrameRecorder

from omniball_common.cia402 import State, state_from_statusword
from omniball_driver.controller.status import LinkState


# -- boot and configuration ---------------------------------------------------------------
def test_boot_succeeds_with_design_configuration_read_back_from_the_drives(rig):
    r = rig()
    r.wait_operational()
    # The NMT start went out last; the drives act on it on their own thread.
    r.wait(lambda: all(r.robot.nmt_state(n) == 'OPERATIONAL' for n in (1, 2)),
           'both drives OPERATIONAL')
    for node_id in (1, 2):
        value = lambda index, sub=0: r.drive_value(node_id, index, sub)  # noqa: E731
        # Cyclic synchronous velocity, verified, interpolating over the 10 ms SYNC period.
        assert value(0x6060) == 9 and value(0x6061) == 9
        assert (value(0x60C2, 1), value(0x60C2, 2)) == (100, -4)   # 100 × 10⁻⁴ s
        # RPDO1: 0x6040 (16 bit) + 0x60FF (32 bit), asynchronous (255), COB-ID 0x200 + id.
        assert [value(0x1600, s) for s in range(3)] == [2, 0x60400010, 0x60FF0020]
        assert value(0x1400, 1) == 0x200 + node_id and value(0x1400, 2) == 255
        # RPDO2: 0x60B2 (16 bit), synchronous (1): taken at the SYNC that starts its line,
        # 0x300 + id.
        assert [value(0x1601, s) for s in range(2)] == [1, 0x60B20010]
        assert value(0x1401, 1) == 0x300 + node_id and value(0x1401, 2) == 1
        # TPDO1: 0x6041 + 0x606C on every SYNC (type 1), 0x180 + id.
        assert [value(0x1A00, s) for s in range(3)] == [2, 0x60410010, 0x606C0020]
        assert value(0x1800, 1) == 0x180 + node_id and value(0x1800, 2) == 1
        # TPDO2: 0x6064 + 0x6077 on every SYNC, 0x280 + id.
        assert [value(0x1A01, s) for s in range(3)] == [2, 0x60640020, 0x60770010]
        assert value(0x1801, 1) == 0x280 + node_id and value(0x1801, 2) == 1
        assert value(0x1017) == 100                        # heartbeat every 100 ms
        assert value(0x1016, 1) == (127 << 16) | 300       # watches node 127 for 300 ms
        assert value(0x6076) == 120                        # 0.12 N·m in mN·m
        # Configured is not enabled: the power stage stays off until asked.
        assert r.robot.cia402_state(node_id) is State.SWITCH_ON_DISABLED
    status = r.controller.status()
    assert not status.enabled and not status.enable_requested
    assert all(d.problem is None and d.warnings == () for d in status.drives)


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='/proc is Linux only')
def test_threads_succeed_telling_the_os_their_names(rig):
    r = rig()
    r.wait_operational()
    # What top -H and ps -L show: each of the driver's and the simulator's threads by name
    # (without the names, every one is the interpreter's "python").
    shown = set()
    for tid in os.listdir('/proc/self/task'):
        try:
            with open(f'/proc/self/task/{tid}/comm', encoding='ascii') as comm:
                shown.add(comm.read().strip())
        except FileNotFoundError:
            continue                                # a short-lived thread ended meanwhile
    assert {'control-loop', 'supervisor', 'can-notifier', 'emulated-drives'} <= shown


def test_boot_succeeds_from_power_on_communication_whatever_an_earlier_master_left():
    r = Rig('earlier-master', record=True)
    earlier = can.Bus(interface='virtual', channel=r.channel)
    try:
        r.robot.start()
        # An earlier master (a tool with node id 0x7E) left both drives OPERATIONAL, watching
        # its heartbeat for 200 ms in 0x1016:02, an entry omniball's configuration leaves.
        for node_id in (1, 2):
            watch = (0x7E << 16 | 200).to_bytes(4, 'little')
            earlier.send(can.Message(arbitration_id=0x600 + node_id, is_extended_id=False,
                                     data=bytes([0x23, 0x16, 0x10, 0x02]) + watch))
            r.recorder.wait_for(0x580 + node_id, lambda m: m.data[0] == 0x60,
                                what='SDO download confirmed')
            earlier.send(can.Message(arbitration_id=0x000, is_extended_id=False,
                                     data=bytes([0x01, node_id])))
        r.wait(lambda: all(r.robot.nmt_state(n) == 'OPERATIONAL' for n in (1, 2)),
               'drives started by the earlier master')
        assert r.drive_value(2, 0x1016, 2) == 0x7E << 16 | 200
        started = time.monotonic()
        r.controller.start()
        r.wait_operational()
        frames = [m for _, m in r.recorder.since(started)]

        def first(can_id: int, data: bytes | None = None) -> int:
            return next(i for i, m in enumerate(frames) if m.arbitration_id == can_id
                        and (data is None or bytes(m.data) == data))
        for node_id in (1, 2):
            # Reset communication (NMT 0x82), the drive's boot-up, only then SDO.
            reset = first(0x000, bytes([0x82, node_id]))
            assert reset < first(0x700 + node_id, b'\x00') < first(0x600 + node_id)
            assert r.drive_value(node_id, 0x1016, 2) == 0       # power-on value again
            assert r.drive_value(node_id, 0x1016, 1) == 127 << 16 | 300
        # Both are reset before either is configured: the second does not sit through the
        # first one's configuration still watching the earlier master.
        assert first(0x000, bytes([0x82, 2])) < first(0x601)
        assert all(d.configurations == 1 and d.problem is None
                   for d in r.controller.status().drives)
    finally:
        r.close()
        earlier.shutdown()


def test_boot_fails_naming_node_and_object_then_succeeds_when_the_drive_appears(rig):
    # The SDO timeout holds for node 1 too, which is there: the default 0.2 s, not one so
    # short that a late answer of node 1 fails it as well.
    r = rig(record=True, powered_off=(2,), sdo_timeout=0.2, sdo_tries=3)
    r.wait(lambda: r.drive_status(1).problem is not None and 'SDO' in r.drive_status(1).problem,
           'boot error of node 2', BOOT_TIMEOUT)
    assert r.drive_status(1).problem == 'node 0x02: SDO read 0x1000:00 timed out after 3 tries'
    r.wait_operational((0,))                                   # node 1 is not held up
    accepted, message = r.controller.request_enable(True)
    assert not accepted and 'node 0x02' in message
    # It keeps trying: a second attempt (three upload requests, 0x40, each) reaches the bus.
    r.wait(lambda: sum(m.data[0] == 0x40 for m in r.recorder.matching(0x602)) > 3,
           'a second boot attempt')
    r.robot.power_on(2)                                        # boot-up → configured at once
    r.wait_operational()
    assert r.drive_status(1).problem is None and r.drive_status(1).configurations == 1


def test_enable_succeeds_only_on_request_one_transition_per_cycle(rig):
    r = rig(record=True)
    r.wait_operational()
    seen = len(r.feedback)
    # 20 cycles, and the recorder (its own thread) has their RPDO1s before the request.
    r.wait(lambda: len(r.feedback) >= seen + 20 and len(r.recorder.matching(0x201)) >= 20,
           '20 SYNC cycles')
    assert r.robot.cia402_state(1) is State.SWITCH_ON_DISABLED     # nothing asked yet
    start = time.monotonic()
    r.enable()
    assert r.robot.cia402_state(1) is State.OPERATION_ENABLED
    # Waiting, node 1 got quick stop (0x02) until its first statusword told its state, then
    # disable voltage (0x00) on every cycle; once asked, deduplicated: shutdown, switch on,
    # enable operation (CiA 402 transitions 2, 3, 4).
    before = r.recorder.matching(0x201)[:-len(r.recorder.matching(0x201, since=start)) or None]
    waiting = [struct.unpack_from('<H', m.data)[0] for m in before]
    assert len(waiting) >= 20 and set(waiting) <= {0x00, 0x02}
    assert 0x02 not in waiting[waiting.index(0x00):], waiting

    def words() -> list[int]:
        return [struct.unpack_from('<H', m.data)[0]
                for m in r.recorder.matching(0x201, since=start)]
    r.wait(lambda: 0x0F in words(), 'the recorder saw enable operation')
    words = words()
    changes = [w for i, w in enumerate(words) if i == 0 or w != words[i - 1]]
    assert [w for w in changes if w][:3] == [0x06, 0x07, 0x0F]


# -- motion -------------------------------------------------------------------------------
def test_enable_on_start_succeeds_once_then_waits_for_a_request_after_a_fault(rig):
    r = rig(enable_on_start=True)
    # No request: both drives come up and are enabled once they are ready.
    r.wait(lambda: all(r.robot.cia402_state(n) is State.OPERATION_ENABLED for n in (1, 2)),
           'both drives enabled at start-up')
    r.run((5.0, 5.0))
    r.robot.inject_fault(1, 0x2310)
    r.wait(lambda: r.robot.cia402_state(2) is State.SWITCH_ON_DISABLED, 'node 2 stopped')
    assert r.controller.reset_faults() == (True, 'fault reset: node 0x01')
    r.wait(lambda: r.drive_status(0).cia402_state == 'SWITCH ON DISABLED', 'node 1 reset')
    # The start-up wish is spent: after the fault the drives stay off until asked.
    assert not r.controller.status().enable_requested
    assert r.robot.cia402_state(1) is State.SWITCH_ON_DISABLED
    r.enable()
    r.run((5.0, 5.0))


def test_velocity_succeeds_tracking_setpoints_in_hand_computed_increments(rig):
    r = rig(setpoint_timeout=10.0)      # the setpoints stay in force while the test reads
    r.enable()
    r.run((10.0, -5.0), tolerance=0.01)
    # 10 rad/s × 2607.5946 = 26075.95 → 26076; −5 rad/s → −13037.97 → −13038.
    assert r.drive_value(1, 0x60FF) == 26076
    assert r.drive_value(2, 0x60FF) == -13038
    # Feedback back in rad/s: 26076 / 2607.5946 = 10.00002 rad/s, in five sets in a row.
    joints = r.steady(lambda f: abs(f.joints[0].velocity - 10.0) <= 0.01
                      and abs(f.joints[1].velocity + 5.0) <= 0.01, 'steady at (10, -5)')
    assert joints[0].velocity == pytest.approx(10.0, abs=0.01)
    assert joints[1].velocity == pytest.approx(-5.0, abs=0.01)
    # Ground truth at the motor shaft: × gear ratio 4 → 40 and −20 rad/s.
    assert r.motor_speed(0) == pytest.approx(40.0, rel=0.01)
    assert r.motor_speed(1) == pytest.approx(-20.0, rel=0.01)
    status = r.controller.status().drives[0]
    assert status.velocity_command == 10.0
    assert status.velocity_error == pytest.approx(0.0, abs=0.01)


def test_torque_offset_succeeds_in_per_mille_of_rated_torque(rig):
    r = rig(setpoint_timeout=10.0)      # the setpoints stay in force while the test reads
    r.enable()
    r.run((2.0, 2.0))

    def offsets_arrived() -> bool:
        r.controller.set_velocity_setpoints([2.0, 2.0])
        r.controller.set_torque_offsets([0.12, -0.048])
        return r.drive_value(1, 0x60B2) == 250 and r.drive_value(2, 0x60B2) == -100
    # 0x60B2 = 1000 τ / 0.48 N·m: 0.12 → 250 ‰, −0.048 → −100 ‰.
    r.wait(offsets_arrived, 'torque offsets at the drives')
    # Effort is 0x6077 ‰ × 0.48 N·m / 1000: compare with the drive's own 0x6077 and with the
    # simulated motor torque × gear ratio 4 (the velocity loop decides the torque itself).
    # The offset's step settles in about 0.3 s; compared once five sets in a row agree to
    # 1 ‰ (0.48 mN·m), the drive's present values are those of the last set.
    efforts = lambda f: f.joints[0].effort  # noqa: E731
    joints = r.steady(lambda f: True, 'the torque step settled',
                      agree=lambda a, b: abs(efforts(a) - efforts(b)) <= 0.00048 + 1e-9)
    with r.robot.locked():
        permille = r.robot.drive(1).value(0x6077)
        motor_torque = r.robot.simulator.motor_state(0).torque
    assert joints[0].effort == pytest.approx(permille * 0.48 / 1000, abs=0.005)
    assert joints[0].effort == pytest.approx(4 * motor_torque, abs=0.005)


def test_torque_offset_succeeds_holding_the_speed_through_a_sync_without_a_new_setpoint(rig):
    """A setpoint later than its SYNC period: the drive holds its target, with its hold torque.

    The emulated drives run cyclic synchronous velocity, so the SYNC that takes no new target
    draws no line: the torque offset in force then is the setpoint's hold torque, not the
    line torque that accelerated to it.
    """
    r = rig(setpoint_timeout=10.0, tap=True)
    r.enable()
    r.run((2.0, 2.0))
    stamp = time.time_ns()
    start = time.monotonic()
    r.controller.set_velocity_setpoints([2.0, 2.0], stamp=stamp)
    r.controller.set_hold_torques([0.048, 0.048], stamp)
    r.controller.set_torque_offsets([0.12, 0.12], stamp=stamp)
    # No setpoint after it: 1000 × 0.048 / 0.48 N·m = 100 ‰ once a SYNC holds it.
    r.wait(lambda: r.drive_value(1, 0x60B2) == 100, 'the hold torque at the drive')
    offsets, in_force = [], None
    for seen, msg in list(r.tapped):
        if seen < start:
            continue
        if msg.arbitration_id == 0x301:               # RPDO2 of node 1: 0x60B2, INTEGER16
            in_force = struct.unpack_from('<h', msg.data)[0]
        elif msg.arbitration_id == 0x080 and in_force is not None:
            offsets.append(in_force)                  # what that SYNC took
    # The first SYNC after it took the setpoint as a new target (its line from a target of
    # no known stamp: the line torque, 0.12 → 250 ‰); every SYNC after it holds (100 ‰).
    first_hold = offsets.index(100)
    assert set(offsets[:first_hold]) <= {250} and set(offsets[first_hold:]) == {100}


def test_position_succeeds_continuous_across_the_int32_wrap(rig):
    r = rig()
    r.enable()
    r.run((20.0, 0.0))

    def keep_running(condition):
        def check() -> bool:
            r.controller.set_velocity_setpoints([20.0, 0.0])
            return condition()
        return check
    # 0x6064 30 000 increments below the wrap: at 20 rad/s (52 152 inc/s) it wraps in 0.58 s.
    r.robot.preset_position(1, 2 ** 31 - 30_000)
    r.wait(keep_running(lambda: r.drive_value(1, 0x6064) > 2 ** 31 - 30_000 - 1),
           'preset applied')
    first = len(r.feedback)
    r.wait(keep_running(lambda: r.drive_value(1, 0x6064) < 0 and len(r.feedback) > first + 20),
           'the drive counter wrapped')
    r.wait(keep_running(lambda: len(r.feedback) > first + 60), 'feedback after the wrap')
    positions = [f.joints[0].position for f in r.feedback[first + 2:] if f.joints[0]]
    steps = [b - a for a, b in zip(positions, positions[1:])]
    # 20 rad/s × 10 ms = 0.2 rad per SYNC. A wrong unwrap would jump by 2³² increments
    # (1 647 099 rad); a stalled test machine only lengthens a step (20 rad = a 1 s stall).
    assert all(0.0 <= step < 20.0 for step in steps), (min(steps), max(steps))
    assert positions[-1] - positions[0] > 0.2 * 50          # it kept moving forward
    assert positions[-1] > 2 ** 31 / INCREMENTS_PER_RADIAN   # beyond the int32 range


#: What the driver sends on the PDO ids: per cycle RPDO1 and RPDO2 of each drive, then SYNC.
MASTER_PDO_IDS = (0x080, 0x201, 0x202, 0x301, 0x302)


def rpdo1_periods(recorder: FrameRecorder, since: float) -> list[list[tuple]]:
    """Node 1's RPDO1s per SYNC period from ``since``, in bus order.

    (bus time, (controlword, velocity), sent by the cycle) each; the first period is partial,
    the last, still open, is left out. In a cycle RPDO2 follows RPDO1; a setpoint sent at once
    is RPDO1s alone.
    """
    frames = [m for _, m in recorder.since(since) if m.arbitration_id in MASTER_PDO_IDS]
    periods: list[list[tuple]] = [[]]
    for msg, following in zip(frames, frames[1:]):
        if msg.arbitration_id == 0x080:
            periods.append([])
        elif msg.arbitration_id == 0x201:
            periods[-1].append((msg.timestamp, struct.unpack('<Hi', bytes(msg.data)),
                                following.arbitration_id == 0x301))
    return periods[:-1]


def test_setpoint_succeeds_going_out_between_cycles_within_the_inhibit_time(rig):
    r = rig(control_rate=20.0, rpdo_inhibit_time=0.02, record=True)   # cycles 50 ms apart
    r.enable()
    r.run((1.0, 1.0))
    seen = len(r.feedback)
    r.wait(lambda: len(r.feedback) >= seen + 5, 'five quiet cycles')
    # The period a new setpoint arrives in carries it twice: at once, and in the cycle's
    # RPDO1 refresh just before the next SYNC. A cycle-only driver would send it once. It is
    # set just after a SYNC, 50 ms before the next cycle; should the control thread still
    # run late enough for that cycle to be due, the cycle carries it alone, and another
    # value is tried.
    sent_between_cycles = False
    for value, increments in ((3.0, 7823), (2.0, 5215)) * 5:   # 3 × 2607.5946 = 7822.8, …
        r.recorder.wait_for(0x080, since=time.monotonic(), timeout=MOTION_TIMEOUT,
                            what='SYNC')
        start = time.monotonic()
        r.controller.set_velocity_setpoints([value, value])

        def carrying() -> list[list[tuple]]:
            return [p for p in rpdo1_periods(r.recorder, start)
                    if any(data == (0x0F, increments) for _, data, _ in p)]
        r.wait(carrying, f'a SYNC period carrying {value} rad/s')
        period = [(data, by_cycle) for _, data, by_cycle in carrying()[0]]
        if period[0][1]:
            assert period == [((0x0F, increments), True)], period
            continue
        assert period == [((0x0F, increments), False), ((0x0F, increments), True)], period
        sent_between_cycles = True
        break
    assert sent_between_cycles, 'ten new setpoints, each went out with a cycle only'
    # A stream far faster than the inhibit time (1 kHz) for ten periods: each carries the
    # cycle's frame, and the frames sent at once are 20 ms apart at least by the control
    # loop's clock. Bus times also hold each send's delay after its decision, which shortens
    # the span from the first one by up to that delay: 2 frames (40 ms) are left for it.
    burst = time.monotonic()
    deadline = burst + MOTION_TIMEOUT
    value = 3.0
    while len(r.recorder.matching(0x080, since=burst)) < 11:
        assert time.monotonic() < deadline, 'no ten SYNC periods within the stream'
        value = 7.0 - value                                   # 3, 4, 3, 4 …
        r.controller.set_velocity_setpoints([value, value])
        time.sleep(0.001)                                     # the stream's pace
    periods = rpdo1_periods(r.recorder, burst)[1:]
    assert len(periods) >= 9 and all(
        [by_cycle for _, _, by_cycle in p].count(True) == 1 for p in periods), periods
    at_once = [t for p in periods for t, _, by_cycle in p if not by_cycle]
    assert at_once, 'no setpoint of the stream went out between cycles'
    span = at_once[-1] - at_once[0]
    assert len(at_once) <= 1 + span / 0.02 + 2, (len(at_once), span)


def test_setpoint_timeout_succeeds_commanding_zero(rig):
    r = rig(setpoint_timeout=0.3)
    r.enable()
    r.run((5.0, 5.0))
    # Counted from a status that shows the last setpoints still in force (one lock holds
    # both): a test thread stalled for 0.3 s in run() already saw them time out.
    counted = []

    def in_force() -> bool:
        r.controller.set_velocity_setpoints([5.0, 5.0])
        status = r.controller.status()
        if all(d.velocity_command == 5.0 for d in status.drives):
            counted.append(status.setpoint_timeouts)
        return bool(counted)
    r.wait(in_force, 'the last setpoints in force')
    # No further setpoints: after 0.3 s the controller itself sends zero.
    r.wait(lambda: r.speed_near(0, 0.0, 0.05) and r.speed_near(1, 0.0, 0.05),
           'rollers stopped by the setpoint timeout')
    assert r.drive_value(1, 0x60FF) == 0 and r.drive_value(2, 0x60FF) == 0
    assert r.controller.status().setpoint_timeouts == counted[0] + 2     # one per drive
    assert r.controller.status().enabled                       # stopped, still enabled


def test_setpoints_fail_when_not_finite_changing_nothing(rig):
    r = rig(setpoint_timeout=10.0)      # the setpoints stay in force while the test reads
    r.enable()
    r.run((3.0, 3.0))
    with pytest.raises(ValueError, match='non-finite'):
        r.controller.set_velocity_setpoints([math.nan, 1.0])
    with pytest.raises(ValueError, match='non-finite'):
        r.controller.set_torque_offsets([0.0, math.inf])
    assert r.drive_value(1, 0x60FF) == 7823      # 3 × 2607.5946 = 7822.78, unchanged
    assert r.drive_value(2, 0x60B2) == 0


# -- faults and recovery --------------------------------------------------------------------
def test_drive_power_loss_succeeds_stopping_the_other_and_recovering_disabled(rig):
    r = rig()
    r.enable()
    r.run((5.0, 5.0))
    r.robot.power_off(2)
    r.wait(lambda: r.drive_status(1).link is LinkState.LOST, 'node 2 lost')
    assert r.drive_status(1).problem.startswith('no heartbeat for')
    assert 'node 0x02 lost' in r.controller.status().stop_reason
    # The other one is quick-stopped and disabled, although setpoints keep coming.
    r.wait(lambda: (r.controller.set_velocity_setpoints([5.0, 5.0]) or
                    r.robot.cia402_state(1) is State.SWITCH_ON_DISABLED),
           'node 1 quick-stopped to SWITCH ON DISABLED')
    r.wait(lambda: abs(r.motor_speed(0)) < 0.2, 'node 1 motor at rest')
    accepted, message = r.controller.request_enable(True)
    assert not accepted and 'node 0x02 lost' in message
    r.robot.power_on(2)          # boot-up with the default dictionary
    r.wait(lambda: r.drive_status(1).configurations == 2, 'node 2 configured again')
    assert r.drive_value(2, 0x6060) == 9 and r.drive_value(2, 0x1A01, 1) == 0x60640020
    assert r.robot.cia402_state(2) is State.SWITCH_ON_DISABLED   # back, but not enabled
    assert not r.controller.status().enable_requested
    r.enable()
    r.run((5.0, 5.0))


def test_drive_power_loss_succeeds_re_enabling_by_itself_with_auto_enable(rig):
    r = rig(auto_enable=True)
    r.wait(lambda: r.controller.status().enabled, 'enabled without a request')
    r.robot.power_off(1)
    r.wait(lambda: r.drive_status(0).link is LinkState.LOST, 'node 1 lost')
    r.robot.power_on(1)
    r.wait(lambda: r.drive_status(0).configurations == 2 and all(
        r.drive_status(i).cia402_state == 'SWITCH ON DISABLED' for i in (0, 1)),
        'node 1 back, both disabled')
    # The cause is gone, but no setpoint came since the stop: nobody is commanding the
    # robot, so it stays disabled (five cycles seen, feedback sets from 10 ms each).
    seen = len(r.feedback)
    r.wait(lambda: len(r.feedback) >= seen + 5, 'five more feedback sets')
    assert not r.controller.status().enabled and r.controller.status().enable_requested
    r.controller.set_velocity_setpoints([0.0, 0.0])
    r.wait(lambda: r.controller.status().enabled, 'both enabled again')
    r.run((4.0, -4.0))


def test_emcy_succeeds_stopping_both_and_reset_faults_recovers(rig):
    r = rig()
    r.enable()
    r.run((5.0, 5.0))
    r.robot.inject_fault(1, 0x2310)
    r.wait(lambda: r.drive_status(0).cia402_state == 'FAULT', 'node 1 in FAULT')
    status = r.controller.status()
    assert status.stop_reason == ('node 0x01: EMCY 0x2310 continuous over-current '
                                  '(error register 0x03)')   # generic | current bits
    assert status.drives[0].fault_latched
    r.wait(lambda: r.robot.cia402_state(2) is State.SWITCH_ON_DISABLED, 'node 2 stopped')
    accepted, message = r.controller.request_enable(True)
    assert not accepted and 'node 0x01 in FAULT' in message
    assert r.controller.reset_faults() == (True, 'fault reset: node 0x01')
    r.wait(lambda: r.drive_status(0).cia402_state == 'SWITCH ON DISABLED', 'node 1 reset')
    assert r.robot.cia402_state(1) is State.SWITCH_ON_DISABLED
    assert not r.controller.status().drives[0].fault_latched
    r.enable()
    r.run((5.0, 5.0))


def test_emcy_fails_to_reset_while_the_fault_persists(rig):
    r = rig(transition_timeout=0.3)
    r.enable()
    r.robot.inject_fault(2, 0x4210, persistent=True)
    r.wait(lambda: r.drive_status(1).cia402_state == 'FAULT', 'node 2 in FAULT')
    r.controller.reset_faults()
    r.wait(lambda: r.drive_status(1).stalled is not None, 'the reset reported as stalled')
    assert r.drive_status(1).stalled == ('fault reset (controlword 0x80) not acknowledged in '
                                         'FAULT within 0.3 s')
    assert r.robot.cia402_state(2) is State.FAULT
    r.robot.clear_fault(2)
    r.controller.reset_faults()
    r.wait(lambda: r.robot.cia402_state(2) is State.SWITCH_ON_DISABLED, 'reset succeeds now')


def test_master_loss_succeeds_drives_stop_by_themselves(rig):
    r = rig()
    r.enable()
    r.run((8.0, -8.0))
    # The driver dies: its interface goes away and never comes back.
    r.reopen_allowed = False
    r.driver_buses[-1].shutdown()
    # No SYNC, RPDO or master heartbeat: each drive quick-stops on its own (0x6007 = 3).
    r.wait(lambda: all(r.robot.cia402_state(n) is State.SWITCH_ON_DISABLED for n in (1, 2)),
           'both drives quick-stopped by themselves')
    r.wait(lambda: abs(r.motor_speed(0)) < 0.2 and abs(r.motor_speed(1)) < 0.2,
           'both motors at rest')
    status = r.controller.status()
    assert not status.bus.connected
    assert 'interface gone (test)' in status.bus.last_error


@pytest.mark.parametrize('failure', ['interface vanishes', 'bus-off error frame'])
def test_bus_failure_succeeds_reconnecting_and_resuming(rig, failure):
    r = rig()
    r.enable()
    r.run((5.0, 5.0))
    if failure == 'interface vanishes':
        # Gone long enough for the drives to stop by themselves (and report it, unheard).
        r.reopen_allowed = False
        r.driver_buses[-1].shutdown()
        r.wait(lambda: all(r.robot.cia402_state(n) is State.SWITCH_ON_DISABLED
                           for n in (1, 2)), 'drives stopped without their master')
        assert not r.controller.status().bus.connected
        r.reopen_allowed = True            # the interface is back: the next attempt opens it
    else:
        # SocketCAN reports bus-off as an error frame with class CAN_ERR_BUSOFF (0x40).
        r.robot.send_frames([can.Message(is_error_frame=True, arbitration_id=0x40)])
    r.wait(lambda: r.controller.status().bus.reconnects == 1, 'one reconnect')
    assert 'CAN bus failed' in r.controller.status().stop_reason
    r.wait_operational()
    assert all(d.configurations == 2 for d in r.controller.status().drives)
    assert not r.controller.status().enable_requested   # a bus failure dropped the request
    r.enable()
    r.run((5.0, 5.0))


def test_malformed_frames_succeed_ignored_and_counted(rig):
    r = rig()
    r.enable()
    r.run((5.0, 5.0))
    std = {'is_extended_id': False}
    r.robot.send_frames([
        can.Message(arbitration_id=0x181, data=bytes(3), **std),      # TPDO1, 3 of 6 bytes
        can.Message(arbitration_id=0x282, data=bytes(8), **std),      # TPDO2, 8 of 6 bytes
        can.Message(arbitration_id=0x701, data=b'', **std),           # empty heartbeat
        can.Message(arbitration_id=0x082, data=bytes(4), **std),      # EMCY, 4 of 8 bytes
        can.Message(arbitration_id=0x123, data=bytes(8), **std),      # nobody's id
        can.Message(arbitration_id=0x7FF, data=b'\xff' * 8, **std),   # garbage
        can.Message(arbitration_id=0x181, is_remote_frame=True, dlc=6, **std),
        can.Message(arbitration_id=0x1ABCDE, data=bytes(8), is_extended_id=True),
    ])
    expected = {'wrong length': 4, 'unknown id': 2, 'remote frame': 1, 'extended id': 1}
    r.wait(lambda: r.controller.status().bus.rejected_frames == expected, f'counts {expected}')
    status = r.controller.status()
    assert status.enabled and status.stop_reason is None
    assert all(d.link is LinkState.OPERATIONAL and not d.fault_latched for d in status.drives)
    r.run((5.0, 5.0))                     # still tracking, no jump from the short TPDO


def test_shutdown_succeeds_zeroing_disabling_and_leaving_operational(rig):
    r = rig()
    r.enable()
    r.run((6.0, 6.0))
    r.controller.stop()
    # stop() returns once both drives reported SWITCH ON DISABLED after their quick stop.
    for node_id, axis in ((1, 0), (2, 1)):
        assert r.robot.cia402_state(node_id) is State.SWITCH_ON_DISABLED
        assert r.robot.nmt_state(node_id) == 'PRE-OPERATIONAL'
        assert r.drive_value(node_id, 0x60FF) == 0
        assert abs(r.motor_speed(axis)) < 0.5
    r.controller.stop()                   # idempotent


# -- bus statistics and the CAN log -----------------------------------------------------------
#: Worst-case frame length by data bytes, 11-bit id, by hand from Davis et al. 2007 Eq. 1:
#: 34 + 8n stuffed bits, 13 not, ⌊(33 + 8n) / 4⌋ stuff bits.
FRAME_BITS = {0: 55, 1: 65, 2: 75, 6: 115, 8: 135}


def test_bus_load_succeeds_matching_the_frames_on_the_wire(rig):
    r = rig(tap=True)
    r.enable()
    r.run((5.0, 5.0))
    seen = len(r.feedback)
    r.wait(lambda: len(r.feedback) > seen + 120, 'over a second of steady traffic')
    before = time.monotonic()
    load = r.controller.status().bus.load_percent
    after = time.monotonic()
    frames = list(r.tapped)

    def percent(start: float, end: float) -> float:
        return 100.0 * sum(FRAME_BITS[len(m.data)] for t, m in frames
                           if start < t <= end) / 1_000_000
    # The meter's window is the second up to a moment between before and after, and holds
    # the frames the driver's bus sent or received in it, as the tap times them (a frame
    # received late is late for both). Apart by at most the frame each of the three driver
    # threads has between tap and meter: 3 × 135 bits = 0.04 %.
    assert percent(after - 1.0, before) - 0.1 <= load <= percent(before - 1.0, after) + 0.1
    # At the nominal rate, per 10 ms: SYNC 55 + 2 RPDO1 115 + 2 RPDO2 75 + 2 TPDO1 115 +
    # 2 TPDO2 115 = 895 bits, and per second 10 × (2 drive + 1 master) heartbeats of 65:
    # 9.15 %. Less if cycles were late. More by frames received late from before the window
    # (0.6 % on a loaded machine; 1.5 % is over twice that), but never by a burst of the
    # loop after a late cycle: its deadlines are a period apart, so a second holds at most
    # 1 s / 10 ms + 3 cycle starts and their SYNCs (+1 begun before it).
    assert load <= 9.145 + 1.5
    syncs = [t for t, m in frames if m.arbitration_id == 0x080 and before - 1.0 < t <= before]
    assert 0 < len(syncs) <= 104, len(syncs)
    jitter = r.controller.status().bus.sync_jitter
    assert jitter.count > 100 and math.isfinite(jitter.std)


@pytest.mark.parametrize('extension', ['.log', '.asc', '.blf'])
def test_can_log_succeeds_decoding_every_frame_both_directions(rig, tmp_path, extension):
    path = tmp_path / f'bus{extension}'
    r = rig(can_log_file=str(path))
    r.enable()
    r.run((10.0, -5.0))
    logged = r.controller.status().bus.frames_logged
    r.controller.stop()
    frames = list(can.LogReader(str(path)))
    assert len(frames) >= logged > 100
    tx_ids = {0x000, 0x080, 0x601, 0x602, 0x201, 0x202, 0x301, 0x302, 0x77F}
    rx_ids = {0x581, 0x582, 0x181, 0x182, 0x281, 0x282, 0x701, 0x702}
    for msg in frames:
        assert msg.arbitration_id in tx_ids | rx_ids, hex(msg.arbitration_id)
        assert msg.is_rx == (msg.arbitration_id in rx_ids), hex(msg.arbitration_id)

    # Decoded in order for node 1: the expedited SDO write of 0x6060 = 9 (2F 60 60 00 09),
    # its confirmation (60 60 60 00), then NMT start (01 01); SYNC goes out meanwhile.
    def first(predicate, after: int = -1) -> int:
        return next(i for i, m in enumerate(frames) if i > after and predicate(m))
    write = first(lambda m: m.arbitration_id == 0x601
                  and bytes(m.data[:5]) == bytes([0x2F, 0x60, 0x60, 0x00, 0x09]))
    confirm = first(lambda m: m.arbitration_id == 0x581
                    and bytes(m.data[:4]) == bytes([0x60, 0x60, 0x60, 0x00]), write)
    start = first(lambda m: m.arbitration_id == 0x000 and bytes(m.data) == b'\x01\x01',
                  confirm)
    first(lambda m: m.arbitration_id == 0x080 and len(m.data) == 0, start)
    # RPDO1 of node 1 while running: controlword 0x000F, 0x60FF = 26076 (10 rad/s).
    rpdo1 = [struct.unpack('<Hi', bytes(m.data)) for m in frames if m.arbitration_id == 0x201]
    assert (0x0F, 26076) in rpdo1
    # TPDO1 of node 2: OPERATION ENABLED and about −13038 increments/s (−5 rad/s).
    tpdo1 = [struct.unpack('<Hi', bytes(m.data)) for m in frames if m.arbitration_id == 0x182]
    assert any(state_from_statusword(word) is State.OPERATION_ENABLED
               and abs(velocity + 13038) < 150 for word, velocity in tpdo1)
    # Heartbeats: the drives' OPERATIONAL (0x05) received, the master's sent.
    assert any(bytes(m.data) == b'\x05' for m in frames if m.arbitration_id == 0x701)
    assert any(bytes(m.data) == b'\x05' and not m.is_rx for m in frames
               if m.arbitration_id == 0x77F)
