"""driver_node over real DDS, driving its embedded simulator (and the process it runs in).

Hand numbers: 4096 increments per motor turn × gear ratio 4 = 2607.5946 increments per
roller radian; 0x60B2 = 1000 τ / (4 × 0.12 N·m).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from support import REPO, Inbox, start_executable, status_values, stop_process, wait_for

from omniball_common.cia402 import State
from omniball_common.ros import diagnostics
from omniball_driver.ros.driver_node import DriverNode

JOINTS = ['roller_1_joint', 'roller_2_joint']
CONFIG = REPO / 'src' / 'omniball_driver' / 'config' / 'driver_node.yaml'
TIMEOUT = 10.0


def start_node(ros, **overrides) -> DriverNode:
    overrides.setdefault('can_interface', 'virtual')
    parameters = [Parameter(name, value=value) for name, value in overrides.items()]
    return ros.add(DriverNode(context=ros.context, parameter_overrides=parameters))


class Probe:
    """The test's side of the topics and services of one driver node."""

    def __init__(self, ros) -> None:
        self.node = ros.node('probe')
        self.setpoints = self.node.create_publisher(JointState, 'roller_setpoints', 10)
        self.torques = self.node.create_publisher(JointState, 'feedforward_torque', 10)
        self.joint_states = Inbox(self.node, JointState, 'joint_states')
        self.diagnostics = Inbox(self.node, DiagnosticArray, '/diagnostics')
        self.enable_client = self.node.create_client(SetBool, 'driver_node/enable')
        self.reset_client = self.node.create_client(Trigger, 'driver_node/reset_faults')
        ros.wait_for_subscribers(self.setpoints)
        ros.wait_for_subscribers(self.torques)
        ros.wait_for_publishers(self.joint_states.subscription)
        assert self.enable_client.wait_for_service(timeout_sec=TIMEOUT)
        assert self.reset_client.wait_for_service(timeout_sec=TIMEOUT)

    def call(self, client, request):
        future = client.call_async(request)
        wait_for(future.done, TIMEOUT, f'{client.srv_name} answer')
        return future.result()

    def enable(self, on: bool = True):
        return self.call(self.enable_client, SetBool.Request(data=on))

    def send(self, velocity=None, effort=None, names=JOINTS) -> None:
        msg = JointState(name=list(names))
        if velocity is not None:
            msg.velocity = list(velocity)
            self.setpoints.publish(msg)
        if effort is not None:
            msg.effort = list(effort)
            self.torques.publish(msg)

    def latest_status(self, suffix: str) -> dict[str, str]:
        return status_values(self.diagnostics.messages, suffix)


def velocities_near(expected, tolerance=0.05):
    def check(messages) -> bool:
        if not messages:
            return False
        last = messages[-1]
        return list(last.name) == JOINTS and all(
            abs(v - e) <= tolerance for v, e in zip(last.velocity, expected))
    return check


def wait_enabled(node: DriverNode, probe: Probe) -> None:
    wait_for(lambda: all(d.link.value == 'operational' for d in node.controller.status().drives),
             TIMEOUT, 'drives configured')
    response = probe.enable()
    assert response.success, response.message
    wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled')


def test_node_succeeds_tracking_setpoints_and_publishing_joint_states(ros):
    node = start_node(ros, setpoint_timeout=10.0)   # in force while the test reads the drives
    probe = Probe(ros)
    wait_enabled(node, probe)

    def keep_sending(messages) -> bool:
        probe.send(velocity=[6.0, -3.0])
        # 20 sets of both joints to compare with (a busy machine can get there in fewer).
        return velocities_near([6.0, -3.0])(messages) and len(messages) > 20 and \
            list(messages[-20].name) == JOINTS
    probe.joint_states.wait_for(keep_sending, TIMEOUT, 'joint_states at (6, -3) rad/s')
    last = probe.joint_states.last()
    assert len(last.position) == 2 and len(last.effort) == 2
    # 6 rad/s → round(15645.57) = 15646 increments/s at drive 1; −3 → −7822.78 → −7823.
    with node.simulator.robot.locked():
        assert node.simulator.robot.drive(1).value(0x60FF) == 15646
        assert node.simulator.robot.drive(2).value(0x60FF) == -7823
    # Positions advance with the speeds: roller 1 forward, roller 2 backward.
    earlier = probe.joint_states.messages[-20]
    assert last.position[0] > earlier.position[0] and last.position[1] < earlier.position[1]


