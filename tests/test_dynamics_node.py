"""dynamics_node over real DDS.

Odometry, feedforward torque, IMU heading, reset/set_pose, rejections, parameters, and the
executable without tf2_ros.

R = 25 mm, α = π/4: Δφ = (1, 1) rad moves K·2 = 0.0353553 m ahead and (−1, 1) rad as far
left, K = (√2/2) R = 0.0176777 m/rad. Paper masses: M = 11 kg, M g = 107.87315 N,
H = 0.0207639 I₂ kg·m², C_rr M g = 2.157463 N, grip μ_T λ M g = 43.14926 N.
"""

from __future__ import annotations

import math
import threading

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterType, ParameterValue
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.time import Time
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger
from support import (REPO, Inbox, RosHarness, set_parameter_over_dds, start_executable,
                     status_values, stop_process, wait_for)

from omniball_common.ros.cached_wait_set_executor import CachedWaitSetExecutor
from omniball_common.ros.intra_process import IntraProcessSubscription
from omniball_dynamics.ros.dynamics_node import DynamicsNode

K = math.sqrt(2.0) / 2.0 * 0.025
JOINTS = ['roller_1_joint', 'roller_2_joint']
MS = 1_000_000
T0 = 1_000 * 1_000_000_000   # an arbitrary, non-zero stamp origin [ns]


def stamp(ns: int):
    return Time(nanoseconds=ns).to_msg()


def joint_state(ns: int, positions, velocities=(), names=JOINTS) -> JointState:
    msg = JointState(name=list(names), position=[float(p) for p in positions],
                     velocity=[float(v) for v in velocities])
    msg.header.stamp = stamp(ns)
    return msg


def setpoint(ns: int, w1: float, w2: float) -> JointState:
    msg = JointState(name=list(JOINTS), velocity=[w1, w2])
    msg.header.stamp = stamp(ns)
    return msg


def imu(ns: int, yaw: float | None, rate: float | None = None) -> Imu:
    msg = Imu()
    msg.header.stamp = stamp(ns)
    if yaw is None:
        msg.orientation_covariance[0] = -1.0
    else:
        msg.orientation.z, msg.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        msg.orientation_covariance[8] = 1e-4
    if rate is None:
        msg.angular_velocity_covariance[0] = -1.0
    else:
        msg.angular_velocity.z = rate
    return msg


class Rig:
    """The test's own node: publishers into dynamics_node and inboxes for what it says."""

    def __init__(self, ros, prefix: str = '') -> None:
        self.probe = ros.node('probe')
        p = self.probe
        self.joints = p.create_publisher(JointState, f'{prefix}joint_states', 50)
        self.setpoints = p.create_publisher(JointState, f'{prefix}roller_setpoints', 50)
        self.imu = p.create_publisher(Imu, f'{prefix}imu', 50)
        self.set_pose = p.create_publisher(PoseWithCovarianceStamped,
                                           f'{prefix}dynamics_node/set_pose', 10)
        self.odom = Inbox(p, Odometry, f'{prefix}odom')
        self.torque = Inbox(p, JointState, f'{prefix}feedforward_torque')
        self.hold = Inbox(p, JointState, f'{prefix}feedforward_hold_torque')
        self.margin = Inbox(p, Float64, f'{prefix}traction_margin')
        self.diagnostics = Inbox(p, DiagnosticArray, '/diagnostics')
        for publisher in (self.joints, self.setpoints, self.set_pose):
            ros.wait_for_subscribers(publisher)
        for inbox in (self.odom, self.torque, self.hold, self.margin):
            ros.wait_for_delivery(inbox.subscription.topic_name)

    def anchor(self, ns: int, positions) -> None:
        """Send the first roller sample and wait until the odometry stands on it.

        Motion before the first sample the node receives is unknowable, so the bursts below
        start only once it is taken; samples lost inside a burst cost nothing (positions).
        """
        self.joints.publish(joint_state(ns, positions))
        self.odom.wait_for(lambda m: m and Time.from_msg(m[-1].header.stamp).nanoseconds == ns,
                           10.0, 'odometry anchored on the first sample')

    def drive(self, start_ns: int, phi_start, phi_end, steps: int, dt_ns: int = 10 * MS) -> int:
        for i in range(1, steps + 1):
            f = i / steps
            self.joints.publish(joint_state(start_ns + i * dt_ns, [
                a + f * (b - a) for a, b in zip(phi_start, phi_end)]))
        return start_ns + steps * dt_ns

    def wait_for_pose(self, x: float, y: float, yaw: float = 0.0, what: str = 'pose',
                      tolerance: float = 1e-6) -> Odometry:
        def there(messages: list) -> bool:
            if not messages:
                return False
            pose = messages[-1].pose.pose
            heading = 2 * math.atan2(pose.orientation.z, pose.orientation.w)
            return (abs(pose.position.x - x) <= tolerance and
                    abs(pose.position.y - y) <= tolerance and
                    abs(math.remainder(heading - yaw, 2 * math.pi)) <= tolerance)
        self.odom.wait_for(there, 10.0, f'{what}: ({x}, {y}, {yaw})')
        return self.odom.last()

    def diagnostic_values(self, suffix: str, condition, what: str) -> dict[str, str]:
        """Wait for a status ending in ``suffix`` whose values satisfy ``condition``."""
        def check(messages: list) -> bool:
            return any(v and condition(v) for v in (status_values([m], suffix)
                                                    for m in messages))
        self.diagnostics.wait_for(check, 10.0, what)
        return next(v for v in (status_values([m], suffix)
                                for m in reversed(self.diagnostics.messages))
                    if v and condition(v))


