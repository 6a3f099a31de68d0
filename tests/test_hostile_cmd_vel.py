"""Hostile input to cmd_vel_node and to the parameter tables (issue 26).

Sent over real DDS from other participants as a user's tools would: the node lives,
nothing moves that should not, and the WARN or refusal says what was wrong.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from rcl_interfaces.msg import Log, ParameterType, ParameterValue
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from support import (ROSOUT_QOS, Inbox, SpunContext, set_parameter_over_dds, status_values,
                     wait_for)

from omniball_common.parameter_spec import ParameterSpec, Refusal, defaults
from omniball_common.ros.parameters import DeclaredParameters
from omniball_driver.ros.driver_node import DriverNode
from omniball_driver.ros.driver_parameters import DRIVER_PARAMETERS
from omniball_driver.ros.driver_parameters import cross_check as driver_cross_check
from omniball_dynamics.ros.dynamics_parameters import DYNAMICS_PARAMETERS
from omniball_dynamics.ros.dynamics_parameters import cross_check as dynamics_cross_check
from omniball_kinematics.ros.cmd_vel_node import CmdVelNode
from omniball_kinematics.ros.cmd_vel_parameters import CMD_VEL_PARAMETERS
from omniball_kinematics.ros.cmd_vel_parameters import cross_check as cmd_vel_cross_check

R = 0.025
SQRT2 = math.sqrt(2.0)
#: cmd_vel_timeout [s] of the tests not about the watchdog: a command is held throughout.
HOLD = 10.0
#: 0.5 m/s straight ahead: w1 = w2 = 0.5 / (√2 R) = 14.14214 rad/s.
HALF = 0.5 / (SQRT2 * R)


def double(value: float) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)


def string(value: str) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)


def twist(vx: float = 0.0, wz: float = 0.0) -> Twist:
    msg = Twist()
    msg.linear.x, msg.angular.z = vx, wz
    return msg


def stamped(vx: float, sec: int, nanosec: int = 0) -> TwistStamped:
    msg = TwistStamped()
    msg.header.stamp = TimeMsg(sec=sec, nanosec=nanosec)
    msg.twist.linear.x = vx
    return msg


def start_cmd_vel(ros, **overrides) -> CmdVelNode:
    parameters = [Parameter(name, value=value) for name, value in overrides.items()]
    return ros.add(CmdVelNode(context=ros.context, parameter_overrides=parameters))


def start_driver(ros, **overrides) -> DriverNode:
    overrides.setdefault('can_interface', 'virtual')
    parameters = [Parameter(name, value=value) for name, value in overrides.items()]
    return ros.add(DriverNode(context=ros.context, parameter_overrides=parameters))


def matched(ros, node: CmdVelNode, publisher) -> None:
    """Wait until the node under test knows ``publisher`` as well as it knows the node.

    A first command sent before then may be lost.
    """
    ros.wait_for_subscribers(publisher)
    wait_for(lambda: node.count_publishers(publisher.topic_name) >= 1, 10.0,
             f'{node.get_name()} to discover the publisher on {publisher.topic_name}')


def logged(log: Inbox, node: str, level: int, text: str) -> list[str]:
    return [m.msg for m in list(log.messages)
            if m.name == node and m.level == level and text in m.msg]


def at(expected: tuple[float, ...], tolerance: float = 1e-6):
    def check(messages: list) -> bool:
        return bool(messages) and len(messages[-1].velocity) == len(expected) and all(
            abs(a - b) <= tolerance for a, b in zip(messages[-1].velocity, expected))
    return check


class StampedRig:
    """A TwistStamped publisher, the setpoints, /rosout and /diagnostics of one node."""

    def __init__(self, ros, node: CmdVelNode) -> None:
        probe = ros.node('probe')
        self.node = node
        self.publisher = probe.create_publisher(TwistStamped, 'cmd_vel', 10)
        self.setpoints = Inbox(probe, JointState, 'roller_setpoints', 1000)
        self.log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
        self.diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics')
        matched(ros, node, self.publisher)
        ros.wait_for_publishers(self.setpoints.subscription)

    def now(self) -> TimeMsg:
        return self.node.get_clock().now().to_msg()

    def drive(self) -> None:
        """Drive at 0.5 m/s with a fresh stamp, and wait until the rollers are there."""
        now = self.now()
        self.publisher.publish(stamped(0.5, now.sec, now.nanosec))
        self.setpoints.wait_for(at((HALF, HALF)), 5.0, 'driving at 0.5 m/s')

    def counted(self, reason: str, count: int) -> None:
        self.diagnostics.wait_for(
            lambda m: status_values(m, ': cmd_vel').get(f'rejected {reason}') == str(count),
            5.0, f'{count} × rejected {reason} in /diagnostics')


# -- 1. stamps -------------------------------------------------------------------------------

def test_malformed_stamps_fail_killing_the_node_and_stop_the_rollers(ros):
    node = start_cmd_vel(ros, cmd_vel_type='twist_stamped', max_linear_accel=50.0,
                         cmd_vel_timeout=HOLD)
    rig = StampedRig(ros, node)
    rig.drive()
    # `ros2 topic pub … "{header: {stamp: {sec: -1}}, twist: {linear: {x: 0.1}}}"`: rclpy's
    # Time.from_msg raised ValueError here and the process exited.
    rig.publisher.publish(stamped(0.1, -1))
    rig.setpoints.wait_for(at((0.0, 0.0), 1e-9), 5.0, 'stop after a negative stamp')
    rig.counted('malformed_stamp', 1)
    rig.log.wait_for(lambda m: logged(rig.log, 'cmd_vel_node', Log.WARN, 'sec=-1 '), 5.0,
                     'the WARN naming the negative sec')
    assert 'cmd_vel rejected (malformed_stamp)' in logged(rig.log, 'cmd_vel_node', Log.WARN,
                                                          'sec=-1 ')[0]
    # nanosec = 10⁹ is one second more, not a time; taken as is it moved the stamp on.
    rig.drive()
    now = rig.now()
    rig.publisher.publish(stamped(0.5, now.sec, 1_000_000_000))
    rig.setpoints.wait_for(at((0.0, 0.0), 1e-9), 5.0, 'stop after nanosec = 10⁹')
    rig.counted('malformed_stamp', 2)
    # The node lives and follows the next good command.
    rig.drive()


def test_future_stamps_fail_defeating_the_stale_check(ros):
    node = start_cmd_vel(ros, cmd_vel_type='twist_stamped', max_linear_accel=50.0,
                         cmd_vel_timeout=HOLD)
    rig = StampedRig(ros, node)
    hour_ahead = (node.get_clock().now() + Duration(seconds=3600.0)).to_msg()
    rig.publisher.publish(stamped(1.0, hour_ahead.sec, hour_ahead.nanosec))
    rig.counted('future_stamp', 1)
    # Nothing moved: every setpoint so far (the idle ticks) is zero.
    assert rig.setpoints.messages and all(
        v == 0.0 for m in rig.setpoints.messages for v in m.velocity)
    rig.log.wait_for(lambda m: logged(rig.log, 'cmd_vel_node', Log.WARN, 'ahead'), 5.0,
                     'the WARN about the future stamp')
    warning = logged(rig.log, 'cmd_vel_node', Log.WARN, 'ahead')[0]
    # 3600 s ahead, less the time the message took (under a second).
    prefix = 'cmd_vel rejected (future_stamp): TwistStamped is stamped '
    assert warning.startswith(prefix)
    assert 3599.0 < float(warning[len(prefix):].split(' ')[0]) <= 3600.0
    # 0.1 s ahead is within the 0.25 s tolerance for clocks that agree: followed.
    soon = (node.get_clock().now() + Duration(seconds=0.1)).to_msg()
    rig.publisher.publish(stamped(0.5, soon.sec, soon.nanosec))
    rig.setpoints.wait_for(at((HALF, HALF)), 5.0, 'a stamp 0.1 s ahead followed')


def test_a_publisher_of_the_other_type_fails_being_ignored_without_a_warn(ros):
    node = start_cmd_vel(ros, max_linear_accel=50.0, cmd_vel_timeout=HOLD)   # type: auto
    probe = ros.node('probe')
    log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
    diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics')
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 1000)
    publisher = probe.create_publisher(Twist, 'cmd_vel', 10)
    ros.wait_for_subscribers(publisher)
    # The node has seen the Twist publisher, so auto stays with Twist when the other comes.
    wait_for(lambda: [info.topic_type for info in node.get_publishers_info_by_topic(
        '/cmd_vel')] == ['geometry_msgs/msg/Twist'], 5.0, 'the Twist publisher discovered')
    # A second process: one participant cannot hold one topic with two types.
    teleop_context = SpunContext(ros.domain_id, 'test-teleop-executor')
    try:
        # A 207-character node name (its services' names must stay within 247): the WARN
        # quotes at most 200 characters of the names.
        long_name = 'teleop_' + 'x' * 200
        teleop = teleop_context.add(Node(long_name, context=teleop_context.context))
        stamped_publisher = teleop.create_publisher(TwistStamped, 'cmd_vel', 10)

        def ignored_warnings() -> list[str]:
            return logged(log, 'cmd_vel_node', Log.WARN, 'TwistStamped on /cmd_vel from')
        log.wait_for(lambda m: ignored_warnings(), 10.0, 'a WARN about the TwistStamped one')
        warning = ignored_warnings()[0]
        names = warning[warning.index(' from ') + 6:warning.index(' is ignored')]
        assert names.startswith("['/teleop_xxx") and names.endswith('…] (1 items)')
        assert len(names) <= 200
        assert 'this node takes geometry_msgs/msg/Twist there' in warning
        assert 'cmd_vel_type auto follows one type' in warning
        diagnostics.wait_for(lambda m: status_values(m, ': cmd_vel').get(
            'publishers of another type ignored') == '1', 5.0, 'the ignored publisher counted')
        # The Twist publisher is still followed, and the warning is not repeated.
        publisher.publish(twist(0.5))
        setpoints.wait_for(at((HALF, HALF)), 5.0, 'the Twist followed')
        # Two more diagnostics periods are four more looks at the publishers: one WARN.
        seen = len(diagnostics)
        diagnostics.wait_for(lambda m: len(m) >= seen + 2, 5.0, 'two diagnostics periods')
        assert len(ignored_warnings()) == 1
        assert stamped_publisher.get_subscription_count() == 0
    finally:
        teleop_context.close()


# -- 2. the yaw joint ------------------------------------------------------------------------

def test_yaw_joint_fails_being_a_roller_at_start_and_at_run_time(ros):
    node = start_cmd_vel(ros, yaw_joint='roller_1_joint', max_linear_speed=1.0,
                         cmd_vel_timeout=HOLD)
    # Refused at start: only it falls back (to '': no yaw axis); the speed limit is kept.
    assert node.get_parameter('yaw_joint').value == ''
    assert node.get_parameter('max_linear_speed').value == 1.0
    probe = ros.node('probe')
    log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
    log.wait_for(lambda m: logged(log, 'cmd_vel_node', Log.ERROR, 'parameter yaw_joint'), 5.0,
                 'the ERROR at start')
    assert 'is a roller joint' in logged(log, 'cmd_vel_node', Log.ERROR, 'parameter yaw_joint')[0]
    for name in ('roller_2_joint', 'roller_1_joint\u200b', 'pan joint', '\u200b' * 10000):
        result = set_parameter_over_dds(probe, '/cmd_vel_node', 'yaw_joint', string(name))
        assert not result.successful, name
        assert result.reason.startswith('yaw_joint'), result.reason
    assert 'is a roller joint' in set_parameter_over_dds(
        probe, '/cmd_vel_node', 'yaw_joint', string('roller_2_joint')).reason
    # The hidden character is shown, and a 10 000-character name quoted in 200 characters.
    assert "'roller_1_joint\\u200b'" in set_parameter_over_dds(
        probe, '/cmd_vel_node', 'yaw_joint', string('roller_1_joint\u200b')).reason
    quoted = result.reason[len('yaw_joint '):result.reason.index(' has a space')]
    assert len(quoted) <= 200 and quoted.endswith('…')   # the last try: 10 000 characters
    assert node.get_parameter('yaw_joint').value == ''
    # angular.z 100 now moves nothing: two joints, both at zero (the 2.5 m/s).
    publisher = probe.create_publisher(Twist, 'cmd_vel', 10)
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 1000)
    matched(ros, node, publisher)
    publisher.publish(twist(0.0, 100.0))
    log.wait_for(lambda m: logged(log, 'cmd_vel_node', Log.WARN, 'angular.z=100 rad/s ignored'),
                 5.0, 'the ignored yaw rate')
    assert all(list(m.name) == ['roller_1_joint', 'roller_2_joint'] and
               m.velocity[0] == m.velocity[1] == 0.0 for m in setpoints.messages)


def test_yaw_axis_succeeds_within_its_own_rate_and_acceleration(ros):
    node = start_cmd_vel(ros, yaw_joint='pan_joint', max_yaw_rate=1.0, max_yaw_accel=2.0,
                         publish_rate=50.0, cmd_vel_timeout=HOLD)
    probe = ros.node('probe')
    publisher = probe.create_publisher(Twist, 'cmd_vel', 10)
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 1000)
    diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics')
    matched(ros, node, publisher)
    ros.wait_for_publishers(setpoints.subscription)
    publisher.publish(twist(0.0, 5.0))
    # 5 rad/s asked, 1 rad/s allowed (5 is under the 10 × 1 rad/s of an absurd command).
    setpoints.wait_for(at((0.0, 0.0, 1.0)), 5.0, 'yaw rate at max_yaw_rate')
    rates = [m.velocity[2] for m in setpoints.messages]
    # Each step changes it by at most 2 rad/s² × two publish periods (0.04 s) = 0.08 rad/s,
    # so 0 → 1 rad/s takes at least 13 setpoints.
    assert all(abs(b - a) <= 0.08 + 1e-9 for a, b in zip([0.0, *rates], rates))
    assert sum(1 for rate in rates if 0.0 < rate < 1.0) >= 12
    assert max(rates) <= 1.0
    # 100 rad/s is absurd for a 1 rad/s axis: refused, and the axis ramps down to rest.
    publisher.publish(twist(0.0, 100.0))
    setpoints.wait_for(at((0.0, 0.0, 0.0), 0.0), 5.0, 'yaw axis stopped')
    diagnostics.wait_for(lambda m: status_values(m, ': cmd_vel').get('rejected absurd') == '1',
                         5.0, 'the absurd yaw rate counted')
    stop = [m.velocity[2] for m in setpoints.messages][len(rates):]
    assert all(a - b <= 0.08 + 1e-9 for a, b in zip([1.0, *stop], stop))


# -- 3. run-time changes that defeat a stop -------------------------------------------------

def test_run_time_changes_fail_defeating_a_stop(ros):
    node = start_cmd_vel(ros, cmd_vel_type='twist_stamped', max_linear_accel=2.0,
                         cmd_vel_timeout=HOLD)
    rig = StampedRig(ros, node)
    client = ros.node('param_client')
    rig.drive()
    # 0.01 m/s² beside max_linear_speed 3 m/s: a stop of 3 / 0.01 = 300 s (50 s from 0.5).
    result = set_parameter_over_dds(client, '/cmd_vel_node', 'max_linear_accel', double(0.01))
    assert not result.successful
    assert 'a stop from max_linear_speed 3.0 m/s would take 300 s, more than 5.0 s' in \
        result.reason
    assert 'at least 0.6 m/s^2' in result.reason          # 3 m/s / 5 s
    assert node.get_parameter('max_linear_accel').value == 2.0
    # The same pair of limits for the yaw axis: 1 rad/s at 0.1 rad/s² is a 10 s stop.
    result = set_parameter_over_dds(client, '/cmd_vel_node', 'max_yaw_accel', double(0.1))
    assert not result.successful and 'would take 10 s' in result.reason
    # 1 Hz idle setpoints would time out at the driver (0.5 s) between two ticks.
    result = set_parameter_over_dds(client, '/cmd_vel_node', 'publish_rate', double(1.0))
    assert not result.successful and 'publish_rate' in result.reason
    assert node.get_parameter('publish_rate').value == 50.0
    # The watchdog off is taken, with a WARN that says what is lost, at the speed now.
    result = set_parameter_over_dds(client, '/cmd_vel_node', 'cmd_vel_timeout', double(0.0))
    assert result.successful
    rig.log.wait_for(lambda m: logged(rig.log, 'cmd_vel_node', Log.WARN, 'watchdog is off'),
                     5.0, 'the watchdog-off WARN')
    warning = logged(rig.log, 'cmd_vel_node', Log.WARN, 'watchdog is off')[0]
    assert 'the rollers keep the last command (now 0.50 m/s)' in warning
    assert 'no bound on the time' in warning
    rig.diagnostics.wait_for(lambda m: status_values(m, ': cmd_vel').get(
        'watchdog timeout [s]') == 'off', 5.0, 'the watchdog shown off')


# -- 4. start-up overrides: keep the valid ones ---------------------------------------------

def test_tables_succeed_with_their_defaults_breaking_no_rule():
    # The start-up fallback relies on it: the defaults are always a way out.
    for table, check in ((CMD_VEL_PARAMETERS, cmd_vel_cross_check),
                         (DRIVER_PARAMETERS, driver_cross_check),
                         (DYNAMICS_PARAMETERS, dynamics_cross_check)):
        assert check(defaults(table)) == []


#: A table of three lengths [m] for the generic tests: low < high < top.
ORDERED = (ParameterSpec('low', 1.0, 'a length', 'm', 0.0, 10.0, runtime=True),
           ParameterSpec('high', 2.0, 'a longer one', 'm', 0.0, 10.0, runtime=True),
           ParameterSpec('top', 5.0, 'the longest', 'm', 0.0, 10.0, runtime=True))


def ordered(values) -> list[Refusal]:
    refusals = []
    for shorter, longer in (('low', 'high'), ('high', 'top')):
        if values[shorter] >= values[longer]:
            refusals.append(Refusal((shorter, longer), f'{shorter} {values[shorter]} m must be '
                                    f'below {longer} {values[longer]} m'))
    return refusals


def declared(ros, name: str, **overrides) -> DeclaredParameters:
    node = ros.add(Node(name, context=ros.context, parameter_overrides=[
        Parameter(key, value=value) for key, value in overrides.items()]))
    return DeclaredParameters(node, ORDERED, ordered)


def test_declared_parameters_succeed_defaulting_only_what_a_broken_rule_names(ros):
    # low 3 m ≥ the default high 2 m: of the two only low was overridden, so only it falls
    # back; top 7 m (breaking nothing) is kept.
    params = declared(ros, 'one', low=3.0, top=7.0)
    assert params.values == {'low': 1.0, 'high': 2.0, 'top': 7.0}
    assert params.refused_at_start == frozenset({'low'})
    assert params.start_refusals == {'low': 'low 3.0 m must be below high 2.0 m'}
    assert params._node.get_parameter('low').value == 1.0
    # low 3 < high 4, but high 4 ≥ top 3.5: high and top fall back (2 m, 5 m), and then
    # low 3 ≥ high 2 breaks the first rule: low follows in a second round.
    params = declared(ros, 'chain', low=3.0, high=4.0, top=3.5)
    assert params.refused_at_start == frozenset({'low', 'high', 'top'})
    assert params.values == defaults(ORDERED)
    # At run time the same rule refuses the set, with its reason, and the value stays.
    result = params._node.set_parameters([Parameter('high', value=6.0)])[0]
    assert not result.successful and result.reason == 'high 6.0 m must be below top 5.0 m'
    assert params['high'] == 2.0
    # A clean start refuses nothing.
    assert declared(ros, 'clean', low=0.5, high=4.0).refused_at_start == frozenset()


def test_start_overrides_succeed_kept_beside_refused_ones(ros):
    node = start_cmd_vel(ros, max_linear_speed=1.0, max_roller_speed=100.0,
                         yaw_joint='roller_2_joint', publish_rate=1.0, max_yaw_accel=0.1)
    # yaw_joint broke its rule, publish_rate its range; max_yaw_accel 0.1 rad/s² with the
    # default max_yaw_rate 1 rad/s is a 10 s stop: only the override of the pair falls back.
    assert node._params.refused_at_start == frozenset({'yaw_joint', 'publish_rate',
                                                       'max_yaw_accel'})
    values = {name: node.get_parameter(name).value for name in (
        'max_linear_speed', 'max_roller_speed', 'yaw_joint', 'publish_rate', 'max_yaw_accel',
        'max_yaw_rate')}
    assert values == {'max_linear_speed': 1.0, 'max_roller_speed': 100.0, 'yaw_joint': '',
                      'publish_rate': 50.0, 'max_yaw_accel': 2.0, 'max_yaw_rate': 1.0}
    # A clean start refuses nothing.
    clean = ros.add(CmdVelNode(context=ros.context, cli_args=[
        '--ros-args', '-r', '__node:=clean_cmd_vel', '-p', 'max_linear_speed:=1.0']))
    assert clean._params.refused_at_start == frozenset()


def test_driver_start_succeeds_keeping_gear_ratio_beside_duplicate_node_ids(ros):
    # `driver_node --ros-args -p gear_ratio:=10.0 -p "node_ids:=[1,1]"`: only node_ids is
    # refused; before, gear_ratio fell back to 4 as well and a 10:1 robot ran 2.5× fast.
    probe = ros.node('probe')
    log = Inbox(probe, Log, '/rosout', ROSOUT_QOS)
    node = start_driver(ros, gear_ratio=10.0, node_ids=[1, 1])
    assert node.get_parameter('gear_ratio').value == 10.0
    assert list(node.get_parameter('node_ids').value) == [1, 2]
    assert node._params.refused_at_start == frozenset({'node_ids'})
    assert node._params.start_refusals['node_ids'] == 'node_ids must differ, got [1, 1]'
    log.wait_for(lambda m: logged(log, 'driver_node', Log.ERROR, 'parameter node_ids'), 10.0,
                 'the ERROR at start')
    assert logged(log, 'driver_node', Log.ERROR, 'parameter node_ids')[0] == (
        'parameter node_ids: override [1, 1] refused (node_ids must differ, got [1, 1]); '
        'using the default [1, 2]')
    assert logged(log, 'driver_node', Log.ERROR, 'gear_ratio') == []


# -- 5. the driver's own rules ---------------------------------------------------------------

def test_driver_max_roller_speed_fails_beyond_the_int32_target_velocity(ros):
    # 20-bit encoder, 100:1 gear: 2²⁰ × 100 / 2π = 16 688 605.36 increments/s per rad/s, so
    # 0x60FF ≤ 2³¹ − 1 = 2 147 483 647 allows 128.68 rad/s: 128.6 fits (2 146 154 649),
    # 128.7 does not (2 147 823 509.9, rounded 2147823510).
    node = start_driver(ros, gear_ratio=100.0, encoder_increments_per_rev=2 ** 20,
                        max_roller_speed=128.6)
    assert node._params.refused_at_start == frozenset()
    probe = ros.node('probe')
    result = set_parameter_over_dds(probe, '/driver_node', 'max_roller_speed', double(128.7))
    assert not result.successful
    assert ('max_roller_speed 128.7 rad/s needs a target velocity 0x60FF of 2147823510 '
            'increments/s') in result.reason
    assert 'beyond INTEGER32 (2147483647)' in result.reason
    assert 'at most 128.6 rad/s' in result.reason
    assert node.get_parameter('max_roller_speed').value == 128.6
    assert set_parameter_over_dds(probe, '/driver_node', 'max_roller_speed',
                                  double(100.0)).successful


def test_driver_max_roller_speed_fails_at_start_holding_the_unit_changes_back(ros):
    # The default max_roller_speed 150 rad/s does not fit a 100:1 gear and a 20-bit
    # encoder: the rule names all three, and the two overrides fall back, reported as
    # refused, so the node can hold back the drives (issue 26 item 5).
    node = start_driver(ros, gear_ratio=100.0, encoder_increments_per_rev=2 ** 20)
    assert node._params.refused_at_start == frozenset({'gear_ratio',
                                                       'encoder_increments_per_rev'})
    assert 'at most 128.6 rad/s' in node._params.start_refusals['gear_ratio']


def test_driver_frames_fail_empty_at_start_and_at_run_time(ros):
    probe = ros.node('probe')
    node = start_driver(ros, odom_frame='')
    assert node.get_parameter('odom_frame').value == 'odom'
    assert node._params.start_refusals == {
        'odom_frame': 'odom_frame and base_frame must not be empty'}
    for value in ('', 'odom'):
        result = set_parameter_over_dds(probe, '/driver_node', 'base_frame', string(value))
        assert not result.successful, value
    assert result.reason == "odom_frame and base_frame are both 'odom'"
    assert node.get_parameter('base_frame').value == 'base_link'
