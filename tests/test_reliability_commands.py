"""Reliability of the command path.

/cmd_vel going silent, non-finite and absurd inputs on every topic, cmd_vel_node dying,
parameters out of range at start and at run time.

Hand numbers (R = 25 mm, α = π/4): 0.5 m/s straight ahead is w1 = w2 = 0.5 / (√2 R) =
14.1421 rad/s; the 2 m/s² deceleration takes it to rest in 0.25 s, at most 2 × 0.02 s × 2
m/s² = 0.08 m/s, i.e. 2.263 rad/s, per 50 Hz step of cmd_vel_node.
"""

from __future__ import annotations

import math
import signal
import time

from geometry_msgs.msg import Twist
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters
from reliability_cases import bound
from reliability_support import (JOINTS, LENIENT_WATCH, UDP_ONLY, Stream, Suite, at_rest, near,
                                 published_at, settled_since, target_velocities, torque_offsets)
from sensor_msgs.msg import Imu, JointState
from support import (REPO, FrameRecorder, set_parameter_over_dds, start_executable,
                     status_values, stop_process, wait_for)

from omniball_common.ros import diagnostics

CRUISE = 0.5 / (math.sqrt(2.0) * 0.025)     # 14.1421 rad/s at both rollers
#: Largest setpoint change per cmd_vel_node step at 2 m/s², 50 Hz (dt capped at 2 periods).
MAX_STEP = 2.0 * (2.0 / 50.0) / (math.sqrt(2.0) * 0.025)
#: From a zero command to rest: the drives' velocity loops brake 14.14 rad/s in 0.17 s.
VELOCITY_LOOP_BRAKING = 0.3
SHARED_CONFIG = REPO / 'src/omniball_driver/config/omniball.yaml'


def twist(vx: float = 0.0, vy: float = 0.0, wz: float = 0.0) -> Twist:
    msg = Twist()
    msg.linear.x, msg.linear.y, msg.angular.z = vx, vy, wz
    return msg


# -- /cmd_vel goes silent -------------------------------------------------------------------------
def test_silent_cmd_vel_fails_to_keep_the_rollers_turning(ros, capfd, record_property):
    suite = Suite(ros, driver=LENIENT_WATCH, cmd_vel={}, truth=False)
    probe = suite.wait_ready()
    stream = Stream(lambda: probe.twist(0.5), rate=20.0)
    with stream:
        reached = probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers at 14.14 rad/s')
        # Cruising, not still on the ramp, when the commands stop.
        probe.wait_speeds(lambda v: near([CRUISE, CRUISE], 0.2)(v) and
                          probe.joint_states.times[-1] > reached + 0.3, 'cruising for 0.3 s')
        # A loaded machine can hold the stream back past the timeout once before: count
        # from what was reported so far (a later report can only add such a one).
        before = int(probe.status(': cmd_vel').get('watchdog timeouts', 0))
    last_command = stream.stop()
    probe.wait_speeds(at_rest, 'rollers at rest')
    # At rest from then on: wait two more diagnostics periods (the watchdog's report).
    status = probe.wait_status(': cmd_vel', lambda v: int(v.get('watchdog timeouts', 0)) > before
                               and v['_message'] == 'idle: rollers held at zero',
                               'watchdog counted, then idle')
    rest = settled_since(probe.joint_states, last_command,
                         lambda m: list(m.name) == JOINTS and at_rest(list(m.velocity)))
    assert rest is not None
    elapsed = rest - last_command
    assert elapsed <= bound('cmd_vel_silent'), elapsed
    record_property('cmd_vel silent: rollers at rest [s]', round(elapsed, 3))
    # Not earlier than the timeout: for 0.4 s after the last Twist the rollers kept (within
    # the velocity loop's ripple) their speed; a ramp down would have lost 2.26 rad/s a step.
    early = [m for m in probe.joint_states.messages
             if last_command < published_at(m) < last_command + 0.4]
    assert early and all(min(m.velocity) > 0.9 * CRUISE for m in early), early
    # A ramp, not a step: the setpoints fall by at most 2.263 rad/s a step, over ≥ 7 steps.
    falling = [m.velocity[0] for m in probe.setpoints.since(last_command)]
    drops = [a - b for a, b in zip(falling, falling[1:]) if a - b > 1e-9]
    assert max(drops) <= MAX_STEP + 1e-6 and len(drops) >= 7, drops
    assert suite.driver.controller.status().enabled          # drives still enabled
    assert status['_level'] == diagnostics.OK
    logs = capfd.readouterr().err
    assert 'stopping the rollers' in logs and '[cmd_vel_node]: no cmd_vel for 0.5' in logs
    # Recovery: the next Twist moves the robot again, nothing to re-enable.
    with Stream(lambda: probe.twist(0.5), rate=20.0):
        probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers turning again')


