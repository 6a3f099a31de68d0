"""Physics of the simulator without CAN.

The DC motor, the drive's velocity loop and the platform coupling, against values derived by
hand from the constants (shown beside each assert) or closed chains (energy balances,
kinematics).

Default motor: R = 0.30 Ω, L = 0.08 mH, k = 0.030 N·m/A, J = 1.4e-5 kg·m², 24 V; gear 4;
platform defaults of DESIGN §3 (M = 11 kg, I_M = I_W = 0.0125 kg·m², r = 0.075 m,
R = 0.025 m, α = π/4, C_rr = 0.02, μ_T = 0.8, λ = 0.5).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from omniball_dynamics.platform_model import GRAVITY, PlatformParameters
from omniball_sim.physics.dc_motor import DCMotor, MotorParameters
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.physics.simulator_records import SimulatorConfig
from omniball_sim.physics.velocity_loop import VelocityLoop, VelocityLoopParameters

MOTOR = MotorParameters()
STEP = 0.001


def run(sim: PlatformSimulator, duration: float, dt: float = STEP) -> None:
    for _ in range(round(duration / dt)):
        sim.step(dt)


# -- the bare motor ---------------------------------------------------------------------------

@pytest.mark.parametrize('dt', [1e-5, 1e-3])
def test_motor_succeeds_reaching_no_load_speed_v_over_ke(dt):
    motor = DCMotor(MOTOR)
    for _ in range(round(0.1 / dt)):      # 0.1 s = 23 dominant time constants
        motor.step(12.0, 0.0, dt)
    assert motor.speed == pytest.approx(12.0 / 0.030, rel=1e-4)   # 400 rad/s
    assert motor.current == pytest.approx(0.0, abs=1e-3)


def test_motor_succeeds_with_stall_current_v_over_r():
    motor = DCMotor(MOTOR)
    for _ in range(20):
        motor.electrical_step(12.0, 0.0, STEP)   # rotor held: ω = 0
    assert motor.current == pytest.approx(12.0 / 0.30, rel=1e-9)   # 40 A


def test_motor_current_succeeds_with_electrical_time_constant():
    tau = 0.08e-3 / 0.30                   # L / R = 0.2667 ms
    motor = DCMotor(MOTOR)
    motor.electrical_step(12.0, 0.0, tau)
    assert motor.current == pytest.approx(40.0 * (1.0 - math.exp(-1.0)), rel=1e-12)  # 25.285 A
    motor = DCMotor(MOTOR)
    motor.electrical_step(12.0, 0.0, 1e-3)
    # One 1 ms step is 3.75 τ_e: 40 (1 − e^−3.75) = 39.0593 A, exact and not overshooting.
    assert motor.current == pytest.approx(39.0593, abs=1e-4)


def test_motor_succeeds_following_the_second_order_step_response():
    # L J s² + R J s + k² = 0 with the defaults: s1 = −228.17 /s, s2 = −3521.83 /s
    # (τ = 4.383 ms and 0.284 ms); from rest at 12 V:
    # ω(t) = 400 (1 + (s2 e^{s1 t} − s1 e^{s2 t}) / (s1 − s2)).
    s1, s2 = -228.1686, -3521.8314
    motor = DCMotor(MOTOR)
    dt = 1e-6
    steps = 0
    for t in (1e-3, 4.383e-3, 10e-3):
        while steps < round(t / dt):
            motor.step(12.0, 0.0, dt)
            steps += 1
        expected = 400.0 * (1.0 + (s2 * math.exp(s1 * t) - s1 * math.exp(s2 * t)) / (s1 - s2))
        assert motor.speed == pytest.approx(expected, rel=2e-3)


def test_motor_energy_succeeds_balancing_supply_with_heat_and_kinetic_energy():
    motor = DCMotor(MOTOR)
    dt = 1e-6
    supplied = heat = 0.0
    for _ in range(30000):                 # 30 ms from rest at 12 V
        current = motor.step(12.0, 0.0, dt)
        supplied += 12.0 * current * dt
        heat += 0.30 * motor.current ** 2 * dt
    stored = 0.5 * 1.4e-5 * motor.speed ** 2 + 0.5 * 0.08e-3 * motor.current ** 2
    assert supplied == pytest.approx(heat + stored, rel=5e-3)


# -- the drive's velocity loop ------------------------------------------------------------------

def test_velocity_loop_succeeds_limiting_current_and_not_winding_up():
    loop = VelocityLoop(VelocityLoopParameters(), MOTOR)
    # A blocked rotor demanded at 600 rad/s: the current command stays at the 15 A limit,
    # so the voltage is R × 15 A = 4.5 V at standstill.
    for _ in range(1000):
        voltage = loop.voltage(600.0, 0.0, 0.0, STEP)
    assert voltage == pytest.approx(0.30 * 15.0)
    assert loop.limited
    # Released, the error reverses: with no wound-up integral the output leaves the limit
    # at once (the integral is clamped at the current limit, 15 A, not at 1000 × 600 × 56).
    assert abs(loop.integral) <= 15.0
    voltage = loop.voltage(0.0, 10.0, 0.0, STEP)
    assert voltage < 0.30 * 15.0 + 0.030 * 10.0


# -- drive + motor + platform ----------------------------------------------------------------

def test_platform_succeeds_moving_straight_ahead_as_kinematics_says():
    sim = PlatformSimulator()
    sim.set_roller_speed_targets(100.0, 100.0)
    run(sim, 3.0)
    truth = sim.ground_truth()
    assert truth.roller_speeds == pytest.approx((100.0, 100.0), abs=1e-3)
    # v = J w: vx = 2 R cos α w = √2 × 0.025 × 100 = 3.53553 m/s, vy = 0.
    assert truth.vx == pytest.approx(3.53553, abs=1e-4)
    assert truth.vy == pytest.approx(0.0, abs=1e-9)
    assert truth.y == pytest.approx(0.0, abs=1e-9) and truth.yaw == 0.0
    assert not truth.slipping


def test_platform_succeeds_moving_sideways_and_in_the_heading_frame():
    config = SimulatorConfig(initial_pose=(1.0, 2.0, math.pi / 2))
    sim = PlatformSimulator(config)
    sim.set_roller_speed_targets(-40.0, 40.0)
    run(sim, 2.0)
    start_x = sim.ground_truth().x
    run(sim, 1.0)
    truth = sim.ground_truth()
    # w1 = −w2 = −40: vx = 0, vy = R sin α (w2 − w1) = 0.025 × 0.70711 × 80 = 1.41421 m/s
    # (left); heading π/2 turns base_link +y into odom −x.
    assert truth.vx == pytest.approx(0.0, abs=1e-9)
    assert truth.vy == pytest.approx(1.41421, abs=1e-4)
    assert truth.x - start_x == pytest.approx(-1.41421, abs=2e-3)
    assert truth.y == pytest.approx(2.0, abs=1e-6)


def test_platform_succeeds_reaching_150_rad_per_s_at_the_roller():
    sim = PlatformSimulator()
    sim.set_roller_speed_targets(150.0, 150.0)
    run(sim, 6.0)
    assert sim.ground_truth().roller_speeds == pytest.approx((150.0, 150.0), abs=1e-2)
    state = sim.motor_state(0)
    # 600 rad/s at the motor: back-EMF 0.030 × 600 = 18 V, below the 24 V supply.
    assert state.velocity == pytest.approx(600.0, abs=0.05)
    assert state.voltage < 24.0 and not state.current_limited


def test_platform_succeeds_with_steady_current_for_rolling_resistance():
    sim = PlatformSimulator()
    sim.set_roller_speed_targets(60.0, 60.0)
    run(sim, 4.0)
    # F_res = C_rr M g = 0.02 × 11 × 9.80665 = 2.15746 N along x; each roller supplies
    # (Jᵀ F)_k = R cos α F = 0.0176777 × 2.15746 = 0.038139 N·m, the motor a quarter:
    # 0.0095347 N·m, i.e. 0.31782 A.
    assert sim.motor_state(0).torque == pytest.approx(0.0095347, rel=1e-3)
    assert sim.motor_state(1).current == pytest.approx(0.31782, rel=1e-3)
    # Traction margin 1 − C_rr / (μ_T λ) = 1 − 0.02 / 0.4 = 0.95.
    assert sim.ground_truth().traction_margin == pytest.approx(0.95, abs=1e-6)


def test_torque_offset_succeeds_carrying_the_slope_as_feedforward():
    beta = 0.1
    platform = PlatformParameters(slope_angle=beta, rolling_resistance=0.0)
    sim = PlatformSimulator(SimulatorConfig(platform=platform))
    # Holding on the slope (uphill along +x) needs τ1 = τ2 = (√2/2) R M g sin β
    # = 0.70711 × 0.025 × 11 × 9.80665 × 0.099833 = 0.19034 N·m at each roller.
    hold = math.sqrt(2) / 2 * 0.025 * 11 * GRAVITY * math.sin(beta)
    sim.set_roller_speed_targets(0.0, 0.0, feedforward=(hold, hold))
    run(sim, 2.0)
    # The feedforward carries it all: the motor torque is the offset, nothing moves.
    assert sim.motor_state(0).torque == pytest.approx(0.19034 / 4, rel=1e-3)
    assert abs(sim.ground_truth().x) < 1e-6


def test_slope_succeeds_rolling_the_unpowered_platform_back():
    beta = 0.1
    sim = PlatformSimulator(SimulatorConfig(platform=PlatformParameters(slope_angle=beta)))
    run(sim, 1.0)                          # drives unpowered: the motors coast
    truth = sim.ground_truth()
    # Along x the rolling robot has inertia m_x = M + I_M/r² + 2 I_W'/(2R²) with
    # I_W' = 0.0125 + 4² × 1.4e-5: 11 + 2.22222 + 20.35840 = 33.58062 kg; the net force
    # downhill M g sin β − C_rr M g cos β = 10.76941 − 2.14675 = 8.62266 N, so
    # a = 0.256775 m/s²: after 1 s, v = −0.256775 m/s and x = −0.128387 m.
    assert truth.vx == pytest.approx(-0.256775, rel=1e-3)
    assert truth.x == pytest.approx(-0.128387, rel=2e-3)
    assert not truth.slipping


def test_platform_energy_succeeds_balancing_supply_with_heat_and_motion():
    platform = PlatformParameters(rolling_resistance=0.0)
    sim = PlatformSimulator(SimulatorConfig(platform=platform))
    dt = 1e-4
    supplied = heat = 0.0
    # 3 V and 1.5 V: at most 10 A at start, so the ball grips (ẇ ≤ 57 rad/s²).
    sim.set_motor_voltage(0, 3.0)
    sim.set_motor_voltage(1, 1.5)
    for _ in range(20000):                 # 2 s
        sim.step(dt)
        for axis, voltage in ((0, 3.0), (1, 1.5)):
            mean = sim.motor_state(axis).mean_current
            supplied += voltage * mean * dt
            heat += 0.30 * mean ** 2 * dt
    magnetic = sum(0.5 * 0.08e-3 * sim.motor_state(a).current ** 2 for a in (0, 1))
    assert supplied == pytest.approx(heat + sim.kinetic_energy() + magnetic, rel=5e-3)
    assert not sim.ground_truth().slipping


def test_slipping_ball_fails_to_move_the_platform_as_kinematics_says():
    sim = PlatformSimulator()
    sim.set_traction_coefficient(0.05)
    sim.set_roller_speed_targets(100.0, 100.0)
    run(sim, 1.0)
    truth = sim.ground_truth()
    assert truth.slipping and truth.traction_margin <= 0.0
    # Sliding, the floor passes μ λ M g: the platform accelerates at
    # g (μ λ − C_rr) = 9.80665 × (0.025 − 0.02) = 0.04903 m/s² (a little more while the
    # rolling resistance fades in below 1 mm/s); kinematics says 3.5 m/s.
    assert truth.vx == pytest.approx(0.04903, abs=1e-3)
    kinematic = sim.kinematics.body_velocity(np.array(truth.roller_speeds))[0]
    assert kinematic > 3.0


def test_slipping_ball_succeeds_gripping_again_when_traction_returns():
    sim = PlatformSimulator()
    sim.set_traction_coefficient(0.05)
    sim.set_roller_speed_targets(40.0, 40.0)
    run(sim, 0.5)
    assert sim.ground_truth().slipping
    sim.set_traction_coefficient(None)
    run(sim, 3.0)
    truth = sim.ground_truth()
    assert not truth.slipping
    assert truth.vx == pytest.approx(math.sqrt(2) * 0.025 * 40.0, abs=1e-3)   # 1.41421 m/s


def test_stuck_ball_fails_to_turn_and_the_drive_hits_its_current_limit():
    sim = PlatformSimulator()
    sim.set_ball_stuck(True)
    sim.set_roller_speed_targets(50.0, -20.0)
    run(sim, 1.0)
    truth = sim.ground_truth()
    assert truth.roller_speeds == (0.0, 0.0) and truth.x == 0.0 and truth.y == 0.0
    for axis in (0, 1):
        state = sim.motor_state(axis)
        assert abs(state.current) == pytest.approx(15.0, rel=1e-6) and state.current_limited
    sim.set_ball_stuck(False)
    run(sim, 3.0)
    assert sim.ground_truth().roller_speeds == pytest.approx((50.0, -20.0), abs=1e-2)


def test_stuck_ball_succeeds_braking_a_moving_platform_by_sliding():
    sim = PlatformSimulator()
    sim.set_roller_speed_targets(40.0, 40.0)
    run(sim, 2.0)
    moving = sim.ground_truth().vx        # 1.41421 m/s
    sim.set_ball_stuck(True)
    run(sim, 0.1)
    truth = sim.ground_truth()
    # Sliding on the blocked ball: decelerates at g (μ λ + C_rr) = 9.80665 × 0.42
    # = 4.11879 m/s², so 0.41188 m/s slower after 0.1 s.
    assert truth.slipping
    assert moving - truth.vx == pytest.approx(0.41188, rel=1e-2)
    run(sim, 1.0)
    assert sim.ground_truth().vx == 0.0


def test_unpowered_platform_succeeds_conserving_energy_without_resistance():
    sim = PlatformSimulator(SimulatorConfig(platform=replace(PlatformParameters(),
                                                             rolling_resistance=0.0)))
    sim.set_roller_speed_targets(30.0, 50.0)
    run(sim, 3.0)
    for axis in (0, 1):
        sim.set_drive_command(axis, False, 0.0, 0.0)
    sim.step(STEP)
    energy = sim.kinetic_energy()
    run(sim, 2.0)
    assert sim.kinetic_energy() == pytest.approx(energy, rel=1e-12)
    # ½ wᵀ H w with H = diag(0.0209882): 0.5 × 0.0209882 × (30² + 50²) = 35.680 J.
    assert energy == pytest.approx(0.5 * 0.0209882 * (30 ** 2 + 50 ** 2), rel=1e-3)


def test_rolling_step_succeeds_matching_the_platform_model_forward_dynamics():
    platform = PlatformParameters(slope_angle=0.2, slope_direction=0.7)
    sim = PlatformSimulator(SimulatorConfig(platform=platform,
                                            initial_pose=(0.0, 0.0, -0.4)))
    sim.set_roller_speed_targets(20.0, -35.0)
    run(sim, 0.5)
    speeds = np.array(sim.ground_truth().roller_speeds)
    sim.step(STEP)
    # The step's roller acceleration is the model's ẇ = H⁻¹ (τ − Jᵀ F_res) for the
    # torques the motors produced in it (their mean current), rotor inertia in H.
    applied = np.array([sim.motor_state(a).torque * 4.0 for a in (0, 1)])
    expected = sim.model.forward_dynamics(applied, speeds, -0.4)
    measured = (np.array(sim.ground_truth().roller_speeds) - speeds) / STEP
    assert measured == pytest.approx(expected, rel=1e-9, abs=1e-9)
    assert not np.allclose(applied, 0.0)  # the slope loads both motors
