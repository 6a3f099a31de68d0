"""Reliability: a stall of the process is not a lost master or a lost drive.

When the driver embeds the simulator, the master and the emulated drives share one Python
process. A stall of that process (a long garbage collection, a loaded machine, a debugger)
stops both alike: a drive that was itself not running cannot know that the master was
silent, and a master that was not running cannot know that a drive was. Real master loss
(the master's process stopped while the drives run on) must still be detected; the
socketcand tests in test_reliability_bus.py show that, across processes.

The stalls are injected, not waited for: holding the robot's lock (the drives are not
scheduled, the master keeps sending), or one C call that holds the GIL (nothing in the
process runs), as a garbage collection does.
"""

from __future__ import annotations

import ctypes
import math
import os
import signal
import struct
import time

from rclpy.parameter import Parameter
from reliability_support import Stream, Suite, near
from sensor_msgs.msg import JointState
from sim_support import MASTER_TIMEOUT_MS, TIMEOUT, enable, make_rig, send_rpdo1, tpdo1
from support import Inbox, start_executable, stop_process, wait_for

from omniball_common.cia402 import State
from omniball_driver.ros.driver_node import DriverNode

JOINTS = ['roller_1_joint', 'roller_2_joint']
CRUISE = 0.5 / (math.sqrt(2.0) * 0.025)     # 0.5 m/s: 14.1421 rad/s at both rollers

MASTER_ID = 0x7F
#: Longer than the RPDO deadline (0x1400:05 = 250 ms), the master heartbeat timeout the
#: driver writes (0x1016 = 300 ms) and the driver's heartbeat timeout (350 ms).
STALL = 0.6
#: The emulated drives' own stall: 1.5 times their RPDO deadline and heartbeat consumer
#: time, MASTER_TIMEOUT_MS (not the EDS's 250 ms: the rig's master shares this process).
ROBOT_STALL = 1.5 * MASTER_TIMEOUT_MS / 1000


def stall_the_process(seconds: float) -> float:
    """Hold the GIL for ``seconds`` in one C call (as a garbage collection does).

    No other thread of the process runs Python meanwhile. Returns the stall's length [s].

    ctypes.PyDLL keeps the GIL through the foreign call (CDLL would release it); libc's
    usleep makes the length wall-clock time, whatever the speed of the machine.
    """
    libc = ctypes.PyDLL(None)
    start = time.monotonic()
    libc.usleep(ctypes.c_uint(round(seconds * 1e6)))
    return time.monotonic() - start


def emcy_codes(rig, node_id: int, since: float) -> list[int]:
    return [struct.unpack_from('<H', m.data)[0]
            for m in rig.frames.matching(0x80 + node_id, since)]


def test_emulated_drive_succeeds_staying_enabled_through_its_own_stall():
    rig = make_rig('stall-robot')
    heartbeat = rig.network.send_periodic(0x700 + MASTER_ID, [0x05], 0.1)
    try:
        node = rig.nodes[1]
        node.sdo[0x1016][1].raw = MASTER_ID << 16 | MASTER_TIMEOUT_MS   # watch the master
        enable(rig, 1)
        start = time.monotonic()
        send_rpdo1(node, 0x0F, 50000)                        # arms the RPDO deadline
        rig.frames.wait_for(0x181, lambda m: tpdo1(m)[1] > 49000, since=start, what='running')
        # The drives are not scheduled for ROBOT_STALL while SYNC and heartbeat go on: the
        # frames wait in the bus queue, as they would for a drive whose process stalled.
        stalled = time.monotonic()
        with rig.robot.locked():
            time.sleep(ROBOT_STALL)                          # the fault injected: a stall
        # Ten SYNC periods after the stall, the drive must still be running, with no EMCY.
        rig.frames.wait_for(0x181, since=time.monotonic() + 0.1, what='TPDO1 after the stall')
        assert rig.robot.cia402_state(1) is State.OPERATION_ENABLED
        assert emcy_codes(rig, 1, stalled) == []
        # A master that really goes silent after the stall is still detected (RPDO deadline).
        rig.network.sync.stop()
        rig.sync_running = False
        lost = time.monotonic()
        emcy = rig.frames.wait_for(0x81, since=lost, what='EMCY RPDO timeout')
        assert struct.unpack_from('<H', emcy.data)[0] == 0x8250
        wait_for(lambda: rig.robot.cia402_state(1) is State.SWITCH_ON_DISABLED, TIMEOUT,
                 'quick stop to SWITCH ON DISABLED')
    finally:
        heartbeat.stop()
        rig.close()


