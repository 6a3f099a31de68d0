"""The odometry while the ball slips: it integrates the fused velocity, not the rollers'.

Its position variance grows by σ_v Δt in standard deviation per step.

R = 25 mm, α = π/4: Δφ = (1, 1) rad is 2 K = 0.0353553 m ahead, K = (√2/2) R.
"""

from __future__ import annotations

import math

import pytest

from omniball_dynamics.odometry import RollerOdometry
from omniball_dynamics.odometry_types import FusedMotion, OdometryNoise
from omniball_kinematics.roller_kinematics import RollerKinematics

K = math.sqrt(2.0) / 2.0 * 0.025
MS = 1_000_000
QUIET = OdometryNoise(position_variance_per_metre=0.0, heading_variance_per_metre=0.0,
                      minimum_variance=1e-12)


def test_slipping_odometry_succeeds_following_the_fused_velocity():
    odometry = RollerOdometry(RollerKinematics(0.025, math.pi / 4), 500.0, QUIET)
    odometry.update(0, (0.0, 0.0))
    # The rollers turn 1 rad each in every 10 ms step (3.54 m/s), the platform is still.
    still = FusedMotion((0.0, 0.0), 0.01 ** 2)
    for k in range(1, 11):
        assert odometry.update(k * 10 * MS, (float(k), float(k)), (100.0, 100.0),
                               fused=still) is None
    state = odometry.state
    assert (state.x, state.y) == (0.0, 0.0)
    assert (state.vx, state.vy) == (0.0, 0.0)
    # σ_p = Σ σ_v Δt = 10 × 0.01 × 0.01 = 1e-3 m: variance 1e-6 m² (+ the 1e-12 floor).
    assert state.pose_covariance[0, 0] == pytest.approx(1e-6, rel=1e-4)
    assert state.twist_covariance[0, 0] == pytest.approx(1e-4)
    # Grip again: the next roller step counts, from the roller anchor of the last sample.
    odometry.update(110 * MS, (11.0, 11.0), (100.0, 100.0))
    assert odometry.state.x == pytest.approx(2 * K)
    assert odometry.state.pose_covariance[0, 0] == pytest.approx(1e-6, rel=1e-4)


def test_slipping_odometry_succeeds_moving_by_the_fused_velocity_alone():
    odometry = RollerOdometry(RollerKinematics(0.025, math.pi / 4), 500.0, QUIET)
    odometry.update(0, (0.0, 0.0))
    # Rollers held, the platform sliding at 0.3 m/s left: 0.3 × 0.05 s = 0.015 m.
    for k in range(1, 6):
        odometry.update(k * 10 * MS, (0.0, 0.0), (0.0, 0.0),
                        fused=FusedMotion((0.0, 0.3), 1e-4))
    state = odometry.state
    assert state.y == pytest.approx(0.015)
    assert state.distance == pytest.approx(0.015)
    assert state.vy == pytest.approx(0.3)
