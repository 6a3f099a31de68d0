"""SYNC period jitter and CAN bus load at several control rates, from the driver's CAN log.

The whole suite runs in one process (bringup) at ``control_rate`` R while the probe
drives the reference path at the demo's 20 Hz, so the bus carries what it carries in use:
per SYNC period the cyclic RPDO1 and RPDO2 of both drives, SYNC, and their TPDO1 and
TPDO2; between cycles the setpoints and feedforward torques sent at once; heartbeats.

Jitter: the periods between the SYNC frames the driver sent, |period − 1/R|.
Bus load: every logged frame (both directions) at its worst-case stuffed length
(``omniball_driver.bus.statistics.frame_bits``), over the measurement window, as a share of
1 Mbit/s. On the virtual bus frames take no wire time, so this is the load the same
frames would put on a real 1 Mbit/s bus, against its physical limit of 100 %.
"""

from __future__ import annotations

import time
from pathlib import Path

from benchmarks import stats
from benchmarks.can_log import bus_load_percent, read_frames, sync_times
from benchmarks.driving import drive, path_lasting
from benchmarks.suite import Layout, suite_on_own_domain

BITRATE = 1_000_000
#: Seconds at the start of driving left out (the drives accelerate, the log warms up).
SETTLE = 1.0


def run_once(rate: float, duration: float, workdir: Path, run: int) -> dict[str, object]:
    log = workdir / f'bus-{rate:.0f}hz-{run}.log'
    with suite_on_own_domain(Layout.ONE_PROCESS, {'control_rate': rate, 'can_log_file': str(log)},
                             workdir) as (suite, probe):
        probe.wait_until_driving(60.0, suite.alive)
        start = time.time()
        drive(probe, path_lasting(duration))
        end = time.time()
    frames = read_frames(log)
    syncs = [t for t in sync_times(frames) if start + SETTLE <= t <= end]
    nominal = 1.0 / rate
    deviations = [abs(b - a - nominal) for a, b in zip(syncs, syncs[1:])]
    periods = [b - a for a, b in zip(syncs, syncs[1:])]
    return {'deviations_ms': [1e3 * d for d in deviations],
            'mean_period_ms': 1e3 * sum(periods) / len(periods) if periods else float('nan'),
            'load_percent': bus_load_percent(frames, start + SETTLE, end, BITRATE),
            'frames_per_second': sum(1 for f in frames if start + SETTLE <= f.timestamp < end)
            / (end - start - SETTLE)}


def run(rates: tuple[float, ...], runs: int, duration: float,
        workdir: Path) -> dict[str, object]:
    results = {}
    for rate in rates:
        per_run = [run_once(rate, duration, workdir, n) for n in range(runs)]
        pooled = [d for r in per_run for d in r['deviations_ms']]
        results[f'{rate:.0f}'] = {
            'rate_hz': rate,
            'jitter_ms': stats.summary(pooled),
            'samples_ms': pooled,
            'p99_per_run_ms': [stats.percentile(r['deviations_ms'], 99.0) for r in per_run],
            'mean_period_ms': stats.median([r['mean_period_ms'] for r in per_run]),
            'load_percent': stats.median([r['load_percent'] for r in per_run]),
            'load_per_run_percent': [r['load_percent'] for r in per_run],
            'frames_per_second': stats.median([r['frames_per_second'] for r in per_run]),
            'runs': runs,
        }
    return results
