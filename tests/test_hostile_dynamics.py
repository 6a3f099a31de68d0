"""Hostile input to dynamics_node (issue 26), sent over real DDS as a user's tools would.

Issue 26, items 3, 4 and 6, and its crash item 1 for this node; sent over real DDS from
another participant as a user's tools would: the node lives, /odom and the feedforward are
not ruined, and the WARN or ERROR says what was wrong.

R = 25 mm, α = π/4: Δφ = (1, 1) rad moves K·2 = 0.0353553 m ahead, K = (√2/2) R. Stamps
of the "real" samples are taken from the probe's clock, the system clock dynamics_node
reads too, and start in the past so that no burst of them runs ahead of it.
"""

from __future__ import annotations

import math
import re

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Log
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Header
from std_srvs.srv import Trigger
from support import (REPO, ROSOUT_QOS, Inbox, start_executable, status_values, stop_process,
                     wait_for)
from test_dynamics_node import JOINTS, MS, T0, Rig, imu, joint_state, setpoint, start_node

S = 1_000_000_000
HOUR = 3600 * S
NODE = 'dynamics_node'


def now_ns(rig: Rig) -> int:
    return rig.probe.get_clock().now().nanoseconds


def heading(odom: Odometry) -> float:
    return 2.0 * math.atan2(odom.pose.pose.orientation.z, odom.pose.pose.orientation.w)


class Logs:
    """dynamics_node's lines on /rosout, as ``ros2 topic echo /rosout`` shows them."""

    def __init__(self, rig: Rig) -> None:
        self.inbox = Inbox(rig.probe, Log, '/rosout', ROSOUT_QOS)

    def wait(self, level: int, text: str, what: str) -> str:
        """Return the first line of ``level`` containing ``text``."""
        found: list[str] = []

        def logged(messages: list) -> bool:
            found[:] = [m.msg for m in messages
                        if m.name == NODE and m.level == level and text in m.msg]
            return bool(found)
        self.inbox.wait_for(logged, 10.0, what)
        return found[0]


def counted(rig: Rig, suffix: str, expected: dict[str, int], what: str) -> dict[str, str]:
    """Wait for a /diagnostics status of ``suffix`` with at least these counts."""
    return rig.diagnostic_values(
        suffix, lambda v: all(int(v[k]) >= n for k, n in expected.items()), what)


class Stream:
    """A sender on the probe's executor, publishing ``make()`` at ``rate`` Hz.

    As a driver or an IMU does; stopped on exit.
    """

    def __init__(self, rig: Rig, publisher, make, rate: float) -> None:
        self._rig, self._publisher, self._make = rig, publisher, make
        self._timer = rig.probe.create_timer(1.0 / rate, self._tick)

    def _tick(self) -> None:
        self._publisher.publish(self._make())

    def __enter__(self) -> Stream:
        return self

    def __exit__(self, *exc) -> None:
        self._rig.probe.destroy_timer(self._timer)


# -- item 3: one rule for a well-formed joint message ------------------------------------
def test_ambiguous_setpoints_fail_to_give_torque_and_the_warn_says_why(ros):
    start_node(ros, feedforward_accel_time_constant=0.0)
    rig = Rig(ros)
    logs = Logs(rig)
    bad = [
        # The driver took the last duplicate: 100 rad/s on roller_1.
        (['roller_1_joint', 'roller_2_joint', 'roller_1_joint'], [0.0, 0.0, 100.0]),
        (['roller_1_joint'], [100.0]),
        (['roller_1_joint', 'roller_2_joint\u200b'], [0.0, 100.0]),   # zero-width space
        # 1000 names, 999 values of 1e300: copied whole, a 14 KB log line.
        ([f'joint_{i}' for i in range(1000)], [1e300] * 999),
    ]
    for k, (names, velocities) in enumerate(bad):
        msg = JointState(name=names, velocity=velocities)
        msg.header.stamp = TimeMsg(sec=1000, nanosec=k * MS)
        rig.setpoints.publish(msg)
    # The next good setpoint gets its torque (at rest, flat floor: zero); the bad ones,
    # sent before it on a reliable topic, got none.
    rig.setpoints.publish(setpoint(T0 + 10 * MS, 0.0, 0.0))
    rig.torque.wait_for(lambda m: len(m) >= 1, 10.0, 'torque of the good setpoint')
    assert len(rig.torque.messages) == 1
    assert list(rig.torque.last().effort) == [0.0, 0.0]
    counted(rig, ': traction', {'roller_setpoints rejected malformed': 4}, 'four refused')
    for text in ('duplicate name', 'missing joint',
                 "unknown name: names ['roller_1_joint', 'roller_2_joint\\u200b']"):
        logs.wait(Log.WARN, f'roller_setpoints sample rejected (malformed): {text}', text)
    line = logs.wait(Log.WARN, 'roller_setpoints sample rejected (malformed): length mismatch',
                     'the 1000-entry setpoint')
    # Both arrays quoted to ~100 characters each and the count said: no 14 KB line.
    assert '(1000 items)' in line and '(999 items)' in line
    assert len(line) < 400, line


