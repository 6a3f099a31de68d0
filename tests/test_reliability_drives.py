"""Reliability at the drives and the odometry.

A drive losing power, a drive fault (EMCY), the position counter wrapping, joint states out of
order or repeated, and a demand beyond the floor's grip (acceleration or slope).

All against the real nodes over DDS, driver_node on its embedded simulator. Hand numbers
(R = 25 mm, α = π/4): 0.5 m/s straight ahead is w1 = w2 = 0.5 / (√2 R) = 14.1421 rad/s =
36 877 increments/s; grip μ_T λ M g = 0.1 × 0.5 × 11 × 9.80665 = 5.39 N on a μ_T = 0.1 floor,
so 2 m/s² (22 N) slips; on a 0.5 rad slope M g sin β = 51.7 N exceeds the grip
0.8 × 0.5 × M g cos β = 37.9 N: the platform slides while the rollers hold.
"""

from __future__ import annotations

import bisect
import collections
import math
import time
from typing import Callable

import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped
from reliability_cases import bound
from reliability_support import (AT_REST, JOINTS, LENIENT_WATCH, TIMEOUT, Stream, Suite,
                                 at_rest, near, published_at, settled_since)
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from support import FrameRecorder, Inbox, stamp_seconds, wait_for

from omniball_common.cia402 import State, state_from_statusword
from omniball_common.ros import diagnostics

CRUISE = 0.5 / (math.sqrt(2.0) * 0.025)     # 14.1421 rad/s
OVER_CURRENT = 'node 0x01: EMCY 0x2310 continuous over-current (error register 0x03)'
#: From a drive stopping to rest: the quick-stop ramp (0x6085) takes 14.14 rad/s to rest
#: in 0.18 s.
QUICK_STOP_RAMP = 0.3
#: How long before its stamp an odom's roller positions can have been sampled. The stamp is
#: that of the joint_states it integrated, taken when the driver has the drives' TPDOs,
#: which a loaded machine can delay after the drives sampled them on SYNC (0.23 s measured).
SAMPLE_LAG = 0.5


def left_enabled(wire: FrameRecorder, node_id: int, since: float) -> float | None:
    """Return when the drive first reported a state other than OPERATION ENABLED after ``since``.

    The state is the TPDO1 statusword, sampled on SYNC; the time is the frame's send stamp;
    None before it has.
    """
    for sent, msg in wire.sent(0x180 + node_id, since):
        statusword = int.from_bytes(bytes(msg.data[:2]), 'little')
        if len(msg.data) == 6 and state_from_statusword(statusword) is not \
                State.OPERATION_ENABLED:
            return sent
    return None


def still(joint: str) -> Callable[[JointState], bool]:
    """joint_states with ``joint`` below the standstill speed (the others as they are)."""
    def condition(msg) -> bool:
        names = list(msg.name)
        return joint in names and abs(msg.velocity[names.index(joint)]) < AT_REST
    return condition


def xy(msg) -> tuple[float, float]:
    return msg.pose.pose.position.x, msg.pose.pose.position.y


def follows_the_truth(probe, since: float, start_odom, start_truth) -> None:
    """Check that every odom since ``since`` follows the ground truth.

    Every odom since ``since`` has moved from ``start_odom`` as the ground truth had from
    ``start_truth`` at some moment of the SAMPLE_LAG before its stamp, within 2 cm + 2 %:
    it may lag the truth by that much (see SAMPLE_LAG), never run ahead of it, nor jump.
    """
    truths = sorted((stamp_seconds(t), [a - b for a, b in zip(xy(t), xy(start_truth))])
                    for t in probe.truth.since(since))
    stamps = [t for t, _ in truths]
    for odom in probe.odom.since(since):
        stamp = stamp_seconds(odom)
        moved = [a - b for a, b in zip(xy(odom), xy(start_odom))]
        # The truth's path from stamp - SAMPLE_LAG to stamp (interpolated at both ends).
        inside = truths[bisect.bisect_right(stamps, stamp - SAMPLE_LAG):
                        bisect.bisect_left(stamps, stamp)]
        path = ([truth_at(truths, stamps, stamp - SAMPLE_LAG)]
                + [position for _, position in inside] + [truth_at(truths, stamps, stamp)])
        error, truly = min(distance_to_segment(moved, a, b) for a, b in zip(path, path[1:]))
        assert error < 0.02 + 0.02 * math.hypot(*truly), (moved, truly, stamp)