def test_node_succeeds_publishing_the_simulator_ground_truth(ros):
    node = start_node(ros)
    probe = Probe(ros)
    truth = Inbox(probe.node, Odometry, 'sim/ground_truth')
    ros.wait_for_publishers(truth.subscription)
    wait_enabled(node, probe)
    # w1 = w2 = 4 rad/s: vx = R cos α (w1 + w2) = 0.025 × 0.70711 × 8 = 0.14142 m/s, vy = 0.
    moving = []

    def forward(messages) -> bool:
        probe.send(velocity=[4.0, 4.0])
        if messages and abs(messages[-1].twist.twist.linear.x - 0.14142) < 0.005 \
                and abs(messages[-1].twist.twist.linear.y) < 0.005:
            moving.append(messages[-1])
        return bool(moving)
    truth.wait_for(forward, TIMEOUT, 'ground truth moving straight ahead at 0.1414 m/s')
    last = moving[0]
    assert last.header.frame_id == 'odom' and last.child_frame_id == 'base_link'
    assert last.pose.pose.position.x > 0.0


def test_node_succeeds_forwarding_feedforward_torque_in_per_mille(ros):
    node = start_node(ros)
    probe = Probe(ros)
    wait_enabled(node, probe)

    def offsets() -> bool:
        probe.send(velocity=[1.0, 1.0], effort=[0.24, -0.12])
        with node.simulator.robot.locked():
            robot = node.simulator.robot
            return robot.drive(1).value(0x60B2) == 500 and robot.drive(2).value(0x60B2) == -250
    # 1000 × 0.24 / 0.48 = 500 ‰; 1000 × −0.12 / 0.48 = −250 ‰.
    wait_for(offsets, TIMEOUT, 'torque offsets at the drives')


def test_node_fails_refusing_non_finite_and_too_fast_setpoints_with_counts(ros):
    node = start_node(ros, max_roller_speed=50.0)
    probe = Probe(ros)
    wait_enabled(node, probe)

    def running(messages) -> bool:
        probe.send(velocity=[4.0, 4.0])
        return velocities_near([4.0, 4.0])(messages)
    probe.joint_states.wait_for(running, TIMEOUT, 'running at 4 rad/s')
    probe.send(velocity=[math.nan, 4.0])
    probe.joint_states.wait_for(velocities_near([0.0, 0.0]), TIMEOUT, 'stopped after NaN')
    probe.send(velocity=[6000.0, 0.0])                # beyond any max_roller_speed
    probe.send(velocity=[1.0], names=JOINTS)          # two names, one value
    probe.send(effort=[math.inf, 0.0])

    def counted(messages) -> bool:
        values = probe.latest_status('CAN bus')
        return (values.get('setpoints refused: non-finite') == '1'
                and values.get('setpoints refused: beyond any max_roller_speed') == '1'
                and values.get('setpoints refused: malformed') == '1'
                and values.get('torques refused: non-finite') == '1')
    probe.diagnostics.wait_for(counted, TIMEOUT, 'refusals counted in /diagnostics')
    with node.simulator.robot.locked():
        assert node.simulator.robot.drive(1).value(0x60FF) == 0


def test_torque_fails_to_follow_a_refused_velocity(ros):
    node = start_node(ros, max_roller_speed=50.0)
    probe = Probe(ros)
    wait_enabled(node, probe)
    robot = node.simulator.robot

    def offsets() -> tuple[int, int]:
        with robot.locked():
            return robot.drive(1).value(0x60B2), robot.drive(2).value(0x60B2)

    def feeding(velocity) -> Callable[[], bool]:
        def sent() -> bool:
            probe.send(velocity=velocity, effort=[0.24, 0.24])
            return True
        return sent
    # 1000 × 0.24 / 0.48 = 500 ‰ with an accepted velocity.
    wait_for(lambda: feeding([4.0, 4.0])() and offsets() == (500, 500), TIMEOUT,
             'the feedforward at the drives')
    # 6000 rad/s is beyond any max_roller_speed: refused, and the feedforward that keeps
    # coming (dynamics_node computed it for that refused motion) must not reach the drives.
    wait_for(lambda: feeding([6000.0, 4.0])() and offsets() == (0, 0), TIMEOUT,
             'the torque offsets zeroed by the refusal')
    seen = []
    for _ in range(30):
        feeding([6000.0, 4.0])()
        probe.joint_states.wait_for(lambda m, n=len(probe.joint_states.messages):
                                    len(m) > n, TIMEOUT, 'the next joint_states')
        seen.append(offsets())
    assert set(seen) == {(0, 0)}, seen
    # A velocity accepted again lets the next feedforward through.
    wait_for(lambda: feeding([4.0, 4.0])() and offsets() == (500, 500), TIMEOUT,
             'the feedforward back with an accepted velocity')