def start_node(ros, **overrides) -> DynamicsNode:
    parameters = [Parameter(name, value=value) for name, value in overrides.items()]
    return ros.add(DynamicsNode(context=ros.context, parameter_overrides=parameters))


def test_odometry_succeeds_integrating_scripted_roller_positions(ros):
    start_node(ros)
    rig = Rig(ros)
    rig.anchor(T0, [0.0, 0.0])
    # Straight ahead: Δφ = (2, 2) → x = K·4 = 0.0707107 m; then sideways Δφ = (−1, 1)
    # → y = K·2 = 0.0353553 m. The last sample carries measured speeds (−5, 5): a pure
    # sideways twist vy = K·10 = 0.176777 m/s in base_link.
    t = rig.drive(T0, (0.0, 0.0), (2.0, 2.0), 20)
    t = rig.drive(t, (2.0, 2.0), (1.0, 3.0), 9)
    rig.joints.publish(joint_state(t + 10 * MS, [1.0, 3.0], [-5.0, 5.0]))
    # The pose is already there one sample earlier: wait for the odometry of the last one,
    # stamped T0 + 30 samples × 10 ms.
    rig.odom.wait_for(lambda m: m and Time.from_msg(m[-1].header.stamp).nanoseconds ==
                      T0 + 300 * MS, 10.0, 'odometry of the last sample')
    odom = rig.wait_for_pose(0.0707107, 0.0353553, 0.0, 'scripted path')
    assert odom.header.frame_id == 'odom' and odom.child_frame_id == 'base_link'
    assert odom.twist.twist.linear.x == pytest.approx(0.0, abs=1e-9)
    assert odom.twist.twist.linear.y == pytest.approx(0.176777, abs=1e-6)
    assert Time.from_msg(odom.header.stamp).nanoseconds == T0 + 300 * MS
    # Covariance: never zero, and the position variance grew with the 0.106 m travelled
    # (1e-4 m²/m → about 1.06e-5 m², far above the 1e-9 floor).
    diagonal = [odom.pose.covariance[i * 7] for i in range(6)]
    assert all(v > 0 for v in diagonal)
    assert diagonal[0] > 1e-5 and diagonal[1] > 1e-5
    assert all(odom.twist.covariance[i * 7] > 0 for i in range(6))


