"""``make bench``: run every benchmark, print the table, write the JSON.

    .venv/bin/python -m benchmarks                 # everything, about 35 minutes
    .venv/bin/python -m benchmarks --quick         # one short run of each (a smoke test)
    .venv/bin/python -m benchmarks --only latency,offline --markdown

Results go to ``bench/results/bench-<UTC time>.json`` (and ``latest.json``), with the
machine they came from and its load average at the start and the end. Every ROS process
runs on a ROS_DOMAIN_ID leased for it, DDS on loopback only.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import tempfile
import time
from pathlib import Path

# Before any rclpy context exists: discovery stays on this machine (DESIGN §5).
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)

from benchmarks import (bus, dds_hop, identify, latency, log_timestamps,  # noqa: E402
                        machine, odometry, offline, pictures, resources, slip, stress,
                        two_robots)
from benchmarks.report import Row, markdown_table, ms, percent, text_table  # noqa: E402
from benchmarks import suite  # noqa: E402
from benchmarks.suite import Layout  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = ('offline', 'method', 'hop', 'latency', 'bus', 'resources', 'odometry',
             'stress', 'two_robots', 'identify', 'slip')
RATES = (100.0, 200.0, 500.0)
QUIET_WAIT = 600.0
#: Where each latency layout's Twist comes from, and its target (issue 13) [ms].
LATENCY_SETUPS = {
    'one_process_teleop': 'bringup, the Twist published in its process',
    'one_process': 'bringup, the Twist from another process',
    'per_node': 'one process per node, the Twist from another process',
}
LATENCY_TARGETS_MS = {'one_process_teleop': 2.0, 'one_process': 3.0}


def _plan(quick: bool) -> dict[str, float]:
    """Return the runs and durations: the full plan takes about 35 minutes on 2 cores."""
    if quick:
        return {'runs': 1, 'hop_messages': 200, 'latency_s': 6.0, 'bus_runs': 1,
                'bus_s': 5.0, 'method_s': 2.0, 'resource_runs': 1, 'driving_s': 5.0,
                'odometry_runs': 1, 'offline_runs': 2, 'rtf_s': 0.5, 'stress_s': 10.0,
                'identify_s': 20.0, 'false_slip_s': 20.0}
    return {'runs': 3, 'hop_messages': 2000, 'latency_s': 20.0, 'bus_runs': 2,
            'bus_s': 12.0, 'method_s': 4.0, 'resource_runs': 2, 'driving_s': 15.0,
            'odometry_runs': 2, 'offline_runs': 7, 'rtf_s': 1.0, 'stress_s': 60.0,
            'identify_s': 60.0, 'false_slip_s': slip.FALSE_SLIP_SECONDS}


def wait_for_quiet(load: float, timeout: float) -> None:
    """Poll the load average until it is below ``load``; go on after ``timeout`` anyway."""
    deadline = time.monotonic() + timeout
    while os.getloadavg()[0] >= load and time.monotonic() < deadline:
        print(f'[bench] load average {os.getloadavg()[0]:.2f} ≥ {load}: waiting', flush=True)
        time.sleep(15.0)


def _run_scenario(name: str, plan: dict[str, float], workdir: Path) -> dict[str, object]:
    if name == 'offline':
        return {
            'simulator': offline.simulator_rtf(int(plan['offline_runs']), plan['rtf_s']),
            'kinematics': offline.kinematics_throughput(int(plan['offline_runs']))}
    elif name == 'method':
        return log_timestamps.run(plan['method_s'], workdir)
    elif name == 'hop':
        return dds_hop.run(int(plan['hop_messages']))
    elif name == 'latency':
        return latency.run((Layout.ONE_PROCESS_TELEOP, Layout.ONE_PROCESS, Layout.PER_NODE),
                           int(plan['runs']), plan['latency_s'], workdir)
    elif name == 'bus':
        return bus.run(RATES, int(plan['bus_runs']), plan['bus_s'], workdir)
    elif name == 'resources':
        return resources.run((Layout.ONE_PROCESS, Layout.PER_NODE),
                             int(plan['resource_runs']), plan['driving_s'], workdir)
    elif name == 'stress':
        return stress.run(plan['stress_s'], workdir)
    elif name == 'two_robots':
        return two_robots.run(plan['stress_s'], workdir)
    elif name == 'odometry':
        return odometry.run((None, odometry.SLIPPERY_TRACTION), int(plan['odometry_runs']),
                            workdir)
    elif name == 'identify':
        return {'fit': identify.fit_speed(workdir),
                'round_trip': identify.round_trip(plan['identify_s'], workdir / 'identify')}
    elif name == 'slip':
        return slip.run(plan['false_slip_s'], workdir)
    raise ValueError(name)


def run_scenarios(names: tuple[str, ...], plan: dict[str, float],
                  workdir: Path) -> dict[str, object]:
    results: dict[str, object] = {}
    for name in names:
        started = time.monotonic()
        load = os.getloadavg()
        print(f'[bench] {name} (load average {load[0]:.2f})', flush=True)
        try:
            results[name] = _run_scenario(name, plan, workdir)
        except Exception as error:  # noqa: BLE001 - one scenario's failure keeps the others'
            print(f'[bench] {name} failed: {error!r}', flush=True)
            results[name] = {'error': repr(error)}
        results[name]['load_average_start'] = load
        results[name]['seconds'] = time.monotonic() - started
    return results


def _configurations(scenario: dict[str, object]) -> list[tuple[str, dict]]:
    """Return the figures of each configuration a scenario ran (a layout, a rate, a traction).

    Without the bookkeeping run_scenarios adds beside them (load average, seconds).
    """
    return [(key, figures) for key, figures in scenario.items() if isinstance(figures, dict)]


def completed(results: dict[str, object]) -> dict[str, object]:
    """Return the scenarios that ran to their end."""
    return {name: figures for name, figures in results.items() if 'error' not in figures}


def rows_from(results: dict[str, object]) -> list[Row]:
    """Return the table.

    Targets are issue 7's, three of them raised because they were met by far (simulator 20× →
    30×, odometry 0.5 % → 0.01 %, kinematics 5 → 100 M twists/s).
    """
    rows: list[Row] = [Row(f'scenario {name}', 'failed: no figures', figures['error'])
                       for name, figures in results.items() if 'error' in figures]
    results = completed(results)
    if 'hop' in results:
        hop = results['hop']['hop_ms']
        rows.append(Row('one DDS hop, publish → callback', 'Twist, one process, 200 Hz (the '
                        'floor of every latency)', f'p50 {ms(hop["p50"])}, p99 '
                        f'{ms(hop["p99"])} (n={hop["n"]})'))
    if 'latency' in results:
        for key, figures in _configurations(results['latency']):
            immediate, polled = figures['immediate_ms'], figures['polled_ms']
            setup = LATENCY_SETUPS.get(key, figures['layout'])
            limit = LATENCY_TARGETS_MS.get(key)
            p99 = immediate['p99']
            count = f'n={immediate["n"]}, {figures["runs"]} runs'
            if figures['missed']:
                count += f', {figures["missed"]} unmatched'
            rows.append(Row('Twist → RPDO1 latency', f'{setup}, sent at once',
                            f'p50 {ms(immediate["p50"])}, p99 {ms(p99)} ({count})',
                            f'p99 < {limit:g} ms' if limit else '',
                            p99 < limit if limit else None))
            rows.append(Row('Twist → RPDO1 latency', f'{setup}, polled at SYNC '
                            '(ros2_control-style baseline)',
                            f'p50 {ms(polled["p50"])}, p99 {ms(polled["p99"])}'))
    if 'method' in results:
        offset = results['method']['offset_us']
        rows.append(Row('CAN log time − bus time', 'driver frames, in process (method check)',
                        f'p50 {offset["p50"]:.0f} µs, p99 {offset["p99"]:.0f} µs '
                        f'(n={offset["n"]})'))
    if 'bus' in results:
        for key, figures in _configurations(results['bus']):
            rate = figures['rate_hz']
            jitter = figures['jitter_ms']
            at_200 = rate == 200.0
            rows.append(Row('SYNC period jitter |T − 1/f|', f'{rate:.0f} Hz, bringup, driving',
                            f'p50 {ms(jitter["p50"])}, p99 {ms(jitter["p99"])}, '
                            f'max {ms(jitter["max"])}',
                            'p99 < 0.5 ms' if at_200 else '',
                            jitter['p99'] < 0.5 if at_200 else None))
        for key, figures in _configurations(results['bus']):
            rate = figures['rate_hz']
            at_200 = rate == 200.0
            rows.append(Row('CAN bus load, worst-case stuffing', f'{rate:.0f} Hz, 1 Mbit/s, '
                            'both drives', f'{percent(figures["load_percent"])} of the 100 % '
                            f'limit ({figures["frames_per_second"]:.0f} frames/s)',
                            '< 25 %' if at_200 else '',
                            figures['load_percent'] < 25.0 if at_200 else None))
    if 'resources' in results:
        for key, figures in _configurations(results['resources']):
            total = figures['cpu_total_percent']
            idle = figures['idle_cpu_total_percent']
            floor = figures['floor_cpu_percent']
            processes = figures['cpu_percent']
            detail = '' if len(processes) == 1 else ' = ' + ' + '.join(
                f'{name} {value:.1f}' for name, value in processes.items())
            # The target is relative (issue 13): rclpy's own cost of the message pattern
            # was above the old absolute 30 %.
            one_process = key == 'one_process'
            rows.append(Row('CPU, % of one core', f'{figures["layout"]}, 100 Hz, driving '
                            '(simulator included)', f'{percent(total)}{detail} '
                            f'({total / floor:.2f}× the floor); at rest {percent(idle)} '
                            f'({idle / floor:.2f}× the floor)'))
            own = figures['idle_cpu_without_simulator_percent']
            rows.append(Row('CPU, % of one core', f'{figures["layout"]}, 100 Hz, at rest, '
                            'the simulator\'s thread apart', f'{percent(own)} '
                            f'({own / floor:.2f}× the floor) + simulator {percent(idle - own)}',
                            'at rest ≤ 1.3× the floor' if one_process else '',
                            own <= 1.3 * floor if one_process else None))
            for process, groups in figures['idle_thread_cpu_percent'].items():
                split = ', '.join(f'{group} {value:.1f}' for group, value in
                                  sorted(groups.items(), key=lambda item: -item[1]))
                rows.append(Row('CPU by thread at rest, % of one core', process, split))
            rows.append(Row('CPU, % of one core', 'rclpy floor: the same topics at the same '
                            'rates, no omniball code, one process', percent(floor)))
            rss = ', '.join(f'{name} {value:.0f} MiB'
                            for name, value in figures['peak_rss_mib'].items())
            rows.append(Row('peak RSS', figures['layout'], rss))
    if 'offline' in results:
        rtf = results['offline']['simulator']['rtf']
        rows.append(Row('simulator real-time factor', 'PlatformSimulator, 1 ms steps, one '
                        'core', f'{rtf:.0f}×', '≥ 30×', rtf >= 30.0))
    if 'odometry' in results:
        for key, figures in _configurations(results['odometry']):
            slip = figures['traction_coefficient']
            error = figures['max_error_percent']
            millimetres = 10.0 * figures['path_length_m'] * error
            setup = f'10 m path, {figures["layout"]}, ' + (
                'no slip' if slip is None else f'slip (μ_T = {slip})')
            rows.append(Row('odometry error vs ground truth', setup,
                            f'max {error:.4f} % of path ({millimetres:.3f} mm) at the '
                            f'4 stops; at the end {figures["final_error_percent"]:.4f} %',
                            '< 0.01 %' if slip is None else '',
                            error < 0.01 if slip is None else None))
    if 'stress' in results:
        for key, loaded in _configurations(results['stress']):
            thread = (f'control thread SCHED_FIFO {loaded["priority"]}' if loaded['priority']
                      else 'ordinary control thread')
            setup = (f'bringup, Twist steps, {loaded["workers"]} busy processes beside it, '
                     f'{loaded["load_seconds"]:.0f} s, {thread}')
            losses = loaded['false_master_loss_emcys']
            rows.append(Row('false master-loss stops under load', setup,
                            f'{losses} EMCY 0x8130 / 0x8250', '0', losses == 0))
            jitter = loaded['sync_jitter_ms']
            ordinary = not loaded['priority']
            rows.append(Row('SYNC period jitter |T − 1/f| under load', f'100 Hz, {setup}',
                            f'p50 {ms(jitter["p50"])}, p99 {ms(jitter["p99"])}, '
                            f'max {ms(jitter["max"])}', 'p99 < 3 ms' if ordinary else '',
                            jitter['p99'] < 3.0 if ordinary else None))
            reached = loaded['twists'] - loaded['twists_missed']
            immediate = loaded['immediate_ms']
            rows.append(Row('Twists on the bus within 100 ms under load', setup,
                            f'{reached} of {loaded["twists"]}; p50 {ms(immediate["p50"])}, '
                            f'p99 {ms(immediate["p99"])}', 'every one',
                            loaded['twists_missed'] == 0))
    if 'two_robots' in results:
        rows.extend(_two_robot_rows(results['two_robots']))
    if 'identify' in results:
        fit = results['identify']['fit']
        rows.append(Row('identify fit speed', f'10 min at 100 Hz ({fit["messages"]} '
                        'messages), MCAP, its own process', f'{fit["seconds"]:.1f} s, peak '
                        f'RSS {fit["peak_rss_mib"]:.0f} MiB', '≤ 10 s', fit['seconds'] <= 10.0))
        trip = results['identify']['round_trip']
        figures = trip['figures']
        for key, label, unit in (('velocity_rms', 'velocity tracking error RMS', 'rad/s'),
                                 ('torque_rms', 'torque prediction error RMS', 'N·m')):
            configured, identified = (figures[m][key] for m in ('configured', 'identified'))
            rows.append(Row(f'{label}, identified vs configured model', 'make identify: '
                            'Table 1 plant with friction, bringup, the same excitation',
                            f'{identified:.4f} vs {configured:.4f} {unit} '
                            f'({identified / configured:.2f}×)', '≤ 0.5×',
                            identified <= 0.5 * configured))
    if 'slip' in results:
        rows.extend(_slip_rows(results['slip']))
    if 'offline' in results:
        kinematics = results['offline']['kinematics']
        inverse = kinematics['inverse_per_s']
        rows.append(Row('kinematics throughput', f'roller_speeds on ({kinematics["batch"]}, 2)'
                        ' batches', f'{inverse / 1e6:.0f} M twists/s (forward '
                        f'{kinematics["forward_per_s"] / 1e6:.0f} M/s; scalar form '
                        f'{kinematics["scalar_inverse_per_s"] / 1e6:.1f} M/s)',
                        '≥ 100 M/s', inverse >= 100e6))
    return rows


def _two_robot_rows(results: dict[str, object]) -> list[Row]:
    """Per robot: the longest SYNC period, false stops, joint_states out of order."""
    rows = []
    setup = (f'two robots in one domain, one process per node each, '
             f'{results["workers"]} busy processes beside them, {results["load_seconds"]:.0f} s')
    half = two_robots.MASTER_TIMEOUT / 2
    for robot, figures in results['robots'].items():
        longest = figures['longest_sync_period_s']
        rows.append(Row('longest control-loop stall (SYNC period)', f'{robot}: {setup}',
                        f'{ms(1e3 * longest)} over {figures["syncs"]} SYNCs',
                        f'< {ms(1e3 * half)} (master_timeout / 2)', longest < half))
        losses, stops = figures['false_master_loss_emcys'], figures['master_stops']
        rows.append(Row('false stops', f'{robot}: {setup}',
                        f'{losses} EMCY 0x8130 / 0x8250 (drives), {stops} by the master', '0',
                        losses == 0 and stops == 0))
        disorder = figures['joint_states_out_of_order']
        rows.append(Row('joint_states out of order', f'{robot}: {setup}',
                        f'{disorder} of {figures["joint_states"]}', '0', disorder == 0))
    return rows


def _slip_rows(results: dict[str, object]) -> list[Row]:
    """Issue 22's figures.

    Detection latency and odometry error beside roller-only odometry for the obstacle and the
    patch; no slip event on a floor that grips.
    """
    rows = []
    for name, setup, target in (
            ('obstacle', 'wall at 0.4 m, held 3 s, rollers at 0.5 m/s', 0.3),
            ('patch', 'μ_T 0.05 to x = 0.3 m, 1 m/s ahead (from the first Twist)', None)):
        figures = results[name]
        latency = figures['latency_s']
        rows.append(Row('slip detection latency', f'{name}: {setup}',
                        'not reported' if latency is None else f'{latency:.3f} s',
                        f'≤ {target:g} s' if target else '',
                        (latency is not None and latency <= target) if target else None))
        rows.append(Row('odometry error at the end vs ground truth', f'{name}: '
                        f'{figures["truth_travel_m"]:.2f} m travelled',
                        f'{figures["fused_error_m"]:.3f} m with slip detection, '
                        f'{figures["roller_only_error_m"]:.3f} m roller-only'))
    for key, figures in _configurations(results):
        if not key.startswith('false_slip'):
            continue
        rows.append(Row('false slip events', f'{figures["slope_deg"]:.0f}° floor, '
                        f'{figures["seconds"] / 60:.1f} min: demo path ×{figures["laps"]}, '
                        f'{figures["twists"]} random Twists', f'{figures["slip_events"]} '
                        f'events, {figures["slip_warnings"]} WARN', '0',
                        figures['slip_events'] == 0 and figures['slip_warnings'] == 0))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='python -m benchmarks', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--quick', action='store_true', help='one short run of each')
    parser.add_argument('--only', default=','.join(SCENARIOS),
                        help=f'comma-separated subset of {", ".join(SCENARIOS)}')
    parser.add_argument('--output-dir', type=Path, default=REPO / 'bench' / 'results')
    parser.add_argument('--markdown', action='store_true', help='also print Markdown')
    parser.add_argument('--quiet-load', type=float, default=None, metavar='LOAD',
                        help='first wait (up to 10 min) for the 1-minute load average to '
                        'fall below LOAD, so that other work on the machine does not '
                        'show in the figures')
    suite.add_run_parameter_option(parser)
    args = parser.parse_args(argv)
    suite.take_run_parameters(parser, args.set)
    names = tuple(name.strip() for name in args.only.split(',') if name.strip())
    unknown = set(names) - set(SCENARIOS)
    if unknown:
        parser.error(f'unknown scenario(s) {sorted(unknown)}; choose from {SCENARIOS}')

    if args.quiet_load is not None:
        wait_for_quiet(args.quiet_load, QUIET_WAIT)
    record: dict[str, object] = {'machine': machine.describe(), 'quick': args.quick,
                                 'parameters': dict(suite.RUN_PARAMETERS)}
    load = record['machine']['load_average_start'][0]
    print(f'[bench] {record["machine"]["cpu_model"]}, {record["machine"]["cores"]} cores, '
          f'load average {load:.2f}', flush=True)
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix='omniball-bench-') as workdir:
        record['results'] = run_scenarios(names, _plan(args.quick), Path(workdir))
    record['machine']['load_average_end'] = machine.load_average()
    record['seconds'] = time.monotonic() - started
    rows = rows_from(record['results'])
    record['table'] = [row.as_dict() for row in rows]

    args.output_dir.mkdir(parents=True, exist_ok=True)
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    output = args.output_dir / f'bench-{stamp}.json'
    text = json.dumps(record, indent=1, default=float)
    output.write_text(text, encoding='utf-8')
    (args.output_dir / 'latest.json').write_text(text, encoding='utf-8')
    drawn = pictures.draw(completed(record['results']), args.output_dir)

    start_load, end_load = (record['machine'][k] for k in ('load_average_start',
                                                           'load_average_end'))
    print()
    print(text_table(rows))
    described = record['machine']
    print(f'\n{described["cpu_model"]}, {described["cores"]} cores, Python '
          f'{described["python"]}, rclpy {described["versions"]["ros-jazzy-rclpy"]}; '
          f'load average {start_load[0]:.2f} at the start, {end_load[0]:.2f} at the end; '
          f'{record["seconds"] / 60:.1f} min')
    if args.markdown:
        print()
        print(markdown_table(rows))
    print(f'\n[bench] wrote {output}' + ''.join(f', {path}' for path in drawn))
    return 0


if __name__ == '__main__':
    sys.exit(main())