# -- non-finite and absurd inputs -----------------------------------------------------------------
def test_non_finite_and_absurd_inputs_fail_to_reach_can_or_odom(ros, capfd):
    suite = Suite(ros, driver={}, cmd_vel={}, dynamics={'use_imu': True})
    probe = suite.wait_ready()
    wire = FrameRecorder(suite.driver.simulator.channel)
    node = probe.node
    try:
        imu = node.create_publisher(Imu, 'imu', 10)
        joints = node.create_publisher(JointState, 'joint_states', 10)
        for publisher, readers in ((imu, 1), (joints, 1), (probe.setpoint_publisher, 2),
                                   (probe.torque_publisher, 1)):
            ros.wait_for_subscribers(publisher, readers)
        start = time.monotonic()
        for bad in (twist(math.nan), twist(vy=math.inf), twist(wz=-math.inf), twist(31.0)):
            probe.cmd_vel.publish(bad)               # 3 non-finite, 1 absurd (> 10 × 3 m/s)
        for bad in ([math.nan, 1.0], [math.inf, 0.0], [1e9, 0.0]):
            probe.setpoint_publisher.publish(JointState(name=JOINTS, velocity=bad))
        probe.torque(math.nan, 0.0)
        not_finite = Imu()
        not_finite.orientation.w = math.nan
        not_a_rotation = Imu()                       # |q| = 5, no rate: no heading at all
        not_a_rotation.orientation.w = 5.0
        not_a_rotation.angular_velocity_covariance[0] = -1.0

        # Each refused with its reason counted, by the node it reached.
        probe.wait_status(': cmd_vel', lambda v: v.get('rejected non_finite') == '3'
                          and v.get('rejected absurd') == '1', 'cmd_vel refusals')
        probe.wait_status('CAN bus', lambda v: v.get('setpoints refused: non-finite') == '2'
                          and v.get('setpoints refused: beyond any max_roller_speed') == '1'
                          and v.get('torques refused: non-finite') == '1', 'driver refusals')

        # The odometry's inputs are sent until each refusal is counted: before dynamics_node
        # reads another publisher's joint_states, its reader keeps only the last 10 samples,
        # which the driver's own 100 Hz sets can push one of the test's out of.
        def odometry_refused(messages) -> bool:
            for positions, velocities in (([math.nan, 0.0], [0.0, 0.0]),
                                          ([0.0, 0.0], [0.0, math.inf]),
                                          ([0.0, 0.0], [0.0, 900.0])):   # above 500 rad/s
                msg = JointState(name=JOINTS, position=positions, velocity=velocities)
                msg.header.stamp = node.get_clock().now().to_msg()
                joints.publish(msg)
            imu.publish(not_finite)
            imu.publish(not_a_rotation)
            counts = status_values(messages, ': odometry')
            return all(int(counts.get(f'{key} rejected {reason}', 0)) >= 1 for key, reason in (
                ('joint_states', 'non_finite'), ('joint_states', 'impossible_speed'),
                ('imu', 'non_finite'), ('imu', 'no_heading')))
        probe.diagnostics.wait_for(odometry_refused, 10.0, 'odometry refusals')
        probe.wait_status(': traction', lambda v: v.get(
            'roller_setpoints rejected non_finite') == '2' and v.get(
            'roller_setpoints rejected impossible_speed') == '1', 'feedforward refusals')
        # Nothing moved: every RPDO since carries zero velocity and zero torque offset (the
        # absurd setpoint turned into feedforward would have kicked the drives at ±2000 ‰).
        wait_for(lambda: len(target_velocities(wire, 1, start)) > 50, 5.0, 'RPDO1 frames')
        for node_id in (1, 2):
            assert set(target_velocities(wire, node_id, start)) == {0}
            assert set(torque_offsets(wire, node_id, start)) <= {0}
        truth = probe.truth.last()
        assert math.hypot(truth.twist.twist.linear.x, truth.twist.twist.linear.y) < 1e-3
    finally:
        wire.close()
    # /odom stayed finite (pose, twist, covariances) and where the robot is.
    for odom in probe.odom.messages:
        pose, velocity = odom.pose.pose, odom.twist.twist
        numbers = [pose.position.x, pose.position.y, pose.orientation.z, pose.orientation.w,
                   velocity.linear.x, velocity.linear.y, velocity.angular.z,
                   *odom.pose.covariance, *odom.twist.covariance]
        assert all(math.isfinite(n) for n in numbers)
    assert abs(probe.odom.last().pose.pose.position.x) < 1e-3
    logs = capfd.readouterr().err
    # One line per node and second (throttled); the counts above give every reason.
    for line in ('cmd_vel rejected (non_finite)', 'setpoints refused (non-finite)',
                 'joint_states sample rejected (non_finite)', 'imu sample rejected (non_finite)'):
        assert line in logs, line