def truth_at(truths: list, stamps: list[float], stamp: float) -> list[float]:
    """Return the truth's position at ``stamp``, linear between the samples around it."""
    n = bisect.bisect_left(stamps, stamp)
    if n == 0 or n == len(truths):
        return truths[min(n, len(truths) - 1)][1]
    (t0, p0), (t1, p1) = truths[n - 1], truths[n]
    f = 0.0 if t1 == t0 else (stamp - t0) / (t1 - t0)
    return [a + f * (b - a) for a, b in zip(p0, p1)]


def distance_to_segment(point, a, b) -> tuple[float, list[float]]:
    """Distance from ``point`` to the segment a-b, and the nearest point of it."""
    ab = [bb - aa for aa, bb in zip(a, b)]
    length2 = sum(c * c for c in ab)
    f = 0.0 if length2 == 0.0 else max(0.0, min(1.0, sum(
        (pp - aa) * c for pp, aa, c in zip(point, a, ab)) / length2))
    nearest = [aa + f * c for aa, c in zip(a, ab)]
    return math.dist(point, nearest), nearest


def wait_for_odom_after(probe, stamp: float) -> None:
    """Wait for an odom stamped at or after ``stamp`` (monotonic, a joint_states stamp)."""
    probe.odom.wait_for(lambda m: bool(m) and published_at(m[-1]) >= stamp - 1e-6, 5.0,
                        'an odom of the rollers at rest')


# -- one drive loses power ------------------------------------------------------------------------
@pytest.mark.parametrize('auto_enable', [False, True], ids=['enable-service', 'auto-enable'])
def test_drive_power_loss_fails_to_keep_the_other_running(ros, capfd, record_property,
                                                          auto_enable):
    # The drives watch the master leniently (not this test's subject); the driver watches
    # them with the default heartbeat_timeout.
    suite = Suite(ros, driver={'auto_enable': auto_enable,
                               'master_timeout': LENIENT_WATCH['master_timeout']},
                  cmd_vel={}, truth=False)
    probe = suite.wait_ready()
    wire = FrameRecorder(suite.driver.simulator.channel)
    try:
        power_loss_and_recovery(suite, probe, wire, record_property, auto_enable)
    finally:
        wire.close()
    logs = capfd.readouterr().err
    assert 'stopping the drives: node 0x02 lost: no heartbeat for' in logs
    # Its boot-up heard while lost, or a retry under way as it came back.
    assert ('node 0x02 is back: configuring it' in logs
            or 'node 0x02 is back: configured again' in logs), logs


def power_loss_and_recovery(suite: Suite, probe, wire: FrameRecorder, record_property,
                            auto_enable: bool) -> None:
    robot = suite.robot
    with Stream(lambda: probe.twist(0.5), rate=20.0):
        probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers at 14.14 rad/s')
        lost = time.monotonic()
        robot.power_off(2)
        wait_for(lambda: left_enabled(wire, 1, lost) is not None, 5.0,
                 'drive 1 leaving OPERATION ENABLED')
        stop = left_enabled(wire, 1, lost) - lost
        probe.joint_states.wait_for(lambda m: bool(m) and still('roller_1_joint')(m[-1]), 5.0,
                                    'roller 1 at rest')
        rest = settled_since(probe.joint_states, lost, still('roller_1_joint')) - lost
        assert stop <= bound('drive_power_loss'), stop
        assert rest <= bound('drive_power_loss') + QUICK_STOP_RAMP, rest
        record_property('power loss: other drive stopping [s]', round(stop, 3))
        record_property('power loss: other roller at rest [s]', round(rest, 3))
        status = probe.wait_status('roller_2_joint drive', lambda v: v.get('_message', '')
                                   .startswith('lost: no heartbeat for'), 'roller_2 ERROR lost')
        assert status['_level'] == diagnostics.ERROR and status['node id'] == '0x02'
        assert 'node 0x02 lost: no heartbeat' in probe.status('CAN bus')['stop reason']
        probe.joint_states.wait_for(lambda m: list(m[-1].name) == ['roller_1_joint'], 5.0,
                                    'joint_states of roller 1 alone')
        response = probe.enable()
        assert not response.success
        assert response.message.startswith('cannot enable: node 0x02 lost: no heartbeat')
        # Power returns: boot-up, re-configured, and (without auto_enable) disabled.
        robot.power_on(2)
        controller = suite.driver.controller
        wait_for(lambda: controller.status().drives[1].configurations == 2, 10.0,
                 'drive 2 configured again')
        if not auto_enable:
            probe.joint_states.wait_for(lambda m: list(m[-1].name) == JOINTS, 5.0,
                                        'both joints again')
            assert not controller.status().enable_requested
            assert [robot.cia402_state(n) for n in (1, 2)] == [State.SWITCH_ON_DISABLED] * 2
            assert probe.enable().success
        probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers turning again')