def test_joint_states_succeed_matched_by_name_under_a_namespace(ros):
    ros.add(DynamicsNode(context=ros.context, cli_args=['--ros-args', '-r', '__ns:=/robot1']))
    rig = Rig(ros, '/robot1/')
    # Reordered names and an extra joint: roller_1 is at index 2, roller_2 at index 0.
    names = ['roller_2_joint', 'pan_joint', 'roller_1_joint']
    rig.joints.publish(joint_state(T0, [0.0, 7.0, 0.0], names=names))
    rig.odom.wait_for(lambda m: m and Time.from_msg(m[-1].header.stamp).nanoseconds == T0,
                      10.0, 'first named sample')
    # φ1 = 1, φ2 = 3: x = K·4 = 0.0707107, y = K·2 = 0.0353553.
    rig.joints.publish(joint_state(T0 + 10 * MS, [3.0, -7.0, 1.0], names=names))
    rig.wait_for_pose(0.0707107, 0.0353553, 0.0, 'pose from named joints')


def test_feedforward_succeeds_leading_from_the_setpoint_derivative(ros):
    start_node(ros, feedforward_accel_time_constant=0.0)
    rig = Rig(ros)
    rig.setpoints.publish(setpoint(T0, 0.0, 0.0))
    rig.torque.wait_for(lambda m: len(m) >= 1, 10.0, 'torque of the first setpoint')
    # At rest and steady on a flat floor: no torque.
    assert list(rig.torque.last().effort) == pytest.approx([0.0, 0.0])
    assert list(rig.torque.last().name) == JOINTS
    # (0, 0) → (5, 5) in 100 ms: ẇ = 50 rad/s² each; τ = H ẇ + Jᵀ F_res
    # = 0.0207639 · 50 + (√2/2) R · 2.157463 = 1.038194 + 0.038139 = 1.076333 N·m.
    rig.setpoints.publish(setpoint(T0 + 100 * MS, 5.0, 5.0))
    rig.torque.wait_for(lambda m: len(m) >= 2, 10.0, 'torque of the second setpoint')
    assert list(rig.torque.last().effort) == pytest.approx([1.076333, 1.076333], abs=1e-6)
    assert Time.from_msg(rig.torque.last().header.stamp).nanoseconds == T0 + 100 * MS
    # Traction: a = √2 R · 50 = 1.767767 m/s², F_f = 11 · 1.767767 + 2.157463 = 21.602899 N,
    # margin = 1 − 21.602899/43.14926 = 0.499345.
    rig.margin.wait_for(lambda m: len(m) >= 2, 10.0, 'traction margins')
    assert rig.margin.last().data == pytest.approx(0.499345, abs=1e-6)
    values = rig.diagnostic_values(': traction', lambda v: v['traction margin'] == '0.4993',
                                   'traction margin in diagnostics')
    assert values['accelerations clamped to grip'] == '0'


def test_feedforward_succeeds_holding_on_a_slope_and_flagging_slip(ros):
    start_node(ros, slope_angle=0.2, feedforward_accel_time_constant=0.0)
    rig = Rig(ros)
    # Holding still straight uphill: τ1 = τ2 = (√2/2) R M g sin 0.2 = 0.378852 N·m.
    rig.setpoints.publish(setpoint(T0, 0.0, 0.0))
    rig.torque.wait_for(lambda m: len(m) >= 1, 10.0, 'holding torque')
    assert list(rig.torque.last().effort) == pytest.approx([0.378852, 0.378852], abs=1e-6)
    # A 20 rad/s step in 1 ms cannot be transmitted: the torque is clamped, the margin of
    # the demand is negative and /diagnostics warns.
    rig.setpoints.publish(setpoint(T0 + 1 * MS, 20.0, 20.0))
    rig.margin.wait_for(lambda m: len(m) >= 2, 10.0, 'margin of the step')
    assert rig.margin.last().data < 0.0
    rig.diagnostics.wait_for(
        lambda m: any(s.level == DiagnosticStatus.WARN and 'slips' in s.message
                      for a in m for s in a.status),
        10.0, 'a WARN about slipping')
    assert all(math.isfinite(e) for m in rig.torque.messages for e in m.effort)


