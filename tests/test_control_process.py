"""The control process (``control_process: true``): its faults, each one a safe state.

The emulated drives run in this test's process on the drives' end of a socket pair, as
driver_node has them; the control process is the real one, started as driver_node starts
it. Hand numbers: 4096 increments per motor turn × gear ratio 4 / 2π = 2607.5946 increments
per roller radian, so 6 rad/s is a target velocity 0x60FF of round(15645.57) = 15646.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from support import Inbox, wait_for

from omniball_common.cia402 import State
from omniball_common.ros import diagnostics
from omniball_driver.bus.socket_pair_bus import ReattachableSocketBus, socket_pair
from omniball_driver.control_process.proxy import ControlProcess
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.drive.units import DriveUnits
from omniball_driver.ros.driver_node import DriverNode
from omniball_sim.robot.virtual_robot import VirtualRobot

TARGET_AT_6 = 15646
MASTER_TIMEOUT = 0.3
SETPOINT_TIMEOUT = 0.5
TIMEOUT = 15.0
MAIN = 'omniball_driver.control_process.main'


def shared_memory() -> set[str]:
    """Return the named shared memory segments, but Fast DDS's own (its SHM transport's)."""
    return {name for name in os.listdir('/dev/shm') if 'fastrtps' not in name}


def control_processes() -> list[psutil.Process]:
    """Return the control processes this test started (directly or through a helper)."""
    return [child for child in psutil.Process().children(recursive=True)
            if MAIN in ' '.join(child.cmdline())]


@pytest.fixture
def drives():
    """Yield the emulated drives on the drives' end of the wire."""
    bus = ReattachableSocketBus('test')
    robot = VirtualRobot(bus, (1, 2))
    robot.start()
    yield bus, robot
    robot.stop()
    bus.shutdown()


def state(robot: VirtualRobot, node_id: int) -> State:
    with robot.locked():
        return robot.cia402_state(node_id)


def nmt(robot: VirtualRobot, node_id: int) -> str:
    with robot.locked():
        return robot.nmt_state(node_id)


def target(robot: VirtualRobot, node_id: int) -> int:
    with robot.locked():
        return robot.drive(node_id).value(0x60FF)


def test_a_setpoint_the_ros_side_stops_renewing_is_replaced_by_zero(drives):
    bus, robot = drives
    settings = ControllerSettings(DriveUnits(), node_ids=(1, 2),
                                  setpoint_timeout=SETPOINT_TIMEOUT)
    controller = ControlProcess(settings, None, bus)
    controller.start()
    try:
        wait_for(lambda: controller.status().enabled, TIMEOUT, 'drives enabled')
        written = time.monotonic()
        controller.set_velocity_setpoints([6.0, -6.0])
        wait_for(lambda: target(robot, 1) == TARGET_AT_6, 1.0, 'the setpoint at drive 1')
        assert target(robot, 2) == -TARGET_AT_6
        # Nothing more is written: the record in shared memory goes stale, as a setpoint
        # stream that stopped. Zero within the timeout and two control periods (20 ms) of
        # the write, with 100 ms margin for a loaded machine.
        wait_for(lambda: target(robot, 1) == 0 and target(robot, 2) == 0,
                 SETPOINT_TIMEOUT + 0.12, 'the stale setpoint replaced by zero')
        assert time.monotonic() - written >= SETPOINT_TIMEOUT
        assert state(robot, 1) is State.OPERATION_ENABLED     # zero, not a stop
    finally:
        controller.stop()
    assert control_processes() == []


#: The ROS side, as a process of its own: it starts the control process on the wire it is
#: handed, says the control process's pid and keeps a setpoint stream going until killed.
ROS_SIDE = textwrap.dedent('''
    import socket, sys, time
    from omniball_driver.control_process.proxy import ControlChannel
    from omniball_driver.control_process.shared_rings import SetpointKind
    from omniball_driver.controller.settings import ControllerSettings
    from omniball_driver.drive.units import DriveUnits
    wire = socket.socket(fileno=int(sys.argv[1]))
    settings = ControllerSettings(DriveUnits(), node_ids=(1, 2), master_timeout=0.3)
    channel = ControlChannel.spawn(settings, None, wire)
    print(channel.process.pid, flush=True)
    while True:
        channel.put(SetpointKind.VELOCITY, [6.0, -6.0])
        time.sleep(0.02)
''')


def test_the_ros_side_killed_the_control_process_stops_the_drives_and_ends(drives):
    bus, robot = drives
    plant_end, wire = socket_pair()
    bus.attach(plant_end)
    before = shared_memory()
    ros_side = subprocess.Popen([sys.executable, '-c', ROS_SIDE, str(wire.fileno())],
                                pass_fds=[wire.fileno()], stdout=subprocess.PIPE, text=True)
    wire.close()
    try:
        control = psutil.Process(int(ros_side.stdout.readline()))
        wait_for(lambda: target(robot, 1) == TARGET_AT_6
                 and state(robot, 1) is State.OPERATION_ENABLED, TIMEOUT, 'drive 1 at 6 rad/s')
        ros_side.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        # The control process sees the command connection end at once and quick-stops on its
        # next cycle (10 ms); the bound is master_timeout, when the drives would have
        # stopped by themselves for a master gone silent.
        wait_for(lambda: all(state(robot, n) is not State.OPERATION_ENABLED for n in (1, 2)),
                 MASTER_TIMEOUT, 'both drives out of OPERATION ENABLED')
        assert time.monotonic() - killed < MASTER_TIMEOUT
        # The control process's whole stop: disabled, then NMT pre-operational (a drive that
        # stopped by itself for a silent master would still be OPERATIONAL).
        wait_for(lambda: all(state(robot, n) is State.SWITCH_ON_DISABLED for n in (1, 2)),
                 2.0, 'both drives disabled')
        wait_for(lambda: all(nmt(robot, n) == 'PRE-OPERATIONAL' for n in (1, 2)), 2.0,
                 'both drives pre-operational')
        # Nothing is left running, and no shared memory has a name to leave behind.
        control.wait(timeout=5.0)
        assert shared_memory() == before
    finally:
        ros_side.kill()
        ros_side.wait()
        ros_side.stdout.close()


def test_driver_node_reports_a_killed_control_process_and_starts_another(ros):
    before = shared_memory()
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual'), Parameter('control_process', value=True)]))
    probe = ros.node('probe')
    states = Inbox(probe, JointState, 'joint_states')
    statuses = Inbox(probe, DiagnosticArray, '/diagnostics')
    ros.wait_for_publishers(states.subscription)
    wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled')
    (first,) = control_processes()
    first.send_signal(signal.SIGKILL)

    def reported(messages) -> bool:
        return any(status.level == diagnostics.ERROR
                   and 'control process killed by SIGKILL' in status.message
                   and status.name.endswith('roller_1_joint drive')
                   for msg in messages for status in msg.status)
    statuses.wait_for(reported, 5.0, 'an ERROR saying the control process was killed')
    # Started again after the first back-off (retry_delay 0.2 s); configured, and left
    # disabled (auto_enable is false: a recovery waits for ~/enable).
    wait_for(lambda: [p.pid for p in control_processes()] not in ([], [first.pid]), TIMEOUT,
             'a new control process')
    wait_for(lambda: all(d.link.value == 'operational' for d in node.controller.status().drives),
             TIMEOUT, 'drives configured again')
    assert not node.controller.status().enabled
    accepted, why = node.controller.request_enable(True)
    assert accepted, why
    wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled again')
    node.stop_safely()
    assert control_processes() == []
    assert shared_memory() == before