# -- a drive fault --------------------------------------------------------------------------------
def test_drive_fault_fails_to_keep_either_running_and_reset_recovers(ros, capfd,
                                                                     record_property):
    suite = Suite(ros, driver=LENIENT_WATCH, cmd_vel={}, truth=False)
    probe = suite.wait_ready()
    robot = suite.robot
    wire = FrameRecorder(suite.driver.simulator.channel)
    try:
        with Stream(lambda: probe.twist(0.5), rate=20.0):
            probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers at 14.14 rad/s')
            faulted = time.monotonic()
            robot.inject_fault(1, 0x2310)
            wait_for(lambda: left_enabled(wire, 2, faulted) is not None, 5.0,
                     'drive 2 leaving OPERATION ENABLED')
            stop = left_enabled(wire, 2, faulted) - faulted
            probe.wait_speeds(at_rest, 'both rollers at rest')
            rest = settled_since(probe.joint_states, faulted, lambda m: list(m.name) == JOINTS
                                 and at_rest(list(m.velocity))) - faulted
            assert stop <= bound('drive_fault'), stop
            assert rest <= bound('drive_fault') + QUICK_STOP_RAMP, rest
            record_property('EMCY: other drive stopping [s]', round(stop, 3))
            record_property('EMCY: rollers at rest [s]', round(rest, 3))
            fault_reported_and_reset(suite, probe)
    finally:
        wire.close()
    assert f'stopping the drives: {OVER_CURRENT}' in capfd.readouterr().err


def fault_reported_and_reset(suite: Suite, probe) -> None:
    """Check the fault is named, enable refused until reset_faults, then running again."""
    robot = suite.robot
    status = probe.wait_status('roller_1_joint drive',
                               lambda v: v.get('_message') == f'FAULT: {OVER_CURRENT}',
                               'roller_1 ERROR with the decoded EMCY')
    assert status['_level'] == diagnostics.ERROR and status['last EMCY'] == OVER_CURRENT
    response = probe.enable()
    assert not response.success and 'node 0x01 in FAULT (call reset_faults)' in \
        response.message
    response = probe.reset_faults()
    assert response.success and response.message == 'fault reset: node 0x01'
    wait_for(lambda: robot.cia402_state(1) is State.SWITCH_ON_DISABLED, 5.0,
             'drive 1 out of FAULT')
    wait_for(lambda: suite.driver.controller.status().drives[0].cia402_state ==
             'SWITCH ON DISABLED', 5.0, 'the driver seeing it')
    assert probe.enable().success
    probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers turning again')


# -- position wrap --------------------------------------------------------------------------------
def test_position_wrap_succeeds_keeping_the_odometry_continuous(ros):
    suite = Suite(ros, driver=LENIENT_WATCH, cmd_vel={}, dynamics={})
    probe = suite.wait_ready()
    robot = suite.robot
    # At rest, 0x6064 of both drives is set 60 000 increments below the int32 wrap (a
    # homing offset, seen once as a jump the odometry refuses); at 36 877 increments/s
    # the counters wrap 1.6 s into the run.
    for node_id in (1, 2):
        robot.preset_position(node_id, 2 ** 31 - 60_000)
    probe.wait_status(': odometry', lambda v: v.get('joint_states rejected impossible_jump')
                      == '1', 'the preset refused once as a jump')
    start_odom, start_truth = probe.odom.last(), probe.truth.last()
    begin = time.monotonic()
    with Stream(lambda: probe.twist(0.5), rate=20.0):
        wait_for(lambda: all(robot.drive(n).value(0x6064) < 0 for n in (1, 2)), 10.0,
                 'both counters wrapped', probe.joint_states.arrived)
        wrapped = time.monotonic()
        probe.joint_states.wait_for(lambda m: published_at(m[-1]) > wrapped + 0.3, 5.0,
                                    'joint_states of 0.3 s after the wrap')
    probe.wait_speeds(at_rest, 'rollers at rest')
    wait_for_odom_after(probe, published_at(probe.joint_states.last()))
    end_odom, end_truth = probe.odom.last(), probe.truth.last()
    odom_travel = math.dist(xy(end_odom), xy(start_odom))
    truth_travel = math.dist(xy(end_truth), xy(start_truth))
    # 1.6 s at up to 0.5 m/s: about 0.9 m, and the odometry within 2 % + 1 cm of the truth.
    assert truth_travel > 0.7, truth_travel
    assert abs(odom_travel - truth_travel) < 0.02 * truth_travel + 0.01, (odom_travel,
                                                                          truth_travel)
    # Continuous: all the way, the odometry's path stays on the truth's (a wrong unwrap
    # would jump by 2³² increments, i.e. 29 km).
    follows_the_truth(probe, begin, start_odom, start_truth)
    status = probe.status(': odometry')
    assert status['joint_states rejected impossible_jump'] == '1'
    # The roller angles too: forward only (but for the velocity loop rocking back up to
    # 0.05 rad, 1.3 mm at the roller, as it stops), and no step near the 1 647 099 rad
    # (2³² increments) of a wrong unwrap: 10 rad are 0.7 s at 14.14 rad/s, so even a
    # stalled machine stays far below.
    samples = [m.position for m in probe.joint_states.since(begin) if list(m.name) == JOINTS]
    for before, after in zip(samples, samples[1:]):
        for a, b in zip(before, after):
            assert -0.05 < b - a < 10.0, (a, b)
    assert samples[-1][0] > 2 ** 31 / (4096 * 4 / (2 * math.pi))   # beyond int32 range


