"""The simulator's plant with drive-train friction (DESIGN §3a), and its own parameter file.

The plant parameter file is apart from the suite's model (``plant_params_file``).

Friction values: b = 0.002 N·m·s/rad, c = 0.05 N·m at each roller, σ(w) = tanh(w / 0.5);
the dissipated power b w² + c σ(w) w is computed here with math.tanh, not by the plant.
Defaults otherwise (gear 4, k_t = 0.03 N·m/A, rotor 1.4e-5 kg·m²).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from omniball_common.parameter_spec import defaults
from omniball_dynamics.platform_model import PlatformParameters
from omniball_sim.physics.platform_simulator import PlatformSimulator
from omniball_sim.physics.simulator_records import SimulatorConfig
from omniball_sim.robot.parameters import (PHYSICS_PARAMETERS, PLANT_PARAMS_FILE, PlantFileError,
                                           plant_overrides, simulator_config_from)

B = 0.002
C = 0.05
STEP = 0.001
FRICTION = {'roller_viscous_friction': B, 'roller_coulomb_friction': C}
SHIPPED_PLANT = Path(__file__).resolve().parents[1] / 'config' / 'plant_table1_friction.yaml'


def friction_power(w) -> float:
    return sum(B * x * x + C * math.tanh(x / 0.5) * x for x in w)


def coasting(platform: PlatformParameters, speeds, roller_angle: float = math.pi / 4,
             ) -> PlatformSimulator:
    """Return a plant rolling at ``speeds`` [rad/s] with both bridges off (no motor torque)."""
    sim = PlatformSimulator(SimulatorConfig(roller_angle=roller_angle, platform=platform))
    sim.roller_speeds = np.array(speeds, dtype=float)
    sim.platform_velocity = sim.kinematics.jacobian @ sim.roller_speeds
    return sim


def test_unpowered_plant_succeeds_losing_its_energy_to_the_drive_trains_alone():
    # Flat, C_rr = 0, bridges off: τ = 0 and F_res = 0, so dK/dt = −Σ (b w² + c σ(w) w).
    # α = 0.6 couples the rollers: roller 1 (30 rad/s) drags roller 2 (−1 rad/s) through
    # rest, across the smooth sign. K must fall at every step, and K(0) − K(T) must equal
    # the power integrated (trapezoid) over 3 s to 1e-3: the step is first order, its
    # error per step ~ dt/2 × the rate of change of the power, ~1e-4 of the energy overall.
    sim = coasting(PlatformParameters(rolling_resistance=0.0, **FRICTION), (30.0, -1.0), 0.6)
    start = sim.kinetic_energy()
    energy, power, lost, crossed = start, friction_power(sim.roller_speeds), 0.0, False
    for _ in range(3000):
        sim.step(STEP)
        now = friction_power(sim.roller_speeds)
        lost += 0.5 * (power + now) * STEP
        power = now
        assert sim.kinetic_energy() <= energy
        energy = sim.kinetic_energy()
        crossed |= sim.roller_speeds[1] > 0.0
        assert not sim.ground_truth().slipping
    assert crossed
    assert start - energy > 0.3 * start
    assert start - energy == pytest.approx(lost, rel=1e-3)


def test_velocity_loop_succeeds_supplying_exactly_the_friction_at_steady_speed():
    # Flat, C_rr = 0, both rollers held at 10 rad/s (then sideways, ±10): nothing but the
    # drive trains takes torque, so the motors' torque at the roller, gear × k_t × ī (what
    # 0x6077 reports), settles on b w + c σ(w) = 0.02 + 0.05 tanh(20) = 0.07 N·m.
    sim = PlatformSimulator(SimulatorConfig(platform=PlatformParameters(
        rolling_resistance=0.0, **FRICTION)))
    for targets, expected in (((10.0, 10.0), (0.07, 0.07)), ((10.0, -10.0), (0.07, -0.07))):
        sim.set_roller_speed_targets(*targets)
        for _ in range(3000):
            sim.step(STEP)
        assert sim.ground_truth().roller_speeds == pytest.approx(targets, abs=1e-6)
        torques = [4.0 * sim.motor_state(axis).torque for axis in (0, 1)]
        assert torques == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize('dt', [0.001, 0.01])
def test_stiff_coulomb_friction_succeeds_stopping_the_rollers_without_ringing(dt):
    # c = 10 N·m (the range's top) on rollers of 1e-6 kg·m²: H = M_eff R² + I_W + gear² J
    # = 13.22222 · 6.25e-4 + 1e-6 + 16 · 1.4e-5 = 0.0084899 kg·m². From 3 rad/s the friction
    # (≈ c) alone would change the speed by dt c / H = 11.8 rad/s in one 10 ms step, and
    # near rest at c / (w_s H) = 2356 /s: one step, plain or linearised, jumps across
    # w = 0 (to −8.8 rad/s) and rings. The rollers must slow without ever reversing and K
    # never rise. μ_T = 100 lets the ball grip through the hard stop (at c / H ≈ 1200
    # rad/s², 42 m/s² at the floor), so only the friction's integration is tested.
    platform = PlatformParameters(inertia_roller=1e-6, roller_coulomb_friction=10.0,
                                  rolling_resistance=0.0)
    sim = coasting(platform, (3.0, 3.0))
    sim.set_traction_coefficient(100.0)
    energy = sim.kinetic_energy()
    previous = sim.roller_speeds
    for _ in range(round(0.2 / dt)):
        sim.step(dt)
        assert np.all(sim.roller_speeds >= 0.0) and np.all(sim.roller_speeds <= previous)
        assert sim.kinetic_energy() <= energy
        previous, energy = sim.roller_speeds, sim.kinetic_energy()
        assert not sim.ground_truth().slipping
    assert np.all(sim.roller_speeds < 1e-6)


def test_plant_without_friction_succeeds_as_before():
    # b = c = 0 (the defaults): the plant coasts without loss (flat, C_rr = 0) as the
    # paper's model does, to round-off.
    sim = coasting(PlatformParameters(rolling_resistance=0.0), (30.0, 50.0))
    energy = sim.kinetic_energy()
    for _ in range(1000):
        sim.step(STEP)
    assert sim.kinetic_energy() == pytest.approx(energy, rel=1e-12)


# -- the plant's own parameter file ------------------------------------------------------

def write(path: Path, text: str) -> str:
    path.write_text(text)
    return str(path)


def test_plant_file_succeeds_overriding_only_the_platform_values_it_names():
    # The shipped plant: Table 1's 15 kg (14.1 + 0.5 + 0.4) with b = 0.001, c = 0.04; what it
    # leaves out (the slope, C_rr, the geometry, the motors) follows the values given.
    config = simulator_config_from({PLANT_PARAMS_FILE.name: str(SHIPPED_PLANT),
                                    'slope_angle': 0.05, 'mass_platform': 10.1,
                                    'gear_ratio': 5.0})
    p = config.platform
    assert p.total_mass == pytest.approx(15.0)
    assert (p.mass_platform, p.mass_active_wheel, p.mass_passive_wheels) == (14.1, 0.5, 0.4)
    assert (p.roller_viscous_friction, p.roller_coulomb_friction) == (0.001, 0.04)
    assert p.slope_angle == 0.05 and p.rolling_resistance == 0.02
    assert config.gear_ratio == 5.0
    # Without a file the plant is the one configuration.
    plain = simulator_config_from({'mass_platform': 10.1})
    assert plain.platform == PlatformParameters()
    assert PLANT_PARAMS_FILE.default == '' and PLANT_PARAMS_FILE.reason_invalid('') is None
    assert PLANT_PARAMS_FILE.name in defaults(PHYSICS_PARAMETERS)


def test_plant_file_succeeds_taking_whole_numbers_and_ignoring_other_nodes_names(tmp_path):
    path = write(tmp_path / 'plant.yaml', '/**:\n  ros__parameters:\n    mass_platform: 14\n'
                 '    roller_radius: 0.03\n    odom_rate: 20.0\n')
    assert plant_overrides(path) == {'mass_platform': 14.0}
    assert PLANT_PARAMS_FILE.reason_invalid(path) is None


@pytest.mark.parametrize('text, reason', [
    (None, 'No such file'),
    ('/**: [', 'while parsing'),
    ('sim_node:\n  ros__parameters:\n    mass_platform: 14.1\n', 'no "/**: ros__parameters:"'),
    ('/**:\n  ros__parameters:\n    odom_rate: 20.0\n', 'names no platform parameter'),
    ('/**:\n  ros__parameters:\n    roller_coulomb_friction: -0.1\n',
     'roller_coulomb_friction: -0.1 is below the minimum 0.0'),
    ('/**:\n  ros__parameters:\n    inertia_form: lumped\n', "'lumped' is not one of"),
    ('/**:\n  ros__parameters:\n    mass_platform: heavy\n', 'mass_platform must be a float'),
    ('/**:\n  ros__parameters:\n    mass_platform: .nan\n', 'not a finite number'),
])
def test_plant_file_fails_with_the_reason(tmp_path, text, reason):
    path = str(tmp_path / 'plant.yaml') if text is None else write(tmp_path / 'plant.yaml', text)
    with pytest.raises(PlantFileError) as error:
        plant_overrides(path)
    assert reason in str(error.value) and path in str(error.value)
    # The parameter refuses it with the same reason, at start and at a set.
    assert PLANT_PARAMS_FILE.reason_invalid(path) == str(error.value)
    with pytest.raises(PlantFileError):
        simulator_config_from({PLANT_PARAMS_FILE.name: path})


def test_plant_file_succeeds_giving_the_simulator_a_plant_unlike_the_model():
    # The suite's model (11 kg, no friction) and the shipped plant, both at 10 rad/s straight
    # ahead on the flat: the plant needs the 15 kg rolling resistance,
    # C_rr M g R cos α = 0.02 · 15 · 9.80665 · 0.0176777 = 0.0520076 N·m, plus its friction
    # 0.001 · 10 + 0.04 tanh(20) = 0.05 N·m: 0.1020076 N·m per roller.
    plant = PlatformSimulator(simulator_config_from(
        {PLANT_PARAMS_FILE.name: str(SHIPPED_PLANT)}))
    plant.set_roller_speed_targets(10.0, 10.0)
    for _ in range(3000):
        plant.step(STEP)
    torques = [4.0 * plant.motor_state(axis).torque for axis in (0, 1)]
    assert torques == pytest.approx([0.1020076, 0.1020076], abs=1e-6)
    assert replace(plant.model.parameters, inertia_roller=0.0125) == replace(
        PlatformParameters.table1(), roller_viscous_friction=0.001, roller_coulomb_friction=0.04)
