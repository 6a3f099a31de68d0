"""``identify``: record an exciting run (``excite``) and fit the model to a bag (``fit``).

    identify excite --duration 120 --output out/run [--storage mcap|sqlite3] [--ros-args ...]
    identify fit out/run [--mass 15.0] [--output identified.yaml] [--report out/report]

Exit status: 0 done; 1 the data cannot give a model (the reason is printed); 2 the bag
cannot be read, or the command line is wrong. Nothing is written unless the fit succeeds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from omniball_dynamics.identification import zero_phase
from omniball_dynamics.identification.bag_io import JOINT_NAMES, STORAGES, read_joint_states
from omniball_dynamics.identification.errors import BagUnreadable, IdentificationError
from omniball_dynamics.identification.excitation import MIN_DURATION
from omniball_dynamics.identification.fit import identify, split, table
from omniball_dynamics.identification.parameter_file import (configured_model_inputs,
                                                             configured_values,
                                                             write_parameter_file)
from omniball_dynamics.identification.samples import prepare
from omniball_dynamics.platform_model import PlatformModel


def _share(text: str) -> float:
    """Parse a share of a limit: a number in (0, 1]."""
    value = float(text)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f'{text} is not in (0, 1]')
    return value


def _duration(text: str) -> float:
    """[s] of motion: at least the two ramps and a second between them."""
    value = float(text)
    if not value >= MIN_DURATION:
        raise argparse.ArgumentTypeError(f'{text} s is shorter than the {MIN_DURATION:g} s '
                                         f'the excitation needs')
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='identify', description=__doc__.split('\n')[0])
    commands = parser.add_subparsers(dest='command', required=True)
    excite = commands.add_parser('excite', help='drive the running suite and record a bag')
    excite.add_argument('--duration', type=_duration, required=True,
                        help=f'[s] of motion (at least {MIN_DURATION:g})')
    excite.add_argument('--output', type=Path, required=True,
                        help='bag directory to create')
    excite.add_argument('--storage', choices=STORAGES, default='mcap')
    excite.add_argument('--speed-share', type=_share, default=0.6,
                        help='share of the speed limits used (default 0.6)')
    excite.add_argument('--accel-share', type=_share, default=0.6,
                        help='share of the acceleration limits used (default 0.6)')
    fit = commands.add_parser('fit', help='fit the model to /joint_states of a bag')
    fit.add_argument('bag', type=Path, help='rosbag2 directory (MCAP or SQLite 3)')
    fit.add_argument('--mass', type=float,
                     help='weighed total mass [kg]: splits the identified products')
    fit.add_argument('--output', type=Path, help='parameter file to write (/**: section)')
    fit.add_argument('--report', type=Path, help='directory for the picture')
    fit.add_argument('--params-file', type=Path,
                     help='the configured model (default: the parameters\' defaults)')
    fit.add_argument('--topic', default='/joint_states')
    fit.add_argument('--joints', nargs=2, default=list(JOINT_NAMES),
                     metavar=('ROLLER_1', 'ROLLER_2'))
    fit.add_argument('--cutoff', type=float, default=zero_phase.DEFAULT_CUTOFF,
                     help='zero-phase Butterworth cut-off for the speeds [Hz] '
                          f'(default {zero_phase.DEFAULT_CUTOFF:g})')
    fit.add_argument('--filter-order', type=int, default=zero_phase.DEFAULT_ORDER,
                     help='Butterworth order, applied forward and backward '
                          f'(default {zero_phase.DEFAULT_ORDER})')
    fit.add_argument('--max-gap', type=float,
                     help='[s] a longer step between stamps splits the run (default: '
                          'five median periods)')
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``identify`` executable; returns (and exits with) the status."""
    arguments = sys.argv[1:] if argv is None else argv
    ros_arguments: list[str] = []
    if '--ros-args' in arguments:
        at = arguments.index('--ros-args')
        arguments, ros_arguments = arguments[:at], arguments[at:]
    options = _parser().parse_args(arguments)
    if options.command == 'excite':
        status = _excite(options, ros_arguments)
    else:
        status = _fit(options)
    if argv is None:
        sys.exit(status)
    return status