def test_feedforward_succeeds_giving_each_setpoint_its_hold_torque(ros):
    # Only viscous friction b = 0.01 N·m·s/rad besides the inertia (C_rr = 0, c = 0, flat):
    # the hold torque is b w, at the setpoint's own speed. (0, 0), then (0.5, −0.25) with
    # the drives' 10 ms line: ẇ = (50, −25) rad/s² (|J ẇ| = 1.40 m/s², within grip), and
    # the line torque is H ẇ + b · mid = 0.0207639 · (50, −25) + 0.01 · (0.25, −0.125)
    # = (1.038194 + 0.0025, −0.519097 − 0.00125) = (1.040694, −0.520347) N·m, its hold
    # b · (0.5, −0.25) = (0.005, −0.0025) N·m.
    node = start_node(ros, feedforward_accel_time_constant=0.0, feedforward_ramp_period=0.01,
                      rolling_resistance=0.0, roller_viscous_friction=0.01)
    rig = Rig(ros)
    rig.setpoints.publish(setpoint(T0, 0.0, 0.0))
    rig.setpoints.publish(setpoint(T0 + 10 * MS, 0.5, -0.25))
    rig.hold.wait_for(lambda m: len(m) >= 2, 10.0, 'hold torques of both setpoints')
    rig.torque.wait_for(lambda m: len(m) >= 2, 10.0, 'line torques of both setpoints')
    stamps = [T0, T0 + 10 * MS]
    assert [Time.from_msg(m.header.stamp).nanoseconds for m in rig.hold.messages] == stamps
    assert [Time.from_msg(m.header.stamp).nanoseconds for m in rig.torque.messages] == stamps
    assert all(list(m.name) == JOINTS for m in rig.hold.messages)
    # At rest nothing is to hold: σ is not in play (c = 0) and b · 0 = 0.
    assert list(rig.hold.messages[0].effort) == pytest.approx([0.0, 0.0], abs=1e-15)
    assert list(rig.hold.messages[1].effort) == pytest.approx([0.005, -0.0025], abs=1e-12)
    assert list(rig.torque.messages[1].effort) == pytest.approx([1.040694, -0.520347],
                                                                abs=1e-6)
    # The last word on shutdown is zero on both, with one stamp.
    node.stop_safely()
    for inbox in (rig.hold, rig.torque):
        inbox.wait_for(lambda m: len(m) >= 3, 5.0, 'zero feedforward at shutdown')
        assert list(inbox.messages[2].effort) == [0.0, 0.0]
    assert rig.hold.messages[2].header.stamp == rig.torque.messages[2].header.stamp


def test_feedforward_succeeds_handing_the_hold_torque_over_before_the_line_torque(domain_id):
    # A reader in the node's process, on the executor omniball's processes spin, is handed
    # each message inside publish(): what it hears is the order of publishing (across two
    # topics DDS keeps none). One that composes on each line torque, as the driver does,
    # must by then have the hold of the same stamp.
    ros = RosHarness(domain_id, CachedWaitSetExecutor)
    try:
        start_node(ros, feedforward_accel_time_constant=0.0, feedforward_ramp_period=0.01)
        composer = ros.add(Node('composer', context=ros.context))
        holds: set[int] = set()
        composed: list[tuple[int, bool]] = []
        arrived = threading.Event()

        def on_line(msg: JointState) -> None:
            ns = Time.from_msg(msg.header.stamp).nanoseconds
            composed.append((ns, ns in holds))
            arrived.set()
        IntraProcessSubscription(
            composer, JointState, 'feedforward_hold_torque',
            lambda msg: holds.add(Time.from_msg(msg.header.stamp).nanoseconds),
            QoSProfile(depth=10))
        IntraProcessSubscription(composer, JointState, 'feedforward_torque', on_line,
                                 QoSProfile(depth=10))
        setpoints = ros.node('probe').create_publisher(JointState, 'roller_setpoints', 10)
        ros.wait_for_subscribers(setpoints)
        for i in range(3):
            setpoints.publish(setpoint(T0 + i * 10 * MS, 0.5 * i, 0.5 * i))
            wait_for(lambda: len(composed) > i, 10.0, f'line torque of setpoint {i}', arrived)
        assert composed == [(T0 + i * 10 * MS, True) for i in range(3)]
    finally:
        ros.close()


