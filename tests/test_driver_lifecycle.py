"""The managed driver (driver_lifecycle_node), driven through its lifecycle services.

Its ~/change_state and ~/get_state services, as `ros2 lifecycle set` and Nav2's lifecycle
manager drive it, on its embedded simulator: configure moves nothing, activate enables,
deactivate stops and ignores setpoints while joint_states go on, cleanup closes the bus,
shutdown stops safely; a configure no drive answers fails and stays unconfigured.
"""

from __future__ import annotations

import uuid

import psutil

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from reliability_support import Probe, SocketcandServer, Stream, at_rest, near
from support import ROSOUT_QOS, Inbox, wait_for

from omniball_common.cia402 import State as DriveState
from omniball_driver.ros.driver_lifecycle_node import DriverLifecycleNode

TIMEOUT = 20.0
SPEED = 5.0        # rad/s at each roller


class Lifecycle:
    """The probe's clients of the managed node's lifecycle services."""

    def __init__(self, probe: Probe) -> None:
        self._probe = probe
        self._change = probe.node.create_client(ChangeState, 'driver_node/change_state')
        self._get = probe.node.create_client(GetState, 'driver_node/get_state')

    def state(self) -> int:
        return self._probe.call(self._get, GetState.Request()).current_state.id

    def change(self, transition: int) -> bool:
        request = ChangeState.Request(transition=Transition(id=transition))
        return self._probe.call(self._change, request).success


def managed_driver(ros, *overrides: Parameter) -> DriverLifecycleNode:
    node = DriverLifecycleNode(context=ros.context, parameter_overrides=list(overrides))
    ros.add(node)
    return node