def test_ambiguous_joint_states_fail_to_move_the_odometry_and_are_counted(ros):
    start_node(ros)
    rig = Rig(ros)
    logs = Logs(rig)
    rig.anchor(T0, [0.0, 0.0])
    # roller_1 twice: "last wins" read it at 50 rad (a jump), "first wins" at 1 rad.
    rig.joints.publish(joint_state(T0 + 10 * MS, [1.0, 1.0, 50.0],
                                   names=JOINTS + ['roller_1_joint']))
    # A velocity array of the wrong length was ignored, and the sample taken.
    rig.joints.publish(joint_state(T0 + 20 * MS, [3.0, 3.0], [5.0]))
    # The good one: Δφ = (1, 1) from the anchor, x = 0.0353553.
    rig.joints.publish(joint_state(T0 + 30 * MS, [1.0, 1.0]))
    rig.odom.wait_for(lambda m: m and m[-1].header.stamp.nanosec == 30 * MS, 10.0,
                      'odometry of the good sample')
    rig.wait_for_pose(0.0353553, 0.0, 0.0, 'only the good sample counted')
    assert all(o.pose.pose.position.x <= 0.0353554 for o in rig.odom.messages)
    counted(rig, ': odometry', {'joint_states rejected malformed': 2}, 'both refused')
    logs.wait(Log.WARN, 'joint_states sample rejected (malformed): duplicate name', 'dup')
    logs.wait(Log.WARN, 'joint_states sample rejected (malformed): length mismatch: names '
              "['roller_1_joint', 'roller_2_joint'], velocity [5.0]", 'velocity length')


# -- item 4: stamps from the future, clocks that jump ------------------------------------
def test_joint_states_from_an_hour_ahead_fail_to_ruin_the_odometry(ros):
    start_node(ros)
    rig = Rig(ros)
    logs = Logs(rig)
    base = now_ns(rig) - 2 * S
    rig.anchor(base, [0.0, 0.0])
    t = rig.drive(base, (0.0, 0.0), (2.0, 2.0), 10)      # x = K·4 = 0.0707107
    rig.wait_for_pose(0.0707107, 0.0, 0.0, 'driven')
    # The attack: a 1e5 rad jump stamped an hour ahead (it passed the jump check,
    # 1e5 rad in 3600 s being 28 rad/s, and /odom went to 3538 m); then the real samples.
    # (Waiting for its WARN first: the node keeps the last 10 samples, and a burst right
    # behind it could push it out unread.)
    rig.joints.publish(joint_state(now_ns(rig) + HOUR, [1e5, 1e5]))
    line = logs.wait(Log.WARN, 'joint_states sample rejected (future_stamp): stamped ',
                     'the future stamp named')
    rig.drive(t, (2.0, 2.0), (3.0, 3.0), 10)              # x = K·6 = 0.1060660
    rig.wait_for_pose(0.1060660, 0.0, 0.0, 'the real samples integrated after it')
    assert all(o.pose.pose.position.x <= 0.1060661 for o in rig.odom.messages)
    counted(rig, ': odometry', {'joint_states rejected future_stamp': 1}, 'counted')
    lead = float(re.search(r'stamped (\d+\.\d+) s ahead of this node\'s clock', line)[1])
    assert abs(lead - 3600.0) < 10.0, line