def test_imu_heading_succeeds_rotating_the_path(ros):
    start_node(ros, use_imu=True)
    rig = Rig(ros)
    ros.wait_for_subscribers(rig.imu)
    # The first orientation anchors heading 0; turning the IMU by π/2 turns the odometry.
    # The IMU keeps reporting at 20 Hz, as a real one does (a silent IMU is dropped), at
    # 0.3 rad until the node has taken one (imu is sensor-data QoS: a sample may be lost),
    # then at 0.3 + π/2.
    ticks = iter(range(1_000_000))
    turned = threading.Event()
    rig.probe.create_timer(0.05, lambda: rig.imu.publish(
        imu(T0 + next(ticks) * 10 * MS, 0.3 + (math.pi / 2 if turned.is_set() else 0.0))))
    rig.diagnostic_values(': odometry', lambda v: v['heading source'] == 'imu_orientation',
                          'the first IMU orientation taken')
    turned.set()
    rig.wait_for_pose(0.0, 0.0, math.pi / 2, 'heading from the IMU')
    rig.anchor(T0 + 20 * MS, [0.0, 0.0])
    rig.drive(T0 + 20 * MS, (0.0, 0.0), (1.0, 1.0), 5)
    # Straight ahead in base_link is odom +y: (0, 0.0353553).
    rig.wait_for_pose(0.0, 0.0353553, math.pi / 2, 'path rotated by the IMU')
    values = rig.diagnostic_values(': odometry',
                                   lambda v: v['heading source'] == 'imu_orientation',
                                   'heading source in diagnostics')
    assert values['imu rejected non_finite'] == '0'


def test_reset_and_set_pose_succeed(ros):
    start_node(ros)
    rig = Rig(ros)
    rig.anchor(T0, [0.0, 0.0])
    t = rig.drive(T0, (0.0, 0.0), (2.0, 2.0), 4)
    rig.wait_for_pose(0.0707107, 0.0, 0.0, 'moved')
    client = rig.probe.create_client(Trigger, '/dynamics_node/reset_odometry')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    wait_for(future.done, 10.0, 'reset_odometry')
    assert future.result().success
    rig.wait_for_pose(0.0, 0.0, 0.0, 'reset')
    # Set (1, 2, π/2) with σ² = (0.01, 0.02, 0.03); the next 1 rad on both rollers goes
    # along odom +y: (1, 2.0353553).
    pose = PoseWithCovarianceStamped()
    pose.header.frame_id = 'odom'
    pose.pose.pose.position.x, pose.pose.pose.position.y = 1.0, 2.0
    pose.pose.pose.orientation.z = math.sin(math.pi / 4)
    pose.pose.pose.orientation.w = math.cos(math.pi / 4)
    pose.pose.covariance[0], pose.pose.covariance[7], pose.pose.covariance[35] = \
        0.01, 0.02, 0.03
    rig.set_pose.publish(pose)
    odom = rig.wait_for_pose(1.0, 2.0, math.pi / 2, 'set pose')
    assert [odom.pose.covariance[i] for i in (0, 7, 35)] == pytest.approx([0.01, 0.02, 0.03])
    # The reset and the set pose forgot the rollers' anchor: the next sample is the new one.
    rig.anchor(t + 10 * MS, [2.0, 2.0])
    rig.drive(t + 10 * MS, (2.0, 2.0), (3.0, 3.0), 2)
    rig.wait_for_pose(1.0, 2.0353553, math.pi / 2, 'moving on from the set pose')
    # A pose in another frame is refused: it would need a tf lookup.
    pose.header.frame_id = 'map'
    rig.set_pose.publish(pose)
    rig.diagnostic_values(': odometry', lambda v: v['set_pose rejected'] == '1',
                          'set_pose in map refused')
    rig.wait_for_pose(1.0, 2.0353553, math.pi / 2, 'pose unchanged')


