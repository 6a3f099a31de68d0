"""The control process (``control_process: true``): its faults, each one a safe state.

The control process is the real one, started as driver_node starts it, with the embedded
simulator inside it; what it sent and heard is read back from its CAN log. Hand numbers:
4096 increments per motor turn × gear ratio 4 / 2π = 2607.5946 increments per roller
radian, so 6 rad/s is a target velocity 0x60FF of round(15645.57) = 15646.
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import can
import psutil
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from reliability_cases import bound
from support import Inbox, wait_for

from omniball_common import cia301
from omniball_common.cia402 import EMCY_HEARTBEAT, State, state_from_statusword
from omniball_common.ros import diagnostics
from omniball_driver.bus.embedded_simulator import Simulation
from omniball_driver.control_process.proxy import ControlProcess
from omniball_driver.controller.settings import ControllerSettings
from omniball_driver.drive.units import DriveUnits
from omniball_driver.ros.driver_node import DriverNode
from omniball_sim.physics.floor_features import FloorLayout
from omniball_sim.physics.simulator_records import SimulatorConfig

TARGET_AT_6 = 15646
SETPOINT_TIMEOUT = 0.5
TIMEOUT = 15.0
MAIN = 'omniball_driver.control_process.main'
SIMULATION = Simulation((1, 2), SimulatorConfig(), (), FloorLayout())


def shared_memory() -> set[str]:
    """Return the named shared memory segments, but Fast DDS's own (its SHM transport's)."""
    return {name for name in os.listdir('/dev/shm') if 'fastrtps' not in name}


def control_processes() -> list[psutil.Process]:
    """Return the control processes this test started (directly or through a helper)."""
    return [child for child in psutil.Process().children(recursive=True)
            if MAIN in ' '.join(child.cmdline())]


def logged(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return [msg for msg in reader if not msg.is_error_frame]


def targets_sent(frames: list[can.Message], node_id: int) -> list[tuple[float, int]]:
    """Return (time, 0x60FF) of each RPDO1 the control process sent ``node_id``."""
    return [(msg.timestamp, struct.unpack_from('<Hi', msg.data)[1]) for msg in frames
            if not msg.is_rx and msg.arbitration_id == cia301.RPDO1_BASE + node_id]


def states_heard(frames: list[can.Message], node_id: int) -> list[tuple[float, State]]:
    """Return (time, CiA 402 state) of each TPDO1 (statusword first) of ``node_id``."""
    return [(msg.timestamp, state_from_statusword(struct.unpack_from('<H', msg.data)[0]))
            for msg in frames
            if msg.is_rx and msg.arbitration_id == cia301.TPDO1_BASE + node_id]


def test_a_setpoint_the_ros_side_stops_renewing_is_replaced_by_zero(tmp_path, record_property):
    log = tmp_path / 'frames.log'
    speeds = []
    settings = ControllerSettings(DriveUnits(), node_ids=(1, 2),
                                  setpoint_timeout=SETPOINT_TIMEOUT, can_log_file=str(log))
    controller = ControlProcess(settings, None, SIMULATION,
                                lambda feedback: speeds.append(feedback.joints[0].velocity))
    controller.start()
    try:
        wait_for(lambda: controller.status().enabled, TIMEOUT, 'drives enabled')
        written = time.time()
        controller.set_velocity_setpoints([6.0, -6.0])
        wait_for(lambda: speeds and abs(speeds[-1] - 6.0) < 0.1, 2.0, 'roller 1 at 6 rad/s')
        # Nothing more is written: the record in shared memory goes stale, as a setpoint
        # stream that stopped, dated by when this side wrote it.
        wait_for(lambda: abs(speeds[-1]) < 0.1, bound('stale_shared_setpoint') + 1.0,
                 'roller 1 at rest again')
    finally:
        controller.stop()
    assert control_processes() == []
    for node_id, sign in ((1, 1), (2, -1)):
        sent = [(t, v) for t, v in targets_sent(logged(log), node_id) if t >= written]
        first = next(t for t, v in sent if v == sign * TARGET_AT_6)
        zero = next(t for t, v in sent if t > first and v == 0)
        record_property(f'zero_after_s_{node_id}', round(zero - written, 3))
        assert SETPOINT_TIMEOUT <= zero - written <= bound('stale_shared_setpoint')


#: The ROS side, as a process of its own: it starts the control process (simulator inside),
#: keeps a setpoint stream going, says "ready" once roller 1 turns at 6 rad/s, until killed.
ROS_SIDE = textwrap.dedent('''
    import sys, time
    from omniball_driver.bus.embedded_simulator import Simulation
    from omniball_driver.control_process.channel import ControlChannel
    from omniball_driver.control_process.shared_rings import SetpointKind
    from omniball_driver.controller.settings import ControllerSettings
    from omniball_driver.drive.units import DriveUnits
    from omniball_sim.physics.floor_features import FloorLayout
    from omniball_sim.physics.simulator_records import SimulatorConfig
    speeds = []
    settings = ControllerSettings(DriveUnits(), node_ids=(1, 2), can_log_file=sys.argv[1])
    channel = ControlChannel.spawn(
        settings, None, Simulation((1, 2), SimulatorConfig(), (), FloorLayout()),
        lambda feedback: speeds.append(feedback.joints[0].velocity))
    print(channel.process.pid, flush=True)
    ready = False
    while True:
        channel.put(SetpointKind.VELOCITY, [6.0, -6.0])
        if not ready and speeds and abs(speeds[-1] - 6.0) < 0.1:
            print('ready', flush=True)
            ready = True
        time.sleep(0.02)
''')


def test_the_ros_side_killed_the_control_process_stops_the_drives_and_ends(tmp_path,
                                                                           record_property):
    log = tmp_path / 'frames.log'
    before = shared_memory()
    ros_side = subprocess.Popen([sys.executable, '-c', ROS_SIDE, str(log)],
                                stdout=subprocess.PIPE, text=True)
    try:
        control = psutil.Process(int(ros_side.stdout.readline()))
        assert ros_side.stdout.readline().strip() == 'ready'
        killed = time.time()
        ros_side.send_signal(signal.SIGKILL)
        # Nothing is left running: the control process stops the drives and ends.
        control.wait(timeout=10.0)
    finally:
        ros_side.kill()
        ros_side.wait()
        ros_side.stdout.close()
    assert shared_memory() == before        # and no shared memory has a name to leave behind
    frames = logged(log)
    for node_id in (1, 2):
        # The control process reads the end of its command connection at once and
        # quick-stops on its next cycle (10 ms); the bound is master_timeout, when the
        # drives would have stopped by themselves for a master gone silent.
        stopped = next(t for t, state in states_heard(frames, node_id)
                       if t > killed and state is not State.OPERATION_ENABLED)
        record_property(f'stopped_after_s_{node_id}', round(stopped - killed, 3))
        assert stopped - killed <= bound('ros_side_dies')
        assert states_heard(frames, node_id)[-1][1] is State.SWITCH_ON_DISABLED
    # The master's whole stop, with no drive noticing a silent master: no EMCY 0x8130, and
    # NMT pre-operational to each drive at the end.
    assert not [msg for msg in frames if msg.is_rx and msg.timestamp > killed
                and msg.arbitration_id in (cia301.EMCY_BASE + 1, cia301.EMCY_BASE + 2)
                and struct.unpack_from('<H', msg.data)[0] == EMCY_HEARTBEAT]
    commands = [bytes(msg.data) for msg in frames if not msg.is_rx and msg.timestamp > killed
                and msg.arbitration_id == cia301.NMT_COB_ID]
    assert {bytes([cia301.NMT_ENTER_PRE_OPERATIONAL, n]) for n in (1, 2)} <= set(commands)


def test_driver_node_reports_a_killed_control_process_and_starts_another(ros):
    before = shared_memory()
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual'), Parameter('control_process', value=True)]))
    probe = ros.node('probe')
    statuses = Inbox(probe, DiagnosticArray, '/diagnostics')
    ros.wait_for_publishers(statuses.subscription)
    wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled')
    (first,) = control_processes()
    first.send_signal(signal.SIGKILL)

    def reported(messages) -> bool:
        return any(status.level == diagnostics.ERROR
                   and 'control process killed by SIGKILL' in status.message
                   and status.name.endswith('roller_1_joint drive')
                   for msg in messages for status in msg.status)
    statuses.wait_for(reported, 5.0, 'an ERROR saying the control process was killed')
    # Started again after the first back-off (retry_delay 0.2 s), its simulator with it;
    # configured, and left disabled (auto_enable is false: a recovery waits for ~/enable).
    wait_for(lambda: [p.pid for p in control_processes()] not in ([], [first.pid]), TIMEOUT,
             'a new control process')
    wait_for(lambda: all(d.link.value == 'operational' for d in node.controller.status().drives),
             TIMEOUT, 'drives configured again')
    assert not node.controller.status().enabled

    def restarted(messages) -> bool:
        return any(status.level == diagnostics.WARN and status.name.endswith('control process')
                   and 'running again after 1 unasked end(s)' in status.message
                   for msg in messages for status in msg.status)
    statuses.wait_for(restarted, 5.0, 'the restart said')
    accepted, why = node.controller.request_enable(True)
    assert accepted, why
    wait_for(lambda: node.controller.status().enabled, TIMEOUT, 'drives enabled again')
    node.stop_safely()
    assert control_processes() == []
    assert shared_memory() == before


def test_a_request_the_simulator_cannot_take_is_refused_with_its_reason():
    controller = ControlProcess(ControllerSettings(DriveUnits(), node_ids=(1, 2)), None,
                                SIMULATION)
    controller.start()
    try:
        wait_for(lambda: controller.status().drives[0].link.value == 'operational', TIMEOUT,
                 'drive 1 configured')
        pid = controller.pid
        with pytest.raises(RuntimeError, match='refused set_floor'):
            controller.ask_simulator('set_floor', 'no floor layout')
        # The control process goes on: the same one answers.
        assert controller.status().drives[0].link.value == 'operational'
        assert controller.pid == pid and controller.restarts == 0
    finally:
        controller.stop()
