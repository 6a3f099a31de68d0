"""The whole suite, as users run it.

Twist in → the emulated robot moves → /odom follows the simulator's ground truth. Once in one
process (`bringup`) and once with each node in its own process, as `omniball.launch.py` runs
them; once with Twist, once with TwistStamped.
"""

from __future__ import annotations

import ast
import math
import threading
import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from support import REPO, Inbox, stamp_seconds, start_executable, status_values, stop_process

from omniball_kinematics.reference_path import PAPER_FIG8_PATH, command_at, duration, path_length

SHARED_CONFIG = REPO / 'src/omniball_driver/config/omniball.yaml'
GEOMETRY = yaml.safe_load(SHARED_CONFIG.read_text())['/**']['ros__parameters']
LAUNCH_FILE = REPO / 'src/omniball_driver/launch/omniball.launch.py'
COMMAND_RATE = 20.0
#: After the path, long enough for the 2 m/s² deceleration limit to stop 0.5 m/s.
SETTLE = 1.5
#: From the first zero setpoint after the path, the time by which the robot is at rest [s]:
#: the zero reaches the drives and their loops stop the rollers in 0.15 s, up to 0.5 s when
#: a loaded machine stalls the driver; 1 s leaves twice that.
AT_REST_AFTER = 1.0


def launch_nodes() -> tuple[tuple[str, str], ...]:
    """(package, executable) pairs the launch file runs, read from its SUITE_NODES table."""
    for node in ast.parse(LAUNCH_FILE.read_text()).body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'SUITE_NODES':
            return ast.literal_eval(node.value)
    raise AssertionError('omniball.launch.py has no SUITE_NODES table')


def xy(msg: Odometry) -> tuple[float, float]:
    return msg.pose.pose.position.x, msg.pose.pose.position.y


def platform_velocity(msg: JointState) -> tuple[float, float]:
    """Return v = J w (DESIGN §2): vx = R cos α (w1 + w2), vy = R sin α (w2 − w1).

    R and α as configured.
    """
    radius, angle = GEOMETRY['roller_radius'], GEOMETRY['roller_angle']
    w1, w2 = msg.velocity
    return radius * math.cos(angle) * (w1 + w2), radius * math.sin(angle) * (w2 - w1)


def setpoints_path(setpoints: list[JointState]) -> np.ndarray:
    """Where the roller setpoints lead, each held until the next (as the driver holds them).

    The commands as cmd_vel_node received them, limits and timing included. (x, y) at each
    setpoint's stamp.
    """
    path = [(0.0, 0.0)]
    for msg, later in zip(setpoints, setpoints[1:]):
        vx, vy = platform_velocity(msg)
        dt = stamp_seconds(later) - stamp_seconds(msg)
        path.append((path[-1][0] + vx * dt, path[-1][1] + vy * dt))
    return np.array(path)


def ready(arrays: list) -> bool:
    """Both drives in OPERATION ENABLED, and dynamics_node integrating joint_states.

    Motion before its first sample is unknowable to the odometry.
    """
    return (all(status_values(arrays, f'{joint} drive').get('CiA 402 state')
                == 'OPERATION ENABLED' for joint in ('roller_1_joint', 'roller_2_joint'))
            and int(status_values(arrays, ': odometry').get('samples accepted', '0')) > 0)


