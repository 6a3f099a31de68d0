"""The simulated IMU against values derived by hand.

Gravity on a slope, the lever arm's centripetal and tangential terms, the mount's yaw, and the
noise its densities give.

g = 9.80665 m/s²; sin 10° = 0.1736482, cos 10° = 0.9848078.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniball_dynamics.imu_frame import ImuMounting, base_specific_force
from omniball_sim.physics.imu_sensor import DEFAULT_ERRORS, ImuErrors, ImuModel

G = 9.80665
TEN_DEGREES = math.radians(10.0)
EXACT = ImuErrors()
AT_ORIGIN = ImuMounting(0.0, 0.0, 0.0, 0.0)


def test_reading_succeeds_showing_gravity_along_the_uphill_axis_at_rest_on_a_slope():
    imu = ImuModel(AT_ORIGIN, EXACT)
    reading = imu.measure(0.0, (0.0, 0.0), 0.0, heading=0.0, slope_angle=TEN_DEGREES)
    # Facing uphill: f = (g sin β, 0, g cos β) = (1.702907, 0, 9.657665).
    assert reading.specific_force == pytest.approx((1.702907, 0.0, 9.657665), abs=1e-6)
    assert reading.angular_velocity == (0.0, 0.0, 0.0)


def test_reading_succeeds_turning_the_uphill_axis_with_the_heading():
    imu = ImuModel(AT_ORIGIN, EXACT)
    # Heading +90° on a slope rising towards odom's x: uphill is the body's −y.
    reading = imu.measure(0.0, (0.0, 0.0), 0.0, heading=math.pi / 2, slope_angle=TEN_DEGREES)
    assert reading.specific_force == pytest.approx((0.0, -1.702907, 9.657665), abs=1e-6)


def test_reading_succeeds_giving_minus_omega_squared_r_at_a_lever_arm():
    imu = ImuModel(ImuMounting(0.2, 0.0, 0.0, 0.0), EXACT)
    imu.measure(0.0, (0.0, 0.0), 2.0, heading=0.0)
    reading = imu.measure(0.005, (0.0, 0.0), 2.0, heading=0.0)
    # Centripetal: −ω² r = −4 × 0.2 = −0.8 m/s² along x, towards the axis.
    assert reading.specific_force == pytest.approx((-0.8, 0.0, G), abs=1e-9)
    assert reading.angular_velocity == pytest.approx((0.0, 0.0, 2.0))


def test_reading_succeeds_adding_the_tangential_term_of_a_yaw_acceleration():
    imu = ImuModel(ImuMounting(0.2, 0.0, 0.0, 0.0), EXACT)
    imu.measure(0.0, (0.0, 0.0), 0.0, heading=0.0)
    reading = imu.measure(0.1, (0.0, 0.0), 1.0, heading=0.0)
    # ω̇ = 1 / 0.1 = 10 rad/s²: tangential ω̇ r = 2.0 m/s² along y; centripetal at the
    # sample's ω = 1 rad/s: −1 × 0.2 = −0.2 m/s² along x.
    assert reading.specific_force == pytest.approx((-0.2, 2.0, G), abs=1e-9)


def test_reading_succeeds_averaging_the_acceleration_over_the_sample_period():
    imu = ImuModel(AT_ORIGIN, EXACT)
    imu.measure(0.0, (0.0, 0.0), 0.0, heading=0.0)
    reading = imu.measure(0.05, (0.1, -0.05), 0.0, heading=0.0)
    # Δv / Δt = (0.1, −0.05) / 0.05 = (2, −1) m/s².
    assert reading.specific_force == pytest.approx((2.0, -1.0, G), abs=1e-9)


def test_reading_succeeds_in_the_axes_of_a_turned_mount():
    imu = ImuModel(ImuMounting(0.0, 0.0, 0.0, math.pi / 2), EXACT)
    reading = imu.measure(0.0, (0.0, 0.0), 0.0, heading=0.0, slope_angle=TEN_DEGREES)
    # imu_link's x is base_link's y and its y is base_link's −x: a force along the body's
    # +x reads on the IMU's −y.
    assert reading.specific_force == pytest.approx((0.0, -1.702907, 9.657665), abs=1e-6)


def test_base_specific_force_succeeds_undoing_mount_and_lever_arm():
    mounting = ImuMounting(0.2, -0.1, 0.05, 0.7)
    imu = ImuModel(mounting, EXACT)
    imu.measure(0.0, (0.3, 0.1), 0.5, heading=0.0)
    reading = imu.measure(0.01, (0.32, 0.09), 0.6, heading=0.0)
    back = base_specific_force(reading.specific_force[:2], 0.6, (0.6 - 0.5) / 0.01, mounting)
    # At the origin: Δv/Δt + ω̄ ẑ × v̄ with ω̄ = 0.55, v̄ = (0.31, 0.095):
    # (2 − 0.55 × 0.095, −1 + 0.55 × 0.31) = (1.94775, −0.8295).
    assert back == pytest.approx((1.94775, -0.8295), abs=1e-9)


def test_noise_succeeds_matching_the_density_and_the_reported_variance():
    imu = ImuModel(AT_ORIGIN, DEFAULT_ERRORS, rate=200.0, seed=7)
    readings = [imu.measure(k / 200.0, (0.0, 0.0), 0.0, heading=0.0) for k in range(4000)]
    force = np.array([r.specific_force for r in readings])
    rate = np.array([r.angular_velocity for r in readings])
    # σ = N √f_s: 70 µg/√Hz × g × √200 = 9.7082e-3 m/s²; 0.0028 °/s/√Hz × √200 =
    # 6.9111e-4 rad/s. 4000 samples give the standard deviation within ±3 % (3σ of its
    # estimate, 1/√(2n) = 1.1 %); the bias walk adds 1e-3 × √20 s = 4.5e-3 at most at 1σ to
    # the accelerometer's spread, so it is left out by differencing successive samples.
    assert np.std(np.diff(force[:, 0])) / math.sqrt(2) == pytest.approx(9.7082e-3, rel=0.03)
    assert np.std(np.diff(rate[:, 2])) / math.sqrt(2) == pytest.approx(6.9111e-4, rel=0.03)
    assert readings[0].accel_variance == pytest.approx(9.7082e-3 ** 2, rel=1e-4)
    assert readings[0].gyro_variance == pytest.approx(6.9111e-4 ** 2, rel=1e-4)
    # Biases start within their bounds: ±20 mg = ±0.196133 m/s², ±0.5 °/s.
    assert np.all(np.abs(imu.accel_bias) < 0.196133 + 0.05)
    assert abs(np.mean(force[:, 2]) - G) < 0.196133 + 0.05


def test_seed_succeeds_repeating_a_run_exactly():
    first = ImuModel(seed=3)
    second = ImuModel(seed=3)
    for k in range(10):
        assert first.measure(k * 0.005, (0.1 * k, 0.0), 0.0, 0.0) == \
            second.measure(k * 0.005, (0.1 * k, 0.0), 0.0, 0.0)
    assert ImuModel(seed=4).measure(0.0, (0.0, 0.0), 0.0, 0.0) != \
        ImuModel(seed=3).measure(0.0, (0.0, 0.0), 0.0, 0.0)


def test_bias_random_walk_succeeds_spreading_as_the_square_root_of_time():
    errors = ImuErrors(accel_bias_random_walk=0.01)
    finals = []
    for seed in range(400):
        imu = ImuModel(AT_ORIGIN, errors, seed=seed)
        for k in range(101):
            imu.measure(k * 0.01, (0.0, 0.0), 0.0, 0.0)
        finals.append(imu.accel_bias[0])
    # After 1 s: σ = 0.01 × √1 = 0.01 m/s²; 400 runs estimate it within ±11 % (3σ: 3/√800).
    assert np.std(finals) == pytest.approx(0.01, rel=0.11)