def test_bad_samples_fail_moving_the_odometry(ros):
    start_node(ros, use_imu=True, max_measured_roller_speed=500.0)
    rig = Rig(ros)
    ros.wait_for_subscribers(rig.imu)
    rig.anchor(T0 + 100 * MS, [0.0, 0.0])
    rig.joints.publish(joint_state(T0 + 110 * MS, [math.nan, 0.0]))          # non_finite
    rig.joints.publish(joint_state(T0 + 50 * MS, [1.0, 1.0]))                # out_of_order
    rig.joints.publish(joint_state(T0 + 100 * MS, [1.0, 1.0]))               # duplicate
    # 500 rad/s allow 5 rad in 10 ms: 100 rad is a glitch (the odometry re-anchors there).
    rig.joints.publish(joint_state(T0 + 110 * MS, [100.0, 100.0]))           # impossible
    rig.joints.publish(joint_state(T0 + 120 * MS, [100.0, 100.0], [0.0, 900.0]))  # speed
    rig.joints.publish(joint_state(T0 + 130 * MS, [1.0]))                    # malformed
    rig.imu.publish(imu(T0, math.nan))                                       # imu non_finite
    rig.setpoints.publish(setpoint(T0, math.inf, 0.0))                       # setpoint

    def counted(v: dict[str, str]) -> bool:
        return all(v[f'joint_states rejected {r}'] == '1' for r in (
            'non_finite', 'out_of_order', 'duplicate', 'impossible_jump', 'impossible_speed',
            'malformed')) and v['imu rejected non_finite'] == '1'
    rig.diagnostic_values(': odometry', counted, 'every rejection counted')
    rig.diagnostic_values(': traction',
                          lambda v: v['roller_setpoints rejected non_finite'] == '1',
                          'the infinite setpoint counted')
    assert rig.torque.messages == []
    # Nothing moved; the next good sample moves on from the re-anchored 100 rad:
    # Δφ = (1, 1) → x = 0.0353553.
    rig.wait_for_pose(0.0, 0.0, 0.0, 'pose after the bad samples')
    rig.joints.publish(joint_state(T0 + 140 * MS, [101.0, 101.0]))
    rig.wait_for_pose(0.0353553, 0.0, 0.0, 'motion after re-anchoring')


def test_parameters_fail_out_of_range_and_succeed_in_range(ros):
    node = start_node(ros, mass_platform=-1.0, inertia_form='lumped',
                      feedforward_accel_time_constant=0.0)
    # Refused at start: the defaults stay.
    assert node.get_parameter('mass_platform').value == 10.1
    assert node.get_parameter('inertia_form').value == 'rolling'
    rig = Rig(ros)
    double = ParameterType.PARAMETER_DOUBLE
    string = ParameterType.PARAMETER_STRING
    for name, value in (('roller_radius', ParameterValue(type=double, double_value=0.0)),
                        ('slope_angle', ParameterValue(type=double, double_value=math.nan)),
                        ('odom_rate', ParameterValue(type=double, double_value=-5.0)),
                        ('inertia_form', ParameterValue(type=string, string_value='lumped'))):
        result = set_parameter_over_dds(rig.probe, '/dynamics_node', name, value)
        assert not result.successful and name in result.reason
    # The cross-field rule gives its reason too.
    result = set_parameter_over_dds(rig.probe, '/dynamics_node', 'base_frame',
                                    ParameterValue(type=string, string_value='odom'))
    assert not result.successful and 'base_frame' in result.reason
    # A valid change takes effect: on a 0.2 rad slope a held setpoint needs 0.378852 N·m.
    result = set_parameter_over_dds(rig.probe, '/dynamics_node', 'slope_angle',
                                    ParameterValue(type=double, double_value=0.2))
    assert result.successful
    rig.setpoints.publish(setpoint(T0, 0.0, 0.0))
    rig.torque.wait_for(lambda m: len(m) >= 1, 10.0, 'torque on the new slope')
    assert list(rig.torque.last().effort) == pytest.approx([0.378852, 0.378852], abs=1e-6)
    # A new frame name is used from the next message on.
    result = set_parameter_over_dds(rig.probe, '/dynamics_node', 'odom_frame',
                                    ParameterValue(type=string, string_value='odom_b'))
    assert result.successful
    rig.odom.wait_for(lambda m: m and m[-1].header.frame_id == 'odom_b', 10.0, 'new frame')


def test_parameters_fail_at_start_on_equal_frames(ros):
    node = start_node(ros, odom_frame='base_link', mass_platform=12.0)
    # The cross-check defaults the override it names and keeps the valid one (issue 26.5).
    assert node.get_parameter('odom_frame').value == 'odom'
    assert node.get_parameter('mass_platform').value == 12.0