def test_reset_and_set_pose_succeed_forgetting_a_stamp_the_stream_went_back_from(ros):
    # The sender's clock jumps back a minute (a restarted simulation, a clock corrected):
    # every sample is older than the last one taken. ~/reset_odometry and ~/set_pose take
    # the stream again at once, without waiting for the re-anchoring timeout.
    start_node(ros)
    rig = Rig(ros)
    base = now_ns(rig) - 2 * S
    rig.anchor(base, [0.0, 0.0])
    rig.drive(base, (0.0, 0.0), (2.0, 2.0), 4)
    rig.wait_for_pose(0.0707107, 0.0, 0.0, 'driven')
    back = base - 60 * S
    rig.joints.publish(joint_state(back, [2.0, 2.0]))
    counted(rig, ': odometry', {'joint_states rejected out_of_order': 1}, 'out of order')
    client = rig.probe.create_client(Trigger, '/dynamics_node/reset_odometry')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    wait_for(future.done, 10.0, 'reset_odometry')
    rig.wait_for_pose(0.0, 0.0, 0.0, 'reset')
    rig.anchor(back + 10 * MS, [2.0, 2.0])                 # taken: the reset forgot base
    rig.drive(back + 10 * MS, (2.0, 2.0), (3.0, 3.0), 4)   # Δφ = (1, 1): x = 0.0353553
    rig.wait_for_pose(0.0353553, 0.0, 0.0, 'moving on after the reset')
    # Again a minute back, then ~/set_pose (1, 2, 0): the odometry goes on from there.
    back2 = back - 60 * S
    rig.joints.publish(joint_state(back2, [3.0, 3.0]))
    counted(rig, ': odometry', {'joint_states rejected out_of_order': 2}, 'out of order')
    pose = PoseWithCovarianceStamped()
    pose.header.frame_id = 'odom'
    pose.pose.pose.position.x, pose.pose.pose.position.y = 1.0, 2.0
    pose.pose.pose.orientation.w = 1.0
    rig.set_pose.publish(pose)
    rig.wait_for_pose(1.0, 2.0, 0.0, 'set pose')
    rig.anchor(back2 + 10 * MS, [3.0, 3.0])
    rig.drive(back2 + 10 * MS, (3.0, 3.0), (4.0, 4.0), 4)
    rig.wait_for_pose(1.0353553, 2.0, 0.0, 'moving on after set_pose')


def test_joint_states_refused_for_a_second_are_taken_again_with_an_error(ros):
    # A driver whose clock runs an hour ahead, at 50 Hz, the robot standing: refused one by
    # one, then (after STAMP_REANCHOR_TIMEOUT, 1 s) taken again with an ERROR. Then it
    # drives 1 rad on both rollers: x = 0.0353553, stamped by the sender's clock.
    start_node(ros)
    rig = Rig(ros)
    logs = Logs(rig)
    rig.anchor(now_ns(rig) - S, [0.0, 0.0])
    positions = [0.0, 0.0]
    with Stream(rig, rig.joints, lambda: joint_state(now_ns(rig) + HOUR, positions), 50.0):
        line = logs.wait(Log.ERROR, 'joint_states: every sample refused for its stamp for 1 s;'
                         ' taking the stream again', 'the ERROR of re-anchoring')
        assert re.search(r'stamped \+(\d+\.\d+) s from this node', line), line
        values = counted(rig, ': odometry', {'joint_states rejected reanchored': 1,
                                             'joint_states rejected future_stamp': 1},
                         'the refusals and the re-anchoring counted')
        positions[:] = [1.0, 1.0]          # the stream's next samples: the robot moved
        rig.wait_for_pose(0.0353553, 0.0, 0.0, 'the stream followed again')
    assert values['joint_states rejected reanchored'] == '1'
    error = next(s for a in rig.diagnostics.messages for s in a.status
                 if s.name.endswith(': odometry') and s.level == DiagnosticStatus.ERROR)
    assert 'stamps refused' in error.message
    lead = rig.odom.last().header.stamp.sec - now_ns(rig) // S
    assert abs(lead - 3600) < 10                         # /odom follows the sender's clock
    assert all(o.pose.pose.position.x <= 0.0353554 for o in rig.odom.messages)