# -- joint states out of order or repeated --------------------------------------------------------
class Echo:
    """Republishes every joint_states message once more, and the one before it again.

    A duplicate, then a message out of order, as a second path or a replayed bag would.
    """

    def __init__(self, ros) -> None:
        self.node = ros.node('echo')
        self._publisher = self.node.create_publisher(JointState, 'joint_states', 50)
        self._seen: collections.deque[tuple[int, int]] = collections.deque(maxlen=2000)
        self._previous: JointState | None = None
        self.node.create_subscription(JointState, 'joint_states', self._echo, 50)

    def _echo(self, msg: JointState) -> None:
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        if stamp in self._seen:
            return                           # one of ours, come back
        self._seen.append(stamp)
        self._publisher.publish(msg)
        if self._previous is not None:
            self._publisher.publish(self._previous)
        self._previous = msg


def test_out_of_order_and_duplicate_joint_states_fail_to_make_the_odometry_jump(ros):
    # Over DDS: handed the driver's sets directly, dynamics_node would drop the echoes as the
    # DDS copies of those very sets before the odometry saw them (test_intra_process.py).
    suite = Suite(ros, driver=LENIENT_WATCH, cmd_vel={},
                  dynamics={'use_intra_process_comms': False})
    probe = suite.wait_ready()
    Echo(ros)
    start_odom, start_truth = probe.odom.last(), probe.truth.last()
    begin = time.monotonic()
    with Stream(lambda: probe.twist(0.3, 0.2), rate=20.0):
        probe.wait_status(': odometry', lambda v: int(v.get('joint_states rejected duplicate',
                                                            0)) > 20
                          and int(v.get('joint_states rejected out_of_order', 0)) > 20,
                          'duplicates and out-of-order samples refused')
        # And far enough for the comparison below, however long the counts took.
        probe.truth.wait_for(lambda m: math.dist(xy(m[-1]), xy(start_truth)) > 0.3, TIMEOUT,
                             'the robot 0.3 m on')
    probe.wait_speeds(at_rest, 'rollers at rest')
    wait_for_odom_after(probe, published_at(probe.joint_states.last()))
    end_odom, end_truth = probe.odom.last(), probe.truth.last()
    odom_move = [e - s for e, s in zip(xy(end_odom), xy(start_odom))]
    truth_move = [e - s for e, s in zip(xy(end_truth), xy(start_truth))]
    distance = math.hypot(*truth_move)
    assert distance > 0.2, distance
    assert math.dist(odom_move, truth_move) < 0.02 * distance + 0.005, (odom_move, truth_move)
    run = probe.odom.since(begin)
    assert all(stamp_seconds(b) >= stamp_seconds(a) for a, b in zip(run, run[1:]))
    follows_the_truth(probe, begin, start_odom, start_truth)


