"""sim_node over real DDS (loopback) with its drives on an in-process virtual CAN channel."""

from __future__ import annotations

import math
import uuid

import can
import canopen
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter

from omniball_sim.firmware.eds_files import eds_path
from omniball_sim.ros.sim_node import SimNode
from support import REPO, Inbox, start_executable, stop_process, wait_for

CONFIG = REPO / 'src' / 'omniball_sim' / 'config' / 'sim_node.yaml'
#: Bound of the waits for the drives [s]; costs nothing when they answer.
TIMEOUT = 10.0
#: The master's wait for each SDO answer [s], one try: sim_node and its drives run in this
#: process, sharing the GIL with the master's and the DDS threads.
SDO_TIMEOUT = 5.0


def sim_node(ros, channel: str, **kwargs) -> SimNode:
    overrides = [Parameter('can_interface', value='virtual'),
                 Parameter('can_channel', value=channel)]
    node = SimNode(context=ros.context, parameter_overrides=overrides, **kwargs)
    ros.add(node)
    return node


@pytest.fixture
def channel(request):
    return f'simnode-{request.node.name}-{uuid.uuid4().hex[:8]}'


@pytest.fixture
def master(channel):
    network = canopen.Network(can.Bus(interface='virtual', channel=channel,
                                      receive_own_messages=False))
    network.NOTIFIER_CYCLE = 0.1
    network.connect()
    yield network
    network.sync.stop()
    network.disconnect()


def drive_rollers(network: canopen.Network, speeds: dict[int, int]) -> None:
    """Profile velocity, NMT start, enable, target velocity [increments/s] by SDO."""
    network.sync.start(0.01)
    for node_id, velocity in speeds.items():
        node = network.add_node(node_id, eds_path())
        node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT
        node.nmt.wait_for_heartbeat(TIMEOUT)
        node.sdo[0x1400][5].raw = 0       # no RPDO deadline: this master uses SDO only
        node.sdo[0x6060].raw = 3
        node.nmt.state = 'OPERATIONAL'
        for controlword in (0x06, 0x07, 0x0F):
            node.sdo[0x6040].raw = controlword
        node.sdo[0x60FF].raw = velocity


def test_sim_node_succeeds_publishing_ground_truth_of_commanded_motion(ros, channel, master):
    sim_node(ros, channel)
    probe = ros.node('probe')
    truth = Inbox(probe, Odometry, '/sim/ground_truth')
    truth.wait_for(lambda msgs: len(msgs) > 0, 10.0, 'ground truth')
    first = truth.last()
    assert (first.header.frame_id, first.child_frame_id) == ('odom', 'base_link')
    # 40 rad/s at the roller = 160 rad/s at the motor = 655360 / 2π = 104303.9 increments/s.
    increments = round(40.0 * 4.0 * 4096 / (2 * math.pi))
    assert increments == 104304
    drive_rollers(master, {1: increments, 2: increments})

    # v = J w: vx = √2 × 0.025 × 40 = 1.41421 m/s straight ahead, vy = 0 (once the
    # transient of enabling one drive after the other has settled).
    def settled(msgs: list) -> bool:
        linear = msgs[-1].twist.twist.linear
        return abs(linear.x - 1.41421) < 1e-4 and abs(linear.y) < 1e-5
    truth.wait_for(settled, 10.0, 'vx = 1.41421 m/s, vy = 0')
    last = truth.last()
    assert last.pose.pose.orientation.w == pytest.approx(1.0)
    assert last.pose.pose.position.x > 0.0


def test_sim_node_succeeds_changing_the_slope_and_fails_changing_the_gear(ros, channel):
    node = sim_node(ros, channel)
    wait_for(lambda: node.robot is not None, TIMEOUT, 'bus open')
    result = node.set_parameters([Parameter('slope_angle', value=0.1)])[0]
    assert result.successful
    assert node.robot.simulator.config.platform.slope_angle == 0.1
    result = node.set_parameters([Parameter('gear_ratio', value=5.0)])[0]
    assert not result.successful and 'restart sim_node' in result.reason
    result = node.set_parameters([Parameter('traction_coefficient', value=-1.0)])[0]
    assert not result.successful and 'out of range' in result.reason
    assert node.robot.simulator.config.gear_ratio == 4.0


def test_sim_node_fails_to_open_a_missing_bus_and_stays_up_reporting_it(ros):
    overrides = [Parameter('can_interface', value='socketcan'),
                 Parameter('can_channel', value='nosuchcan7')]
    node = SimNode(context=ros.context, parameter_overrides=overrides)
    ros.add(node)
    probe = ros.node('probe')
    inbox = Inbox(probe, DiagnosticArray, '/diagnostics')

    def bus_error(msgs: list) -> bool:
        return any(s.level == DiagnosticStatus.ERROR and 'bus not open' in s.message
                   for m in msgs for s in m.status)
    inbox.wait_for(bus_error, 10.0, 'diagnostics ERROR about the bus')
    assert node.robot is None


def test_sim_node_succeeds_in_a_namespace(ros, channel):
    sim_node(ros, channel, namespace='robot7')
    probe = ros.node('probe')
    truth = Inbox(probe, Odometry, '/robot7/sim/ground_truth')
    truth.wait_for(lambda msgs: len(msgs) > 0, 10.0, 'namespaced ground truth')


def test_sim_node_executable_succeeds_starting_with_its_config_and_stopping_on_sigint(ros):
    # No vcan here: the node starts, reports the bus it cannot open, and exits on SIGINT.
    process = start_executable('sim_node', ['--ros-args', '--params-file', str(CONFIG)],
                               ros.env())
    probe = ros.node('probe')
    inbox = Inbox(probe, DiagnosticArray, '/diagnostics')
    try:
        inbox.wait_for(lambda msgs: any('emulated drives' in s.name
                                        for m in msgs for s in m.status), 20.0,
                       'sim_node diagnostics')
    finally:
        output = stop_process(process)
    assert process.returncode == 0, output
    assert 'Traceback' not in output