def test_imu_from_an_hour_ahead_fails_to_freeze_the_heading(ros):
    # Before: an orientation of π/2 stamped an hour ahead was taken, then every real sample
    # refused as out of order: the heading stuck at π/2 while the IMU turned to 0.3.
    start_node(ros, use_imu=True)
    rig = Rig(ros)
    ros.wait_for_subscribers(rig.imu)
    yaw = [0.0]
    with Stream(rig, rig.imu, lambda: imu(now_ns(rig), yaw[0]), 20.0):
        rig.diagnostic_values(': odometry', lambda v: v['heading source'] == 'imu_orientation',
                              'the first IMU orientation taken')
        # imu is best effort: the forged one is sent until the node has seen it.
        with Stream(rig, rig.imu, lambda: imu(now_ns(rig) + HOUR, math.pi / 2), 20.0):
            counted(rig, ': odometry', {'imu rejected future_stamp': 1}, 'forged imu refused')
        yaw[0] = 0.3
        rig.wait_for_pose(0.0, 0.0, 0.3, 'heading following the real IMU')
    assert all(abs(heading(o)) <= 0.3 + 1e-6 for o in rig.odom.messages)


# -- item 6: finite but absurd values ------------------------------------------------------
def test_imu_yaw_rate_of_1e300_fails_to_turn_the_heading(ros):
    start_node(ros, use_imu=True)
    rig = Rig(ros)
    logs = Logs(rig)
    ros.wait_for_subscribers(rig.imu)
    with Stream(rig, rig.imu, lambda: imu(now_ns(rig), None, 0.0), 20.0):
        rig.diagnostic_values(': odometry', lambda v: v['heading source'] == 'imu_yaw_rate',
                              'the yaw rate taken')
        with Stream(rig, rig.imu, lambda: imu(now_ns(rig), None, 1e300), 20.0):
            counted(rig, ': odometry', {'imu rejected impossible_yaw_rate': 1}, 'refused')
        # Integrated at rate 0 throughout: the heading is still 0 on a fresh /odom.
        n = len(rig.odom)
        rig.odom.wait_for(lambda m: len(m) > n + 5, 10.0, 'odometry after the refusal')
    assert all(heading(o) == 0.0 for o in rig.odom.messages)
    line = logs.wait(Log.WARN, 'imu sample rejected (impossible_yaw_rate): ', 'named')
    assert 'yaw rate 1e+300' in line


def test_set_pose_fails_on_absurd_values_and_odom_stays_finite(ros):
    start_node(ros)
    rig = Rig(ros)
    logs = Logs(rig)

    def pose(x: float = 0.0, covariance: dict[int, float] | None = None):
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = 'odom'
        msg.pose.pose.position.x = x
        msg.pose.pose.orientation.w = 1.0
        for index, value in (covariance or {}).items():
            msg.pose.covariance[index] = value
        return msg
    # Row-major 6×6: x is index 0, y index 7, their cross terms 1 and 6, yaw 35.
    rig.set_pose.publish(pose(x=1e300))
    rig.set_pose.publish(pose(covariance={0: 1e308}))                  # became inf on /odom
    rig.set_pose.publish(pose(covariance={0: -1.0, 7: -1.0, 35: 0.1}))  # published as given
    rig.set_pose.publish(pose(covariance={0: 1.0, 1: 2.0, 6: 2.0, 7: 1.0}))  # correlation 2
    rig.set_pose.publish(pose(x=1.0, covariance={0: 0.04, 1: -0.02, 6: -0.02, 7: 0.04}))
    odom = rig.wait_for_pose(1.0, 0.0, 0.0, 'the good pose, set after the bad ones')
    assert [odom.pose.covariance[i] for i in (0, 1, 6, 7)] == [0.04, -0.02, -0.02, 0.04]
    values = counted(rig, ': odometry', {'set_pose rejected': 4}, 'four refused')
    assert values['set_pose rejected impossible_position'] == '1'
    assert values['set_pose rejected impossible_variance'] == '1'
    assert values['set_pose rejected not_positive_semidefinite'] == '2'
    for odom in rig.odom.messages:
        assert all(math.isfinite(v) for v in odom.pose.covariance)
        assert abs(odom.pose.pose.position.x) <= 1.0
    logs.wait(Log.WARN, 'set_pose rejected (impossible_position): pose (1e+300, 0) m is '
              'further than 1e+07 m', 'the position named')
    logs.wait(Log.WARN, 'set_pose rejected (impossible_variance): the pose covariance has '
              'an entry of 1e+308', 'the variance named')
    logs.wait(Log.WARN, 'set_pose rejected (not_positive_semidefinite): ', 'not PSD')