def test_node_succeeds_scaling_setpoints_above_its_own_limit_together(ros, capfd):
    node = start_node(ros, max_roller_speed=50.0, setpoint_timeout=10.0)
    probe = Probe(ros)
    wait_enabled(node, probe)
    robot = node.simulator.robot

    def targets() -> tuple[int, int]:
        with robot.locked():
            return robot.drive(1).value(0x60FF), robot.drive(2).value(0x60FF)
    # (60, 24) above 50 rad/s: both × 50/60, (50, 20) rad/s, the direction kept; at
    # 2607.5946 increments/rad: round(130379.73) = 130380 and round(52151.89) = 52152.
    wait_for(lambda: probe.send(velocity=[60.0, 24.0]) or targets() == (130380, 52152),
             TIMEOUT, 'both setpoints scaled by 5/6')
    assert capfd.readouterr().err.count('above max_roller_speed 50.0 rad/s: both scaled') == 1


def test_node_fails_to_enable_when_a_unit_parameter_was_refused_at_start(ros):
    # node_ids [1, 1] breaks a rule and falls back to [1, 2]; the valid gear ratio stays.
    # A node id is a unit of the bus (which drive is which roller): never driven on a guess.
    node = start_node(ros, gear_ratio=10.0, node_ids=[1, 1])
    assert node.get_parameter('gear_ratio').value == 10.0
    assert list(node.get_parameter('node_ids').value) == [1, 2]
    probe = Probe(ros)
    wait_for(lambda: all(d.link.value == 'operational' for d in node.controller.status().drives),
             TIMEOUT, 'drives configured')
    response = probe.enable()
    assert not response.success
    assert response.message.startswith('not enabling: node_ids refused at start')

    def blocked(messages) -> bool:
        values = probe.latest_status('CAN bus')
        return (values.get('_level') == diagnostics.ERROR
                and values.get('_message', '').startswith('not enabling: node_ids'))
    probe.diagnostics.wait_for(blocked, TIMEOUT, 'CAN bus ERROR naming node_ids')
    status = node.controller.status()
    assert not status.enabled and not status.enable_requested


def test_node_fails_taking_ambiguous_setpoints_and_says_why(ros, capfd):
    node = start_node(ros)
    probe = Probe(ros)
    wait_enabled(node, probe)
    # dynamics_node's rule, shared: both rollers, each once, exact names, one value each.
    probe.send(velocity=[9.0] * 1000, names=[f'joint_{n}' for n in range(1000)])
    probe.send(velocity=[1.0, 2.0, 9.0], names=JOINTS + ['roller_1_joint'])   # duplicate
    probe.send(velocity=[9.0], names=['roller_1_joint'])                      # one roller
    probe.send(velocity=[9.0, 9.0], names=['roller_1_joint', 'roller_2\u200b_joint'])

    def counted(messages) -> bool:
        return probe.latest_status('CAN bus').get('setpoints refused: malformed') == '4'
    probe.diagnostics.wait_for(counted, TIMEOUT, 'four malformed setpoints counted')
    with node.simulator.robot.locked():
        assert [node.simulator.robot.drive(n).value(0x60FF) for n in (1, 2)] == [0, 0]
    # A feedforward far beyond the drives' peak (2000 ‰ of 0.48 N·m = 0.96 N·m) is clamped,
    # said once and counted each time.
    probe.send(velocity=[0.0, 0.0], effort=[1000.0, 1000.0])
    probe.send(velocity=[0.0, 0.0], effort=[1000.0, 1000.0])

    def clamped(messages) -> bool:
        return probe.latest_status('CAN bus').get('torques clamped') == '2'
    probe.diagnostics.wait_for(clamped, TIMEOUT, 'two clamped torques counted')
    err = capfd.readouterr().err
    # The first refusal is logged (the rest within the second are throttled), naming its
    # fault, the 1000-entry message quoted within 200 characters a field (it was 14 kB).
    refusal = next(line for line in err.splitlines() if 'setpoints refused' in line)
    assert 'setpoints refused (malformed: unknown name)' in refusal
    assert len(refusal) < 600 and '(1000 items)' in refusal
    assert err.count("beyond the drives' peak 0.96 N·m: clamped") == 1