def test_tf_succeeds_reporting_its_state(ros):
    start_node(ros, publish_tf=True)
    rig = Rig(ros)
    rig.diagnostic_values(': odometry', lambda v: v['tf'] == 'tf2_ros not importable',
                          'tf status without tf2_ros')
    result = set_parameter_over_dds(rig.probe, '/dynamics_node', 'publish_tf', ParameterValue(
        type=ParameterType.PARAMETER_BOOL, bool_value=False))
    assert result.successful
    rig.diagnostic_values(': odometry', lambda v: v['tf'] == 'disabled', 'tf disabled')


def test_executable_succeeds_without_tf2_ros_and_stops_with_zero_torque(ros):
    config = REPO / 'src/omniball_dynamics/config/dynamics_node.yaml'
    process = start_executable('dynamics_node', ['--ros-args', '--params-file', str(config),
                                                 '-p', 'slope_angle:=0.2'], ros.env())
    try:
        rig_node = ros.node('probe')
        odom = Inbox(rig_node, Odometry, 'odom')
        torque = Inbox(rig_node, JointState, 'feedforward_torque')
        setpoints = rig_node.create_publisher(JointState, 'roller_setpoints', 10)
        ros.wait_for_subscribers(setpoints, timeout=20.0)
        odom.wait_for(lambda m: len(m) >= 2, 20.0, 'odom from the executable')
        setpoints.publish(setpoint(T0, 0.0, 0.0))
        torque.wait_for(lambda m: len(m) >= 1, 10.0, 'holding torque from the executable')
        assert list(torque.last().effort) == pytest.approx([0.378852, 0.378852], abs=1e-6)
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    # tf2_ros is not installed here: one clear line says so.
    assert output.count('tf2_ros is not importable') == 1, output
    # Its last word on SIGINT is zero feedforward.
    torque.wait_for(lambda m: len(m) >= 2 and list(m[-1].effort) == [0.0, 0.0], 5.0,
                    'zero torque at shutdown')


def test_joint_states_of_one_roller_fail_moving_the_odometry_without_a_warning(ros, capfd):
    """The driver leaves a lost (or not yet configured) drive out of joint_states.

    That is no malformed message, and it moves nothing; diagnostics say the odometry is stale.
    """
    start_node(ros)
    rig = Rig(ros)
    done = threading.Event()

    def one_roller() -> None:
        ns = T0
        while not done.is_set():
            ns += 10 * MS
            rig.joints.publish(joint_state(ns, [ns / 1e9], names=['roller_1_joint']))
            done.wait(0.01)                                   # the driver's 100 Hz
    thread = threading.Thread(target=one_roller, name='one-roller-joint-states')
    thread.start()

    def counted(status: DiagnosticStatus) -> bool:
        values = {kv.key: kv.value for kv in status.values}
        return (status.name.endswith(': odometry')
                and float(values['partial joint_states rate [Hz]']) > 10.0)
    try:
        rig.diagnostics.wait_for(lambda m: any(counted(s) for a in m for s in a.status), 10.0,
                                 'the partial joint_states counted')
    finally:
        done.set()
        thread.join()
    status = next(s for a in rig.diagnostics.messages for s in a.status if counted(s))
    values = {kv.key: kv.value for kv in status.values}
    assert status.message == 'joint_states of one roller only: odometry stale', status
    assert status.level == DiagnosticStatus.WARN
    assert values['joint_states rejected malformed'] == '0'
    assert values['samples accepted'] == '0'
    assert 'rejected' not in capfd.readouterr().err


def test_slip_fails_to_be_measured_without_an_imu_and_says_so(ros):
    start_node(ros)
    rig = Rig(ros)
    values = rig.diagnostic_values(': traction', lambda v: 'slipping' in v,
                                   'the traction status')
    assert values['slipping'] == 'cannot be measured'
    assert values['slip measurement'] == 'no imu (use_imu is false)'
    assert values['slip events'] == '0'
    # Nothing else changes: no setpoints yet, so the status is OK as before.
    assert values['_level'] == DiagnosticStatus.OK
