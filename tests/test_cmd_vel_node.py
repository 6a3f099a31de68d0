"""cmd_vel_node over real DDS: kinematics, limits, watchdog, message types, parameters."""

from __future__ import annotations

import math
import time

import pytest
from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.msg import Log, ParameterType, ParameterValue
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from support import (REPO, ROSOUT_QOS, Inbox, set_parameter_over_dds, stamp_seconds,
                     start_executable, status_values, stop_process, wait_for)

from omniball_kinematics.ros.cmd_vel_node import CmdVelNode

R = 0.025
SQRT2 = math.sqrt(2.0)
# v = (0.5, 0.2) m/s at R = 25 mm, α = π/4: w = (0.3, 0.7)/(√2 R) = (8.48528, 19.79899) rad/s.
EXPECTED_05_02 = (0.3 / (SQRT2 * R), 0.7 / (SQRT2 * R))
#: cmd_vel_timeout [s] of the tests that are not about the watchdog: one command is held far
#: longer than they take to look at it, however late their thread runs.
HOLD = 10.0


def twist(vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> Twist:
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.angular.z = vx, vy, wz
    return msg


def start_node(ros, **overrides) -> CmdVelNode:
    parameters = [Parameter(name, value=value) for name, value in overrides.items()]
    return ros.add(CmdVelNode(context=ros.context, parameter_overrides=parameters))


def rig(ros, prefix: str = ''):
    """Return the test's own node: a Twist publisher and a setpoint inbox, matched to the node.

    The inbox keeps 1000 samples, so that a late test executor loses none of the ramps.
    """
    probe = ros.node('probe')
    publisher = probe.create_publisher(Twist, f'{prefix}cmd_vel', 10)
    setpoints = Inbox(probe, JointState, f'{prefix}roller_setpoints', 1000)
    ros.wait_for_subscribers(publisher)
    ros.wait_for_publishers(setpoints.subscription)
    return probe, publisher, setpoints


def close_to(expected: tuple[float, ...], tolerance: float = 1e-6):
    def check(messages: list) -> bool:
        return bool(messages) and len(messages[-1].velocity) == len(expected) and all(
            abs(a - b) <= tolerance for a, b in zip(messages[-1].velocity, expected))
    return check


def test_twist_succeeds_giving_hand_computed_roller_speeds(ros):
    start_node(ros, max_linear_accel=50.0, cmd_vel_timeout=HOLD)
    _, publisher, setpoints = rig(ros)
    publisher.publish(twist(0.5, 0.2))
    # The accel limit lets 50 m/s² × one step through; a few publish periods reach the target.
    setpoints.wait_for(close_to(EXPECTED_05_02), 5.0, 'setpoints for v = (0.5, 0.2)')
    last = setpoints.last()
    assert list(last.name) == ['roller_1_joint', 'roller_2_joint']
    assert last.velocity[0] == pytest.approx(8.48528, abs=1e-5)
    assert last.velocity[1] == pytest.approx(19.79899, abs=1e-5)


def test_limits_succeed_keeping_direction_and_acceleration_bound(ros):
    start_node(ros, max_linear_speed=1.0, max_linear_accel=2.0, cmd_vel_timeout=5.0)
    _, publisher, setpoints = rig(ros)
    publisher.publish(twist(3.0, 4.0))   # 5 m/s along (0.6, 0.8) → 1 m/s: (0.6, 0.8)
    # w = J⁻¹ (0.6, 0.8) = (-0.2, 1.4)/(√2 R) = (-5.65685, 39.59798) rad/s.
    expected = (-0.2 / (SQRT2 * R), 1.4 / (SQRT2 * R))
    setpoints.wait_for(close_to(expected, 1e-6), 5.0, 'speed-limited setpoints')
    # Every setpoint on the way lies on the commanded direction, and the body velocity
    # changes by at most 2 m/s² × dt per step. The limiter's dt comes from its own clock,
    # at most two publish periods (2 / 50 Hz = 0.04 s): 0.08 m/s per step, on any machine.
    ramp = list(setpoints.messages)
    body = [(R * (w1 + w2) / SQRT2, R * (w2 - w1) / SQRT2)          # Eq. 12 by hand
            for w1, w2 in (msg.velocity for msg in ramp)]
    for (vx, vy), (last_vx, last_vy) in zip(body, [(0.0, 0.0), *body]):
        assert vx * 0.8 - vy * 0.6 == pytest.approx(0.0, abs=1e-9)
        assert math.hypot(vx, vy) <= 1.0 + 1e-9
        assert math.hypot(vx - last_vx, vy - last_vy) <= 2.0 * 0.04 + 1e-9
    # From rest, 1 m/s at 2 m/s² takes 0.5 s of the limiter's clock, in steps of at most
    # 0.08 m/s: at least 13 setpoints. Their stamps, taken just after each step, span that
    # time less the delay of the first one's stamp: half of it is left for that delay.
    speeds = [math.hypot(vx, vy) for vx, vy in body]
    first = next(i for i, speed in enumerate(speeds) if speed > 0.0)
    full = next(i for i, msg in enumerate(ramp) if close_to(expected, 1e-6)([msg]))
    assert full - first + 1 >= 13
    ramp_time = (1.0 - speeds[first]) / 2.0
    assert stamp_seconds(ramp[full]) - stamp_seconds(ramp[first]) >= 0.5 * ramp_time


def test_ticks_fail_adding_setpoints_between_a_stream_of_commands(ros):
    # 50 commands at 100 Hz against publish_rate 50 Hz: each command steps once (5 ms
    # inhibit < 10 ms apart) and no tick adds a setpoint of its own in between: a tick
    # would repeat the speeds at a moment that is not a command's, a pause in the line the
    # drives follow. 25 ticks fall in the 0.5 s; the bound leaves five for a tick before the
    # first command reaches the node and for gaps of a loaded machine's delivery (a tick
    # after 20 ms without a command is the rule).
    start_node(ros, max_linear_accel=50.0, cmd_vel_timeout=HOLD, publish_rate=50.0)
    _, publisher, setpoints = rig(ros)
    commands = 50
    start = time.monotonic()
    for k in range(commands):
        time.sleep(max(0.0, start + k * 0.01 - time.monotonic()))   # pacing, not waiting
        publisher.publish(twist(0.5, 0.2))
    end = time.monotonic()
    during = [t for t in setpoints.times if start <= t <= end]
    assert 1 <= len(during) <= commands + 5, len(during)


def test_watchdog_succeeds_stopping_after_timeout_within_decel(ros):
    start_node(ros, cmd_vel_timeout=0.5, max_linear_accel=8.0, publish_rate=100.0)
    _, publisher, setpoints = rig(ros)
    sent = time.monotonic()   # the node receives the command at or after this instant
    publisher.publish(twist(1.0, 0.0))
    # Straight ahead at 1 m/s: w1 = w2 = 1/(√2 R) = 28.28427 rad/s, reached after
    # 1 m/s / 8 m/s² = 0.125 s (at least 7 ticks of ≤ 0.02 s), well before the 0.5 s timeout.
    full = 1.0 / (SQRT2 * R)

    def at_full(msg) -> bool:
        return abs(msg.velocity[0] - full) < 1e-6 and abs(msg.velocity[1] - full) < 1e-6
    setpoints.wait_for(lambda m: any(at_full(msg) for msg in m), 5.0, 'full speed')
    setpoints.wait_for(close_to((0.0, 0.0), 1e-9), 5.0, 'watchdog stop')
    stopped = time.monotonic()
    received = list(zip(setpoints.times, setpoints.messages))
    reached = next(t for t, m in received if at_full(m))
    first_decel = next(t for t, m in received if t > reached and m.velocity[0] < full - 1e-6)
    # The rollers hold speed until the timeout (both clocks are this process's monotonic
    # one); then 1 m/s at 8 m/s² takes 0.125 s. The stop is a time to safe state: 1 s is
    # left for the node's ticks and the delivery on a loaded machine (8 × the decel time).
    assert first_decel - sent >= 0.5
    assert stopped - sent <= 0.5 + 0.125 + 1.0
    assert all(m.velocity[0] >= -1e-12 for m in setpoints.since(sent))   # never reverses


def test_bad_twists_fail_reaching_the_rollers(ros):
    # The watchdog holds off: the stop below is the rejected commands' alone.
    start_node(ros, max_linear_accel=50.0, cmd_vel_timeout=HOLD)
    probe, publisher, setpoints = rig(ros)
    diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics')
    publisher.publish(twist(0.5, 0.0))
    setpoints.wait_for(lambda m: m and m[-1].velocity[0] > 10.0, 5.0, 'moving')
    for bad in (twist(math.nan, 0.0), twist(0.0, math.inf), twist(0.0, 0.0, -math.inf),
                twist(1e9, 0.0)):
        publisher.publish(bad)
    setpoints.wait_for(close_to((0.0, 0.0), 1e-9), 5.0, 'stop after rejected commands')
    assert all(math.isfinite(v) for m in setpoints.messages for v in m.velocity)
    diagnostics.wait_for(
        lambda m: status_values(m, ': cmd_vel').get(
            'rejected non_finite') == '3', 5.0, 'three non-finite rejections reported')
    values = status_values(diagnostics.messages, ': cmd_vel')
    assert values['rejected absurd'] == '1'


def test_angular_z_succeeds_being_reported_not_dropped(ros):
    start_node(ros)
    probe, publisher, setpoints = rig(ros)
    diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics')
    publisher.publish(twist(0.0, 0.0, 0.8))
    publisher.publish(twist(0.0, 0.0, 0.8))
    diagnostics.wait_for(
        lambda m: any(s.level == DiagnosticStatus.WARN and 'angular.z ignored' in s.message
                      for a in m for s in a.status), 5.0, 'a WARN about angular.z')
    diagnostics.wait_for(
        lambda m: status_values(m, ': cmd_vel').get(
            'angular.z ignored') == '2', 5.0, 'count of ignored yaw commands')


def test_yaw_joint_succeeds_forwarding_angular_z(ros):
    start_node(ros, yaw_joint='pan_joint', cmd_vel_timeout=HOLD)
    _, publisher, setpoints = rig(ros)
    publisher.publish(twist(0.0, 0.0, 0.8))
    setpoints.wait_for(close_to((0.0, 0.0, 0.8)), 5.0, 'yaw rate on the third joint')
    assert list(setpoints.last().name)[2] == 'pan_joint'


def stamped(vx: float, stamp: TimeMsg) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.twist.linear.x = vx
    return msg


def test_twist_stamped_succeeds_when_fresh_or_zero_stamped_and_drops_stale(ros):
    node = start_node(ros, cmd_vel_type='twist_stamped', max_linear_accel=50.0,
                      cmd_vel_timeout=HOLD)
    probe = ros.node('probe')
    publisher = probe.create_publisher(TwistStamped, 'cmd_vel', 10)
    setpoints = Inbox(probe, JointState, 'roller_setpoints')
    probe_diag = Inbox(probe, DiagnosticArray, '/diagnostics')
    ros.wait_for_subscribers(publisher)
    now = node.get_clock().now()
    stale = (now - Duration(seconds=HOLD + 2.0)).to_msg()   # older than cmd_vel_timeout
    publisher.publish(stamped(1.0, stale))
    probe_diag.wait_for(
        lambda m: status_values(m, ': cmd_vel').get(
            'rejected stale') == '1', 5.0, 'stale TwistStamped counted')
    assert all(abs(v) < 1e-12 for m in setpoints.messages for v in m.velocity)
    # Straight ahead at 0.5 m/s: w1 = w2 = 0.5/(√2 R) = 14.14214 rad/s.
    half = 0.5 / (SQRT2 * R)
    publisher.publish(stamped(0.5, TimeMsg()))
    setpoints.wait_for(close_to((half, half)), 5.0, 'zero stamp taken as now')
    publisher.publish(stamped(1.0, node.get_clock().now().to_msg()))
    full = 1.0 / (SQRT2 * R)
    setpoints.wait_for(close_to((full, full)), 5.0, 'fresh TwistStamped followed')


def warnings_of(log: Inbox, text: str) -> list[str]:
    return [m.msg for m in log.messages if m.name == 'cmd_vel_node' and m.level == Log.WARN
            and text in m.msg]


def publisher_nodes(node) -> set[str]:
    return {info.node_name for info in node.get_publishers_info_by_topic('cmd_vel')}


def test_zero_stamp_succeeds_taken_as_now_with_one_warn_per_publisher(ros):
    node = start_node(ros, cmd_vel_type='twist_stamped', cmd_vel_timeout=HOLD)
    probe = ros.node('probe')
    log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 100)
    first = probe.create_publisher(TwistStamped, 'cmd_vel', 10)
    ros.wait_for_subscribers(first)
    # The WARN names the publisher's node, which discovery announces apart from (and can
    # be later than) the endpoint itself: wait until the node knows the name.
    wait_for(lambda: publisher_nodes(node) == {'probe'}, 5.0, 'the publisher named')
    # 0.2 m/s straight ahead: w1 = w2 = 0.2 / (√2 R) = 5.65685 rad/s, reached ramping at
    # 2 m/s²; ten zero-stamped commands, one WARN naming the publisher.
    speed = 0.2 / (SQRT2 * R)
    for _ in range(10):
        first.publish(stamped(0.2, TimeMsg()))
    setpoints.wait_for(lambda m: any(close_to((speed, speed))([x]) for x in m), 5.0,
                       'zero-stamped commands followed')
    log.wait_for(lambda m: warnings_of(log, 'zero stamp'), 5.0, 'the WARN')
    assert len(warnings_of(log, 'zero stamp')) == 1
    assert '/probe' in warnings_of(log, 'zero stamp')[0]
    # Another publisher joins: one more WARN, naming it, and no more for the first.
    second_node = ros.node('teleop')
    second = second_node.create_publisher(TwistStamped, 'cmd_vel', 10)
    ros.wait_for_subscribers(second, count=1)
    wait_for(lambda: publisher_nodes(node) == {'probe', 'teleop'}, 5.0, 'both publishers named')
    for _ in range(10):
        second.publish(stamped(0.2, TimeMsg()))
        first.publish(stamped(0.2, TimeMsg()))
    log.wait_for(lambda m: len(warnings_of(log, 'zero stamp')) == 2, 5.0, 'a second WARN')
    assert '/teleop' in warnings_of(log, 'zero stamp')[1]
    assert '/probe' not in warnings_of(log, 'zero stamp')[1]