class PathDriver:
    """Publishes the reference path on cmd_vel at 20 Hz, and integrates the commands sent.

    It publishes as a teleop or planner would, and integrates the commands as they were sent
    (where they lead if handled without delay).
    """

    def __init__(self, probe, stamped: bool) -> None:
        self.stamped = stamped
        self.publisher = probe.create_publisher(TwistStamped if stamped else Twist, 'cmd_vel',
                                                10)
        self.clock = probe.get_clock()
        self.sent: list[tuple[float, float, float]] = []
        self.done = threading.Event()
        self._thread = threading.Thread(target=self._run, name='path-driver')

    def start(self) -> None:
        self._thread.start()

    def _message(self, vx: float, vy: float):
        if not self.stamped:
            msg = Twist()
            msg.linear.x, msg.linear.y = vx, vy
            return msg
        msg = TwistStamped()
        msg.header.stamp = self.clock.now().to_msg()
        msg.twist.linear.x, msg.twist.linear.y = vx, vy
        return msg

    def _run(self) -> None:
        start = time.monotonic()
        end = duration(PAPER_FIG8_PATH) + SETTLE
        tick = 0
        while (t := time.monotonic() - start) < end:
            vx, vy = command_at(PAPER_FIG8_PATH, t)
            self.publisher.publish(self._message(vx, vy))
            self.sent.append((time.monotonic(), vx, vy))
            tick += 1
            # Pace the stream (a command rate, not a synchronisation).
            time.sleep(max(0.0, start + tick / COMMAND_RATE - time.monotonic()))
        self.done.set()

    def join(self) -> None:
        self._thread.join(timeout=5.0)

    def ideal_path(self) -> np.ndarray:
        """Σ v_i Δt_i over the commands as actually sent: (x, y) at each send."""
        path = [(0.0, 0.0)]
        for (t0, vx, vy), (t1, _, _) in zip(self.sent, self.sent[1:]):
            path.append((path[-1][0] + vx * (t1 - t0), path[-1][1] + vy * (t1 - t0)))
        return np.array(path)