def test_transitions_succeed_bringing_the_drives_up_and_down(ros):
    node = managed_driver(ros, Parameter('can_interface', value='virtual'))
    probe = Probe(ros)
    log = Inbox(probe.node, Log, '/rosout', ROSOUT_QOS)
    lifecycle = Lifecycle(probe)
    try:
        assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert node.simulator is None                         # nothing opened yet
        # configure: the drives configured, none enabled; setpoints change nothing.
        assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
        assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
        robot = node.simulator.robot
        with Stream(lambda: probe.setpoint(SPEED, SPEED)):
            probe.joint_states.wait_for(lambda m: len(m) > 20, TIMEOUT, 'joint_states')
            assert [robot.cia402_state(n) for n in (1, 2)] == [DriveState.SWITCH_ON_DISABLED] * 2
            assert at_rest(probe.speeds())
            # activate: enabled, the setpoints are followed.
            assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
            assert lifecycle.state() == State.PRIMARY_STATE_ACTIVE
            probe.joint_states.wait_for(lambda m: bool(m) and near([SPEED] * 2, 0.1)(
                list(m[-1].velocity)), TIMEOUT, 'rollers at the setpoint')
            # deactivate: quick stop and disabled while the setpoints keep coming; the joint
            # states go on (the rollers at rest in them).
            assert lifecycle.change(Transition.TRANSITION_DEACTIVATE)
            assert lifecycle.state() == State.PRIMARY_STATE_INACTIVE
            wait_for(lambda: [robot.cia402_state(n) for n in (1, 2)] ==
                     [DriveState.SWITCH_ON_DISABLED] * 2, TIMEOUT, 'both drives disabled')
            count = len(probe.joint_states)
            probe.joint_states.wait_for(lambda m: len(m) > count + 20 and at_rest(
                list(m[-1].velocity)), TIMEOUT, 'joint_states at rest, still coming')
            assert not probe.enable().success                 # not while inactive
        # cleanup: the bus closed, the simulator gone; configure again works.
        assert lifecycle.change(Transition.TRANSITION_CLEANUP)
        assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert node.simulator is None and robot.nmt_state(1) == 'OFF'   # powered down with it
        assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
        assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
        again = node.simulator.robot
        wait_for(lambda: [again.cia402_state(n) for n in (1, 2)] ==
                 [DriveState.OPERATION_ENABLED] * 2, TIMEOUT, 'enabled again')
        # shutdown from active: the drives stopped and disabled before the bus closed (the
        # controller says so; the simulator is powered down after it), finalized.
        assert lifecycle.change(Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert lifecycle.state() == State.PRIMARY_STATE_FINALIZED
        log.wait_for(lambda m: any('stopped: node 0x01 SWITCH ON DISABLED, node 0x02 SWITCH '
                                   'ON DISABLED; bus closed' in entry.msg for entry in m),
                     TIMEOUT, 'the drives disabled at shutdown')
        assert node.simulator is None
    finally:
        node.stop_safely()


def test_configure_fails_when_no_drive_answers(ros, monkeypatch):
    # A bus that opens (socketcand, served by this test) with no drive on it.
    server = SocketcandServer(f'lifecycle-empty-{uuid.uuid4().hex[:8]}')
    monkeypatch.setenv('CAN_CONFIG', server.can_config())
    node = managed_driver(ros, Parameter('can_interface', value='socketcand'),
                          Parameter('can_channel', value='can0'),
                          Parameter('fallback_to_sim', value=False))
    probe = Probe(ros)
    log = Inbox(probe.node, Log, '/rosout', ROSOUT_QOS)
    lifecycle = Lifecycle(probe)
    try:
        assert not lifecycle.change(Transition.TRANSITION_CONFIGURE)
        assert lifecycle.state() == State.PRIMARY_STATE_UNCONFIGURED
        # The reason, naming the drive and the object that got no answer.
        log.wait_for(lambda m: any(entry.level == Log.ERROR and 'configure failed' in entry.msg
                                   for entry in m), TIMEOUT, 'the reason logged')
        reason = next(entry.msg for entry in log.messages if 'configure failed' in entry.msg)
        assert 'node 0x01' in reason and 'SDO read 0x1000:00 timed out' in reason, reason
        assert not probe.enable().success
    finally:
        node.stop_safely()
        server.close()


def test_enable_fails_naming_the_next_transition_from_each_state(ros):
    node = managed_driver(ros, Parameter('can_interface', value='virtual'))
    probe = Probe(ros)
    lifecycle = Lifecycle(probe)
    unconfigured = ('unconfigured (lifecycle): configure the node next (`ros2 lifecycle set '
                    '/driver_node configure`), then activate it')
    try:
        # Unconfigured, the next step is configure: ~/enable and the diagnostics say so.
        response = probe.enable()
        assert not response.success and response.message == unconfigured
        status = probe.wait_status('driver_node: CAN bus', lambda v: bool(v), 'bus status')
        assert status['_message'] == unconfigured
        # Configured (inactive), it is activate.
        assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
        response = probe.enable()
        assert not response.success and response.message == (
            'inactive (lifecycle): activate the node next (`ros2 lifecycle set /driver_node '
            'activate`)')
    finally:
        node.stop_safely()


def test_transitions_succeed_with_the_controller_in_a_process_of_its_own(ros):
    node = managed_driver(ros, Parameter('can_interface', value='virtual'),
                          Parameter('control_process', value=True))
    probe = Probe(ros)
    log = Inbox(probe.node, Log, '/rosout', ROSOUT_QOS)
    lifecycle = Lifecycle(probe)
    try:
        assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
        pid = node.controller.pid
        with Stream(lambda: probe.setpoint(SPEED, SPEED)):
            probe.joint_states.wait_for(lambda m: len(m) > 20, TIMEOUT, 'joint_states')
            assert at_rest(probe.speeds())                   # configured, not enabled
            assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
            probe.joint_states.wait_for(lambda m: bool(m) and near([SPEED] * 2, 0.1)(
                list(m[-1].velocity)), TIMEOUT, 'rollers at the setpoint')
            assert lifecycle.change(Transition.TRANSITION_DEACTIVATE)
            count = len(probe.joint_states)
            probe.joint_states.wait_for(lambda m: len(m) > count + 20 and at_rest(
                list(m[-1].velocity)), TIMEOUT, 'joint_states at rest, still coming')
        # cleanup ends the control process, its simulator with it; the control process's
        # log reached /rosout under the node's name.
        assert lifecycle.change(Transition.TRANSITION_CLEANUP)
        assert not [p for p in psutil.Process().children(recursive=True) if p.pid == pid]
        log.wait_for(lambda m: any(entry.name == 'driver_node' and 'stopped: node 0x01 SWITCH '
                                   'ON DISABLED, node 0x02 SWITCH ON DISABLED; bus closed'
                                   in entry.msg for entry in m),
                     TIMEOUT, 'the control process\'s shutdown in /rosout')
    finally:
        node.stop_safely()
