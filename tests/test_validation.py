"""`validate` reproduces §5 of the paper.

Every figure and the report, numbers checked against hand derivations.
"""

from __future__ import annotations

import json
import math
import subprocess

import pytest
from support import VENV_BIN

G = 9.80665
R = 0.025
M = 11.0
FIGURES = ('fig8_path.png', 'fig9_displacement.png', 'fig12_slope_torque.png', 'congruence.png',
           'friction.png')
#: Bound of one `validate` run [s]; pytest-timeout counts the module fixture's run into the
#: first test, so its backstop must outlast a run and the test after it.
VALIDATE_TIMEOUT = 300
pytestmark = pytest.mark.timeout(VALIDATE_TIMEOUT + 300)


def run_validate(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(VENV_BIN / 'validate'), *args], capture_output=True, text=True,
                          timeout=VALIDATE_TIMEOUT)


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    output = tmp_path_factory.mktemp('validation')
    result = run_validate('--output-dir', str(output))
    assert result.returncode == 0, result.stderr
    return output, json.loads((output / 'validation.json').read_text())


def test_validate_succeeds_writing_every_figure_and_the_report(report):
    output, _ = report
    for figure in FIGURES:
        data = (output / figure).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, figure
    markdown = (output / 'report.md').read_text()
    for figure in FIGURES:
        assert f']({figure})' in markdown
    for where in ('Eq. 5–8', 'Eq. 7', 'Eq. 10', 'Eq. 17', 'Eq. 22', '§5.2 τ_i', 'Table 1',
                  '| drive-train friction b, c | 0 N·m·s/rad, 0 N·m |',
                  'Drive-train friction: a plant unlike the model'):
        assert where in markdown


def test_kinematic_numbers_succeed_against_hand_derivation(report):
    _, numbers = report
    # 2 m + 1 m + 1 m + √2 m.
    assert numbers['path_length'] == pytest.approx(4.0 + math.sqrt(2.0))
    assert numbers['path_deviation_corrected'] < 1e-9
    # Printed Eq. 10: w1 + w2 = vx/(R cos α), so v = (vx, vx): y copies x; at the corner
    # (2, 0) of the path the printed platform is at (2, 2), 2 m away.
    assert numbers['path_deviation_printed'] == pytest.approx(2.0, abs=1e-9)


def test_slope_numbers_succeed_against_hand_derivation(report):
    _, numbers = report
    # At 30°: (√2/2) R M g sin β = 0.70711 · 0.025 · 11 · 9.80665 · 0.5 = 0.95347 N·m,
    # the printed gravity term without R: 38.139 N.
    assert numbers['holding_torque_at_max_slope'] == pytest.approx(0.95347, abs=1e-5)
    assert numbers['printed_gravity_term_at_max_slope'] == pytest.approx(38.139, abs=1e-3)
    # The ball grips until tan β = μ_T λ = 0.4, β = 21.80°; the first 0.5° sample past it.
    assert numbers['slip_from_deg'] == pytest.approx(22.0)


def test_congruence_succeeds_rolling_and_shows_the_slip(report):
    _, numbers = report
    # Rolling: the simulator's platform moves by J w of its own roller speeds (Eq. 9–12),
    # so the kinematic integration of those speeds lands on the ground truth.
    assert numbers['congruence_model_max'] < 1e-9
    # Motors and loops track the limited commands closely, but not perfectly (> 0).
    assert 0.0 < numbers['congruence_tracking_max'] < 0.005
    # μ_T = 0.1: the ball passes at most 0.1 · 0.5 · g = 0.49 m/s² of the 2 m/s² ramp to
    # 0.5 m/s. Over that 0.25 s ramp the rollers roll 0.5 · 0.25 / 2 = 0.0625 m while the
    # platform moves at most 0.49 · 0.25² / 2 = 0.0153 m: odometry is ahead by ≥ 0.047 m.
    assert numbers['slippery_odometry_error_max'] > 0.047


