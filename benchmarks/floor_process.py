"""The rclpy floor: the suite's message pattern in one process, with no omniball code.

    python -m benchmarks.floor_process --ros-args ...     (started by benchmarks/floor.py)

Three nodes on one SingleThreadedExecutor, as ``bringup`` runs cmd_vel_node, driver_node
and dynamics_node, move the same topics at the same default rates: roller_setpoints at
50 Hz (a timer), joint_states at 100 Hz (from a thread of its own, as the driver's control
thread publishes them), odom and feedforward_torque at 50 Hz (a timer), one /diagnostics
array a second from each node; every topic has its subscriber, whose callback does
nothing. What this process costs is what rclpy and DDS cost for that pattern: the floor
under any implementation of these nodes in Python.
"""

from __future__ import annotations

import signal
import sys
import threading

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

JOINTS = ['roller_1_joint', 'roller_2_joint']
SETPOINT_RATE = 50.0
JOINT_STATE_RATE = 100.0
ODOM_RATE = 50.0
DIAGNOSTICS_RATE = 1.0


def _ignore(msg: object) -> None:
    """Take the message and do nothing with it: the floor's subscription callback."""


def _diagnostics(node: Node) -> None:
    publisher = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
    message = DiagnosticArray(status=[DiagnosticStatus(name=node.get_name())])
    node.create_timer(1.0 / DIAGNOSTICS_RATE, lambda: publisher.publish(message))


def build(context) -> tuple[list[Node], threading.Event]:
    """Return the three nodes; joint_states go out from a thread stopped by the returned event."""
    commands = Node('floor_cmd_vel', context=context)
    driver = Node('floor_driver', context=context)
    dynamics = Node('floor_dynamics', context=context)
    setpoints = commands.create_publisher(JointState, 'roller_setpoints', 10)
    setpoint = JointState(name=JOINTS, velocity=[0.0, 0.0])
    commands.create_timer(1.0 / SETPOINT_RATE, lambda: setpoints.publish(setpoint))
    commands.create_subscription(JointState, 'cmd_vel_stand_in', _ignore, 10)
    driver.create_subscription(JointState, 'roller_setpoints', _ignore, 10)
    driver.create_subscription(JointState, 'feedforward_torque', _ignore, 10)
    joint_states = driver.create_publisher(JointState, 'joint_states', 10)
    state = JointState(name=JOINTS, position=[0.0, 0.0], velocity=[0.0, 0.0],
                       effort=[0.0, 0.0])
    dynamics.create_subscription(JointState, 'joint_states', _ignore, 10)
    odom = dynamics.create_publisher(Odometry, 'odom', 10)
    torque = dynamics.create_publisher(JointState, 'feedforward_torque', 10)
    odometry, feedforward = Odometry(), JointState(name=JOINTS, effort=[0.0, 0.0])

    def dynamics_tick() -> None:
        odom.publish(odometry)
        torque.publish(feedforward)
    dynamics.create_timer(1.0 / ODOM_RATE, dynamics_tick)
    for node in (commands, driver, dynamics):
        _diagnostics(node)
    stop = threading.Event()

    def control_thread() -> None:
        while not stop.wait(1.0 / JOINT_STATE_RATE):
            joint_states.publish(state)
    threading.Thread(target=control_thread, name='floor-control', daemon=True).start()
    return [commands, driver, dynamics], stop


def main(args: list[str] | None = None) -> None:
    rclpy.init(args=args)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    nodes, stop = build(rclpy.get_default_context())
    executor = SingleThreadedExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        stop.set()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main(sys.argv)
