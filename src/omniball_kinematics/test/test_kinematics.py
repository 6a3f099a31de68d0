"""omniball_kinematics library, without ROS: Jacobian, frames, limiter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniball_kinematics.command_limiter import (CommandLimiter, CommandLimits, RejectReason,
                                                 check_command, stop_time_refusals)
from omniball_kinematics.roller_kinematics import (KinematicsError, RollerKinematics,
                                                   jacobian_determinant, roller_jacobian,
                                                   rotation)
from omniball_kinematics.sheth_uicker_frames import (PlatformGeometry, caster_frame,
                                                     caster_to_contact, chain_closure_error,
                                                     contact_frame, printed_caster_to_contact)

R = 0.025
QUARTER = math.pi / 4


def test_inverse_succeeds_on_hand_computed_example():
    # w1 = (vx - vy)/(√2 R) = 0.3/(1.41421·0.025) = 8.48528; w2 = 0.7/0.0353553 = 19.79899
    kinematics = RollerKinematics(R, QUARTER)
    w = kinematics.roller_speeds(np.array([0.5, 0.2]))
    assert w == pytest.approx([8.48528, 19.79899], abs=1e-5)
    assert kinematics.roller_speeds_scalar(0.5, 0.2) == pytest.approx((8.48528, 19.79899),
                                                                      abs=1e-5)


def test_forward_succeeds_on_eq12_entries():
    # Eq. 12 at α = π/4: vx = (√2/2) R (w1 + w2), vy = (√2/2) R (w2 - w1).
    # w = (10, 30): vx = 0.70711·0.025·40 = 0.70711, vy = 0.70711·0.025·20 = 0.35355
    kinematics = RollerKinematics(R, QUARTER)
    assert kinematics.body_velocity([10.0, 30.0]) == pytest.approx([0.70711, 0.35355], abs=1e-5)
    assert kinematics.body_velocity_scalar(10.0, 30.0) == pytest.approx((0.70711, 0.35355),
                                                                        abs=1e-5)


def test_forward_succeeds_where_printed_eq10_would_be_singular():
    # Eq. 10 as printed gives vy = R sin α (w1 + w2): equal roller speeds would move sideways.
    # Corrected: w1 = w2 is straight ahead (vy = 0), w1 = -w2 is pure sideways (vx = 0).
    kinematics = RollerKinematics(R, QUARTER)
    vx, vy = kinematics.body_velocity([4.0, 4.0])
    assert vy == pytest.approx(0.0, abs=1e-15) and vx > 0
    vx, vy = kinematics.body_velocity([-4.0, 4.0])
    assert vx == pytest.approx(0.0, abs=1e-15) and vy > 0


def test_forward_after_inverse_succeeds_as_identity_on_random_batches():
    rng = np.random.default_rng(7)
    for alpha in (0.3, QUARTER, 1.2):
        kinematics = RollerKinematics(0.04, alpha)
        v = rng.uniform(-3.0, 3.0, size=(10_000, 2))
        assert np.allclose(kinematics.body_velocity(kinematics.roller_speeds(v)), v,
                           atol=1e-12)
        w = rng.uniform(-100.0, 100.0, size=(10_000, 2))
        assert np.allclose(kinematics.roller_speeds(kinematics.body_velocity(w)), w,
                           atol=1e-9)


def test_determinant_succeeds_on_hand_values():
    # α = π/6, R = 0.03: J = 0.03 [[0.86603, 0.86603], [-0.5, 0.5]],
    # det = 0.0009 (0.43301 + 0.43301) = 7.7942e-4 = R² sin(π/3)
    assert jacobian_determinant(0.03, math.pi / 6) == pytest.approx(7.7942e-4, rel=1e-4)
    assert np.linalg.det(roller_jacobian(0.03, math.pi / 6)) == pytest.approx(7.7942e-4,
                                                                              rel=1e-4)
    # Eq. 16: det J = R² at π/4.
    assert jacobian_determinant(R, QUARTER) == pytest.approx(R ** 2)


def test_extended_jacobian_succeeds_passing_yaw_through():
    kinematics = RollerKinematics(R, QUARTER)
    extended = kinematics.extended_jacobian()
    twist = extended @ np.array([10.0, 30.0, 0.4])
    assert twist == pytest.approx([0.70711, 0.35355, 0.4], abs=1e-5)
    assert kinematics.extended_inverse_jacobian() @ twist == pytest.approx([10.0, 30.0, 0.4])


@pytest.mark.parametrize('radius, angle', [(0.0, QUARTER), (-0.01, QUARTER), (math.nan, QUARTER),
                                           (R, 0.0), (R, math.pi / 2), (R, math.inf)])
def test_geometry_fails_when_singular_or_not_finite(radius, angle):
    with pytest.raises(KinematicsError):
        RollerKinematics(radius, angle)


def test_rotation_succeeds_mapping_body_to_odom():
    # Heading +90°: body x (forward) points along odom +y (REP 103, counter-clockwise yaw).
    assert rotation(math.pi / 2) @ np.array([1.0, 0.0]) == pytest.approx([0.0, 1.0])


# -- Sheth–Uicker frames -------------------------------------------------------------------

GEOMETRY = PlatformGeometry(m_a=0.30, m_b=0.225, l_a=-0.10, l_b=-0.08)


@pytest.mark.parametrize('caster', [1, 2, 3, 4])
def test_chain_succeeds_closing_on_contact_point(caster):
    closed = caster_frame(GEOMETRY, caster) @ caster_to_contact(GEOMETRY, caster)
    assert np.allclose(closed, contact_frame(GEOMETRY), atol=1e-12)
    assert chain_closure_error(GEOMETRY, caster) < 1e-12


def test_caster_to_contact_succeeds_on_hand_computed_l1():
    # ᴸ¹T_O = Rz(-π/4) applied to O - L1 = (-0.3, -0.225, -0.02):
    # x = 0.70711(-0.3) + 0.70711(-0.225) = -0.37123; y = -0.70711(-0.3) + 0.70711(-0.225)
    # = 0.05303; z = l_a - l_b = -0.02; rotation block [[c, s], [-s, c]] as Eq. 5 prints.
    transform = caster_to_contact(GEOMETRY, 1)
    assert transform[:3, 3] == pytest.approx([-0.37123, 0.05303, -0.02], abs=1e-5)
    h = math.sqrt(2) / 2
    assert transform[:2, :2] == pytest.approx(np.array([[h, h], [-h, h]]))


def test_printed_eq7_fails_being_a_rotation():
    assert np.linalg.det(printed_caster_to_contact(GEOMETRY, 3)[:3, :3]) == pytest.approx(-1.0)
    for caster in (1, 2, 4):
        assert np.linalg.det(printed_caster_to_contact(GEOMETRY, caster)[:3, :3]) == \
            pytest.approx(1.0)


def test_printed_eq5_to_8_fail_closing_the_chains():
    # Through L1: origin (0.3, 0.225) plus Rz(π/4)(0.3, -0.225) = (0.37123, -0.05303) lands
    # at (0.67123, 0.27803), 0.72654 m from O (the z offsets agree: l_b + l_a - l_b = l_a).
    assert chain_closure_error(GEOMETRY, 1, printed=True) == pytest.approx(0.72654, abs=1e-5)
    errors = [chain_closure_error(GEOMETRY, caster, printed=True) for caster in (2, 3, 4)]
    assert min(errors) > 0.1


# -- command limiter -------------------------------------------------------------------------

LIMITS = CommandLimits(max_linear_speed=3.0, max_linear_accel=2.0, max_roller_speed=150.0)


def fresh_limiter(limits: CommandLimits = LIMITS) -> CommandLimiter:
    return CommandLimiter(RollerKinematics(R, QUARTER), limits)


def test_limiter_succeeds_scaling_speed_keeping_direction():
    limiter = fresh_limiter()
    # (6, 8) is 10 m/s along (0.6, 0.8); limited to 3 m/s: (1.8, 2.4). Rollers then are
    # w1 = (1.8 - 2.4)/(√2 R) = -16.97, w2 = 4.2/0.0353553 = 118.79 < 150: speed bound only.
    out = limiter.step(6.0, 8.0, dt=10.0)
    assert (out.vx, out.vy) == pytest.approx((1.8, 2.4))
    assert out.speed_limited and not out.roller_limited


def test_limiter_succeeds_scaling_rollers_keeping_direction():
    limiter = fresh_limiter(CommandLimits(3.0, 2.0, max_roller_speed=50.0))
    # Along the diagonal (1, 1)/√2 at 2 m/s: w2 = 2/R = 80 rad/s > 50, w1 = 0.
    # Scale 50/80: v = 1.25 m/s along the diagonal = (0.88388, 0.88388).
    out = limiter.step(2 / math.sqrt(2), 2 / math.sqrt(2), dt=10.0)
    assert (out.vx, out.vy) == pytest.approx((0.88388, 0.88388), abs=1e-5)
    assert (out.w1, out.w2) == pytest.approx((0.0, 50.0), abs=1e-9)
    assert out.roller_limited


def test_limiter_succeeds_bounding_acceleration_along_the_change():
    limiter = fresh_limiter()
    # From rest towards (1, 0) at 2 m/s² for 0.1 s: 0.2 m/s along x.
    out = limiter.step(1.0, 0.0, dt=0.1)
    assert (out.vx, out.vy) == pytest.approx((0.2, 0.0)) and out.accel_limited
    # Then towards (0.2, 1.0): the change (0, 1.0) limited to (0, 0.2).
    out = limiter.step(0.2, 1.0, dt=0.1)
    assert (out.vx, out.vy) == pytest.approx((0.2, 0.2))


def test_limiter_succeeds_within_bounds_on_random_commands():
    rng = np.random.default_rng(3)
    limiter = fresh_limiter(CommandLimits(2.0, 1.5, 70.0))
    previous = np.zeros(2)
    for target in rng.uniform(-8, 8, size=(2000, 2)):
        dt = float(rng.uniform(0.0, 0.05))
        out = limiter.step(float(target[0]), float(target[1]), dt)
        v = np.array([out.vx, out.vy])
        assert np.hypot(*v) <= 2.0 + 1e-9
        assert max(abs(out.w1), abs(out.w2)) <= 70.0 + 1e-9
        assert np.hypot(*(v - previous)) <= 1.5 * dt + 1e-9
        previous = v


def test_limiter_succeeds_applying_a_lowered_limit_at_once():
    limiter = fresh_limiter()
    limiter.step(2.0, 0.0, dt=10.0)
    limiter.set_limits(RollerKinematics(R, QUARTER), CommandLimits(1.0, 2.0, 150.0))
    out = limiter.step(2.0, 0.0, dt=0.0)
    assert out.vx == pytest.approx(1.0)


@pytest.mark.parametrize('twist, reason', [
    ((math.nan, 0.0, 0.0), RejectReason.NON_FINITE),
    ((0.0, math.inf, 0.0), RejectReason.NON_FINITE),
    ((0.0, 0.0, -math.inf), RejectReason.NON_FINITE),
    ((31.0, 0.0, 0.0), RejectReason.ABSURD),       # > 10 × 3 m/s
    ((1e300, 1e300, 0.0), RejectReason.ABSURD),
])
def test_check_command_fails_on_bad_input(twist, reason):
    assert check_command(*twist, LIMITS) is reason


def test_check_command_succeeds_on_fast_but_plausible_input():
    # 5 m/s exceeds the 3 m/s limit but is a real request: scaled, not refused.
    assert check_command(5.0, 0.0, 0.0, LIMITS) is None


def test_check_command_fails_on_an_absurd_yaw_rate_only_for_a_yaw_axis():
    # 11 rad/s > 10 × max_yaw_rate 1 rad/s: absurd when it drives a yaw axis; without one
    # angular.z is only reported, so the linear part of the command is still good.
    assert check_command(0.0, 0.0, 11.0, LIMITS, yaw_axis=True) is RejectReason.ABSURD
    assert check_command(0.0, 0.0, 9.0, LIMITS, yaw_axis=True) is None
    assert check_command(0.0, 0.0, 11.0, LIMITS) is None


def test_limiter_succeeds_bounding_the_yaw_rate_and_its_change():
    limiter = fresh_limiter(CommandLimits(3.0, 2.0, 150.0, max_yaw_rate=1.0, max_yaw_accel=2.0))
    # From rest towards 5 rad/s for 0.1 s at 2 rad/s²: 0.2 rad/s, the goal cut to 1 rad/s.
    out = limiter.step(0.0, 0.0, 0.1, target_wz=5.0)
    assert out.wz == pytest.approx(0.2) and out.yaw_limited and out.saturated
    out = limiter.step(0.0, 0.0, 10.0, target_wz=5.0)
    assert out.wz == pytest.approx(1.0)
    # The linear part does not move the yaw axis, nor the yaw rate the rollers.
    assert (out.w1, out.w2) == (0.0, 0.0)
    # A stop decelerates at 2 rad/s² too: 1 → 0.8 rad/s in 0.1 s.
    assert limiter.step(0.0, 0.0, 0.1).wz == pytest.approx(0.8)
    limiter.reset_yaw()
    assert limiter.step(0.0, 0.0, 0.0).wz == 0.0


def test_stop_time_rule_fails_naming_both_limits_of_a_slow_stop():
    values = {'max_linear_speed': 3.0, 'max_linear_accel': 0.5, 'max_yaw_rate': 1.0,
              'max_yaw_accel': 0.2}
    # 3 / 0.5 = 6 s > 5 s; 1 / 0.2 = 5 s is at the bound: allowed.
    refusals = stop_time_refusals(values)
    assert [refusal.names for refusal in refusals] == [('max_linear_speed', 'max_linear_accel')]
    assert 'would take 6 s, more than 5.0 s' in refusals[0].reason
    assert stop_time_refusals(values | {'max_linear_accel': 0.6}) == []
