"""Odometry from roller positions, without ROS: paths, headings, covariance, rejections.

R = 25 mm, α = π/4 throughout: v = J w with vx = (√2/2) R (w1 + w2), vy = (√2/2) R (w2 − w1),
so Δφ = (1, 1) rad moves 0.0353553 m straight ahead and (−1, 1) rad as far to the left.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniball_dynamics.odometry import RollerOdometry, wrap_angle, yaw_from_quaternion
from omniball_dynamics.odometry_types import HeadingSource, OdometryNoise
from omniball_dynamics.sample_checks import SampleRejection
from omniball_kinematics.roller_kinematics import RollerKinematics

R = 0.025
K = math.sqrt(2.0) / 2.0 * R   # 0.0176777 m of travel per rad of both rollers
MS = 1_000_000
KINEMATICS = RollerKinematics(R, math.pi / 4)


def odometry(max_roller_speed: float = 500.0, **noise) -> RollerOdometry:
    return RollerOdometry(KINEMATICS, max_roller_speed, OdometryNoise(**noise))


def drive(odom: RollerOdometry, start_ns: int, phi_start: tuple[float, float],
          phi_end: tuple[float, float], steps: int, dt_ns: int = 10 * MS) -> int:
    """Feed ``steps`` evenly spaced samples from phi_start (excluded) to phi_end."""
    for i in range(1, steps + 1):
        f = i / steps
        phi = (phi_start[0] + f * (phi_end[0] - phi_start[0]),
               phi_start[1] + f * (phi_end[1] - phi_start[1]))
        assert odom.update(start_ns + i * dt_ns, phi) is None
    return start_ns + steps * dt_ns


def test_scripted_motion_succeeds_equal_to_integrated_forward_kinematics():
    # φ1(t) = 2t + 3 sin t, φ2(t) = 4t − 2 cos(t/2) for t ∈ [0, 5] s; heading held at 0.
    # ∫ J φ̇ dt = J (φ(5) − φ(0)): Δφ1 = 10 + 3 sin 5 = 10 − 2.876773 = 7.123227,
    # Δφ2 = 20 − 2 cos 2.5 + 2 = 23.602287; x = K (Δφ1 + Δφ2) = 0.0176777 · 30.725514
    # = 0.543155 m, y = K (Δφ2 − Δφ1) = 0.0176777 · 16.479060 = 0.291311 m.
    odom = odometry()
    for i in range(501):
        t = i * 0.01
        phi = (2 * t + 3 * math.sin(t), 4 * t - 2 * math.cos(t / 2))
        assert odom.update(i * 10 * MS, phi) is None
    state = odom.state
    assert (state.x, state.y, state.theta) == pytest.approx((0.543155, 0.291311, 0.0),
                                                            abs=1e-6)


def test_lost_samples_succeed_losing_no_distance():
    # Positions, not velocities: dropping two samples of every three changes nothing.
    full, sparse = odometry(), odometry()
    for i in range(301):
        phi = (0.03 * i, 0.01 * i * i / 300)
        full.update(i * 10 * MS, phi)
        if i % 3 == 0:
            sparse.update(i * 10 * MS, phi)
    assert (sparse.state.x, sparse.state.y) == pytest.approx((full.state.x, full.state.y),
                                                             abs=1e-12)


def test_twist_succeeds_from_positions_or_measured_velocities():
    # Δφ = (0.2, 0.4) in 20 ms: w = (10, 20) rad/s → vx = K · 30 = 0.530330,
    # vy = K · 10 = 0.176777 m/s in base_link.
    odom = odometry()
    odom.update(0, (0.0, 0.0))
    odom.update(20 * MS, (0.2, 0.4))
    assert (odom.state.vx, odom.state.vy) == pytest.approx((0.530330, 0.176777), abs=1e-6)
    # Measured speeds (−5, 5) take precedence: pure sideways vy = K · 10 = 0.176777.
    odom.update(40 * MS, (0.3, 0.5), velocities=(-5.0, 5.0))
    assert (odom.state.vx, odom.state.vy) == pytest.approx((0.0, 0.176777), abs=1e-6)


def test_imu_orientation_succeeds_rotating_the_path():
    # The first orientation (yaw 0.4) anchors to heading 0; the IMU then turns π/2 more, so
    # the heading is π/2 and 1 rad on both rollers (0.0353553 m ahead) goes along odom +y.
    # (The turn comes before the first roller sample: a turn between two samples would
    # rightly put that step at the midpoint heading.)
    odom = odometry()
    assert odom.update_imu(0, 0.4, 1e-4, 0.0, 1e-6) is None
    odom.update_imu(1 * MS, 0.4 + math.pi / 2, 1e-4, 0.0, 1e-6)
    odom.update(1 * MS, (0.0, 0.0))
    drive(odom, 1 * MS, (0.0, 0.0), (1.0, 1.0), 10)
    state = odom.state
    assert state.heading_source is HeadingSource.IMU_ORIENTATION
    assert (state.x, state.y, state.theta) == pytest.approx((0.0, 0.0353553, math.pi / 2),
                                                            abs=1e-7)


def test_imu_orientation_succeeds_tracing_a_circle_with_midpoint_heading():
    # Body velocity vx = K (w1 + w2) = 0.5 m/s (w1 = w2 = 14.142136 rad/s) while the IMU
    # turns at ω = 0.5 rad/s: a circle of radius v/ω = 1 m, x = sin ωt, y = 1 − cos ωt.
    # Midpoint heading takes each chord exactly along the arc's mean direction; the chord
    # is shorter than the arc by Δθ²/24 = (0.005)²/24 ≈ 1e-6 relative (dt = 10 ms).
    odom = odometry()
    w = 0.5 / (2 * K)
    for i in range(629):   # t = 6.28 s, just about one turn
        t = i * 0.01
        odom.update_imu(i * 10 * MS, wrap_angle(0.5 * t), None, 0.5, None)
        odom.update(i * 10 * MS, (w * t, w * t))
    t = 6.28
    state = odom.state
    assert (state.x, state.y) == pytest.approx((math.sin(0.5 * t), 1 - math.cos(0.5 * t)),
                                               abs=1e-5)


def test_imu_yaw_rate_succeeds_integrated_when_no_orientation():
    # Rates 0.2 then 0.4 rad/s over 1 s (trapezoid): Δθ = ½ (0.2 + 0.4) · 1 = 0.3 rad;
    # then 0.4 for 0.5 s: + 0.2 → 0.5 rad.
    odom = odometry()
    odom.update_imu(0, None, None, 0.2, 1e-4)
    odom.update_imu(1000 * MS, None, None, 0.4, 1e-4)
    assert odom.state.theta == pytest.approx(0.3)
    odom.update_imu(1500 * MS, None, None, 0.4, 1e-4)
    state = odom.state
    assert state.theta == pytest.approx(0.5)
    assert state.heading_source is HeadingSource.IMU_YAW_RATE
    assert state.yaw_rate == pytest.approx(0.4)
    # σ_θ² grows by σ_ω² dt² per sample: floor 1e-9 + 1e-4 · (1 + 0.25) = 1.25e-4 rad².
    assert state.pose_covariance[2, 2] == pytest.approx(1.25e-4 + 1e-9)


def test_imu_orientation_succeeds_honouring_a_set_pose():
    # set_pose θ = 1.0; the next orientation 0.3 anchors there, then 0.5 reads 1.2.
    odom = odometry()
    odom.set_pose(2.0, -1.0, 1.0)
    odom.update_imu(0, 0.3, None, None, None)
    assert odom.state.theta == pytest.approx(1.0)
    odom.update_imu(10 * MS, 0.5, None, None, None)
    assert (odom.state.x, odom.state.y, odom.state.theta) == pytest.approx((2.0, -1.0, 1.2))


def test_midpoint_heading_succeeds_across_the_pi_wrap():
    # Heading from 3.1 to −3.1 rad is a 0.083 rad turn through π, not 6.2 rad the other
    # way: the midpoint is π, and 1 rad on both rollers goes along (−1, 0)·0.0353553.
    odom = odometry()
    odom.set_pose(0.0, 0.0, 3.1)
    odom.update(0, (0.0, 0.0))
    odom.update_imu(0, 3.1, None, None, None)
    odom.update_imu(10 * MS, -3.1, None, None, None)
    odom.update(10 * MS, (1.0, 1.0))
    assert (odom.state.x, odom.state.y) == pytest.approx((-0.0353553, 0.0), abs=1e-7)


def test_covariance_succeeds_growing_with_distance_and_never_zero():
    odom = odometry()
    covariance = odom.state.pose_covariance
    assert np.all(np.diag(covariance) > 0) and np.all(np.diag(odom.state.twist_covariance) > 0)
    odom.update(0, (0.0, 0.0))
    previous = np.diag(covariance)
    t = 0
    for leg in range(1, 6):
        t = drive(odom, t, (leg - 1.0, leg - 1.0), (float(leg), float(leg)), 10)
        now = np.diag(odom.state.pose_covariance)
        assert np.all(now >= previous) and now[0] > previous[0] and now[2] > previous[2]
        previous = now
    # 5 rad on both rollers is 0.176777 m: σ_x² = 1e-9 + 1e-4 · 0.176777 = 1.76787e-5 m²
    # (heading enters σ_y² only, moving along x), σ_θ² = 1e-9 + 1e-4 · 0.176777.
    state = odom.state
    assert state.distance == pytest.approx(0.176777, abs=1e-6)
    assert state.pose_covariance[0, 0] == pytest.approx(1.76787e-5, rel=1e-4)
    assert state.pose_covariance[2, 2] == pytest.approx(1.76787e-5, rel=1e-4)
    assert state.pose_covariance[1, 1] > state.pose_covariance[0, 0]
    assert np.all(np.linalg.eigvalsh(state.pose_covariance) > 0)
    # At rest it stays where it is.
    odom.update(t + 10 * MS, (5.0, 5.0))
    assert np.diag(odom.state.pose_covariance) == pytest.approx(previous)
    # Twist variance grows with speed: 0.5 m/s gives 1e-9 + 1e-3 · 0.25 = 2.50001e-4.
    odom.update(t + 20 * MS, (5.0, 5.0), velocities=(14.142136, 14.142136))
    assert odom.state.twist_covariance[0, 0] == pytest.approx(2.50001e-4, rel=1e-4)


def test_held_heading_succeeds_after_imu_stops():
    odom = odometry()
    odom.update_imu(0, 0.0, 1e-4, 0.0, None)
    odom.update(0, (0.0, 0.0))
    drive(odom, 0, (0.0, 0.0), (1.0, 1.0), 5)
    with_imu = odom.state.pose_covariance[2, 2]   # the IMU's 1e-4 plus the 1e-9 anchor
    assert with_imu == pytest.approx(1e-4 + 1e-9)
    odom.hold_heading()
    drive(odom, 50 * MS, (1.0, 1.0), (2.0, 2.0), 5)
    assert odom.state.heading_source is HeadingSource.HELD
    assert odom.state.pose_covariance[2, 2] > with_imu


@pytest.mark.parametrize('stamp_ns, positions, velocities, reason', [
    (5 * MS, (0.1, 0.1), None, SampleRejection.OUT_OF_ORDER),
    (10 * MS, (0.1, 0.1), None, SampleRejection.DUPLICATE),
    (20 * MS, (math.nan, 0.0), None, SampleRejection.NON_FINITE),
    (20 * MS, (0.0, math.inf), None, SampleRejection.NON_FINITE),
    (20 * MS, (0.1, 0.1), (math.nan, 0.0), SampleRejection.NON_FINITE),
    # 500 rad/s bound: 10 ms allow 5 rad; 5.1 rad is impossible.
    (20 * MS, (5.1, 0.0), None, SampleRejection.IMPOSSIBLE_JUMP),
    (20 * MS, (0.1, 0.1), (0.0, -501.0), SampleRejection.IMPOSSIBLE_SPEED),
    # No roller turns 1e11 rad (six years at 500 rad/s), whatever the time step.
    (20 * MS, (1.1e11, 0.0), None, SampleRejection.IMPOSSIBLE_POSITION),
])
def test_bad_samples_fail_being_integrated(stamp_ns, positions, velocities, reason):
    odom = odometry()
    odom.update(10 * MS, (0.0, 0.0))
    assert odom.update(stamp_ns, positions, velocities) is reason
    assert (odom.state.x, odom.state.y, odom.state.distance) == (0.0, 0.0, 0.0)
    assert odom.accepted_samples == 1


def test_fast_but_possible_step_succeeds():
    # 4.9 rad in 10 ms is 490 rad/s, within the 500 rad/s bound: x = K · 9.8 = 0.173241 m.
    odom = odometry()
    odom.update(0, (0.0, 0.0))
    assert odom.update(10 * MS, (4.9, 4.9)) is None
    assert odom.state.x == pytest.approx(0.173241, abs=1e-6)


def test_impossible_jump_fails_moving_and_reanchors():
    # An encoder reset from 3 rad to 1000 rad: refused, then motion continues from there.
    odom = odometry()
    odom.update(0, (0.0, 0.0))
    odom.update(10 * MS, (3.0, 3.0))
    assert odom.update(20 * MS, (1000.0, 1000.0)) is SampleRejection.IMPOSSIBLE_JUMP
    assert odom.update(30 * MS, (1001.0, 1001.0)) is None
    # 3 + 1 rad on both rollers: x = K · 8 = 0.141421 m.
    assert odom.state.x == pytest.approx(0.141421, abs=1e-6)


def test_imu_samples_fail_when_bad():
    odom = odometry()
    assert odom.update_imu(0, math.nan, None, 0.0, None) is SampleRejection.NON_FINITE
    assert odom.update_imu(0, None, None, None, None) is SampleRejection.NO_HEADING
    assert odom.update_imu(10 * MS, 0.5, None, None, None) is None
    assert odom.update_imu(5 * MS, 0.7, None, None, None) is SampleRejection.OUT_OF_ORDER
    assert odom.update_imu(10 * MS, 0.7, None, None, None) is SampleRejection.DUPLICATE
    assert odom.state.theta == 0.0   # the accepted one anchored heading 0 to yaw 0.5


def test_reset_and_set_pose_succeed():
    odom = odometry()
    odom.update(0, (0.0, 0.0))
    drive(odom, 0, (0.0, 0.0), (4.0, 2.0), 4)
    odom.reset()
    state = odom.state
    assert (state.x, state.y, state.theta, state.distance) == (0.0, 0.0, 0.0, 0.0)
    assert np.all(np.diag(state.pose_covariance) > 0)
    # The reset forgot the rollers' anchor: the next sample is the new one, without moving;
    # only motion after it counts.
    assert odom.update(50 * MS, (5.0, 3.0)) is None
    assert (odom.state.x, odom.state.stamp_ns) == (0.0, 50 * MS)
    odom.update(55 * MS, (6.0, 4.0))   # Δφ = (1, 1): 0.0353553 m ahead
    assert odom.state.x == pytest.approx(0.0353553, abs=1e-7)
    covariance = np.diag([0.01, 0.02, 0.03])
    odom.set_pose(1.0, 2.0, math.pi / 2, covariance)
    assert odom.state.pose_covariance == pytest.approx(covariance)
    odom.update(60 * MS, (6.0, 4.0))   # the new anchor
    odom.update(70 * MS, (7.0, 5.0))   # heading π/2: ahead is odom +y
    assert (odom.state.x, odom.state.y) == pytest.approx((1.0, 2.0353553), abs=1e-7)
    with pytest.raises(ValueError):
        odom.set_pose(math.nan, 0.0, 0.0)
    with pytest.raises(ValueError):
        odom.set_pose(0.0, 0.0, 0.0, np.eye(2))


def test_yaw_from_quaternion_succeeds_on_hand_values():
    # Yaw 0.7 about z: q = (0, 0, sin 0.35, cos 0.35). With 0.3 rad of roll first
    # (q = q_z q_x), the yaw is still 0.7.
    assert yaw_from_quaternion(0.0, 0.0, math.sin(0.35), math.cos(0.35)) == pytest.approx(0.7)
    cz, sz, cx, sx = math.cos(0.35), math.sin(0.35), math.cos(0.15), math.sin(0.15)
    q = (cz * sx, sz * sx, sz * cx, cz * cx)   # q_z(0.7) ⊗ q_x(0.3)
    assert yaw_from_quaternion(*q) == pytest.approx(0.7)