def test_emulated_drive_succeeds_detecting_a_master_silent_through_its_stall():
    rig = make_rig('stall-silent')
    try:
        node = enable(rig, 1)
        start = time.monotonic()
        send_rpdo1(node, 0x0F, 50000)
        rig.frames.wait_for(0x181, lambda m: tpdo1(m)[1] > 49000, since=start, what='running')
        with rig.robot.locked():
            rig.network.sync.stop()                          # the master dies meanwhile
            rig.sync_running = False
            time.sleep(ROBOT_STALL)                          # and the drives stall
            resumed = time.monotonic()
        # The drive saw the silence only from the end of its stall: it stops one deadline
        # later, not never.
        emcy = rig.frames.wait_for(0x81, since=resumed, what='EMCY RPDO timeout')
        assert struct.unpack_from('<H', emcy.data)[0] == 0x8250
        wait_for(lambda: rig.robot.cia402_state(1) is State.SWITCH_ON_DISABLED, TIMEOUT,
                 'quick stop to SWITCH ON DISABLED')
    finally:
        rig.close()


def test_driver_node_succeeds_riding_through_a_stall_of_its_process(ros, capfd):
    node = ros.add(DriverNode(context=ros.context, parameter_overrides=[
        Parameter('can_interface', value='virtual')]))
    probe = ros.node('probe')
    joint_states = Inbox(probe, JointState, 'joint_states')
    setpoints = probe.create_publisher(JointState, 'roller_setpoints', 10)
    ros.wait_for_subscribers(setpoints)
    wait_for(lambda: node.controller.status().enabled, 10.0, 'drives enabled on start')
    command = JointState(name=JOINTS, velocity=[5.0, 5.0])

    def running(messages) -> bool:
        setpoints.publish(command)
        return bool(messages) and all(abs(v - 5.0) < 0.1 for v in messages[-1].velocity)
    joint_states.wait_for(running, 10.0, 'rollers at 5 rad/s')
    stalled = stall_the_process(STALL)
    assert stalled >= STALL, f'the injected stall lasted only {stalled:.3f} s'
    # After the stall, the setpoint stream resumes and the rollers go on: nothing was lost.
    resumed = time.monotonic()
    joint_states.wait_for(lambda m: running(m) and joint_states.times[-1] > resumed + 0.5,
                          10.0, 'rollers at 5 rad/s half a second after the stall')
    status = node.controller.status()
    assert status.enabled and status.stop_reason is None, status.stop_reason
    assert all(d.link.value == 'operational' and d.last_emcy == 'none' for d in status.drives)
    # The stall itself is not hidden: the log says the control loop missed its deadlines.
    assert 'control loop did not run for' in capfd.readouterr().err


def test_bringup_succeeds_riding_through_its_process_being_stopped(ros):
    # A loaded machine that does not schedule the process for 0.6 s (SIGSTOP/SIGCONT): the
    # whole suite with its embedded simulator stops and resumes together.
    process = start_executable('bringup', [], ros.env())
    try:
        suite = Suite(ros)
        probe = suite.probe
        probe.wait_status('CAN bus', lambda v: v.get('enabled') == 'True', 'drives enabled',
                          timeout=30.0)
        with Stream(lambda: probe.twist(0.5), rate=20.0):
            probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers at 14.14 rad/s',
                              timeout=20.0)
            os.kill(process.pid, signal.SIGSTOP)
            try:
                time.sleep(STALL)                            # the fault injected: a stall
            finally:
                os.kill(process.pid, signal.SIGCONT)
            resumed = time.monotonic()
            probe.joint_states.wait_for(lambda m: probe.joint_states.times[-1] > resumed + 1.0,
                                        10.0, 'joint_states a second after the stall')
            probe.wait_speeds(near([CRUISE, CRUISE], 0.2), 'rollers still at 14.14 rad/s')
            status = probe.wait_status('CAN bus', lambda v: probe.diagnostics.times[-1] >
                                       resumed + 1.0, 'diagnostics after the stall')
            assert status['enabled'] == 'True' and status['stop reason'] == 'none', status
    finally:
        output = stop_process(process)
        print(output)                                        # pytest shows it on a failure
    assert process.returncode == 0, output
    assert 'lost' not in output and 'EMCY' not in output, output
