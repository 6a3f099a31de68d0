"""identify's pure parts: zero-phase filter, regressor, fit, sample cleaning, bags, files.

Simulated data come from the model's own inverse dynamics (DESIGN §3, §3a) plus white
noise; the expected numbers are the plant's parameters, combined by hand as the regressor
must combine them. The plant is Table 1's robot with friction: M = 15 kg, R = 25 mm,
r = 75 mm, I_M = 0.0125, I_W = 0.0127 kg·m², so
    H_ii = (15 + 0.0125 / 0.075²) · 0.025² + 0.0127 = 17.2222 · 6.25e-4 + 0.0127 = 0.0234639,
    C_rr M g = 0.02 · 15 · 9.80665 = 2.941995 N,  b = 0.001 N·m·s/rad,  c = 0.04 N·m.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from omniball_dynamics.identification import zero_phase
from omniball_dynamics.identification.bag_io import read_joint_states
from omniball_dynamics.identification.errors import BagUnreadable, IdentificationError
from omniball_dynamics.identification.excitation import Excitation, Limits
from omniball_dynamics.identification.fit import identify, significant, split, table
from omniball_dynamics.identification.parameter_file import (configured_values,
                                                             write_parameter_file)
from omniball_dynamics.identification.regressor import Regressor
from omniball_dynamics.identification.samples import JointSamples, prepare
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_kinematics.roller_kinematics import RollerKinematics

R = 0.025
QUARTER = RollerKinematics(R, math.pi / 4)
PLANT = PlatformParameters.table1(inertia_roller=0.0127, roller_viscous_friction=0.001,
                                  roller_coulomb_friction=0.04)
TRUE_INERTIA = 17.222222 * 6.25e-4 + 0.0127
TRUE_ROLLING = 0.02 * 15 * 9.80665
RATE = 100.0
#: Torque noise [N·m]: about what the simulated drives' velocity loops leave above the
#: filter's cut-off, and 40 per-mille steps of the drive's 0x6077 (0.48 mN·m each).
NOISE = 0.02


def excitation(duration: float = 120.0, kinematics: RollerKinematics = QUARTER) -> Excitation:
    return Excitation(duration, Limits(3.0, 2.0, 150.0, 0.3), PlatformParameters(),
                      kinematics)


def simulated(duration: float = 120.0, plant: PlatformParameters = PLANT,
              kinematics: RollerKinematics = QUARTER, seed: int = 1,
              velocity: np.ndarray | None = None) -> JointSamples:
    """Return joint samples of the plant following the excitation (or ``velocity``).

    Computed exactly by inverse dynamics, with torque noise.
    """
    if velocity is None:
        t = np.arange(int(duration * RATE)) / RATE
        velocity = excitation(duration, kinematics).velocity(t)
    t = np.arange(len(velocity)) / RATE
    w = kinematics.roller_speeds(velocity)
    dw = np.gradient(w, 1.0 / RATE, axis=0)
    model = PlatformModel(kinematics, plant)
    tau = np.array([model.inverse_dynamics(a, b) for a, b in zip(w, dw)])
    rng = np.random.default_rng(seed)
    return JointSamples((1_000_000_000 + t * 1e9).astype(np.int64), np.cumsum(w, 0) / RATE,
                        w, tau + rng.normal(0.0, NOISE, tau.shape))


def configured(kinematics: RollerKinematics = QUARTER) -> PlatformModel:
    return PlatformModel(kinematics, PlatformParameters())


# -- filter ----------------------------------------------------------------------------------
def test_filter_succeeds_without_phase_shift_and_with_butterworth_gain():
    t = np.arange(2000) / RATE
    sine = np.sin(2 * math.pi * 3.0 * t)
    out = zero_phase.low_pass(sine, RATE, 8.0, 2)
    # |H|² at 3 Hz of a 2nd-order Butterworth at 8 Hz, forward and backward, bilinear:
    # (tan(0.03π) / tan(0.08π))⁴ = (0.0945278 / 0.2567564)⁴ = 0.0183719 → gain 0.981960.
    middle = slice(500, 1500)
    assert np.max(np.abs(out[middle] - 0.981960 * sine[middle])) < 1e-4   # no lag either
    # The derivative of the filtered sine: 2π · 3 · gain · cos, no shift, times the central
    # difference's own gain sin(x) / x at x = 2π · 3 / 100 = 0.188496: 0.994087.
    derivative = zero_phase.derivative(out, RATE)
    expected = 2 * math.pi * 3.0 * 0.981960 * 0.994087 * np.cos(2 * math.pi * 3.0 * t)
    assert np.max(np.abs(derivative[middle] - expected[middle])) < 1e-3
    # The cut-off's −6 dB (|H|² = ½) holds at 8 Hz itself.
    at_cutoff = zero_phase.low_pass(np.sin(2 * math.pi * 8.0 * t), RATE, 8.0, 2)
    assert np.max(np.abs(at_cutoff[middle])) == pytest.approx(0.5, abs=2e-3)


def test_filter_fails_at_or_above_nyquist():
    with pytest.raises(ValueError, match='Nyquist'):
        zero_phase.low_pass(np.zeros(10), 100.0, 50.0)


# -- regressor -------------------------------------------------------------------------------
@pytest.mark.parametrize('angle', [math.pi / 4, 0.6])
def test_regressor_succeeds_reproducing_inverse_dynamics(angle):
    kinematics = RollerKinematics(R, angle)
    model = PlatformModel(kinematics, PLANT)
    regressor = Regressor(kinematics)
    rng = np.random.default_rng(3)
    w, dw = rng.normal(0, 20, (50, 2)), rng.normal(0, 30, (50, 2))
    predicted = regressor.columns(w, dw) @ regressor.parameters_of(model)
    expected = np.array([model.inverse_dynamics(a, b) for a, b in zip(w, dw)])
    assert predicted == pytest.approx(expected, abs=1e-12)


def test_regressor_succeeds_combining_masses_and_inertias_at_quarter_pi():
    # cos 2α = 0 at π/4: no column separates M_eff from I_W.
    assert Regressor(QUARTER).names == ('roller_inertia', 'rolling_force', 'viscous_friction',
                                        'coulomb_friction')
    assert Regressor(QUARTER).combined
    # At 0.6 rad, cos 1.2 = 0.362: the rollers' inertias couple, and M_eff has a column.
    assert 'effective_mass' in Regressor(RollerKinematics(R, 0.6)).names


# -- fit -------------------------------------------------------------------------------------
def test_fit_succeeds_recovering_the_identifiable_quantities():
    result = identify(prepare(simulated()), configured())
    # Tolerances: 0.5 % of H_ii and 3 % of each other term. Noise of 0.02 N·m over
    # 18 000 roller samples gives standard errors of about 0.02 % and 0.3-0.5 % (printed
    # in the table; the residuals are filtered, hence correlated, so the true scatter is
    # some 2.5 times that); the configured model (H_ii 12 % low, no friction) fails them.
    assert result.estimate('roller_inertia').value == pytest.approx(TRUE_INERTIA, rel=5e-3)
    assert result.estimate('rolling_force').value == pytest.approx(TRUE_ROLLING, rel=0.03)
    assert result.estimate('viscous_friction').value == pytest.approx(0.001, rel=0.03)
    assert result.estimate('coulomb_friction').value == pytest.approx(0.04, rel=0.03)
    for estimate in result.estimates:
        low, high = estimate.interval
        assert low < estimate.value < high and estimate.standard_error > 0
    # The noise is what is left: residual RMS near 0.02 N·m less what the 8 Hz filter takes
    # out of white noise sampled at 100 Hz (about 0.39 of it passes, √0.15).
    assert 0.3 * NOISE < result.residual_rms < NOISE
    assert result.held_out_rms['identified'] < 0.2 * result.held_out_rms['configured']
    assert 1.0 <= result.condition_number < 50.0


def test_fit_succeeds_identifying_the_effective_mass_off_quarter_pi():
    kinematics = RollerKinematics(R, 0.6)
    result = identify(prepare(simulated(kinematics=kinematics)), configured(kinematics))
    # M_eff = 15 + 0.0125 / 0.075² = 17.2222 kg, within 3 %.
    assert result.estimate('effective_mass').value == pytest.approx(17.2222, rel=0.03)
    parts = split(result, PlatformParameters(), 15.0)
    assert parts.parameters.inertia_roller == pytest.approx(0.0127, rel=0.05)


def test_split_succeeds_summing_to_the_weighed_mass():
    result = identify(prepare(simulated()), configured())
    weighed = split(result, PlatformParameters(), 15.0).parameters
    assert weighed.total_mass == pytest.approx(15.0)
    assert weighed.mass_active_wheel == 0.5 and weighed.mass_passive_wheels == 0.4
    # I_W = H_ii − (15 + 2.2222) · 6.25e-4 → 0.0127 of the plant; C_rr = 2.942 / (15 g) = 0.02.
    assert weighed.inertia_roller == pytest.approx(0.0127, rel=0.02)
    assert weighed.rolling_resistance == pytest.approx(0.02, rel=0.03)
    kept = split(result, PlatformParameters(), None).parameters
    assert kept.total_mass == pytest.approx(11.0)
    # The 4 kg not weighed go to I_W: 0.0127 + 4 · 6.25e-4 = 0.0152; C_rr M is kept.
    assert kept.inertia_roller == pytest.approx(0.0152, rel=0.02)
    # Equal up to the rounding of each value to its standard error's second digit (its
    # relative size here: under 1e-4).
    assert kept.rolling_resistance * 11.0 == pytest.approx(weighed.rolling_resistance * 15.0,
                                                           rel=1e-4)
    # Both give one feedforward: the products are what the torques need.
    w, dw = np.array([12.0, -5.0]), np.array([30.0, 10.0])
    assert PlatformModel(QUARTER, kept).inverse_dynamics(w, dw) == pytest.approx(
        PlatformModel(QUARTER, weighed).inverse_dynamics(w, dw), rel=1e-4)


def test_split_fails_on_a_mass_the_inertia_cannot_hold():
    result = identify(prepare(simulated()), configured())
    # H_ii = 0.02346 kg·m² holds at most 0.02346 / 6.25e-4 − 2.22 = 35.3 kg.
    with pytest.raises(IdentificationError, match='too large'):
        split(result, PlatformParameters(), 40.0)


def test_fit_fails_when_the_robot_never_moved():
    still = simulated(velocity=np.zeros((3000, 2)))
    with pytest.raises(IdentificationError, match='never moved'):
        identify(prepare(still), configured())


def test_fit_fails_naming_the_quantity_a_run_does_not_excite():
    # Along roller 2's axis only (vx = -vy: w2 = 0): roller 1's share of the rolling
    # resistance is R sign(w1), the Coulomb term's σ(w1) ≈ sign(w1), so the two columns
    # coincide; and a speed that never changes leaves the inertia unexcited.
    t = np.arange(6000) / RATE
    speed = 0.5 * np.sin(2 * math.pi * 0.1 * t)
    with pytest.raises(IdentificationError) as error:
        identify(prepare(simulated(velocity=np.column_stack((speed, -speed)))), configured())
    assert 'rolling_force' in str(error.value) and 'x and y together' in str(error.value)
    steady = np.column_stack((np.full(6000, 0.4), np.zeros(6000)))
    with pytest.raises(IdentificationError, match='roller_inertia .* not excited'):
        identify(prepare(simulated(velocity=steady)), configured())


def test_table_succeeds_printing_no_digits_the_error_does_not_support():
    assert significant(0.0234639123, 3.6e-6) == '0.0234639'
    assert significant(2.94199, 0.0123) == '2.942'
    text = table(identify(prepare(simulated()), configured()))
    for label in ('roller_inertia', 'std error', '95 % interval', 'condition number',
                  'residual RMS', 'held-out', 'configured', 'identified'):
        assert label in text


# -- samples ---------------------------------------------------------------------------------
def test_samples_succeed_dropping_and_counting_bad_ones():
    clean = simulated(20.0)
    stamps = clean.stamps_ns.copy()
    efforts = clean.efforts.copy()
    efforts[100, 0] = math.nan                       # 1 non-finite
    stamps[201] = stamps[200]                        # 1 duplicate
    stamps[301] = stamps[299] - 1                    # 1 back in time
    stamps[1000:] += 2_000_000_000                   # a 2 s gap: 2 segments
    prepared = prepare(JointSamples(stamps, clean.positions, clean.velocities, efforts))
    assert prepared.dropped['non-finite'] == 1
    assert prepared.dropped['duplicate'] == 1
    assert prepared.dropped['out of order'] == 1
    assert prepared.dropped['gaps split'] == 1
    assert len(prepared.segments) == 2
    assert prepared.sample_rate == pytest.approx(RATE)
    for segment in prepared.segments:
        assert np.all(np.isfinite(segment.torques))
        assert np.all(np.diff(segment.time) > 0)


# -- bags written by rosbags itself ----------------------------------------------------------
def write_bag(path: Path, storage: str, samples: JointSamples, names=('roller_1_joint',
              'roller_2_joint'), topic='/joint_states', nan_effort: bool = False) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    joint_state = store.types['sensor_msgs/msg/JointState']
    header = store.types['std_msgs/msg/Header']
    stamp_type = store.types['builtin_interfaces/msg/Time']
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        connection = writer.add_connection(topic, joint_state.__msgtype__, typestore=store)
        for k, ns in enumerate(samples.stamps_ns.tolist()):
            effort = [math.nan, math.nan] if nan_effort else samples.efforts[k]
            # A third joint first: names are matched, not taken by position.
            msg = joint_state(header=header(stamp=stamp_type(sec=ns // 10**9,
                                                             nanosec=ns % 10**9),
                                            frame_id=''),
                              name=['yaw_joint', *names],
                              position=np.array([0.0, *samples.positions[k]]),
                              velocity=np.array([0.0, *samples.velocities[k]]),
                              effort=np.array([0.0, *effort]))
            writer.write(connection, ns, store.serialize_cdr(msg, joint_state.__msgtype__))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_bag_succeeds_read_from_rosbags_own_writer(tmp_path, storage):
    samples = simulated(10.0)
    write_bag(tmp_path / 'bag', storage, samples)
    read = read_joint_states(tmp_path / 'bag')
    assert read.messages == len(samples.stamps_ns)
    assert np.array_equal(read.samples.stamps_ns, samples.stamps_ns)
    assert read.samples.velocities == pytest.approx(samples.velocities)
    assert read.samples.efforts == pytest.approx(samples.efforts)


def test_bag_fails_without_joint_states_unknown_names_or_efforts(tmp_path):
    samples = simulated(8.0)
    write_bag(tmp_path / 'other', 'mcap', samples, topic='/elsewhere')
    with pytest.raises(IdentificationError, match='no /joint_states .*elsewhere'):
        read_joint_states(tmp_path / 'other')
    write_bag(tmp_path / 'names', 'mcap', samples, names=('left', 'right'))
    with pytest.raises(IdentificationError, match='names both roller_1_joint.*left, right'):
        read_joint_states(tmp_path / 'names')
    write_bag(tmp_path / 'nan', 'sqlite3', samples, nan_effort=True)
    with pytest.raises(IdentificationError, match='0x6077'):
        read_joint_states(tmp_path / 'nan')


def test_bag_fails_unreadable(tmp_path):
    (tmp_path / 'broken').mkdir()
    (tmp_path / 'broken' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [')
    for path in (tmp_path / 'broken', tmp_path / 'absent'):
        with pytest.raises(BagUnreadable):
            read_joint_states(path)


# -- excitation ------------------------------------------------------------------------------
def test_excitation_succeeds_within_the_limits_and_ends_at_rest():
    run = excitation(60.0)
    t = np.arange(0.0, run.total, 1e-3)
    v = run.velocity(t)
    a = np.gradient(v, 1e-3, axis=0)
    # 0.6 of each limit: 1.8 m/s, 1.2 m/s² (the traction bound (0.7 · 0.8 · 0.5 − 0.02) g
    # = 2.55 m/s² is above the 2 m/s² limit), 90 rad/s.
    assert np.max(np.hypot(*v.T)) <= 1.8 + 1e-9
    assert np.max(np.hypot(*a.T)) <= 1.2 * 1.01   # sampled at 200 Hz when scaled
    assert np.max(np.abs(QUARTER.roller_speeds(v))) <= 90.0
    assert np.all(v[t >= run.duration] == 0.0)
    # Both rollers turn both ways: each reverses.
    w = QUARTER.roller_speeds(v)
    assert np.all(np.min(w, axis=0) < -1.0) and np.all(np.max(w, axis=0) > 1.0)


# -- parameter file --------------------------------------------------------------------------
def test_parameter_file_succeeds_as_a_params_file_for_every_node(tmp_path):
    path = tmp_path / 'identified.yaml'
    write_parameter_file(path, QUARTER, PLANT, ['from a test'])
    document = yaml.safe_load(path.read_text())
    values = document['/**']['ros__parameters']
    assert values['mass_platform'] == 14.1 and values['roller_coulomb_friction'] == 0.04
    assert values['roller_radius'] == R and values['inertia_form'] == 'rolling'
    assert PlatformParameters.from_values(configured_values(path)) == PLANT
    # A small value in exponent form stays a float for YAML 1.1 readers (PyYAML, ROS 2):
    # 5e-05 without a point would be read back as a string.
    tiny = PlatformParameters(roller_viscous_friction=5e-05, inertia_roller=1e-05)
    write_parameter_file(path, QUARTER, tiny, [])
    values = yaml.safe_load(path.read_text())['/**']['ros__parameters']
    assert values['roller_viscous_friction'] == 5e-05 and values['inertia_roller'] == 1e-05
