"""Slip measured on the simulator (issue 22).

How soon dynamics_node reports it, how far its odometry ends from the ground truth beside
roller-only odometry, and that a long run on a floor that grips reports none.

The suite runs as bringup (one process, ``use_imu`` on, the driver's simulated IMU); the
probe reads sim/ground_truth, odom, joint_states, the traction status in /diagnostics and
dynamics_node's log on /rosout.

- **obstacle**: a wall at x = 0.4 m holds the platform 3 s while the rollers push at
  0.5 m/s. Latency: from the first ground truth at the wall to the stamp of the log line
  ``slip: the ball slips at``.
- **patch**: the platform starts on μ_T = 0.05 (grip 2.7 N) up to x = 0.3 m and is sent
  1 m/s ahead (the 2 m/s² ramp needs 22 N). Latency: from the first Twist to the log line.
- Both: the odometry's error at the end (the robot stopped, 1 m past the feature) against
  the ground truth, and that of roller-only odometry, the rollers' travel since the start
  through the forward kinematics (what dynamics_node integrates without an IMU; the
  heading does not turn here).
- **false slip**: the demo path repeated, then random Twists within ±0.7 m/s held 0.75 s
  each, half the time each, with the IMU's default noise and a bias (seed 11), on a flat
  floor and on a 10° slope (``max_linear_accel`` 1 m/s² there, so that uphill starts stay
  within the grip: 11 kg × (1 + g sin 10°) = 29.7 N of 42.5 N). Slip events are counted
  from the start of the run: before the drives are enabled, the robot coasts down the
  slope (unpowered motors coast) and the enable brakes it, a true slip. Its length is
  ``OMNIBALL_BENCH_FALSE_SLIP_S`` per floor (default 600 s: the issue's 10 minutes).
"""

from __future__ import annotations

import math
import os
import threading
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from omniball_kinematics.reference_path import PAPER_FIG8_PATH
from omniball_kinematics.roller_kinematics import RollerKinematics

from benchmarks.driving import COMMAND_RATE, drive
from benchmarks.ros_probe import wait_until
from benchmarks.suite import Layout, suite_on_own_domain

#: Seconds of the false-slip run per floor; the issue's 10 minutes by default.
FALSE_SLIP_SECONDS = float(os.environ.get('OMNIBALL_BENCH_FALSE_SLIP_S', '600'))
SLIP_WARN = 'slip: the ball slips at'
#: The shared file's rollers (DESIGN §2): R = 25 mm at ±45°.
KINEMATICS = RollerKinematics(0.025, math.pi / 4)
#: At rest before driving, as the test does: the detector learns the accelerometer's bias.
AT_REST = 2.0
#: After the stop command: the rollers come to rest and the last messages arrive.
SETTLE = 2.0
START_TIMEOUT = 60.0
#: The drives' and the master's watch at 1 s, as the tests' rigs have it: slip is measured
#: here, not the watch, and the shipped 0.35 s heartbeat timeout stopped the drives at
#: start-up on a machine at load average 4 (the suite with use_imu, 2 cores).
LENIENT_WATCH = {'heartbeat_timeout': 1.0, 'master_timeout': 1.0}
ROSOUT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
SCENARIOS = {
    'obstacle': ({'obstacle_x': 0.4, 'obstacle_hold_time': 3.0}, 0.5, 0.4),
    'patch': ({'patch_start_x': -1.0, 'patch_end_x': 0.3, 'patch_traction': 0.05}, 1.0, 0.3),
}


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class SlipWatch:
    """The probe's readers of what slip scenarios are judged by."""

    def __init__(self, probe) -> None:
        self._lock = threading.Lock()
        self.changed = threading.Event()
        self.truth = probe.record_poses('sim/ground_truth')
        self.odom = probe.record_poses('odom')
        self.probe = probe
        #: (stamp [s], roller 1 position, roller 2 position) [rad]
        self.joints: list[tuple[float, float, float]] = []
        #: Stamps [s] of dynamics_node's slip WARN lines.
        self.warnings: list[float] = []
        #: The last traction status's values.
        self.traction: dict[str, str] = {}
        node = probe.node
        node.create_subscription(JointState, 'joint_states', self._on_joints,
                                 QoSProfile(depth=50))
        node.create_subscription(Log, '/rosout', self._on_log, ROSOUT_QOS)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                 QoSProfile(depth=10))

    def _on_joints(self, msg: JointState) -> None:
        if list(msg.name) == ['roller_1_joint', 'roller_2_joint']:
            with self._lock:
                self.joints.append((_seconds(msg.header.stamp), *msg.position))

    def _on_log(self, msg: Log) -> None:
        if msg.name == 'dynamics_node' and msg.level == Log.WARN and SLIP_WARN in msg.msg:
            with self._lock:
                self.warnings.append(_seconds(msg.stamp))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(': traction'):
                with self._lock:
                    self.traction = {kv.key: kv.value for kv in status.values}
                self.changed.set()

    def measuring(self, timeout: float) -> None:
        """Until the traction status says slip is measured (the IMU fused)."""
        wait_until(lambda: self.traction.get('slipping') == 'false', timeout,
                   'slip measured (imu and rollers fused)', self.changed)

    def slip_events(self) -> int:
        with self._lock:
            return int(self.traction.get('slip events', 0))

    def warnings_after(self, wall_time: float) -> list[float]:
        with self._lock:
            return [t for t in self.warnings if t >= wall_time]

    def pose_at(self, series: list, wall_time: float) -> np.ndarray:
        """(x, y) of the last sample of ``series`` (stamp [ns], x, y) at or before."""
        with self._lock:
            before = [sample for sample in series if sample[0] <= wall_time * 1e9]
        return np.array(before[-1][1:] if before else series[0][1:])

    def rollers_at(self, wall_time: float) -> np.ndarray:
        with self._lock:
            before = [sample for sample in self.joints if sample[0] <= wall_time]
        return np.array(before[-1][1:] if before else self.joints[0][1:])


