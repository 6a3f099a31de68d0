"""omniball_dynamics platform model and setpoint feedforward, without ROS (DESIGN §3).

Numbers in the comments are worked by hand from the paper's values: R = 25 mm, r = 75 mm,
M = 10.1 + 0.5 + 0.4 = 11 kg, I_M = I_W = 0.0125 kg·m², g = 9.80665 m/s², C_rr = 0.02,
μ_T = 0.8, λ = 0.5; so M g = 107.87315 N, M_eff = 11 + 0.0125/0.075² = 13.22222 kg.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.platform_model import (PLATFORM_PARAMETERS, PlatformModel,
                                              PlatformParameters, reason_invalid)
from omniball_dynamics.sample_checks import SampleRejection
from omniball_kinematics.roller_kinematics import RollerKinematics

R = 0.025
QUARTER = math.pi / 4
G = 9.80665
KINEMATICS = RollerKinematics(R, QUARTER)


def model(**overrides) -> PlatformModel:
    return PlatformModel(KINEMATICS, PlatformParameters(**overrides))


def test_parameters_succeed_matching_the_paper_and_table1():
    p = PlatformParameters()
    assert p.total_mass == pytest.approx(11.0)   # §5.2: 10.1 + 0.5 + 0.4
    assert PlatformParameters.table1().total_mass == pytest.approx(15.0)   # Table 1
    assert PlatformParameters.table1().mass_active_wheel == 0.5
    # from_values keeps the fields and ignores the rest of a node's parameter table.
    built = PlatformParameters.from_values({'mass_platform': 12.0, 'odom_frame': 'odom'})
    assert built.mass_platform == 12.0 and built.total_mass == pytest.approx(12.9)
    # Every parameter of the table is a field with the same default.
    for spec in PLATFORM_PARAMETERS:
        assert getattr(p, spec.name) == spec.default


@pytest.mark.parametrize('overrides', [
    {'ball_radius': 0.0}, {'mass_platform': math.nan}, {'inertia_roller': -1.0},
    {'traction_coefficient': 0.0}, {'slope_angle': math.pi / 2}, {'inertia_form': 'lumped'},
    {'mass_platform': 0.0, 'mass_active_wheel': 0.0, 'mass_passive_wheels': 0.0},
])
def test_model_fails_on_parameters_it_cannot_use(overrides):
    parameters = PlatformParameters(**overrides)
    assert reason_invalid(parameters)
    with pytest.raises(ValueError):
        PlatformModel(KINEMATICS, parameters)


def test_inertia_succeeds_diagonal_at_quarter_pi():
    # JᵀJ = R² I₂ at α = π/4, so H = (M_eff R² + I_W) I₂
    # = (13.22222 · 6.25e-4 + 0.0125) I₂ = 0.0207639 I₂.
    h = model().inertia_matrix
    assert h == pytest.approx(np.diag([0.0207639, 0.0207639]), abs=1e-7)
    assert model().effective_mass == pytest.approx(13.22222, abs=1e-5)
    # Paper Eq. 22 form: I_M rides on the yaw rate, which the drive cannot produce, so
    # M_eff = M: H = (11 · 6.25e-4 + 0.0125) I₂ = 0.019375 I₂.
    paper = model(inertia_form='paper_eq22')
    assert paper.effective_mass == pytest.approx(11.0)
    assert paper.inertia_matrix == pytest.approx(np.diag([0.019375, 0.019375]), abs=1e-9)


def test_inertia_succeeds_coupling_rollers_away_from_quarter_pi():
    # α = π/6: JᵀJ = R² [[c²+s², c²−s²], [c²−s², c²+s²]] = R² [[1, 0.5], [0.5, 1]]
    # (cos² − sin² = cos 2α = 0.5), so the off-diagonal is M_eff R² · 0.5 = 0.00413194.
    h = PlatformModel(RollerKinematics(R, math.pi / 6), PlatformParameters()).inertia_matrix
    assert h[0, 1] == pytest.approx(0.00413194, abs=1e-8)
    assert h[0, 0] == pytest.approx(0.0207639, abs=1e-7)


def test_static_slope_succeeds_with_lever_arm_straight_uphill():
    # Holding still, straight uphill (slope_direction 0 = heading): F_res = M g sin β x̂,
    # Jᵀ (F, 0) = R cos α (F, F), so τ1 = τ2 = (√2/2) R M g sin β.
    # β = 0.2: M g sin β = 107.87315 · 0.198669 = 21.43109 N; τ = 0.0176777 · 21.43109
    # = 0.378852 N·m.
    tau = model(slope_angle=0.2).inverse_dynamics(np.zeros(2), np.zeros(2))
    assert tau == pytest.approx([0.378852, 0.378852], abs=1e-6)


def test_static_slope_succeeds_loading_rollers_as_jt_predicts_sideways():
    # Uphill to the left (slope_direction π/2, heading 0): F_res = (0, M g sin β);
    # Jᵀ (0, F) = R (−sin α F, sin α F): τ = (√2/2) R M g sin β (−1, +1).
    # β = 0.1: 0.0176777 · 107.87315 · 0.0998334 = 0.190377 N·m.
    tau = model(slope_angle=0.1, slope_direction=math.pi / 2).inverse_dynamics(
        np.zeros(2), np.zeros(2))
    assert tau == pytest.approx([-0.190377, 0.190377], abs=1e-6)
    # The same slope seen after the platform turned by π/2 (heading π/2) is straight ahead:
    # u = Rot(θ)ᵀ (cos ψ, sin ψ) = (1, 0), both rollers +0.190377.
    tau = model(slope_angle=0.1, slope_direction=math.pi / 2).inverse_dynamics(
        np.zeros(2), np.zeros(2), heading=math.pi / 2)
    assert tau == pytest.approx([0.190377, 0.190377], abs=1e-6)


def test_rolling_resistance_succeeds_along_the_motion():
    # Moving straight ahead at w1 = w2 = 10 rad/s (vx = 0.353553 m/s), flat floor:
    # F_res = C_rr M g x̂ = 2.157463 N; τ = (√2/2) R · 2.157463 = 0.0381389 N·m per roller.
    tau = model().inverse_dynamics(np.array([10.0, 10.0]), np.zeros(2))
    assert tau == pytest.approx([0.0381389, 0.0381389], abs=1e-7)
    # At rest there is none.
    assert model().inverse_dynamics(np.zeros(2), np.zeros(2)) == pytest.approx([0.0, 0.0])


def test_acceleration_torque_succeeds_on_hand_numbers():
    # ẇ = (50, 50) rad/s² from rest, flat: τ = H ẇ = 0.0207639 · 50 = 1.038194 N·m.
    tau = model().inverse_dynamics(np.zeros(2), np.array([50.0, 50.0]))
    assert tau == pytest.approx([1.038194, 1.038194], abs=1e-6)


def test_forward_after_inverse_dynamics_succeeds_as_identity():
    rng = np.random.default_rng(3)
    for alpha in (0.4, QUARTER, 1.1):
        for form in ('rolling', 'paper_eq22'):
            m = PlatformModel(RollerKinematics(0.03, alpha), PlatformParameters(
                slope_angle=0.15, slope_direction=0.7, inertia_form=form))
            for _ in range(200):
                w = rng.uniform(-50, 50, 2)
                w_dot = rng.uniform(-100, 100, 2)
                heading = rng.uniform(-math.pi, math.pi)
                tau = m.inverse_dynamics(w, w_dot, heading)
                assert m.forward_dynamics(tau, w, heading) == pytest.approx(w_dot, abs=1e-9)


def rk4(derivative, state: np.ndarray, dt: float, steps: int) -> np.ndarray:
    """Classical 4th-order Runge–Kutta with a fixed step."""
    t = 0.0
    for _ in range(steps):
        k1 = derivative(t, state)
        k2 = derivative(t + dt / 2, state + dt / 2 * k1)
        k3 = derivative(t + dt / 2, state + dt / 2 * k2)
        k4 = derivative(t + dt, state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
    return state


def test_energy_succeeds_conserved_without_torque_or_resistance():
    # τ = 0, F_res = 0 (flat, C_rr = 0): K = ½ wᵀ H w is conserved. H is constant, so the
    # exact motion is ẇ = 0; RK4 (dt = 1 ms, 2000 steps) must keep K to 1e-12 relative.
    m = model(rolling_resistance=0.0)
    w0 = np.array([12.0, -7.0])
    w = rk4(lambda t, w: m.forward_dynamics(np.zeros(2), w), w0, 1e-3, 2000)
    assert m.kinetic_energy(w) == pytest.approx(m.kinetic_energy(w0), rel=1e-12)
    # K by hand: ½ (M_eff |J w|² + I_W |w|²), |J w|² = R² |w|² at π/4:
    # |w|² = 193, K = ½ (13.22222 · 6.25e-4 + 0.0125) · 193 = 2.003715 J.
    assert m.kinetic_energy(w0) == pytest.approx(2.003715, abs=1e-6)


def test_energy_succeeds_conserved_rolling_down_a_slope_without_torque():
    # τ = 0, C_rr = 0 on a slope β = 0.1 rising towards ψ = 0.5 rad in odom, heading 0.3:
    # gravity is conservative, so K + U with U = M g sin β (u_odom · p) is constant while
    # the platform rolls. State (w1, w2, x, y), ṗ = Rot(θ) J w. RK4, dt = 1 ms, 3 s;
    # tolerance 1e-9 of the energy exchanged.
    m = model(slope_angle=0.1, slope_direction=0.5, rolling_resistance=0.0)
    heading = 0.3
    rot = np.array([[math.cos(heading), -math.sin(heading)],
                    [math.sin(heading), math.cos(heading)]])
    uphill = np.array([math.cos(0.5), math.sin(0.5)])
    weight_along = 11.0 * G * math.sin(0.1)

    def derivative(t: float, s: np.ndarray) -> np.ndarray:
        w = s[:2]
        return np.concatenate((m.forward_dynamics(np.zeros(2), w, heading),
                               rot @ KINEMATICS.jacobian @ w))

    def energy(s: np.ndarray) -> float:
        return m.kinetic_energy(s[:2]) + weight_along * float(uphill @ s[2:])

    start = np.array([20.0, 5.0, 0.0, 0.0])
    end = rk4(derivative, start, 1e-3, 3000)
    exchanged = abs(m.kinetic_energy(end[:2]) - m.kinetic_energy(start[:2]))
    assert exchanged > 1.0   # it really rolled back: energy moved from K to U and back
    assert energy(end) == pytest.approx(energy(start), abs=1e-9 * exchanged)


def test_energy_succeeds_balancing_the_work_of_the_torques():
    # Flat, C_rr = 0, τ(t) = (0.3 sin t, −0.2 cos 2t): dK/dt = τ · w (power balance), so
    # K(T) − K(0) = ∫ τ · w dt. State (w1, w2, W) integrated with RK4, dt = 1 ms, 4 s;
    # tolerance 1e-9 relative.
    m = model(rolling_resistance=0.0)

    def torque(t: float) -> np.ndarray:
        return np.array([0.3 * math.sin(t), -0.2 * math.cos(2 * t)])

    def derivative(t: float, s: np.ndarray) -> np.ndarray:
        w = s[:2]
        return np.concatenate((m.forward_dynamics(torque(t), w), [torque(t) @ w]))

    start = np.array([3.0, 1.0, 0.0])
    end = rk4(derivative, start, 1e-3, 4000)
    gained = m.kinetic_energy(end[:2]) - m.kinetic_energy(start[:2])
    assert abs(end[2]) > 0.1
    assert gained == pytest.approx(end[2], rel=1e-9)


def test_traction_succeeds_on_hand_numbers():
    # Flat, moving ahead at vx = 0.353553 m/s and accelerating at a = 1 m/s² straight ahead
    # (ẇ = a/(√2 R) = 28.28427 rad/s² each): F_f = M a + C_rr M g = 11 + 2.157463
    # = 13.157463 N; grip μ_T λ M g = 0.4 · 107.87315 = 43.14926 N;
    # margin = 1 − 13.157463/43.14926 = 0.695071.
    a_roller = 1.0 / (math.sqrt(2) * R)
    state = model().traction(np.array([10.0, 10.0]), np.array([a_roller, a_roller]))
    assert state.floor_force == pytest.approx([13.157463, 0.0], abs=1e-6)
    assert state.grip_limit == pytest.approx(43.14926, abs=1e-5)
    assert state.margin == pytest.approx(0.695071, abs=1e-6)


def test_traction_fails_with_negative_margin_on_a_steep_fast_climb():
    # β = 0.2 uphill, a = 0.5 m/s², moving: F_f = 5.5 + 21.431087 + C_rr M g cos β
    # (2.157463 · 0.980067 = 2.114457) = 29.045544 N; grip = 43.14926 · 0.980067
    # = 42.289148 N; margin = 1 − 29.045544/42.289148 = 0.313168.
    a_roller = 0.5 / (math.sqrt(2) * R)
    m = model(slope_angle=0.2)
    state = m.traction(np.array([10.0, 10.0]), np.array([a_roller, a_roller]))
    assert state.margin == pytest.approx(0.313168, abs=1e-6)
    # a = 3 m/s² on the same slope: F_f = 33 + 23.545544 = 56.545544 N > 42.289148 N:
    # margin = 1 − 1.337117 = −0.337117, the ball slips.
    a_roller = 3.0 / (math.sqrt(2) * R)
    state = m.traction(np.array([10.0, 10.0]), np.array([a_roller, a_roller]))
    assert state.margin == pytest.approx(-0.337117, abs=1e-6)


# -- setpoint feedforward -----------------------------------------------------------------
MS = 1_000_000


def test_feedforward_succeeds_differentiating_setpoints():
    # w: (0, 0) at t = 0, then (5, 5) at t = 100 ms: ẇ = 50 rad/s² each (filter off).
    # τ = H ẇ + Jᵀ F_res = 1.038194 + 0.0381389 (rolling resistance, moving ahead)
    # = 1.076333 N·m per roller.
    ff = SetpointFeedforward(model(), time_constant=0.0)
    first = ff.update(0, (0.0, 0.0), heading=0.0)
    assert first.torque == pytest.approx([0.0, 0.0])   # at rest, steady: no torque
    second = ff.update(100 * MS, (5.0, 5.0), heading=0.0)
    assert second.roller_accelerations == pytest.approx([50.0, 50.0])
    assert second.torque == pytest.approx([1.076333, 1.076333], abs=1e-6)
    assert not second.clamped


def test_feedforward_succeeds_with_the_slope_of_the_drives_line():
    # Drives that reach each target in a 10 ms line: (0, 0) then (0.5, 0.5) stamped 13 ms
    # later (stamp jitter) is ẇ = 0.5 / 0.010 = 50 rad/s², not 0.5 / 0.013 = 38.5, and the
    # speed of the torque is the line's middle, 0.25 rad/s: with b = 0.01 N·m·s/rad,
    # τ = 1.038194 (H ẇ) + 0.0381389 (rolling resistance) + 0.0025 (b · 0.25) = 1.078833 N·m.
    ff = SetpointFeedforward(model(roller_viscous_friction=0.01), time_constant=0.0,
                             ramp_period=0.01)
    ff.update(0, (0.0, 0.0), heading=0.0)
    result = ff.update(13 * MS, (0.5, 0.5), heading=0.0)
    assert result.roller_accelerations == pytest.approx([50.0, 50.0])
    assert result.torque == pytest.approx([1.078833, 1.078833], abs=1e-6)


def test_feedforward_succeeds_filtering_with_the_time_constant():
    # τ_f = 20 ms, dt = 20 ms: gain dt/(τ_f + dt) = 0.5, so a step in ẇ from 0 to 50 reads
    # 25, then 37.5 while the raw derivative stays 50.
    ff = SetpointFeedforward(model(), time_constant=0.02)
    ff.update(0, (0.0, 0.0), 0.0)
    assert ff.update(20 * MS, (1.0, 1.0), 0.0).roller_accelerations == pytest.approx(
        [25.0, 25.0])
    assert ff.update(40 * MS, (2.0, 2.0), 0.0).roller_accelerations == pytest.approx(
        [37.5, 37.5])


def test_feedforward_succeeds_clamping_a_step_to_the_grip_limit():
    # A step of 20 rad/s in 1 ms is ẇ = 20000 rad/s²: body 707 m/s². The floor passes at
    # most μ_T λ g = 3.92266 m/s², i.e. ẇ = 3.92266/(√2 R) = 110.9496 rad/s² each.
    # τ = 0.0207639 · 110.9496 + 0.0381389 = 2.303745 + 0.038139 = 2.341884 N·m.
    # The margin uses the demand:
    # 1 − (11 · 707.107 + 2.157)/43.149 < −100.
    ff = SetpointFeedforward(model(), time_constant=0.0)
    ff.update(0, (0.0, 0.0), 0.0)
    result = ff.update(1 * MS, (20.0, 20.0), 0.0)
    assert result.clamped
    assert result.roller_accelerations == pytest.approx([110.9496, 110.9496], abs=1e-3)
    assert result.torque == pytest.approx([2.341884, 2.341884], abs=1e-5)
    assert result.traction.margin < -100.0


def test_feedforward_fails_on_bad_setpoints():
    ff = SetpointFeedforward(model(), time_constant=0.0)
    assert ff.update(10 * MS, (math.nan, 0.0), 0.0) is SampleRejection.NON_FINITE
    ff.update(10 * MS, (1.0, 1.0), 0.0)
    assert ff.update(5 * MS, (2.0, 2.0), 0.0) is SampleRejection.OUT_OF_ORDER
    assert ff.update(10 * MS, (2.0, 2.0), 0.0) is SampleRejection.DUPLICATE
    # The refused ones left no trace: the next derivative is from (1, 1) at 10 ms.
    assert ff.update(20 * MS, (1.5, 1.5), 0.0).roller_accelerations == pytest.approx(
        [50.0, 50.0])


def test_feedforward_succeeds_following_a_new_model():
    # Reconfigured to a 0.2 rad slope straight ahead: the static term 0.378852 N·m appears.
    ff = SetpointFeedforward(model(), time_constant=0.0)
    ff.configure(model(slope_angle=0.2), 0.0)
    assert ff.update(0, (0.0, 0.0), 0.0).torque == pytest.approx(
        [0.378852, 0.378852], abs=1e-6)
    ff.reset()
    assert ff.update(0, (0.0, 0.0), 0.0).torque == pytest.approx(
        [0.378852, 0.378852], abs=1e-6)


def test_table1_mass_succeeds_scaling_the_static_torque():
    # 15 kg: τ = (√2/2) R · 15 · 9.80665 · sin 0.2 = 0.0176777 · 29.22420 = 0.516616 N·m.
    m = PlatformModel(KINEMATICS, replace(PlatformParameters.table1(), slope_angle=0.2))
    assert m.inverse_dynamics(np.zeros(2), np.zeros(2)) == pytest.approx(
        [0.516616, 0.516616], abs=1e-6)
