"""Drive-train friction in the model (DESIGN §3a): τ_f = b w + c σ(w), σ(w) = tanh(w / w_s).

Hand numbers use the paper's values as in test_dynamics_model.py (R = 25 mm, M = 11 kg,
M g = 107.87315 N, H = 0.0207639 I₂ at α = π/4) with b = 0.002 N·m·s/rad, c = 0.05 N·m and
the smoothing speed w_s = 0.5 rad/s; σ is computed here with math.tanh, not the model's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.platform_model import (COULOMB_SMOOTHING_SPEED, PlatformModel,
                                              PlatformParameters, reason_invalid, smooth_sign)
from omniball_dynamics.slope_torque import slope_torque_curve
from omniball_kinematics.roller_kinematics import RollerKinematics

R = 0.025
KINEMATICS = RollerKinematics(R, math.pi / 4)
B = 0.002
C = 0.05
W_S = 0.5


def model(kinematics: RollerKinematics = KINEMATICS, **overrides) -> PlatformModel:
    values = {'roller_viscous_friction': B, 'roller_coulomb_friction': C, **overrides}
    return PlatformModel(kinematics, PlatformParameters(**values))


def sigma(w: float) -> float:
    return math.tanh(w / W_S)


def test_smooth_sign_succeeds_odd_bounded_and_turning_at_the_smoothing_speed():
    assert COULOMB_SMOOTHING_SPEED == W_S   # the documented choice the hand values use
    w = np.array([-100.0, -0.5, -0.01, 0.0, 0.01, 0.5, 100.0])
    s = smooth_sign(w)
    assert s == pytest.approx(-s[::-1])                       # odd
    assert s[3] == 0.0                                        # no torque at rest
    assert s[5] == pytest.approx(0.7615942, abs=1e-7)         # tanh(1)
    assert s[6] == 1.0 and s[0] == -1.0                       # tanh(200) rounds to 1
    assert np.all(s * w >= 0.0)                               # never feeds energy in


def test_defaults_succeed_leaving_the_paper_model_without_friction():
    p = PlatformParameters()
    assert p.roller_viscous_friction == 0.0 and p.roller_coulomb_friction == 0.0
    m = PlatformModel(KINEMATICS, p)
    assert not m.has_friction
    assert m.friction_torque(np.array([10.0, -30.0])) == pytest.approx([0.0, 0.0])


@pytest.mark.parametrize('name', ['roller_viscous_friction', 'roller_coulomb_friction'])
@pytest.mark.parametrize('value', [-1e-3, math.nan])
def test_model_fails_on_friction_that_would_feed_energy_in(name, value):
    parameters = PlatformParameters(**{name: value})
    assert name in reason_invalid(parameters)
    with pytest.raises(ValueError):
        PlatformModel(KINEMATICS, parameters)


def test_inverse_dynamics_succeeds_adding_friction_at_constant_speed():
    # Flat, C_rr = 0, w1 = w2 = 10 rad/s, ẇ = 0: only the drive trains need torque,
    # τ = b w + c σ(w) = 0.002 · 10 + 0.05 · tanh(20) = 0.02 + 0.05 = 0.07 N·m per roller.
    m = model(rolling_resistance=0.0)
    expected = B * 10.0 + C * sigma(10.0)
    assert expected == pytest.approx(0.07, abs=1e-15)
    assert m.inverse_dynamics(np.array([10.0, 10.0]), np.zeros(2)) == \
        pytest.approx([0.07, 0.07], abs=1e-12)
    # Sideways (w1 = −w2) each roller's friction opposes its own motion: (0.07, −0.07).
    assert m.inverse_dynamics(np.array([10.0, -10.0]), np.zeros(2)) == \
        pytest.approx([0.07, -0.07], abs=1e-12)
    # Near rest the sign is smooth: w = 0.25 rad/s, σ = tanh(0.5) = 0.4621172,
    # τ = 0.0005 + 0.05 · 0.4621172 = 0.0236059 N·m.
    assert m.inverse_dynamics(np.array([0.25, 0.25]), np.zeros(2)) == \
        pytest.approx([0.0236059, 0.0236059], abs=1e-7)


def test_inverse_dynamics_succeeds_adding_friction_to_rolling_resistance_and_slope():
    # Flat, C_rr = 0.02: test_dynamics_model's 0.0381389 N·m of rolling resistance + 0.07.
    flat = model().inverse_dynamics(np.array([10.0, 10.0]), np.zeros(2))
    assert flat == pytest.approx([0.1081389, 0.1081389], abs=1e-7)
    # Climbing straight uphill (β = 0.1) at 10 rad/s: F_res = M g (sin β + C_rr cos β) x̂
    # = 107.87315 · (0.0998334 + 0.0199001) = 12.91604 N; Jᵀ gives R cos α · F =
    # 0.0176777 · 12.91604 = 0.228325 N·m, and the drive trains add 0.07: 0.298325 N·m.
    climb = model(slope_angle=0.1).inverse_dynamics(np.array([10.0, 10.0]), np.zeros(2))
    assert climb == pytest.approx([0.298325, 0.298325], abs=1e-6)
    # Holding still on that slope, σ(0) = 0: the model gives friction no holding force (the
    # feedforward does not lean on stiction it cannot know): the gravity term 0.190377 alone.
    hold = model(slope_angle=0.1, rolling_resistance=0.0).inverse_dynamics(
        np.zeros(2), np.zeros(2))
    assert hold == pytest.approx([0.190377, 0.190377], abs=1e-6)


def test_slope_torque_curve_succeeds_with_friction_when_climbing_at_a_speed():
    # 0.5 m/s straight up β = 0.1: w = 0.5 / (√2 R) = 14.1421 rad/s; the slope and rolling
    # part 0.228325 N·m (above) + b w + c σ(w) = 0.0282843 + 0.05 tanh(28.28) = 0.0782843:
    # 0.306609 N·m. Held at rest the curve is the frictionless one (σ(0) = 0).
    parameters = PlatformParameters(roller_viscous_friction=B, roller_coulomb_friction=C)
    moving = slope_torque_curve(np.array([0.1]), KINEMATICS, parameters, speed=0.5)
    assert moving.torque[0] == pytest.approx([0.306609, 0.306609], abs=1e-6)
    held = slope_torque_curve(np.array([0.1]), KINEMATICS, parameters)
    assert held.torque[0] == pytest.approx([0.190377, 0.190377], abs=1e-6)


def test_feedforward_succeeds_carrying_the_friction_torque():
    # Setpoints 10 ms apart: a steady 10 rad/s gives 0.07 N·m per roller (flat, C_rr = 0);
    # 9.5 → 10 rad/s is ẇ = 50 rad/s², τ = H ẇ + τ_f = 0.0207639 · 50 + 0.07 = 1.108194.
    ff = SetpointFeedforward(model(rolling_resistance=0.0), time_constant=0.0)
    ff.update(0, (10.0, 10.0), 0.0)
    steady = ff.update(10_000_000, (10.0, 10.0), 0.0)
    assert steady.torque == pytest.approx([0.07, 0.07], abs=1e-12)
    ff.reset()
    ff.update(0, (9.5, 9.5), 0.0)
    ramp = ff.update(10_000_000, (10.0, 10.0), 0.0)
    assert ramp.torque == pytest.approx([1.108194, 1.108194], abs=1e-6)
    # Friction stays inside the drive train: the floor force, and so the traction margin,
    # is the frictionless model's (here 0: flat, C_rr = 0, steady).
    assert steady.traction.floor_force == pytest.approx([0.0, 0.0], abs=1e-12)


def test_feedforward_succeeds_splitting_off_the_hold_torque_of_the_setpoint():
    # h(w) = τ at ẇ = 0 = Jᵀ F_res + b w + c σ(w). Straight ahead (w1 = w2 = w > 0) on the
    # flat, |v| = √2 R w is above the 1 mm/s where the rolling direction fades, so
    # F_res = C_rr M g x̂ and Jᵀ F_res = R cos α · 2.157463 = 0.0381389 N·m per roller
    # (test_dynamics_model.py), whatever w:
    #   h(0.25) = 0.0381389 + 0.0005 + 0.05 tanh(0.5) = 0.0381389 + 0.0005 + 0.0231059
    #           = 0.0617448 N·m,
    #   h(0.5)  = 0.0381389 + 0.001 + 0.05 tanh(1) = 0.0381389 + 0.001 + 0.0380797
    #           = 0.0772186 N·m,
    #   h(0.75) = 0.0381389 + 0.0015 + 0.05 tanh(1.5) = 0.0381389 + 0.0015 + 0.0452574
    #           = 0.0848963 N·m.
    def hold(w: float) -> float:
        return 0.0381389 + B * w + C * sigma(w)

    ff = SetpointFeedforward(model(), time_constant=0.0, ramp_period=0.01)
    # The first setpoint has no line before it: its torque is its hold.
    first = ff.update(0, (0.25, 0.25), 0.0)
    assert first.hold_torque == pytest.approx([hold(0.25)] * 2, abs=1e-7)
    assert first.hold_torque == pytest.approx([0.0617448, 0.0617448], abs=1e-7)
    assert first.torque == pytest.approx(first.hold_torque, abs=1e-12)
    # 0.25 → 0.75 rad/s, stamped 13 ms later: the line over T = 10 ms is ẇ = 50 rad/s²,
    # τ = H ẇ + h(0.5) = 0.0207639 · 50 + 0.0772186 = 1.038194 + 0.0772186 = 1.115413 N·m,
    # while the hold is at the setpoint's own speed, h(0.75) = 0.0848963 N·m, so
    # τ − h(w_k) = H Δw / T + h(mid) − h(w_k) = 1.038194 + 0.0772186 − 0.0848963 = 1.030517.
    second = ff.update(13_000_000, (0.75, 0.75), 0.0)
    assert second.hold_torque == pytest.approx([hold(0.75)] * 2, abs=1e-7)
    assert second.hold_torque == pytest.approx([0.0848963, 0.0848963], abs=1e-7)
    assert second.torque == pytest.approx([1.115413, 1.115413], abs=1e-6)
    assert second.torque - second.hold_torque == pytest.approx(
        [1.030517, 1.030517], abs=1e-6)
    # At rest on the flat nothing is to hold: b · 0 = 0, σ(0) = 0 and, v = 0, no rolling
    # resistance; the line down to it still needs torque.
    rest = ff.update(23_000_000, (0.0, 0.0), 0.0)
    assert list(rest.hold_torque) == [0.0, 0.0]
    assert np.all(rest.torque < 0.0)


def test_forward_after_inverse_dynamics_succeeds_as_identity_with_friction():
    rng = np.random.default_rng(21)
    for alpha in (0.4, math.pi / 4, 1.1):
        m = model(RollerKinematics(0.03, alpha), slope_angle=0.15, slope_direction=0.7)
        for _ in range(100):
            w = rng.uniform(-2, 2, 2) * rng.choice([1.0, 30.0])   # through and beyond w_s
            w_dot = rng.uniform(-100, 100, 2)
            heading = rng.uniform(-math.pi, math.pi)
            tau = m.inverse_dynamics(w, w_dot, heading)
            assert m.forward_dynamics(tau, w, heading) == pytest.approx(w_dot, abs=1e-9)


def rk4_step(derivative, state: np.ndarray, dt: float) -> np.ndarray:
    k1 = derivative(state)
    k2 = derivative(state + dt / 2 * k1)
    k3 = derivative(state + dt / 2 * k2)
    k4 = derivative(state + dt * k3)
    return state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_energy_succeeds_lost_exactly_to_the_drive_trains_without_torque():
    # τ = 0 and F_res = 0 (flat, C_rr = 0), friction on: dK/dt = −Σ (b w² + c σ(w) w).
    # α = 0.6 couples the rollers (H not diagonal): roller 1 drags roller 2 up through zero,
    # and the smooth sign is crossed. State (w1, w2, E) with Ė the dissipated power,
    # computed here from b, c and tanh; RK4, dt = 1 ms, 3 s. K must never rise, and
    # K(0) − K(T) must equal E(T) to 1e-9 relative (RK4's error at this step is ~1e-12).
    m = model(RollerKinematics(R, 0.6), rolling_resistance=0.0)
    assert m.inertia_matrix[0, 1] > 1e-3   # coupled

    def power(w: np.ndarray) -> float:
        return sum(B * x * x + C * sigma(x) * x for x in w)

    def derivative(s: np.ndarray) -> np.ndarray:
        return np.concatenate((m.forward_dynamics(np.zeros(2), s[:2]), [power(s[:2])]))

    state = np.array([30.0, -1.0, 0.0])
    start = m.kinetic_energy(state[:2])
    energies = [start]
    signs = {math.copysign(1.0, state[1])}
    for _ in range(3000):
        state = rk4_step(derivative, state, 1e-3)
        energies.append(m.kinetic_energy(state[:2]))
        signs.add(math.copysign(1.0, state[1]))
    assert signs == {1.0, -1.0}                      # roller 2 went through rest
    assert np.all(np.diff(energies) <= 0.0)          # friction only takes energy out
    lost = start - energies[-1]
    assert lost > 0.5 * start
    assert lost == pytest.approx(state[2], rel=1e-9)