# -- cmd_vel_node dies ----------------------------------------------------------------------------
def test_cmd_vel_node_dying_fails_to_leave_the_rollers_turning(ros, capfd, record_property):
    # dynamics_node too: the driver then holds the cruise with its hold torque (0.038 N·m
    # at 14.14 rad/s with the shared model: rolling resistance), which the zero replaces.
    suite = Suite(ros, driver=LENIENT_WATCH, dynamics={}, truth=False)
    probe = suite.wait_ready()
    wire = FrameRecorder(suite.driver.simulator.channel)
    args = ['--ros-args', '--params-file', str(SHARED_CONFIG)]
    process = start_executable('cmd_vel_node', args, ros.env() | UDP_ONLY)
    try:
        ros.wait_for_subscribers(probe.cmd_vel, timeout=20.0)
        with Stream(lambda: probe.twist(0.5), rate=20.0):     # the teleop goes on talking
            probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers at 14.14 rad/s')
            controller = suite.driver.controller
            # Counted from here: a loaded machine may have let the stream lapse before.
            timeouts = controller.status().setpoint_timeouts
            killed = time.monotonic()
            process.send_signal(signal.SIGKILL)               # no last zero setpoint
            # The zero command: when each drive's first zero-velocity RPDO1 was sent.
            wait_for(lambda: None not in [zero_sent(wire, n, killed) for n in (1, 2)], 5.0,
                     'the driver commanding zero')
            zero = max(zero_sent(wire, n, killed) for n in (1, 2)) - killed
            probe.wait_speeds(at_rest, 'rollers at rest')
            rest = settled_since(probe.joint_states, killed, lambda m: list(m.name) == JOINTS
                                 and at_rest(list(m.velocity))) - killed
            process.communicate(timeout=10.0)
            assert zero <= bound('cmd_vel_node_dies'), zero
            assert rest <= bound('cmd_vel_node_dies') + VELOCITY_LOOP_BRAKING, rest
            # At rest with a zero torque offset too: no hold torque of the lost stream.
            assert [torque_offsets(wire, n, killed)[-1] for n in (1, 2)] == [0, 0]
            record_property('cmd_vel_node killed: driver commands zero [s]', round(zero, 3))
            record_property('cmd_vel_node killed: rollers at rest [s]', round(rest, 3))
            status = probe.wait_status('CAN bus', lambda v: v.get('setpoint timeouts')
                                       == str(timeouts + 2),
                                       'setpoint timeouts (one per drive) counted')
            assert status['enabled'] == 'True' and status['stop reason'] == 'none'
            # Recovery: a new cmd_vel_node, and the rollers follow the Twist again.
            process = start_executable('cmd_vel_node', args, ros.env() | UDP_ONLY)
            probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers turning again',
                              timeout=20.0)
    finally:
        wire.close()
        output = stop_process(process)
    assert process.returncode == 0, output
    assert 'no setpoint for 0.50 s: commanding zero' in capfd.readouterr().err