def drive_and_compare(ros, stamped: bool) -> None:
    probe = ros.node('probe')
    odom = Inbox(probe, Odometry, 'odom', 100)
    truth = Inbox(probe, Odometry, 'sim/ground_truth', 100)
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 1000)
    diagnostics = Inbox(probe, DiagnosticArray, '/diagnostics', 100)
    # Ready: the simulator runs and the drives are enabled (joint states move odometry only
    # once enabled, but ground truth flows from the start).
    truth.wait_for(lambda m: len(m) >= 10, 60.0, 'ground truth from the simulator')
    odom.wait_for(lambda m: len(m) >= 10, 30.0, 'odometry')
    diagnostics.wait_for(ready, 30.0, 'both drives enabled and the odometry integrating')
    driver = PathDriver(probe, stamped)
    ros.wait_for_subscribers(driver.publisher, timeout=30.0)
    # cmd_vel_node (auto type) re-subscribes when it sees a TwistStamped publisher.
    time_before = time.monotonic()
    driver.start()
    assert driver.done.wait(duration(PAPER_FIG8_PATH) + SETTLE + 30.0)
    driver.join()
    assert time.monotonic() - time_before >= duration(PAPER_FIG8_PATH)

    # /odom against ground truth at the odometry's measurement stamps.
    truth_samples = np.array([(stamp_seconds(m), *xy(m)) for m in truth.messages])
    odom_samples = np.array([(stamp_seconds(m), *xy(m)) for m in odom.messages])
    inside = (odom_samples[:, 0] >= truth_samples[0, 0]) & \
        (odom_samples[:, 0] <= truth_samples[-1, 0])
    odom_samples = odom_samples[inside]
    tx = np.interp(odom_samples[:, 0], truth_samples[:, 0], truth_samples[:, 1])
    ty = np.interp(odom_samples[:, 0], truth_samples[:, 0], truth_samples[:, 2])
    error = np.hypot(odom_samples[:, 1] - tx, odom_samples[:, 2] - ty)
    # At rest a stamp's delay does not matter: every /odom stamped after 0.5 s of ground
    # truth at rest is where the robot is. In motion /odom trails by its stamps' delay (the
    # driver stamps joint_states when it has the TPDO set): twice the 0.12 m seen on a
    # loaded machine (0.25 s at 0.5 m/s) is 4 % of the path length.
    speeds = np.array([(stamp_seconds(m), math.hypot(m.twist.twist.linear.x,
                                                     m.twist.twist.linear.y))
                       for m in truth.messages])
    at_rest = np.array([
        len(before) >= 10 and before.max() < 1e-3 for before in (
            speeds[(speeds[:, 0] >= t - 0.5) & (speeds[:, 0] <= t), 1]
            for t in odom_samples[:, 0])])
    assert at_rest.sum() >= 20, 'too few odometry samples at rest'   # 0.4 s at 50 Hz
    assert error[at_rest].max() <= 0.01, f'odometry at rest off by {error[at_rest].max():.3f} m'
    length = path_length(PAPER_FIG8_PATH)
    assert error.max() <= 0.04 * length, f'odometry left ground truth by {error.max():.3f} m'

    # The robot really drove the path: it went 2 m forward and 1 m sideways (the corner of
    # the rectangle), each leg at its commanded velocity, and ended where the roller
    # setpoints lead. Not where the Twists lead by their send times: the setpoints are
    # stamped as cmd_vel_node handled each Twist, and timing is the benchmarks' job.
    held = [platform_velocity(m) for m in setpoints.messages]
    stamps = [stamp_seconds(m) for m in setpoints.messages]
    truth_v = [(stamp_seconds(m), m.twist.twist.linear.x, m.twist.twist.linear.y)
               for m in truth.messages]
    for leg in PAPER_FIG8_PATH:
        times = [t for t, v in zip(stamps, held) if math.dist(v, (leg.vx, leg.vy)) < 1e-9]
        assert times, (leg, 'never held')
        if (leg.vx, leg.vy) == (0.0, 0.0):
            continue
        # Mid-leg, with 30 % of the hold (≥ 0.75 s) on either side for the ramp (0.28 s),
        # the drives' loops and the delivery: the ground truth moves at the leg's velocity.
        margin = 0.3 * (times[-1] - times[0])
        mid = [(vx, vy) for t, vx, vy in truth_v
               if times[0] + margin <= t <= times[-1] - margin]
        assert mid and all(math.dist(v, (leg.vx, leg.vy)) < 0.01 for v in mid), (leg, mid)
    planned = setpoints_path(setpoints.messages)
    sent = driver.ideal_path()
    truth_xy = truth_samples[:, 1:]
    # Distances depend on when each speed change took effect: one by Δv that is Δt later
    # than the one before shifts what follows by Δv·Δt. So they are checked against where
    # the commands lead by the times they were handled, with 0.5 m (1 s at 0.5 m/s) for
    # their delivery, twice what a loaded machine showed: 0.13 m from the Twists to the
    # setpoints, 0.21 m from the setpoints to the robot (a driver that did not run for
    # 0.42 s). The velocity of each leg and the odometry at rest are checked above, without
    # timing.
    for axis in (0, 1):      # the corner (2, 1): 4 s at 0.5 m/s ahead, 2.5 s at 0.4 m/s left
        assert planned[:, axis].max() == pytest.approx(sent[:, axis].max(), abs=0.5)
        assert truth_xy[:, axis].max() == pytest.approx(planned[:, axis].max(), abs=0.5)
    assert math.dist(truth_xy[-1], planned[-1]) <= 0.5, (truth_xy[-1], planned[-1], sent[-1])

    # Zero Twist → it stops: every ground truth from AT_REST_AFTER past the first zero
    # setpoint after the path on (the path driver sent zeros for another 2.5 s) is at rest.
    moving = [i for i, v in enumerate(held) if v != (0.0, 0.0)]
    rest_from = stamp_seconds(setpoints.messages[moving[-1] + 1]) + AT_REST_AFTER
    truth.wait_for(lambda m: m and stamp_seconds(m[-1]) > rest_from + 0.3, 10.0,
                   f'ground truth stamped {AT_REST_AFTER + 0.3} s past the last zero setpoint')
    settled = [m for m in truth.messages if stamp_seconds(m) >= rest_from]
    assert all(math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y) < 1e-3
               for m in settled), [(stamp_seconds(m) - rest_from, m.twist.twist.linear)
                                   for m in settled][:5]


def test_bringup_succeeds_following_twist_in_one_process(ros):
    process = start_executable('bringup', [], ros.env())
    try:
        drive_and_compare(ros, stamped=False)
    finally:
        output = stop_process(process, timeout=15.0)
    assert process.returncode == 0, output
    # No bus here: the fallback to the simulator is said loudly (issue 20).
    assert 'SIMULATED: no bus on can0' in output
    assert 'the embedded simulator runs in place of the robot' in output


def test_launch_nodes_succeed_following_twist_stamped_in_separate_processes(ros):
    nodes = launch_nodes()
    assert [exe for _, exe in nodes] == ['cmd_vel_node', 'driver_node', 'dynamics_node']
    processes = [start_executable(exe, ['--ros-args', '--params-file', str(SHARED_CONFIG)],
                                  ros.env()) for _, exe in nodes]
    try:
        drive_and_compare(ros, stamped=True)
    finally:
        outputs = [stop_process(process, timeout=15.0) for process in processes]
    for process, output in zip(processes, outputs):
        assert process.returncode == 0, output