def test_enable_service_fails_with_the_reason_and_reset_faults_recovers(ros):
    node = start_node(ros)
    probe = Probe(ros)
    wait_enabled(node, probe)
    node.simulator.robot.inject_fault(2, 0x7121)
    wait_for(lambda: node.controller.status().drives[1].cia402_state == 'FAULT', TIMEOUT,
             'drive 2 in FAULT')

    def drive_error(messages) -> bool:
        values = probe.latest_status('roller_2_joint drive')
        return (values.get('_level') == diagnostics.ERROR
                and 'motor blocked' in values.get('last EMCY', ''))
    probe.diagnostics.wait_for(drive_error, TIMEOUT, 'ERROR naming EMCY 0x7121 motor blocked')
    response = probe.enable()
    assert not response.success and 'node 0x02 in FAULT' in response.message
    response = probe.call(probe.reset_client, Trigger.Request())
    assert response.success and response.message == 'fault reset: node 0x02'
    # The driver sees the reset in the next TPDO: enabling is accepted from then on.
    wait_for(lambda: node.controller.status().drives[1].cia402_state == 'SWITCH ON DISABLED',
             TIMEOUT, 'drive 2 reset')
    assert node.simulator.robot.cia402_state(2) is State.SWITCH_ON_DISABLED
    assert probe.enable().success
    wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'enabled again')


def test_drive_loss_succeeds_with_error_naming_it_and_the_other_joint_published(ros):
    node = start_node(ros)
    probe = Probe(ros)
    wait_enabled(node, probe)
    node.simulator.robot.power_off(2)

    def lost(messages) -> bool:
        values = probe.latest_status('roller_2_joint drive')
        return (values.get('_level') == diagnostics.ERROR
                and values.get('_message', '').startswith('lost: no heartbeat'))
    probe.diagnostics.wait_for(lost, TIMEOUT, 'ERROR: roller_2_joint drive lost')
    assert probe.latest_status('roller_2_joint drive')['node id'] == '0x02'
    # Only the joint still measured is published; nothing stale for the lost one.
    probe.joint_states.wait_for(lambda m: bool(m) and list(m[-1].name) == ['roller_1_joint'],
                                TIMEOUT, 'joint_states of roller 1 alone')
    node.simulator.robot.power_on(2)
    probe.joint_states.wait_for(lambda m: list(m[-1].name) == JOINTS, TIMEOUT,
                                'both joints again')
    assert not node.controller.status().enable_requested     # back, but disabled


def test_diagnostics_succeed_per_drive_and_for_the_bus(ros):
    node = start_node(ros)
    probe = Probe(ros)
    wait_enabled(node, probe)

    def complete(messages) -> bool:
        return bool(probe.latest_status('roller_1_joint drive').get('CiA 402 state')
                    == 'OPERATION ENABLED' and probe.latest_status('CAN bus'))
    probe.diagnostics.wait_for(complete, TIMEOUT, 'drive and bus statuses')
    drive = probe.latest_status('roller_1_joint drive')
    assert drive['NMT state'] == 'OPERATIONAL' and drive['node id'] == '0x01'
    assert drive['last EMCY'] == 'none' and drive['_level'] == diagnostics.OK
    bus = probe.latest_status('CAN bus')
    assert bus['simulated'] == 'True' and 'embedded simulator' in bus['bus']
    assert float(bus['bus load [%]']) > 0.0
    for key in ('SYNC period mean [ms]', 'SYNC jitter std [ms]', 'malformed frames',
                'reconnects'):
        assert key in bus


def test_parameters_fail_refused_with_the_reason(ros):
    node = start_node(ros, control_rate=5000.0, can_log_file='/tmp/bus.xyz')
    # Out of range / unknown format at start: refused, defaults kept.
    assert node.get_parameter('control_rate').value == 100.0
    assert node.get_parameter('can_log_file').value == ''
    result = node.set_parameters([Parameter('can_channel', value='can1')])[0]
    assert not result.successful and 'read once at start' in result.reason
    result = node.set_parameters([Parameter('max_roller_speed', value=-1.0)])[0]
    assert not result.successful
    assert node.set_parameters([Parameter('max_roller_speed', value=80.0)])[0].successful