def test_explicit_zero_succeeds_stopping_without_a_warn(ros):
    node = start_node(ros, cmd_vel_timeout=0.3)
    probe = ros.node('probe')
    log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 100)
    publisher = probe.create_publisher(Twist, 'cmd_vel', 10)
    ros.wait_for_subscribers(publisher)
    publisher.publish(twist(0.0))
    # Well past the 0.3 s timeout (the setpoints are stamped): the node held zero and did
    # not take the silence after a stop it was asked for as a fault.
    setpoints.wait_for(lambda m: len(m) > 2 and stamp_seconds(m[-1]) - stamp_seconds(m[0])
                       > 1.0, 5.0, 'a second of setpoints')
    assert all(abs(v) < 1e-12 for m in setpoints.messages for v in m.velocity)
    assert warnings_of(log, 'no cmd_vel') == []
    assert node.get_name() == 'cmd_vel_node'


def infos_of(log: Inbox, text: str) -> list[str]:
    return [m.msg for m in log.messages if m.name == 'cmd_vel_node' and m.level == Log.INFO
            and text in m.msg]


def test_watchdog_succeeds_telling_an_ended_command_from_a_lost_stream(ros):
    # 1 s: the stream below is published every 0.05 s, and only a gap of 1 s between two of
    # its commands (a stall of this process) would split it into two short ones.
    timeout = 1.0
    start_node(ros, cmd_vel_timeout=timeout)
    probe = ros.node('probe')
    log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
    publisher = probe.create_publisher(Twist, 'cmd_vel', 10)
    ros.wait_for_subscribers(publisher)
    # One command, as one key press of teleop_twist_keyboard sends: the stop it gets after
    # the timeout is what it asked for, an INFO (it was a WARN "no cmd_vel for 1.0x s").
    publisher.publish(twist(0.2))
    log.wait_for(lambda m: infos_of(log, 'cmd_vel ended'), 5.0, 'the INFO of an ended command')
    assert 'cmd_vel ended (1 command over 0.00 s, shorter than cmd_vel_timeout 1.0 s)' in \
        infos_of(log, 'cmd_vel ended')[0]
    assert warnings_of(log, 'no cmd_vel') == []
    # A stream that had been arriving for longer than the timeout, then nothing while
    # moving: lost, a WARN. 0.05 s apart until 1.5 s have passed: at least 30 commands
    # spanning at least 1.45 s, whatever the pace of this thread.
    started = time.monotonic()
    sent = 0
    while time.monotonic() - started < 1.5:
        publisher.publish(twist(0.2))
        sent += 1
        time.sleep(0.05)
    log.wait_for(lambda m: warnings_of(log, 'no cmd_vel'), 5.0, 'the WARN of a lost stream')
    warning = warnings_of(log, 'no cmd_vel')[0]
    assert ': stopping the rollers (the stream had ' in warning
    commands, lasted = warning.split('(the stream had ')[1].split(' commands over ')
    assert 2 <= int(commands) <= sent and float(lasted.split(' s)')[0]) >= timeout
    assert len(infos_of(log, 'cmd_vel ended')) == 1


