"""Hostile input to the odometry and the feedforward, without ROS.

Stamps from the future, a clock that jumps, and values no robot produces (issue 26, items 4
and 6).

R = 25 mm, α = π/4: Δφ = (1, 1) rad moves K·2 = 0.0353553 m ahead, K = (√2/2) R.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.odometry import RollerOdometry
from omniball_dynamics.odometry_types import OdometryNoise
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_dynamics.sample_checks import (FUTURE_STAMP_TOLERANCE_NS, MAX_POSITION,
                                             MAX_VARIANCE, MAX_YAW_RATE,
                                             STAMP_REANCHOR_TIMEOUT_NS, InvalidPose,
                                             SampleRejection, StampGate)
from omniball_kinematics.roller_kinematics import RollerKinematics

KINEMATICS = RollerKinematics(0.025, math.pi / 4)
MS = 1_000_000
S = 1_000_000_000
NOW = 5_000 * S      # the reader's clock at the start of each test [ns]
Reason = SampleRejection


def odometry() -> RollerOdometry:
    return RollerOdometry(KINEMATICS, 500.0, OdometryNoise())


# -- the stamp gate ------------------------------------------------------------------------
def test_gate_fails_a_stamp_ahead_of_the_clock_beyond_the_tolerance():
    gate = StampGate()
    assert gate.check(NOW + FUTURE_STAMP_TOLERANCE_NS + 1, NOW) is Reason.FUTURE_STAMP
    assert gate.last_ns is None          # nothing taken
    assert gate.check(NOW + FUTURE_STAMP_TOLERANCE_NS, NOW) is None
    # Offline (no clock) only the order counts.
    assert gate.check(NOW + 3600 * S, None) is None


def test_gate_succeeds_taking_a_stream_again_after_the_timeout_only():
    gate = StampGate()
    gate.take(NOW)
    # The clock jumped back 10 s: every sample is older than the last one taken.
    for k in range(10):
        t = k * 100 * MS                 # 0 … 0.9 s of refusals: under the 1 s timeout
        assert gate.check(NOW - 10 * S + t, NOW - 10 * S + t) is Reason.OUT_OF_ORDER
    assert gate.check(NOW - 9 * S, NOW - 9 * S) is Reason.REANCHORED   # refused for 1 s
    assert gate.last_ns == NOW - 9 * S and gate.lead_ns == 0
    assert gate.check(NOW - 9 * S + 10 * MS, NOW - 9 * S + 10 * MS) is None


def test_gate_fails_to_reanchor_when_samples_are_taken_in_between():
    # Forged stamps interleaved with a real stream: the real samples are taken, so the
    # forged ones never add up to a refused stream, however long it lasts.
    gate = StampGate()
    for k in range(300):                  # 3 s at 100 Hz
        now = NOW + k * 10 * MS
        assert gate.check(now + 3600 * S, now) is Reason.FUTURE_STAMP
        assert gate.check(now, now) is None
        gate.take(now)


def test_gate_succeeds_following_a_sender_an_hour_ahead_after_the_timeout():
    gate = StampGate()
    assert gate.check(NOW + 3600 * S, NOW) is Reason.FUTURE_STAMP
    assert gate.check(NOW + 3600 * S + S - 1, NOW + S - 1) is Reason.FUTURE_STAMP
    assert gate.check(NOW + 3601 * S, NOW + S) is Reason.REANCHORED
    assert gate.lead_ns == 3600 * S
    # From then on its lead is accepted: the next sample, 10 ms later on both clocks, too.
    assert gate.check(NOW + 3601 * S + 10 * MS, NOW + S + 10 * MS) is None


def test_gate_fails_to_reanchor_on_duplicates():
    gate = StampGate()
    gate.take(NOW)
    for k in range(300):
        assert gate.check(NOW, NOW + k * 10 * MS) is Reason.DUPLICATE


# -- odometry: item 4 ----------------------------------------------------------------------
def test_odometry_fails_a_joint_sample_an_hour_ahead_and_keeps_integrating():
    # The attack: 3.16 m driven, then a 1e5 rad jump stamped now + 3600 s. Refused;
    # the next real sample integrates from the last real one.
    odom = odometry()
    assert odom.update(NOW, (0.0, 0.0), now_ns=NOW) is None
    assert odom.update(NOW + 10 * MS, (1.0, 1.0), now_ns=NOW + 10 * MS) is None
    assert odom.update(NOW + 3600 * S, (1e5, 1e5), now_ns=NOW + 15 * MS) is \
        Reason.FUTURE_STAMP
    assert odom.state.x == pytest.approx(0.0353553, abs=1e-7)
    assert odom.update(NOW + 20 * MS, (2.0, 2.0), now_ns=NOW + 20 * MS) is None
    # Δφ = (2, 2) in all: x = K·4 = 0.0707107 m, stamped by the real sample.
    assert odom.state.x == pytest.approx(0.0707107, abs=1e-7)
    assert odom.state.stamp_ns == NOW + 20 * MS


def test_odometry_succeeds_after_a_reset_that_forgets_a_stamp_from_the_future():
    # Offline (no clock) a sample an hour ahead is taken, and every real one is then out of
    # order; a reset forgets it.
    odom = odometry()
    odom.update(NOW, (0.0, 0.0))
    assert odom.update(NOW + 3600 * S, (1.0, 1.0)) is None
    assert odom.update(NOW + 10 * MS, (2.0, 2.0)) is Reason.OUT_OF_ORDER
    odom.reset()
    assert odom.update(NOW + 20 * MS, (2.0, 2.0)) is None      # the new anchor
    assert odom.update(NOW + 30 * MS, (3.0, 3.0)) is None
    assert odom.state.x == pytest.approx(0.0353553, abs=1e-7)   # Δφ = (1, 1)


def test_odometry_succeeds_reanchoring_after_its_stream_was_refused_for_the_timeout():
    # The node's clock and the sender's jump back 10 s together (a restarted simulation):
    # 1 s of refusals at 100 Hz, then the stream is taken again without moving.
    odom = odometry()
    odom.update(NOW, (0.0, 0.0), now_ns=NOW)
    odom.update(NOW + 10 * MS, (1.0, 1.0), now_ns=NOW + 10 * MS)
    back = NOW - 10 * S
    reasons = [odom.update(back + k * 10 * MS, (1.0 + 0.01 * k, 1.0 + 0.01 * k),
                           now_ns=back + k * 10 * MS) for k in range(101)]
    assert set(reasons[:100]) == {Reason.OUT_OF_ORDER}
    assert reasons[100] is Reason.REANCHORED                  # refused for 1 s: taken again
    assert odom.state.x == pytest.approx(0.0353553, abs=1e-7)  # not moved by the gap
    # Moving on from the anchor (2, 2): Δφ = (1, 1) more, x = 0.0707107 m.
    t = back + 1010 * MS
    assert odom.update(t, (3.0, 3.0), now_ns=t) is None
    assert odom.state.x == pytest.approx(0.0707107, abs=1e-7)
    assert STAMP_REANCHOR_TIMEOUT_NS == S


def test_imu_fails_a_sample_from_the_future_and_a_reset_forgets_its_stamp():
    odom = odometry()
    assert odom.update_imu(NOW, None, None, 0.2, None, now_ns=NOW) is None
    assert odom.update_imu(NOW + 3600 * S, None, None, 0.2, None, now_ns=NOW) is \
        Reason.FUTURE_STAMP
    # Rate 0.2 rad/s for 1 s (trapezoid): θ = 0.2 rad.
    assert odom.update_imu(NOW + S, None, None, 0.2, None, now_ns=NOW + S) is None
    assert odom.state.theta == pytest.approx(0.2)
    # Offline an IMU sample an hour ahead is taken; a reset forgets it, and the rate is
    # not integrated across the reset.
    assert odom.update_imu(NOW + 3600 * S, None, None, 0.2, None) is None
    odom.reset()
    assert odom.update_imu(NOW + 2 * S, None, None, 0.2, None, now_ns=NOW + 2 * S) is None
    assert odom.state.theta == 0.0
    assert odom.update_imu(NOW + 3 * S, None, None, 0.2, None, now_ns=NOW + 3 * S) is None
    assert odom.state.theta == pytest.approx(0.2)


# -- odometry: item 6 ----------------------------------------------------------------------
@pytest.mark.parametrize('yaw, yaw_variance, rate, rate_variance, reason', [
    (None, None, 1e300, None, Reason.IMPOSSIBLE_YAW_RATE),
    (None, None, -MAX_YAW_RATE * 1.001, None, Reason.IMPOSSIBLE_YAW_RATE),
    (None, None, 0.1, 1e7, Reason.IMPOSSIBLE_VARIANCE),
    (0.3, 1e308, None, None, Reason.IMPOSSIBLE_VARIANCE),
])
def test_imu_fails_values_no_gyro_gives(yaw, yaw_variance, rate, rate_variance, reason):
    odom = odometry()
    odom.update_imu(NOW, None, None, 0.0, None, now_ns=NOW)
    assert odom.update_imu(NOW + 10 * MS, yaw, yaw_variance, rate, rate_variance,
                           now_ns=NOW + 10 * MS) is reason
    assert odom.state.theta == 0.0
    assert np.all(np.isfinite(odom.state.pose_covariance))


def test_imu_succeeds_at_the_full_scale_of_a_gyro():
    # 2000 °/s = 34.906585 rad/s for 10 ms after a rate of 0 (trapezoid): θ = 0.174533 rad.
    odom = odometry()
    odom.update_imu(NOW, None, None, 0.0, None, now_ns=NOW)
    assert odom.update_imu(NOW + 10 * MS, None, None, MAX_YAW_RATE, None,
                           now_ns=NOW + 10 * MS) is None
    assert odom.state.theta == pytest.approx(0.174533, abs=1e-6)


@pytest.mark.parametrize('x, covariance, reason, words', [
    (1e300, None, 'impossible_position', 'further than'),
    (MAX_POSITION * 1.001, None, 'impossible_position', 'further than'),
    (math.inf, None, 'non_finite', 'not finite'),
    (0.0, np.diag([1e308, 1.0, 1.0]), 'impossible_variance', 'above'),
    (0.0, np.diag([MAX_VARIANCE * 1.001, 1.0, 1.0]), 'impossible_variance', 'above'),
    (0.0, np.diag([-0.01, 0.01, 0.01]), 'not_positive_semidefinite',
     'not positive semi-definite'),
    # Every variance positive, but a correlation of 2: not a covariance.
    (0.0, np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
     'not_positive_semidefinite', 'not positive semi-definite'),
    (0.0, np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), 'not_symmetric',
     'not symmetric'),
    (0.0, np.eye(2), 'bad_shape', '3×3'),
])
def test_set_pose_fails_what_no_robot_has(x, covariance, reason, words):
    odom = odometry()
    odom.set_pose(1.0, 2.0, 0.5)
    with pytest.raises(InvalidPose, match=words) as refused:
        odom.set_pose(x, 0.0, 0.0, covariance)
    assert refused.value.reason == reason
    state = odom.state
    assert (state.x, state.y, state.theta) == (1.0, 2.0, 0.5)


def test_set_pose_succeeds_with_a_correlated_covariance():
    # Negative entries are fine when the matrix is positive semi-definite: correlation −0.5.
    covariance = np.array([[0.04, -0.02, 0.0], [-0.02, 0.04, 0.0], [0.0, 0.0, 0.01]])
    odom = odometry()
    odom.set_pose(MAX_POSITION, -MAX_POSITION, 0.0, covariance)
    assert odom.state.pose_covariance == pytest.approx(covariance)
    assert (odom.state.x, odom.state.y) == (MAX_POSITION, -MAX_POSITION)


# -- feedforward ---------------------------------------------------------------------------
def test_feedforward_fails_a_setpoint_from_the_future_and_reanchors_a_refused_stream():
    model = PlatformModel(KINEMATICS, PlatformParameters())
    ff = SetpointFeedforward(model, time_constant=0.0)
    assert not isinstance(ff.update(NOW, (0.0, 0.0), 0.0, now_ns=NOW), Reason)
    assert ff.update(NOW + 3600 * S, (1.0, 1.0), 0.0, now_ns=NOW) is Reason.FUTURE_STAMP
    # (0, 0) → (5, 5) in 100 ms: ẇ = 50 rad/s², from the last setpoint taken.
    result = ff.update(NOW + 100 * MS, (5.0, 5.0), 0.0, now_ns=NOW + 100 * MS)
    assert result.roller_accelerations == pytest.approx([50.0, 50.0])
    # The sender's clock now runs an hour ahead for good: refused for 1 s, then taken as
    # steady (no derivative across the jump), then followed.
    t = NOW + 200 * MS
    assert ff.update(t + 3600 * S, (5.0, 5.0), 0.0, now_ns=t) is Reason.FUTURE_STAMP
    assert ff.update(t + 3601 * S, (5.0, 5.0), 0.0, now_ns=t + S) is Reason.REANCHORED
    result = ff.update(t + 3601 * S + 100 * MS, (6.0, 6.0), 0.0, now_ns=t + S + 100 * MS)
    assert result.roller_accelerations == pytest.approx([10.0, 10.0])   # 1 rad/s in 0.1 s
