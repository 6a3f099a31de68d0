"""driver_node and sim_node in processes of their own, on an ``omniball_local`` bus between them.

As on a robot: the drives are not the driver's (no embedded simulator), every frame crosses
between processes, and the control process (``control_process: true``) owns the driver's
end. Hand numbers: rollers at w1 = −w2 = 5 rad/s move the platform sideways at
vy = −(w1 − w2) × √2 × 0.025 / 2 = −0.17678 m/s, vx = 0 (DESIGN §2, the roller radius
0.025 m and π/4 rollers of the shared file).
"""

from __future__ import annotations

import math
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from support import Inbox, start_executable, status_values, stop_process, wait_for

from omniball_driver.shared_config import shared_config_path

JOINTS = ['roller_1_joint', 'roller_2_joint']
#: Bound of each wait [s]: the drives' SDO configuration across two processes on a loaded
#: 2-core machine; it costs nothing when they answer.
TIMEOUT = 60.0
SIDEWAYS = -5.0 * 2 * math.sqrt(2) * 0.025 / 2


def test_driver_and_sim_node_succeed_driving_the_platform_across_processes(ros):
    channel = f'local-{uuid.uuid4().hex[:8]}'
    common = ['--ros-args', '--params-file', str(shared_config_path()),
              '-p', 'can_interface:=omniball_local', '-p', f'can_channel:={channel}']
    drives = start_executable('sim_node', common, ros.env())
    driver = start_executable('driver_node', [*common, '-p', 'control_process:=true',
                                              '-p', 'setpoint_timeout:=2.0'], ros.env())
    try:
        probe = ros.node('local_bus_probe')
        diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics', 50)
        joint_states = Inbox(probe, JointState, 'joint_states', 50)
        truth = Inbox(probe, Odometry, 'sim/ground_truth', 10)
        setpoints = probe.create_publisher(JointState, 'roller_setpoints', 10)
        diagnostics.wait_for(
            lambda m: status_values(m, 'CAN bus').get('enabled') == 'True', TIMEOUT,
            'drives enabled')
        bus = status_values(diagnostics.messages, 'CAN bus')
        assert bus['simulated'] == 'False' and 'omniball_local' in bus['bus'], bus
        ros.wait_for_subscribers(setpoints)

        def sideways() -> bool:
            # Both views settled: the platform (sim_node's truth) and the rollers as the
            # drives report them (driver_node's joint_states); 1 mm/s of vy is 0.028 rad/s.
            setpoints.publish(JointState(name=JOINTS, velocity=[5.0, -5.0]))
            moved, turned = truth.last(), joint_states.last()
            return (moved is not None and turned is not None
                    and abs(moved.twist.twist.linear.y - SIDEWAYS) < 1e-3
                    and abs(moved.twist.twist.linear.x) < 1e-3 and list(turned.name) == JOINTS
                    and abs(turned.velocity[0] - 5.0) < 0.03
                    and abs(turned.velocity[1] + 5.0) < 0.03)
        wait_for(sideways, TIMEOUT, f'vy = {SIDEWAYS:.5f} m/s in sim_node\'s ground truth and '
                 'the rollers at ±5 rad/s in joint_states', truth.arrived)
        output = stop_process(driver)
        assert driver.returncode == 0, output
        # The drives outlive their master, as on a real bus; sim_node ends on its own SIGINT.
        assert drives.poll() is None
        output = stop_process(drives)
        assert drives.returncode == 0, output
    finally:
        # Whatever failed above, neither process is left running.
        for process in (driver, drives):
            if process.poll() is None:
                process.kill()
                process.wait()