def test_auto_type_succeeds_following_a_twist_stamped_publisher(ros):
    start_node(ros, max_linear_accel=50.0, cmd_vel_timeout=HOLD)   # cmd_vel_type: auto
    probe = ros.node('probe')
    setpoints = Inbox(probe, JointState, 'roller_setpoints')
    publisher = probe.create_publisher(TwistStamped, 'cmd_vel', 10)
    # The node notices the publisher's type and re-subscribes as TwistStamped.
    ros.wait_for_subscribers(publisher, timeout=10.0)
    msg = TwistStamped()
    msg.twist.linear.y = 0.5
    publisher.publish(msg)
    # Pure sideways 0.5 m/s: w1 = -0.5/(√2 R) = -14.14214, w2 = +14.14214 rad/s.
    side = 0.5 / (SQRT2 * R)
    setpoints.wait_for(close_to((-side, side)), 5.0, 'setpoints from TwistStamped')


def test_parameters_fail_out_of_range_and_succeed_in_range(ros):
    node = start_node(ros, max_linear_speed=-2.0, cmd_vel_type='sideways',
                      max_linear_accel=50.0, cmd_vel_timeout=HOLD)
    # Refused at start: the defaults stay.
    assert node.get_parameter('max_linear_speed').value == 3.0
    assert node.get_parameter('cmd_vel_type').value == 'auto'
    probe, publisher, setpoints = rig(ros)
    double = ParameterType.PARAMETER_DOUBLE
    for bad in (-1.0, math.nan, math.inf, 500.0):
        result = set_parameter_over_dds(probe, '/cmd_vel_node', 'max_linear_speed',
                                        ParameterValue(type=double, double_value=bad))
        assert not result.successful and 'max_linear_speed' in result.reason
    result = set_parameter_over_dds(probe, '/cmd_vel_node', 'cmd_vel_type',
                                    ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                   string_value='sideways'))
    assert not result.successful and 'auto' in result.reason
    assert node.get_parameter('max_linear_speed').value == 3.0
    # A valid change takes effect: 0.5 m/s cap, so a 2 m/s forward command gives
    # w1 = w2 = 0.5/(√2 R) = 14.14214 rad/s.
    result = set_parameter_over_dds(probe, '/cmd_vel_node', 'max_linear_speed',
                                    ParameterValue(type=double, double_value=0.5))
    assert result.successful
    publisher.publish(twist(2.0, 0.0))
    half = 0.5 / (SQRT2 * R)
    setpoints.wait_for(close_to((half, half)), 5.0, 'new speed limit in effect')


