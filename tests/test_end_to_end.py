"""The whole suite, as users run it: Twist in → the emulated robot moves → /odom follows the
simulator's ground truth. Once in one process (`bringup`) and once with each node in its
own process, as `omniball.launch.py` runs them; once with Twist, once with TwistStamped."""

from __future__ import annotations

import ast
import math
import threading
import time

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from support import REPO, Inbox, stamp_seconds, start_executable, stop_process

from omniball_sim.reference_path import PAPER_FIG8_PATH, command_at, duration, path_length

SHARED_CONFIG = REPO / 'src/omniball_driver/config/omniball.yaml'
GEOMETRY = yaml.safe_load(SHARED_CONFIG.read_text())['/**']['ros__parameters']
LAUNCH_FILE = REPO / 'src/omniball_driver/launch/omniball.launch.py'
COMMAND_RATE = 20.0
#: After the path, long enough for the 2 m/s² deceleration limit to stop 0.5 m/s.
SETTLE = 1.5


def launch_nodes() -> tuple[tuple[str, str], ...]:
    """(package, executable) pairs the launch file runs, read from its SUITE_NODES table."""
    for node in ast.parse(LAUNCH_FILE.read_text()).body:
        if isinstance(node, ast.Assign) and node.targets[0].id == 'SUITE_NODES':
            return ast.literal_eval(node.value)
    raise AssertionError('omniball.launch.py has no SUITE_NODES table')


def xy(msg: Odometry) -> tuple[float, float]:
    return msg.pose.pose.position.x, msg.pose.pose.position.y


def platform_velocity(msg: JointState) -> tuple[float, float]:
    """v = J w (DESIGN §2): vx = R cos α (w1 + w2), vy = R sin α (w2 − w1), R and α as
    configured."""
    radius, angle = GEOMETRY['roller_radius'], GEOMETRY['roller_angle']
    w1, w2 = msg.velocity
    return radius * math.cos(angle) * (w1 + w2), radius * math.sin(angle) * (w2 - w1)


def setpoints_end(setpoints: list[JointState]) -> tuple[float, float]:
    """Where the roller setpoints lead, each held until the next (as the driver holds
    them): the commands as cmd_vel_node received them, limits and timing included."""
    x = y = 0.0
    for msg, later in zip(setpoints, setpoints[1:]):
        vx, vy = platform_velocity(msg)
        x += vx * (stamp_seconds(later) - stamp_seconds(msg))
        y += vy * (stamp_seconds(later) - stamp_seconds(msg))
    return x, y


class PathDriver:
    """Publishes the reference path on cmd_vel at 20 Hz, as a teleop or planner would, and
    integrates the commands as they were sent (where they lead if handled without delay)."""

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

    def ideal_end(self) -> tuple[float, float]:
        """Σ v_i Δt_i over the commands as actually sent."""
        x = y = 0.0
        for (t0, vx, vy), (t1, _, _) in zip(self.sent, self.sent[1:]):
            x += vx * (t1 - t0)
            y += vy * (t1 - t0)
        return x, y


def drive_and_compare(ros, stamped: bool) -> None:
    probe = ros.node('probe')
    odom = Inbox(probe, Odometry, 'odom', 100)
    truth = Inbox(probe, Odometry, 'sim/ground_truth', 100)
    setpoints = Inbox(probe, JointState, 'roller_setpoints', 1000)
    # Ready: the simulator runs and the drives are enabled (joint states move odometry only
    # once enabled, but ground truth flows from the start).
    truth.wait_for(lambda m: len(m) >= 10, 60.0, 'ground truth from the simulator')
    odom.wait_for(lambda m: len(m) >= 10, 30.0, 'odometry')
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
    length = path_length(PAPER_FIG8_PATH)
    assert error.max() <= 0.02 * length, f'odometry left ground truth by {error.max():.3f} m'

    # The robot really drove the path: it went 2 m forward and 1 m sideways (the corner of
    # the rectangle), each leg at its commanded velocity, and ended where the roller
    # setpoints lead. Not where the Twists lead by their send times: a Twist handled 70 ms
    # late on a loaded machine moves the end by 35 mm, and timing is the benchmarks' job.
    truth_xy = truth_samples[:, 1:]
    assert truth_xy[:, 0].max() == pytest.approx(2.0, abs=0.1)
    assert truth_xy[:, 1].max() == pytest.approx(1.0, abs=0.1)
    held = [platform_velocity(m) for m in setpoints.messages]
    for leg in PAPER_FIG8_PATH:
        assert any(math.dist(v, (leg.vx, leg.vy)) < 1e-9 for v in held), (leg, 'never held')
    end = setpoints_end(setpoints.messages)
    assert math.dist(truth_xy[-1], end) <= 0.03, (truth_xy[-1], end, driver.ideal_end())

    # Zero Twist → it stops: over the settle time the last ground truth twists are zero.
    settled = truth.since(time.monotonic() - 0.3)
    assert settled and all(math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y) < 1e-3
                           for m in settled)


def test_bringup_succeeds_following_twist_in_one_process(ros):
    process = start_executable('bringup', [], ros.env())
    try:
        drive_and_compare(ros, stamped=False)
    finally:
        output = stop_process(process, timeout=15.0)
    assert process.returncode == 0, output
    assert 'running the embedded simulator' in output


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