def _drive_until(probe, watch: SlipWatch, speed: float, x_end: float, timeout: float) -> None:
    """Send ``speed`` ahead at the demo's rate until the ground truth passes ``x_end``."""
    deadline = time.monotonic() + timeout
    period = 1.0 / COMMAND_RATE
    while time.monotonic() < deadline:
        probe.send(speed, 0.0)
        if watch.truth and watch.truth[-1][1] >= x_end:
            break
        time.sleep(period)      # the command rate: a planner's pace, not a wait for an event
    probe.send(0.0, 0.0)


def run_feature(name: str, workdir: Path) -> dict[str, object]:
    """Run one slip scenario (:data:`SCENARIOS`): latency, both odometries' end errors."""
    floor, speed, feature_x = SCENARIOS[name]
    with suite_on_own_domain(Layout.ONE_PROCESS, {**LENIENT_WATCH, 'use_imu': True, **floor},
                             workdir) as (suite, probe):
        watch = SlipWatch(probe)
        probe.wait_until_driving(START_TIMEOUT, suite.alive)
        probe.wait_for_publishers(10.0)
        watch.measuring(30.0)
        time.sleep(AT_REST)     # standing still, as a robot does after start (see above)
        start = time.time()
        _drive_until(probe, watch, speed, feature_x + 1.0, 20.0)
        time.sleep(SETTLE)
        end = time.time()
        probe.stop_recording()
    truth = watch.truth
    first_at = next((stamp * 1e-9 for stamp, x, _ in truth if x >= feature_x), math.nan)
    reported = watch.warnings_after(start)
    since = first_at if name == 'obstacle' else start
    origin_truth, end_truth = watch.pose_at(truth, start), watch.pose_at(truth, end)
    fused = watch.pose_at(watch.odom, end) - watch.pose_at(watch.odom, start)
    rollers = KINEMATICS.body_velocity(watch.rollers_at(end) - watch.rollers_at(start))
    travelled = end_truth - origin_truth
    return {
        'latency_s': (reported[0] - since) if reported else None,
        'latency_from': 'the wall reached' if name == 'obstacle' else 'the first Twist',
        'truth_travel_m': float(np.hypot(*travelled)),
        'fused_error_m': float(np.hypot(*(fused - travelled))),
        'roller_only_error_m': float(np.hypot(*(rollers - travelled))),
        'slip_events': watch.slip_events(),
    }


def _random_twists(seed: int, limit: float, count: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    return [tuple(float(v) for v in rng.uniform(-limit, limit, 2)) for _ in range(count)]


def run_false_slip(slope_deg: float, seconds: float, workdir: Path) -> dict[str, object]:
    """Drive the demo path and random Twists on a floor that grips; count slip events."""
    slope = math.radians(slope_deg)
    parameters = {**LENIENT_WATCH, 'use_imu': True, 'imu_seed': 11, 'slope_angle': slope}
    if slope_deg:
        parameters['max_linear_accel'] = 1.0
    laps = max(1, round(0.5 * seconds / sum(s.duration for s in PAPER_FIG8_PATH)))
    twists = _random_twists(5, 0.7, max(1, round(0.5 * seconds / 0.75)))
    with suite_on_own_domain(Layout.ONE_PROCESS, parameters, workdir) as (suite, probe):
        watch = SlipWatch(probe)
        probe.wait_until_driving(START_TIMEOUT, suite.alive)
        probe.wait_for_publishers(10.0)
        watch.measuring(30.0)
        # Counted from here: a slip while the drives were being enabled is a true one.
        before = watch.slip_events()
        start = time.time()
        drive(probe, PAPER_FIG8_PATH * laps)
        for vx, vy in twists:
            held = time.monotonic() + 0.75
            while time.monotonic() < held:
                probe.send(vx, vy)
                time.sleep(1.0 / COMMAND_RATE)     # the command rate (see _drive_until)
        probe.send(0.0, 0.0)
        time.sleep(SETTLE)
        # The traction status of after the stop (once a second), with the run's last events.
        watch.changed.clear()
        watch.changed.wait(2.0)
        after = watch.slip_events()
        duration = time.time() - start
        probe.stop_recording()
    return {'slope_deg': slope_deg, 'seconds': duration, 'laps': laps, 'twists': len(twists),
            'slip_events': after - before, 'slip_warnings': len(watch.warnings_after(start))}


def run(seconds: float, workdir: Path) -> dict[str, object]:
    results: dict[str, object] = {name: run_feature(name, workdir) for name in SCENARIOS}
    for slope in (0.0, 10.0):
        results[f'false_slip_{slope:.0f}deg'] = run_false_slip(slope, seconds, workdir)
    return results