def test_namespace_and_remap_succeed(ros):
    ros.add(CmdVelNode(context=ros.context, cli_args=[
        '--ros-args', '-r', '__ns:=/robot1', '-r', 'cmd_vel:=teleop/cmd_vel',
        '-p', 'max_linear_accel:=50.0', '-p', f'cmd_vel_timeout:={HOLD}']))
    probe = ros.node('probe')
    publisher = probe.create_publisher(Twist, '/robot1/teleop/cmd_vel', 10)
    setpoints = Inbox(probe, JointState, '/robot1/roller_setpoints')
    ros.wait_for_subscribers(publisher)
    publisher.publish(twist(0.5, 0.2))
    setpoints.wait_for(close_to(EXPECTED_05_02), 5.0, 'setpoints under /robot1')


def test_executable_succeeds_running_with_shared_config_and_stopping_at_zero(ros):
    config = REPO / 'src/omniball_driver/config/omniball.yaml'
    process = start_executable('cmd_vel_node', ['--ros-args', '--params-file', str(config),
                                                '-p', 'max_linear_accel:=50.0',
                                                '-p', f'cmd_vel_timeout:={HOLD}'], ros.env())
    try:
        probe = ros.node('probe')
        publisher = probe.create_publisher(Twist, 'cmd_vel', 10)
        setpoints = Inbox(probe, JointState, 'roller_setpoints')
        ros.wait_for_subscribers(publisher, timeout=20.0)
        publisher.publish(twist(0.5, 0.2))
        setpoints.wait_for(close_to(EXPECTED_05_02), 10.0, 'setpoints from the executable')
        count = len(setpoints)
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    # Its last word on SIGINT is a zero command (the watchdog would have waited HOLD s).
    setpoints.wait_for(lambda m: len(m) > count and close_to((0.0, 0.0), 0.0)(m), 5.0,
                       'zero setpoint at shutdown')