def test_friction_numbers_succeed_against_hand_derivation(report):
    _, numbers = report
    # The shipped plant: 14.1 + 0.5 + 0.4 kg, b = 0.001 N·m·s/rad, c = 0.04 N·m.
    assert numbers['plant_params_file'].endswith('plant_table1_friction.yaml')
    assert numbers['plant_total_mass'] == pytest.approx(15.0)
    assert (numbers['plant_viscous_friction'], numbers['plant_coulomb_friction']) == \
        (0.001, 0.04)
    # 1 m/s straight ahead: w = 1 / (√2 R) = 28.2843 rad/s; b w + c tanh(w / 0.5)
    # = 0.0282843 + 0.04 · 1 = 0.0682843 N·m.
    assert numbers['plant_friction_torque'] == pytest.approx(0.0682843, abs=1e-7)
    # Cruising at 0.5 m/s straight ahead (w = 14.1421 rad/s): the plant needs
    # C_rr · 15 kg · g · R cos α = 0.02 · 15 · 9.80665 · 0.0176777 = 0.0520076 N·m plus its
    # friction 0.0141421 + 0.04 = 0.0541421: 0.1061497 N·m; the configured model (11 kg, no
    # friction) feeds 0.02 · 11 · 9.80665 · 0.0176777 = 0.0381389: 0.0680108 N·m missing,
    # which the loops' integrators supply. The plant's own model misses nothing.
    assert numbers['cruise_torque_error_configured'] == pytest.approx([0.0680108] * 2,
                                                                      abs=1e-5)
    assert numbers['cruise_torque_error_plant_model'] == pytest.approx([0.0, 0.0], abs=1e-6)
    assert numbers['torque_error_rms_plant_model'] < numbers['torque_error_rms_configured']


def test_errata_succeed_against_hand_derivation(report):
    _, numbers = report
    errata = {e['key']: e for e in numbers['errata']}
    # w = (-10, 10): corrected vy = R sin α (w2 - w1) = 0.025 · 0.70711 · 20 = 0.35355 m/s;
    # printed vy = R sin α (w1 + w2) = 0.
    assert errata['eq10']['printed_value'] == pytest.approx(0.0, abs=1e-12)
    assert errata['eq10']['corrected_value'] == pytest.approx(0.35355, abs=1e-5)
    assert errata['eq10_det']['printed_value'] == pytest.approx(0.0, abs=1e-15)
    assert errata['eq10_det']['corrected_value'] == pytest.approx(R ** 2)
    assert errata['eq7']['printed_value'] == pytest.approx(-1.0)
    assert errata['eq7']['corrected_value'] == pytest.approx(1.0)
    assert errata['eq5_8']['printed_value'] > 0.1
    assert errata['eq5_8']['corrected_value'] < 1e-12
    assert errata['eq17']['printed_value'] == pytest.approx(-1.0)
    assert errata['eq17']['corrected_value'] == pytest.approx(1.0)
    # β = 10°: (√2/2) M g sin β = 13.2455 N printed; × R = 0.331138 N·m.
    sin10 = math.sin(math.radians(10.0))
    assert errata['torque_units']['printed_value'] == pytest.approx(
        math.sqrt(0.5) * M * G * sin10, rel=1e-9)
    assert errata['torque_units']['corrected_value'] == pytest.approx(
        math.sqrt(0.5) * R * M * G * sin10, rel=1e-9)
    # μ_T F_n = 0.8 · 0.5 · 11 · g · cos 10° = 42.494 N.
    assert errata['friction_term']['printed_value'] == pytest.approx(42.494, abs=1e-3)
    # 15 kg instead of 11 kg scales the holding torque by 15/11.
    assert errata['mass']['corrected_value'] == pytest.approx(
        errata['mass']['printed_value'] * 15.0 / 11.0)
    # H₁₁ = M R² + I_W = 0.019375; rolling: (M + I_M/r²) R² + I_W = 0.0207639 kg·m².
    assert errata['eq22']['printed_value'] == pytest.approx(0.019375)
    assert errata['eq22']['corrected_value'] == pytest.approx(
        (M + 0.0125 / 0.075 ** 2) * R ** 2 + 0.0125)


def test_validate_succeeds_with_table1_mass(tmp_path):
    result = run_validate('--output-dir', str(tmp_path), '--mass-model', 'table1',
                          '--slope-max-deg', '20')
    assert result.returncode == 0, result.stderr
    numbers = json.loads((tmp_path / 'validation.json').read_text())
    assert numbers['total_mass'] == pytest.approx(15.0)
    # 15 kg at 20°: 0.70711 · 0.025 · 15 · 9.80665 · 0.34202 = 0.88938 N·m.
    assert numbers['holding_torque_at_max_slope'] == pytest.approx(0.88938, abs=1e-5)


def test_validate_fails_clearly_on_a_plant_file_it_cannot_take(tmp_path):
    plant = tmp_path / 'plant.yaml'
    plant.write_text('/**:\n  ros__parameters:\n    roller_viscous_friction: -1.0\n')
    result = run_validate('--output-dir', str(tmp_path), '--plant-params-file', str(plant))
    assert result.returncode == 2
    assert 'roller_viscous_friction: -1.0 is below the minimum 0.0' in result.stderr


def test_validate_fails_clearly_on_an_impossible_slope(tmp_path):
    result = run_validate('--output-dir', str(tmp_path), '--slope-max-deg', '95')
    assert result.returncode == 2
    assert 'slope-max-deg' in result.stderr
