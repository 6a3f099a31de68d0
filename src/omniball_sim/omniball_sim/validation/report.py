"""`validate`: reproduce the paper's numerical validation (§5) with the corrections.

Writes PNG figures, ``report.md`` and ``validation.json`` (the report's numbers, for
tools and tests) to the output directory.

    validate --output-dir out/validation [--slope-max-deg 30] [--mass-model paper|table1]
             [--plant-params-file FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
from dataclasses import asdict, replace
from pathlib import Path

import matplotlib

matplotlib.use('Agg')  # files only: no display on a robot or a CI machine
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from omniball_common.parameter_spec import GEOMETRY_PARAMETERS, defaults  # noqa: E402
from omniball_dynamics.platform_model import (COULOMB_SMOOTHING_SPEED, GRAVITY,  # noqa: E402
                                              PlatformModel, PlatformParameters)
from omniball_dynamics.slope_torque import slope_torque_curve  # noqa: E402
from omniball_kinematics.reference_path import PAPER_FIG8_PATH, path_length  # noqa: E402
from omniball_kinematics.roller_kinematics import RollerKinematics  # noqa: E402
from omniball_kinematics.sheth_uicker_frames import PlatformGeometry  # noqa: E402
from omniball_sim.robot.parameters import (PLANT_PARAMS_FILE, TABLE1_FRICTION_PLANT,  # noqa: E402
                                           shipped_config_file, simulator_config_from)
from omniball_sim.validation.congruence import Congruence, run_congruence  # noqa: E402
from omniball_sim.validation.errata import Erratum, compute_errata  # noqa: E402
from omniball_sim.validation.kinematic_validation import (KinematicValidation,  # noqa: E402
                                                          validate_kinematics)

#: The slope at which the errata table compares printed and corrected torques.
ERRATA_SLOPE_DEG = 10.0
#: A floor too slippery for cmd_vel_node's default 2 m/s²: grip μ_T λ g = 0.49 m/s²
#: with the default λ.
SLIPPERY_TRACTION = 0.1
#: The speed straight ahead at which the report states the plant's friction torque [m/s].
FRICTION_REPORT_SPEED = 1.0
#: The cruise of the path's first segment (0.5 m/s straight ahead, from 0 to 4 s) on which
#: the report states the torque the configured feedforward misses [s]: its last second.
CRUISE_WINDOW = (3.0, 4.0)


def plot_path(validation: KinematicValidation, path: Path) -> None:
    figure, axes = plt.subplots(figsize=(6, 5))
    axes.plot(*validation.commanded.T, 'k-', linewidth=2)
    axes.plot(*validation.commanded[0], 'go', label='start')
    axes.set(xlabel='x [m]', ylabel='y [m]', title='Fig. 8: path to follow (heading held at 0)')
    axes.axis('equal')
    axes.grid(True)
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_displacement(validation: KinematicValidation, path: Path) -> None:
    figure, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    t = validation.times
    for index, axis_name in enumerate('xy'):
        axes[index].plot(t, validation.commanded[:, index], 'k-', linewidth=4, alpha=0.25,
                         label='commanded')
        axes[index].plot(t, validation.corrected[:, index], 'b-', label='Eq. 9–12 corrected')
        axes[index].plot(t, validation.printed[:, index], 'r--', label='Eq. 10 as printed')
        axes[index].set(xlabel='time [s]', ylabel=f'{axis_name} [m]',
                        title=f'Fig. 9: displacement along {axis_name}')
        axes[index].grid(True)
        axes[index].legend(fontsize=8)
    plane = axes[2]
    plane.plot(*validation.commanded.T, 'k-', linewidth=4, alpha=0.25, label='path to follow')
    plane.plot(*validation.corrected.T, 'b-', label='corrected Eq. 10')
    plane.plot(*validation.printed.T, 'r--', label='Eq. 10 as printed')
    plane.set(xlabel='x [m]', ylabel='y [m]', title='Fig. 9: displacement in the plane')
    plane.axis('equal')
    plane.grid(True)
    plane.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_slope_torque(curve, path: Path) -> None:
    degrees = np.degrees(curve.slope_angles)
    figure, left = plt.subplots(figsize=(7, 4.5))
    left.plot(degrees, curve.torque[:, 0], 'b-', linewidth=2,
              label='corrected τ1 = τ2 (lever arm R) [N·m]')
    slipping = degrees[curve.traction_margin < 0.0]
    if slipping.size:
        left.axvspan(slipping[0], degrees[-1], color='orange', alpha=0.15,
                     label='traction margin < 0: the ball slips')
    left.set(xlabel='slope inclination β [deg]', ylabel='roller torque [N·m]',
             title='Fig. 12: roller torque to hold the platform on a slope')
    left.grid(True)
    right = left.twinx()
    right.plot(degrees, curve.printed.gravity_term[:, 0], 'r--',
               label='printed gravity term ½mg(…)/h [N]')
    right.plot(degrees, curve.printed.total[:, 0], 'r:',
               label='printed τ total incl. μ_T F_n [mixed N, N·m]')
    right.set_ylabel('printed formula [N]', color='r')
    handles = left.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    labels = left.get_legend_handles_labels()[1] + right.get_legend_handles_labels()[1]
    left.legend(handles, labels, fontsize=8, loc='upper left')
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_congruence(rolling: Congruence, slipping: Congruence, path: Path) -> None:
    figure, (plane, errors) = plt.subplots(1, 2, figsize=(12, 4.8))
    plane.plot(*rolling.commanded.T, 'k-', linewidth=4, alpha=0.25,
               label='kinematic integration of the commands')
    plane.plot(*rolling.ground_truth.T, 'b-', label='simulator ground truth')
    plane.plot(*slipping.ground_truth.T, 'r-',
               label=f'ground truth, μ_T = {SLIPPERY_TRACTION} (slips)')
    plane.plot(*slipping.measured_kinematic.T, 'r--',
               label=f'roller odometry, μ_T = {SLIPPERY_TRACTION}')
    plane.set(xlabel='x [m]', ylabel='y [m]', title='Forward dynamics against kinematics')
    plane.axis('equal')
    plane.grid(True)
    plane.legend(fontsize=8)
    errors.semilogy(rolling.times, np.maximum(rolling.tracking_error, 1e-9), 'b-',
                    label='ground truth − commanded kinematics')
    errors.semilogy(slipping.times, np.maximum(slipping.model_error, 1e-9), 'r--',
                    label=f'ground truth − roller odometry, μ_T = {SLIPPERY_TRACTION}')
    errors.set(xlabel='time [s]', ylabel='distance [m]', title='Departure from the kinematics')
    errors.grid(True, which='both')
    errors.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_friction(configured: Congruence, plant: Congruence, path: Path) -> None:
    figure, (torque, speed) = plt.subplots(1, 2, figsize=(12, 4.5))
    torque.plot(configured.roller_times, configured.roller_torques[:, 0], 'k-', linewidth=2,
                alpha=0.4, label='delivered by the motor (plant), per period')
    torque.plot(configured.roller_times, configured.feedforward[:, 0], 'r--',
                label='feedforward, configured model')
    torque.plot(plant.roller_times, plant.feedforward[:, 0], 'b:',
                label="feedforward, plant's model")
    torque.set(xlabel='time [s]', ylabel='roller 1 torque [N·m]',
               title='Drive-train friction: torque at roller 1')
    torque.grid(True)
    torque.legend(fontsize=8)
    for run, style, label in ((configured, 'r-', 'configured model'),
                              (plant, 'b-', "plant's model")):
        speed.plot(run.roller_times, run.roller_setpoints[:, 0] - run.roller_speeds[:, 0], style,
                   label=f'feedforward from the {label}')
    speed.set(xlabel='time [s]', ylabel='setpoint − speed [rad/s]',
              title='Roller 1 velocity tracking error')
    speed.grid(True)
    speed.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def errata_table(errata: list[Erratum]) -> str:
    rows = ['| where | printed | used instead | check | printed gives | corrected gives |',
            '|---|---|---|---|---|---|']
    for e in errata:
        unit = f' {e.unit}' if e.unit else ''
        cells = [e.where, e.printed, e.used_instead, e.check, f'{e.printed_value:.6g}',
                 f'{e.corrected_value:.6g}{unit}']
        # A bare | inside a cell (|v|) would end the cell.
        rows.append('| ' + ' | '.join(c.replace('|', '\\|') for c in cells) + ' |')
    return '\n'.join(rows)


def build_report(output: Path, slope_max_deg: float, parameters: PlatformParameters,
                 plant_file: Path | None = None) -> dict:
    """Write every figure and the report; return the numbers the report states.

    :param plant_file: a plant parameter file (``plant_params_file``) for the friction
        section; None: the one omniball_sim ships (Table 1's 15 kg with friction).
    """
    plant_file = plant_file or shipped_config_file(TABLE1_FRICTION_PLANT)
    output.mkdir(parents=True, exist_ok=True)
    geometry_defaults = defaults(GEOMETRY_PARAMETERS)
    kinematics = RollerKinematics(geometry_defaults['roller_radius'],
                                  geometry_defaults['roller_angle'])
    geometry = PlatformGeometry()

    kinematic = validate_kinematics(PAPER_FIG8_PATH, kinematics)
    plot_path(kinematic, output / 'fig8_path.png')
    plot_displacement(kinematic, output / 'fig9_displacement.png')

    slopes = np.radians(np.linspace(0.0, slope_max_deg, 61))
    curve = slope_torque_curve(slopes, kinematics, parameters)
    plot_slope_torque(curve, output / 'fig12_slope_torque.png')
    slipping_slopes = curve.slope_angles[curve.traction_margin < 0.0]

    config = simulator_config_from({**geometry_defaults, **asdict(parameters)})
    rolling = run_congruence(PAPER_FIG8_PATH, config)
    slipping = run_congruence(PAPER_FIG8_PATH, config, traction_coefficient=SLIPPERY_TRACTION)
    plot_congruence(rolling, slipping, output / 'congruence.png')

    # The same path on a plant unlike the model: the feedforward of the configured model (as
    # dynamics_node computes it, without the rotors it does not know) against the plant's.
    plant_config = simulator_config_from({**geometry_defaults, **asdict(parameters),
                                          PLANT_PARAMS_FILE.name: str(plant_file)})
    configured = run_congruence(PAPER_FIG8_PATH, plant_config,
                                feedforward_model=PlatformModel(kinematics, parameters))
    matched = run_congruence(PAPER_FIG8_PATH, plant_config)
    plot_friction(configured, matched, output / 'friction.png')
    plant = plant_config.platform
    plant_model = PlatformModel(kinematics, plant)
    ahead = kinematics.roller_speeds(np.array([FRICTION_REPORT_SPEED, 0.0]))

    errata = compute_errata(kinematics, parameters, geometry, math.radians(ERRATA_SLOPE_DEG))
    numbers = {
        'roller_radius': kinematics.roller_radius,
        'roller_angle': kinematics.roller_angle,
        'total_mass': parameters.total_mass,
        'path_length': path_length(PAPER_FIG8_PATH),
        'path_deviation_corrected': kinematic.max_deviation('corrected'),
        'path_deviation_printed': kinematic.max_deviation('printed'),
        'slope_max_deg': slope_max_deg,
        'holding_torque_at_max_slope': float(curve.torque[-1, 0]),
        'printed_gravity_term_at_max_slope': float(curve.printed.gravity_term[-1, 0]),
        'slip_from_deg': float(np.degrees(slipping_slopes[0])) if slipping_slopes.size
        else None,
        'congruence_tracking_max': float(rolling.tracking_error.max()),
        'congruence_model_max': float(rolling.model_error.max()),
        'slippery_traction': SLIPPERY_TRACTION,
        'slippery_odometry_error_max': float(slipping.model_error.max()),
        'slippery_odometry_error_final': float(slipping.model_error[-1]),
        'plant_params_file': str(plant_file),
        'plant_total_mass': plant.total_mass,
        'plant_viscous_friction': plant.roller_viscous_friction,
        'plant_coulomb_friction': plant.roller_coulomb_friction,
        'friction_report_speed': FRICTION_REPORT_SPEED,
        'plant_friction_torque': float(plant_model.friction_torque(ahead)[0]),
        'speed_error_rms_configured': configured.speed_error_rms,
        'speed_error_rms_plant_model': matched.speed_error_rms,
        'torque_error_rms_configured': configured.torque_error_rms,
        'torque_error_rms_plant_model': matched.torque_error_rms,
        'cruise_window': list(CRUISE_WINDOW),
        'cruise_torque_error_configured': configured.torque_error_between(*CRUISE_WINDOW).tolist(),
        'cruise_torque_error_plant_model': matched.torque_error_between(*CRUISE_WINDOW).tolist(),
        'errata': [asdict(e) for e in errata],
    }
    (output / 'validation.json').write_text(json.dumps(numbers, indent=2))
    (output / 'report.md').write_text(render_markdown(numbers, parameters, errata))
    return numbers


def render_markdown(numbers: dict, parameters: PlatformParameters,
                    errata: list[Erratum]) -> str:
    p = parameters
    cruise = numbers['cruise_window']
    configured_cruise = float(np.mean(numbers['cruise_torque_error_configured']))
    plant_cruise = float(np.mean(numbers['cruise_torque_error_plant_model']))
    slip = (f'the ball slips from β = {numbers["slip_from_deg"]:.1f}° on (traction margin < 0)'
            if numbers['slip_from_deg'] is not None else
            f'the ball grips over the whole range up to {numbers["slope_max_deg"]:.0f}°')
    return f"""# omniball validation report

Reproduces the numerical validation of Filomeno Amador & Castillo Castañeda (2022), §5, with
the corrected model of DESIGN §2–3. Generated by `validate`; every number below is also in
`validation.json`.

## Parameters and assumptions

| quantity | value | source |
|---|---|---|
| roller radius R | {numbers['roller_radius']:.4g} m | assumption (the paper gives none) |
| roller angle α | {math.degrees(numbers['roller_angle']):.1f}° | paper §4.1 |
| ball radius r | {p.ball_radius:.4g} m | assumption |
| masses M_p, M_RA, M_RP | {p.mass_platform:.4g}, {p.mass_active_wheel:.4g}, \
{p.mass_passive_wheels:.4g} kg (M = {numbers['total_mass']:.4g} kg) | paper §5.2 (Table 1: 15 kg) |
| inertias I_R, I_M, I_W | {p.inertia_robot:.4g}, {p.inertia_ball:.4g}, \
{p.inertia_roller:.4g} kg·m² | paper §5.2 (placeholders) |
| C_rr, μ_T, λ | {p.rolling_resistance:.3g}, {p.traction_coefficient:.3g}, \
{p.active_wheel_load_share:.3g} | assumptions |
| drive-train friction b, c | {p.roller_viscous_friction:.3g} N·m·s/rad, \
{p.roller_coulomb_friction:.3g} N·m | DESIGN §3a (0: the paper's model has none) |
| inertia form | {p.inertia_form} | DESIGN §3 (ball rolls at \\|v\\|/r) |

## Fig. 8 and Fig. 9: kinematics (§5.1)

![Fig. 8](fig8_path.png)
![Fig. 9](fig9_displacement.png)

The path ({numbers['path_length']:.3f} m, heading held) is driven by the roller speeds of the
inverse kinematics. Integrating Eq. 9 with the corrected Eq. 10 reproduces it to
{numbers['path_deviation_corrected']:.2e} m. With Eq. 10 as printed, vx and vy are both
proportional to w1 + w2: the platform can only move along one diagonal and ends
{numbers['path_deviation_printed']:.3f} m away from the path at worst.

## Fig. 12: torque against inclination (§5.2)

![Fig. 12](fig12_slope_torque.png)

Holding the platform straight uphill on {numbers['slope_max_deg']:.0f}° takes
{numbers['holding_torque_at_max_slope']:.4f} N·m per roller: the printed gravity term,
{numbers['printed_gravity_term_at_max_slope']:.3f} N, times the lever arm R that the printed
formula lacks. The printed μ_T F_n is the grip limit of the ball, not a load; with it,
{slip}. At rest the drive-train friction adds nothing (its smooth sign σ(0) = 0); climbing at
a speed it adds b w + c σ(w) per roller (next section).

## Kinematic–dynamic congruence

![congruence](congruence.png)

The same path, its velocity commands limited as cmd_vel_node limits them, drives the
simulator: each drive's velocity loop tracks its roller speed with the model's feedforward
torque, and the platform moves by the Lagrange model's forward dynamics. The ground truth
stays within {numbers['congruence_tracking_max'] * 1000:.2f} mm of the kinematic integration of
the commands (the lag of motors and loops), and within {numbers['congruence_model_max']:.1e} m
of the kinematic integration of the simulated roller speeds: while the ball rolls, the
dynamic model moves the platform exactly as Eq. 9–12 say. On a floor with
μ_T = {numbers['slippery_traction']} the ball can pass only \
{numbers['slippery_traction'] * p.active_wheel_load_share * GRAVITY:.2f} m/s² of the commanded
2 m/s²; it slips, and roller odometry departs from the truth by up to
{numbers['slippery_odometry_error_max']:.3f} m ({numbers['slippery_odometry_error_final']:.3f} m
at the end) — the error the traction margin warns about.

## Drive-train friction: a plant unlike the model (DESIGN §3a)

![friction](friction.png)

Each roller and its drive train lose τ_f = b w + c σ(w), σ(w) = tanh(w / \
{COULOMB_SMOOTHING_SPEED} rad/s), which the feedforward adds to τ = H ẇ + Jᵀ F_res. The same
path drives a plant that is not the configured model:
`{Path(numbers['plant_params_file']).name}` (M = {numbers['plant_total_mass']:.4g} kg,
b = {numbers['plant_viscous_friction']:.3g} N·m·s/rad, \
c = {numbers['plant_coulomb_friction']:.3g} N·m), whose drive trains alone take \
{numbers['plant_friction_torque']:.4f} N·m per roller at \
{numbers['friction_report_speed']:.3g} m/s straight ahead. Cruising at 0.5 m/s straight ahead
({cruise[0]:.0f}–{cruise[1]:.0f} s), the configured model's feedforward misses \
{configured_cruise:.4f} N·m per roller, which the velocity loops' integrators make up; the plant's
own model (its masses, friction and rotor inertia) misses {plant_cruise:.4f} N·m. Over the
whole path, with its starts and stops, the torque the loops add is \
{numbers['torque_error_rms_configured']:.4f} N·m RMS against \
{numbers['torque_error_rms_plant_model']:.4f} N·m, and the rollers miss their setpoints by \
{numbers['speed_error_rms_configured']:.4f} against {numbers['speed_error_rms_plant_model']:.4f}
rad/s RMS: that error is the loops' lag behind a setpoint that steps every 10 ms, which the
feedforward barely changes here. `identify fit` finds the plant's model from a recorded run.

## Errata

{errata_table(errata)}
"""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--output-dir', type=Path, default=Path('out/validation'),
                        help='directory for the figures and report (created if missing)')
    parser.add_argument('--slope-max-deg', type=float, default=30.0,
                        help='largest inclination of Fig. 12 [deg]')
    parser.add_argument('--mass-model', choices=('paper', 'table1'), default='paper',
                        help='paper: 11 kg as §5.2 computes; table1: the 15 kg of Table 1')
    parser.add_argument('--plant-params-file', type=Path, default=None,
                        help='the plant of the friction section, a parameter file as '
                             f'plant_params_file takes (default: omniball_sim\'s '
                             f'{TABLE1_FRICTION_PLANT})')
    args = parser.parse_args(argv)
    if not 0.0 < args.slope_max_deg < 89.0:
        parser.error('--slope-max-deg must lie in (0, 89) degrees')
    # Before the simulations, not at the first figure after them.
    if args.output_dir.exists() and not args.output_dir.is_dir():
        parser.error(f'--output-dir {args.output_dir}: a file, not a directory')
    try:
        args.output_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        parser.error(f'--output-dir {args.output_dir}: {error.strerror}')
    if not os.access(args.output_dir, os.W_OK | os.X_OK):
        parser.error(f'--output-dir {args.output_dir}: not writable')
    if args.plant_params_file is not None:
        reason = PLANT_PARAMS_FILE.reason_invalid(str(args.plant_params_file))
        if reason:
            parser.error(f'--plant-params-file: {reason}')
    parameters = PlatformParameters.table1() if args.mass_model == 'table1' else \
        PlatformParameters()
    parameters = replace(parameters, ball_radius=defaults(GEOMETRY_PARAMETERS)['ball_radius'])
    numbers = build_report(args.output_dir, args.slope_max_deg, parameters,
                           args.plant_params_file)
    print(f'validation report: {args.output_dir / "report.md"} '
          f'(path reconstructed to {numbers["path_deviation_corrected"]:.1e} m, '
          f'{len(numbers["errata"])} errata checked)')


if __name__ == '__main__':
    main()
