"""Two robots in one ROS domain.

Each suite under its own namespace, on its own simulator, as `ros2 launch omniball_driver
omniball_multi.launch.py robots:=robot1,robot2` runs them.

A command to one moves only that one; each odometry follows its own ground truth;
/diagnostics names every status with its robot's namespace.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from reliability_support import Stream, status_values
from support import Inbox, start_executable, stop_process

ROBOTS = ('robot1', 'robot2')
TIMEOUT = 30.0
SPEED = 0.3          # m/s straight ahead, robot1 only


def position(odometry: Odometry) -> tuple[float, float]:
    return odometry.pose.pose.position.x, odometry.pose.pose.position.y


def test_two_robots_succeed_each_following_only_its_own_commands(ros):
    processes = {robot: start_executable('bringup', ['--ros-args', '-r', f'__ns:=/{robot}'],
                                         ros.env()) for robot in ROBOTS}
    try:
        probe = ros.node('fleet_probe')
        truth = {robot: Inbox(probe, Odometry, f'/{robot}/sim/ground_truth', 50)
                 for robot in ROBOTS}
        odom = {robot: Inbox(probe, Odometry, f'/{robot}/odom', 50) for robot in ROBOTS}
        diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics', 200)
        command = probe.create_publisher(Twist, '/robot1/cmd_vel', 10)
        for robot in ROBOTS:
            diagnostics.wait_for(lambda m, robot=robot: status_values(
                m, f'/{robot}/driver_node: CAN bus').get('enabled') == 'True', TIMEOUT,
                f'{robot} enabled')
        ros.wait_for_subscribers(command)
        forward = Twist()
        forward.linear.x = SPEED
        with Stream(lambda: command.publish(forward)):
            truth['robot1'].wait_for(lambda m: bool(m) and position(m[-1])[0] > 0.3, TIMEOUT,
                                     'robot1 driven 0.3 m')
        # Stopped (the stream ended: its watchdog ramps it down), robot1 comes to rest ...
        truth['robot1'].wait_for(
            lambda m: len(m) > 10 and all(abs(o.twist.twist.linear.x) < 1e-3 for o in m[-10:]),
            TIMEOUT, 'robot1 at rest')
        moved = position(truth['robot1'].last())
        # ... and its odometry, at rest, is where its own ground truth is (the odometry
        # integrates the roller angles the simulator turned: 1 mm).
        odom['robot1'].wait_for(lambda m: bool(m) and math.dist(position(m[-1]), moved) < 1e-3,
                                TIMEOUT, 'robot1 odometry at its ground truth')
        # robot2 never moved: not a millimetre, by its truth and its odometry.
        for inbox in (truth['robot2'], odom['robot2']):
            inbox.wait_for(lambda m: bool(m), TIMEOUT, 'robot2 publishing')
            assert all(math.hypot(*position(o)) < 1e-3 for o in inbox.messages)
        # Every status carries its robot's namespace, and both robots report the same ones.
        names = {status.name for array in diagnostics.messages for status in array.status}
        by_robot = {robot: {name.split(': ', 1)[1] for name in names
                            if name.startswith(f'/{robot}/')} for robot in ROBOTS}
        assert all(name.startswith(('/robot1/', '/robot2/')) for name in names), names
        assert by_robot['robot1'] == by_robot['robot2'] and by_robot['robot1'], by_robot
    finally:
        outputs = {robot: stop_process(process) for robot, process in processes.items()}
    for robot, process in processes.items():
        assert process.returncode == 0, outputs[robot]