# -- item 1 for dynamics_node: no field of a message can end the node --------------------
def test_stamps_that_are_no_time_fail_to_end_the_executable(ros):
    """Check that stamps that are no time fail to end the executable.

    Before: a setpoint stamped sec = −1 raised ValueError in Time(nanoseconds=…) and the
    process exited; a joint sample so stamped did the same in the next odometry tick.
    """
    config = REPO / 'src/omniball_dynamics/config/dynamics_node.yaml'
    process = start_executable('dynamics_node', ['--ros-args', '--params-file', str(config),
                                                 '-p', 'use_imu:=true'], ros.env())
    try:
        probe = ros.node('probe')
        odom = Inbox(probe, Odometry, 'odom')
        torque = Inbox(probe, JointState, 'feedforward_torque')
        diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics')
        joints = probe.create_publisher(JointState, 'joint_states', 10)
        setpoints = probe.create_publisher(JointState, 'roller_setpoints', 10)
        imus = probe.create_publisher(Imu, 'imu', 10)
        for publisher in (joints, setpoints, imus):
            ros.wait_for_subscribers(publisher, timeout=20.0)
        odom.wait_for(lambda m: len(m) >= 2, 20.0, 'odom from the executable')
        no_times = (TimeMsg(sec=-1), TimeMsg(sec=0, nanosec=1_500_000_000))
        for stamp in no_times:
            joints.publish(JointState(header=Header(stamp=stamp), name=JOINTS,
                                      position=[0.0, 0.0]))
            setpoints.publish(JointState(header=Header(stamp=stamp), name=JOINTS,
                                         velocity=[0.0, 0.0]))
        bad_imu = iter(range(1_000_000))

        def forged_imu() -> Imu:
            msg = imu(0, None, 0.0)
            msg.header.stamp = no_times[next(bad_imu) % 2]
            return msg
        timer = probe.create_timer(0.05, lambda: imus.publish(forged_imu()))

        def all_counted(messages: list) -> bool:
            odometry, traction = (status_values(messages, s) for s in (': odometry',
                                                                       ': traction'))
            return (odometry.get('joint_states rejected bad_stamp') == '2'
                    and int(odometry.get('imu rejected bad_stamp', 0)) >= 2
                    and traction.get('roller_setpoints rejected bad_stamp') == '2')
        diagnostics.wait_for(all_counted, 10.0, 'every bad stamp counted')
        probe.destroy_timer(timer)
        assert process.poll() is None
        # Alive and working: odometry still ticking, a good setpoint still answered.
        n = len(odom)
        odom.wait_for(lambda m: len(m) > n + 5, 10.0, 'odom after the bad stamps')
        setpoints.publish(setpoint(T0, 0.0, 0.0))
        torque.wait_for(lambda m: len(m) >= 1, 10.0, 'torque of a good setpoint')
        assert all(torque_msg.header.stamp.sec >= 0 for torque_msg in torque.messages)
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    assert 'Traceback' not in output, output
    assert ('roller_setpoints sample rejected (bad_stamp): stamp sec=-1, nanosec=0 is no '
            'time') in output, output
    assert ('joint_states sample rejected (bad_stamp): stamp sec=-1, nanosec=0 is no '
            'time') in output, output
