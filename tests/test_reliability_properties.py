"""Property-based reliability of the running nodes over DDS (hypothesis).

Random CAN frames at driver_node, random Twists at cmd_vel_node and random setpoint messages at
driver_node never stop a node and never put a non-finite or out-of-range value on the wire or a
topic.

test_driver_properties.py covers the driver library (units, unwrapping, frame check, the
controller alone); here the inputs arrive the way they do in use, at nodes spun by an
executor, and the outputs are read where users read them: on the CAN wire (every RPDO the
master sends), on roller_setpoints and joint_states. One suite serves all examples of a
test: state carries over from example to example, as it would in a long run.

Bound: max_roller_speed = 150 rad/s is 150 × 2607.5946 = 391 139 increments/s; a torque
offset is clamped to ±2000 ‰.
"""

from __future__ import annotations

import math
import time

import can
from geometry_msgs.msg import Twist
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_support import (JOINTS, INCREMENTS_PER_RADIAN, Suite, target_velocities,
                                 torque_offsets)
from sensor_msgs.msg import JointState
from support import FrameRecorder, wait_for

MAX_INCREMENTS = math.ceil(150.0 * INCREMENTS_PER_RADIAN)
SHARED = settings(deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.function_scoped_fixture,
                                         HealthCheck.too_slow])

NUMBERS = st.one_of(st.floats(), st.sampled_from([0.0, -0.0, 1e-300, 1e300, 150.0, 150.001]))
#: The ids a master hears from two drives (EMCY, TPDO1, TPDO2, SDO, heartbeat), the ones it
#: sends itself (NMT, SYNC, RPDO1, RPDO2, SDO requests, its heartbeat), or any other.
DRIVE_IDS = [base + node for base in (0x80, 0x180, 0x280, 0x580, 0x700) for node in (1, 2)]
MASTER_IDS = [0x000, 0x080, 0x77F] + [base + node for base in (0x200, 0x300, 0x600)
                                      for node in (1, 2)]
FRAMES = st.builds(
    lambda can_id, data, remote, extended: can.Message(
        arbitration_id=can_id if extended else can_id & 0x7FF, data=b'' if remote else data,
        dlc=len(data), is_remote_frame=remote, is_extended_id=extended),
    st.one_of(st.sampled_from(DRIVE_IDS + MASTER_IDS), st.integers(0, 0x7FF),
              st.integers(0, 0x1FFFFFFF)),
    st.binary(max_size=8), st.booleans(), st.booleans())


def assert_wire_sane(wire: FrameRecorder, since: float) -> None:
    for node_id in (1, 2):
        assert all(abs(v) <= MAX_INCREMENTS for v in target_velocities(wire, node_id, since))
        assert all(abs(t) <= 2000 for t in torque_offsets(wire, node_id, since))


def assert_finite_joint_states(messages: list) -> None:
    for msg in messages:
        assert all(math.isfinite(v) for v in (*msg.position, *msg.velocity, *msg.effort))