def _excite(options: argparse.Namespace, ros_arguments: list[str]) -> int:
    from omniball_common.ros.process import run_nodes
    from omniball_dynamics.ros.excite_node import ExciteNode
    if options.output.exists():
        print(f'identify excite: {options.output} exists; give a new bag directory',
              file=sys.stderr)
        return 1
    created: list[ExciteNode] = []

    def factory() -> ExciteNode:
        node = ExciteNode(options.duration, options.output, options.storage,
                          options.speed_share, options.accel_share)
        created.append(node)
        return node
    run_nodes((factory,), ['identify', *ros_arguments])
    complete = bool(created) and created[0].finished.done() and created[0].finished.result()
    return 0 if complete else 1


def _fit(options: argparse.Namespace) -> int:
    try:
        return _fit_or_raise(options)
    except BagUnreadable as error:
        print(f'identify fit: {error}; no parameter file written', file=sys.stderr)
        return 2
    except IdentificationError as error:
        print(f'identify fit: {error}; no parameter file written', file=sys.stderr)
        return 1


def _fit_or_raise(options: argparse.Namespace) -> int:
    values = configured_values(options.params_file)
    kinematics, parameters = configured_model_inputs(values)
    if parameters.slope_angle != 0.0:
        raise IdentificationError(
            f'the configured slope_angle is {parameters.slope_angle} rad: the fit models a '
            f'level floor; record and fit on one')
    if options.mass is not None and not options.mass > 0.0:
        raise IdentificationError(f'--mass must be a positive mass in kg, got {options.mass}')
    configured = PlatformModel(kinematics, parameters)
    read = read_joint_states(options.bag, options.topic, tuple(options.joints))
    prepared = prepare(read.samples, options.cutoff, options.filter_order, options.max_gap)
    result = identify(prepared, configured)
    values_split = split(result, parameters, options.mass)
    dropped = {**dict(read.skipped), **{k: v for k, v in prepared.dropped.items()}}
    print(f'bag {options.bag}: {read.messages} {options.topic} messages, '
          f'{len(read.samples.stamps_ns)} with both rollers; '
          f'{prepared.sample_count} samples fitted or validated at {prepared.sample_rate:.1f} Hz '
          f'in {len(prepared.segments)} segment(s)')
    print('dropped or split: ' + ', '.join(f'{k} {v}' for k, v in dropped.items()))
    print(f'accelerations: zero-phase Butterworth (order {options.filter_order} forward and '
          f'backward) of the speeds, cut-off {options.cutoff:g} Hz, central differences')
    print()
    print(table(result))
    print()
    if result.regressor.combined:
        print('At roller_angle = π/4, JᵀJ = R² I: M, I_M and I_W reach the torques only as '
              'roller_inertia = (M + I_M/r²) R² + I_W, and C_rr and M only as rolling_force '
              '= C_rr M g. They are not identified one by one.')
        print('To split them give --mass (the weighed total mass); I_M (inertia_ball) stays '
              'configured, I_W is what remains. The feedforward needs only the products, so '
              'any split gives the same torques.')
    else:
        print('C_rr and M reach the torques only as rolling_force = C_rr M g: give --mass to '
              'split it (and the effective mass into M and I_M).')
    print(f'written values (mass {values_split.mass_source}: '
          f'{values_split.parameters.total_mass:g} kg):')
    for name, how in values_split.derived.items():
        print(f'  {name} = {getattr(values_split.parameters, name)!r}  ({how})')
    for name in ('roller_viscous_friction', 'roller_coulomb_friction'):
        if name not in values_split.derived:
            print(f'  {name} = {getattr(values_split.parameters, name)!r}  (identified)')
    if options.report is not None:
        from omniball_dynamics.identification.report import write_report
        print(f'report: {write_report(options.report, prepared, result, configured)}')
    if options.output is not None:
        write_parameter_file(options.output, kinematics, values_split.parameters, [
            f'identify fit {options.bag}: the model identified from {options.topic}',
            f'total mass {values_split.parameters.total_mass:g} kg '
            f'({values_split.mass_source})',
            *(f'{name}: {how}' for name, how in values_split.derived.items())])
        print(f'parameter file: {options.output}')
    return 0


if __name__ == '__main__':
    main()
