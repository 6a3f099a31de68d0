"""Odometry error against the simulator's ground truth over a 10 m multi-segment path.

The probe drives the demo's path (forward, left, back, diagonally back, each leg followed
by a pause) stretched to 10 m through cmd_vel at 20 Hz, the whole suite in one process,
and records odom and sim/ground_truth throughout. The path ends where it started, so the
final error alone would hide a scale error; the figure is the largest error at the end of
each leg's pause, where the robot stands still (so no question of which instants to
pair: the driver samples the rollers at SYNC and the truth a little later, which while
moving would show the sampling delay as a position error).

With slip the floor's traction coefficient is lowered (``traction_coefficient``, which
the embedded simulator reads): the path's accelerations then ask for more force than the
ball can pass, it spins against the floor, and roller odometry cannot see it.
"""

from __future__ import annotations

import bisect
import math
import time
from pathlib import Path

from omniball_kinematics.reference_path import Segment

from benchmarks import stats
from benchmarks.driving import drive, path_of_length
from benchmarks.suite import Layout, suite_on_own_domain

PATH_LENGTH = 10.0
#: After the path: the rollers decelerate (2 m/s²) and the velocity loops settle.
SETTLE_TIME = 2.0
#: A pause's pose is read this long before the pause ends (the robot has long stopped).
BEFORE_PAUSE_END = 0.2
#: μ_T of a slippery floor (default 0.8): grip 5.4 N, while 2 m/s² needs 22 N.
SLIPPERY_TRACTION = 0.1

Poses = list[tuple[int, float, float]]


def rest_times(segments: tuple[Segment, ...], start: float) -> list[float]:
    """Wall-clock times [s] shortly before each pause of the path ends."""
    times, t = [], start
    for segment in segments:
        t += segment.duration
        if segment.vx == 0.0 and segment.vy == 0.0:
            times.append(t - BEFORE_PAUSE_END)
    return times


def pose_at(poses: Poses, wall_time: float) -> tuple[float, float]:
    """Return the last pose stamped at or before ``wall_time``."""
    stamps = [pose[0] for pose in poses]
    index = bisect.bisect_right(stamps, round(wall_time * 1e9)) - 1
    if index < 0:
        raise ValueError('no pose before the requested time')
    return poses[index][1], poses[index][2]


def run_once(traction: float | None, workdir: Path) -> dict[str, object]:
    parameters = {} if traction is None else {'traction_coefficient': traction}
    segments = path_of_length(PATH_LENGTH)
    with suite_on_own_domain(Layout.ONE_PROCESS, parameters, workdir) as (suite, probe):
        odometry = probe.record_poses('odom')
        truth = probe.record_poses('sim/ground_truth')
        probe.wait_until_driving(60.0, suite.alive)
        probe.wait_for_publishers(10.0)
        start = drive(probe, segments)
        time.sleep(SETTLE_TIME)
        probe.stop_recording()
    odometry.sort()
    truth.sort()
    errors = []
    for when in rest_times(segments, start):
        (ox, oy), (tx, ty) = pose_at(odometry, when), pose_at(truth, when)
        errors.append(math.hypot(ox - tx, oy - ty))
    return {'rest_errors_m': errors, 'max_error_m': max(errors), 'final_error_m': errors[-1]}


def run(tractions: tuple[float | None, ...], runs: int, workdir: Path) -> dict[str, object]:
    results = {}
    for traction in tractions:
        per_run = [run_once(traction, workdir) for _ in range(runs)]
        results['no_slip' if traction is None else 'slip'] = {
            'layout': Layout.ONE_PROCESS.value,
            'traction_coefficient': traction,
            'path_length_m': PATH_LENGTH,
            'max_error_percent': stats.median([100.0 * r['max_error_m'] / PATH_LENGTH
                                               for r in per_run]),
            'final_error_percent': stats.median([100.0 * r['final_error_m'] / PATH_LENGTH
                                                 for r in per_run]),
            'runs_detail': per_run,
            'runs': runs,
        }
    return results