def test_driver_node_succeeds_surviving_random_frames(ros):
    suite = Suite(ros, driver={})
    probe = suite.wait_ready()
    wire = FrameRecorder(suite.driver.simulator.channel)
    start = time.monotonic()
    # The frames go to the master only (the robot's bus does not hear itself): whatever the
    # drives refuse from now on came from the master.
    refused_before = suite.robot.rejected_frames()

    @settings(SHARED, max_examples=12)
    @given(st.lists(FRAMES, min_size=1, max_size=40), st.floats(-20.0, 20.0))
    def random_frames(frames, speed):
        probe.setpoint(speed, -speed)
        suite.robot.send_frames(frames)
        # Whatever the frames did (a stop, a re-configuration), the node goes on: more
        # joint_states come, and everything on the wire and the topic stays in range.
        seen = len(probe.joint_states)
        probe.joint_states.wait_for(lambda m: len(m) >= seen + 5, 10.0, 'joint_states')
    try:
        random_frames()
        assert_wire_sane(wire, start)
    finally:
        wire.close()
    assert suite.robot.rejected_frames() == refused_before
    assert_finite_joint_states(probe.joint_states.messages)
    # And it still recovers to drive: faults reset, enabled, following a setpoint.
    controller = suite.driver.controller
    wait_for(lambda: all(d.link.value == 'operational' for d in controller.status().drives),
             10.0, 'both drives configured')
    assert probe.reset_faults().success
    wait_for(lambda: all(d.cia402_state != 'FAULT' and not d.fault_latched
                         for d in controller.status().drives), 10.0, 'both drives reset')
    response = probe.enable()
    assert response.success, response.message
    probe.wait_speeds(lambda s: all(abs(v - 3.0) < 0.2 for v in s), 'following 3 rad/s',
                      keep=lambda: probe.setpoint(3.0, 3.0))


def test_command_path_succeeds_keeping_random_twists_finite_and_bounded(ros):
    # Ticks every 5 ms: each batch has been taken once three more setpoints came.
    suite = Suite(ros, driver={}, cmd_vel={'publish_rate': 200.0})
    probe = suite.wait_ready()
    wire = FrameRecorder(suite.driver.simulator.channel)
    start = time.monotonic()

    @settings(SHARED, max_examples=30)
    # At most 8 at once: the readers keep the last 10 (QoS depth), so none is dropped.
    @given(st.lists(st.tuples(NUMBERS, NUMBERS, NUMBERS), min_size=1, max_size=8))
    def random_twists(twists):
        seen = len(probe.setpoints)
        for vx, vy, wz in twists:
            msg = Twist()
            msg.linear.x, msg.linear.y, msg.angular.z = vx, vy, wz
            probe.cmd_vel.publish(msg)
        probe.setpoints.wait_for(lambda m: len(m) >= seen + 3, 10.0, 'setpoints')
    try:
        random_twists()
        assert_wire_sane(wire, start)
    finally:
        wire.close()
    for msg in probe.setpoints.messages:
        assert list(msg.name) == JOINTS
        assert all(math.isfinite(w) and abs(w) <= 150.0 + 1e-9 for w in msg.velocity), msg
    assert_finite_joint_states(probe.joint_states.messages)
    assert suite.driver.controller.status().stop_reason is None     # nothing faulted


NAMES = st.lists(st.sampled_from(JOINTS + ['yaw_joint', '', 'roller_1_joint ']), max_size=4)


def test_driver_node_succeeds_refusing_random_setpoint_messages(ros):
    suite = Suite(ros, driver={}, dynamics={})
    probe = suite.wait_ready()
    wire = FrameRecorder(suite.driver.simulator.channel)
    start = time.monotonic()

    @settings(SHARED, max_examples=30)
    @given(NAMES, st.lists(NUMBERS, max_size=4), st.lists(NUMBERS, max_size=4))
    def random_setpoints(names, velocities, efforts):
        seen = len(probe.joint_states)
        probe.setpoint_publisher.publish(JointState(name=names, velocity=velocities))
        probe.torque_publisher.publish(JointState(name=names, effort=efforts))
        probe.joint_states.wait_for(lambda m: len(m) >= seen + 2, 10.0, 'joint_states')
    try:
        random_setpoints()
        wait_for(lambda: len(target_velocities(wire, 1, start)) > 10, 5.0, 'RPDO1 frames')
        assert_wire_sane(wire, start)
    finally:
        wire.close()
    assert_finite_joint_states(probe.joint_states.messages)
    for odom in probe.odom.messages:
        assert all(math.isfinite(v) for v in (odom.pose.pose.position.x,
                                              odom.pose.pose.position.y,
                                              odom.twist.twist.linear.x,
                                              odom.twist.twist.linear.y))
    assert suite.driver.controller.status().stop_reason is None