def zero_sent(wire: FrameRecorder, node_id: int, since: float) -> float | None:
    """Return when the first RPDO1 to ``node_id`` with a zero target velocity was sent.

    The first after ``since``, by its stamp on the bus; None before there is one.
    """
    for sent, msg in wire.sent(0x200 + node_id, since):
        if len(msg.data) == 6 and int.from_bytes(bytes(msg.data[2:6]), 'little') == 0:
            return sent
    return None


# -- parameters out of range ----------------------------------------------------------------------
def parameter_values(probe, node_name: str, names: list[str]) -> list:
    client = probe.create_client(GetParameters, f'{node_name}/get_parameters')
    try:
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(GetParameters.Request(names=names))
        wait_for(future.done, 10.0, f'get_parameters on {node_name}')
        return [v.double_value if v.type == ParameterType.PARAMETER_DOUBLE else v.string_value
                for v in future.result().values]
    finally:
        probe.destroy_client(client)


def double(value: float) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)


def text(value: str) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)


def test_out_of_range_parameters_fail_refused_with_the_reason(ros):
    # One bringup process, every node given a value outside its range at start.
    process = start_executable('bringup', [
        '--ros-args', '-p', 'max_linear_speed:=100.0', '-p', 'control_rate:=5000.0',
        '-p', 'odom_rate:=0.0', '-p', 'cmd_vel_timeout:=-1.0'], ros.env())
    try:
        suite = Suite(ros, probe=True)
        probe = suite.probe
        # The robot still comes up, on the defaults: the drives are enabled at 100 Hz SYNC.
        probe.wait_status('CAN bus', lambda v: v.get('enabled') == 'True', 'drives enabled',
                          timeout=30.0)
        node = probe.node
        assert parameter_values(node, '/cmd_vel_node', ['max_linear_speed', 'cmd_vel_timeout']
                                ) == [3.0, 0.5]
        assert parameter_values(node, '/driver_node', ['control_rate']) == [100.0]
        assert parameter_values(node, '/dynamics_node', ['odom_rate']) == [50.0]
        # At run time (ros2 param set): refused with the reason, the old value kept.
        refusals = [
            ('/cmd_vel_node', 'max_linear_accel', double(-1.0),
             'Parameter max_linear_accel out of range Min: 0.01, Max: 50.0, value: -1.0'),
            ('/cmd_vel_node', 'publish_rate', double(math.nan), 'out of range'),
            ('/driver_node', 'max_roller_speed', double(1e6), 'Max: 5000.0'),
            ('/driver_node', 'can_channel', text('can1'), 'can_channel: read once at start'),
            ('/dynamics_node', 'odom_rate', double(0.0), 'Min: 1.0'),
            ('/dynamics_node', 'base_frame', text('odom'),
             "odom_frame and base_frame are both 'odom'"),
        ]
        for node_name, name, value, reason in refusals:
            result = set_parameter_over_dds(node, node_name, name, value)
            assert not result.successful, (node_name, name)
            assert reason in result.reason, (node_name, name, result.reason)
        # The shared file's values kept (publish_rate: a setpoint each 100 Hz SYNC period).
        assert parameter_values(node, '/cmd_vel_node', ['max_linear_accel', 'publish_rate']
                                ) == [2.0, 100.0]
        assert parameter_values(node, '/driver_node', ['max_roller_speed', 'can_channel']
                                ) == [150.0, 'can0']
        assert parameter_values(node, '/dynamics_node', ['odom_rate', 'base_frame']
                                ) == [50.0, 'base_link']
        status = probe.wait_status('CAN bus', lambda v: bool(v), 'bus status')
        assert float(status['SYNC period mean [ms]']) < 20.0      # still 100 Hz, not 5 kHz
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    for name, default in (('max_linear_speed', '3.0'), ('control_rate', '100.0'),
                          ('odom_rate', '50.0'), ('cmd_vel_timeout', '0.5')):
        refused = [line for line in output.splitlines()
                   if f'parameter {name}: override refused' in line]
        assert len(refused) == 1 and f'using the default {default}' in refused[0], output