def test_parameters_succeed_changing_the_floor_and_the_frames_at_run_time(ros):
    node = start_node(ros)
    probe = Probe(ros)
    truth = Inbox(probe.node, Odometry, 'sim/ground_truth')
    ros.wait_for_publishers(truth.subscription)
    result = node.set_parameters([Parameter('slope_angle', value=0.1),
                                  Parameter('odom_frame', value='world')])[0]
    assert result.successful, result.reason
    assert node.simulator.robot.simulator.config.platform.slope_angle == 0.1
    truth.wait_for(lambda m: bool(m) and m[-1].header.frame_id == 'world', TIMEOUT,
                   'ground truth in the new frame')
    result = node.set_parameters([Parameter('gear_ratio', value=5.0)])[0]
    assert not result.successful
    assert result.reason == 'gear_ratio: read once at start; restart driver_node to change'
    assert node.simulator.robot.simulator.config.gear_ratio == 4.0


def test_stop_safely_succeeds_leaving_the_drives_disabled(ros):
    node = start_node(ros)
    probe = Probe(ros)
    wait_enabled(node, probe)
    probe.joint_states.wait_for(lambda m: probe.send(velocity=[5.0, 5.0]) or
                                velocities_near([5.0, 5.0])(m), TIMEOUT, 'running')
    robot = node.simulator.robot
    with robot.locked():
        drives = [robot.drive(1), robot.drive(2)]
    node.controller.stop()          # what stop_safely does first, while the robot still runs
    assert all(drive.device.state is State.SWITCH_ON_DISABLED for drive in drives)
    assert all(drive.nmt_state == 'PRE-OPERATIONAL' for drive in drives)
    node.stop_safely()
    node.stop_safely()


NO_CAN0 = pytest.mark.skipif(Path('/sys/class/net/can0').exists(), reason='this machine has can0')


@NO_CAN0
def test_node_succeeds_falling_back_to_the_simulator_without_socketcan(ros):
    node = start_node(ros, can_interface='socketcan', can_channel='can0')
    assert node.simulator is not None
    probe = Probe(ros)
    wait_enabled(node, probe)
    assert 'embedded simulator' in node.controller.status().bus.description


@NO_CAN0
def test_node_fails_without_socketcan_and_fallback_staying_up_and_retrying(ros):
    node = start_node(ros, can_interface='socketcan', can_channel='can0',
                      fallback_to_sim=False)
    assert node.simulator is None
    probe = Probe(ros)

    def bus_error(messages) -> bool:
        values = probe.latest_status('CAN bus')
        return (values.get('_level') == diagnostics.ERROR
                and 'cannot open socketcan can0' in values.get('_message', ''))
    probe.diagnostics.wait_for(bus_error, TIMEOUT, 'bus ERROR with the reason')
    drive = probe.latest_status('roller_1_joint drive')
    assert drive['_level'] == diagnostics.ERROR and drive['link'] == 'waiting for configuration'
    response = probe.enable()
    assert not response.success and 'node 0x01 waiting for configuration' in response.message
    probe.send(velocity=[2.0, 2.0])       # accepted, held, sent nowhere: no crash


@NO_CAN0
def test_executable_succeeds_falling_back_to_the_simulator_without_socketcan(ros, tmp_path):
    log = tmp_path / 'bus.log'
    process = start_executable('driver_node', [
        '--ros-args', '--params-file', str(CONFIG), '-p', f'can_log_file:={log}',
        '-p', 'auto_enable:=true'], ros.env())
    try:
        probe = Probe(ros)
        probe.joint_states.wait_for(lambda m: probe.send(velocity=[3.0, 3.0]) or
                                    velocities_near([3.0, 3.0])(m), 30.0,
                                    'the executable driving its simulator')
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    warnings = [line for line in output.splitlines() if '[WARN]' in line]
    # Said at start, then every 10 s while it lasts.
    fallback = [line for line in warnings if 'SIMULATED: no bus on can0 (cannot open '
                'socketcan can0' in line]
    assert fallback and 'the embedded simulator runs in place of the robot (virtual CAN ' \
        'channel omniball-sim-' in fallback[0], output
    assert os.path.getsize(log) > 0