# -- beyond traction ------------------------------------------------------------------------------
def test_acceleration_beyond_traction_fails_to_hide_the_slip(ros, record_property):
    floor = {'traction_coefficient': 0.1}
    suite = Suite(ros, driver=floor | LENIENT_WATCH, cmd_vel={}, dynamics=floor)
    probe = suite.wait_ready()
    margins = Inbox(probe.node, Float64, 'traction_margin', 50)
    ros.wait_for_publishers(margins.subscription)
    with Stream(lambda: probe.twist(1.0), rate=20.0):
        margins.wait_for(lambda m: any(x.data < 0.0 for x in m), 5.0, 'a negative margin')
        traction = probe.wait_status(': traction', lambda v: v.get('_message', '').startswith(
            'ball slips'), 'traction WARN about the slip')
        assert traction['_level'] == diagnostics.WARN
        assert traction['_message'] == 'ball slips: the demanded floor force exceeds the grip'
        simulator = probe.wait_status(': simulator', lambda v: v.get('_message', '').startswith(
            'odometry diverges from the ground truth by') and v['ball slipped'] == 'True',
            'divergence reported with the slip')
    # The odometry (roller positions) ran ahead of the truth (the ball slipped), at its
    # most: ahead of the truth of its own stamp, though its positions can be older
    # (SAMPLE_LAG), which only makes it look less ahead.
    truths = sorted((stamp_seconds(t), list(xy(t))) for t in probe.truth.messages)
    stamps = [t for t, _ in truths]
    ahead = max(xy(odom)[0] - truth_at(truths, stamps, stamp_seconds(odom))[0]
                for odom in probe.odom.messages)
    record_property('acceleration beyond traction: odometry ahead [m]', round(ahead, 3))
    assert ahead > 0.05, ahead
    assert simulator['_level'] == diagnostics.WARN
    assert simulator['_message'].endswith('(the ball slipped)')
    # Recovery: at rest the demand is within the grip again; the odometry error stays until
    # the odometry is set (here to the truth, as a localisation would).
    probe.wait_speeds(at_rest, 'rollers at rest')
    probe.wait_status(': traction', lambda v: v.get('_level') == diagnostics.OK,
                      'traction OK at rest')
    set_pose = probe.node.create_publisher(PoseWithCovarianceStamped, 'dynamics_node/set_pose',
                                           10)
    ros.wait_for_subscribers(set_pose)
    pose = PoseWithCovarianceStamped()
    pose.header.frame_id = 'odom'
    truth = probe.truth.last()
    pose.pose.pose.position.x, pose.pose.pose.position.y = xy(truth)
    pose.pose.pose.orientation.w = 1.0
    set_pose.publish(pose)
    probe.wait_status(': simulator', lambda v: v.get('_message') ==
                      'odometry follows the ground truth', 'odometry back on the truth')


def test_slope_beyond_traction_fails_to_hide_the_slide(ros):
    slope = {'slope_angle': 0.5}
    suite = Suite(ros, driver=slope | LENIENT_WATCH, cmd_vel={}, dynamics=slope)
    probe = suite.wait_ready()
    # Until the drives hold them the rollers turn freely and the odometry goes downhill with
    # the platform (the longer, the more loaded the machine): compare from when they hold.
    enabled = time.monotonic()
    probe.joint_states.wait_for(lambda m: published_at(m[-1]) > enabled and list(m[-1].name)
                                == JOINTS and at_rest(list(m[-1].velocity)), 5.0,
                                'rollers held')
    wait_for_odom_after(probe, published_at(probe.joint_states.last()))
    start_odom, start_truth = probe.odom.last(), probe.truth.last()
    # Holding still on 0.5 rad: the demand exceeds the grip, the platform slides downhill
    # (odom −x) with the rollers held, so the odometry, which counts roller turns, stays.
    traction = probe.wait_status(': traction', lambda v: v.get('_message', '').startswith(
        'ball slips'), 'traction WARN while holding')
    assert traction['_level'] == diagnostics.WARN and float(traction['traction margin']) < 0.0
    probe.wait_status(': simulator', lambda v: v.get('_message', '').startswith(
        'odometry diverges from the ground truth by') and v['ball slipped'] == 'True',
        'the slide reported, with the slip')
    # That status may come from a slip before the drives held (on a loaded machine the test
    # can get here within 0.1 s of the start): the slide compared is one after the start.
    probe.truth.wait_for(lambda m: xy(m[-1])[0] - xy(start_truth)[0] < -0.05, TIMEOUT,
                         'the platform 5 cm downhill of where it was held')
    slid = [a - b for a, b in zip(xy(probe.truth.last()), xy(start_truth))]
    counted = [a - b for a, b in zip(xy(probe.odom.last()), xy(start_odom))]
    assert slid[0] < -0.05 and math.hypot(*counted) < 0.1 * abs(slid[0]), (slid, counted)
    assert at_rest(probe.speeds())
