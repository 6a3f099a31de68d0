"""The suite on a loaded machine: one busy process per core while Twists step.

The busy processes are ``tests/cpu_load.py``, what ``make test-stress`` runs beside the
tests; the Twists step as in :mod:`benchmarks.latency`, into bringup on its simulator.

Counted from the driver's CAN log: master-loss EMCYs (0x8130, 0x8250) the drives sent,
every one a false stop (the master was alive); the SYNC period's deviation from 1/f; the
Twists whose change never reached an RPDO1 within 100 ms. Once with the control thread as
an ordinary thread, once with ``control_thread_priority`` 50 (SCHED_FIFO where granted).
"""

from __future__ import annotations

import struct
from pathlib import Path

from benchmarks import stats
from benchmarks.can_log import Frame, read_frames, sync_times
from benchmarks.latency import analyse, step_twists
from benchmarks.ros_probe import load_tests_module
from benchmarks.suite import Layout, suite_on_own_domain
from omniball_common import cia301, cia402

MASTER_LOSS = {cia402.EMCY_HEARTBEAT, cia402.EMCY_RPDO_TIMEOUT}
NODE_IDS = (1, 2)
CONTROL_RATE = 100.0
#: The load outlives the run by this much at most, should the run hang [s].
LOAD_MARGIN = 120.0


#: control_thread_priority of each run: an ordinary thread, then SCHED_FIFO 50.
PRIORITIES = (0, 50)


def master_loss_emcys(frames: list[Frame]) -> list[Frame]:
    """Return the EMCYs of a lost master (0x8130, 0x8250) the drives sent."""
    return [f for f in frames if not f.transmitted and f.can_id in
            {cia301.EMCY_BASE + n for n in NODE_IDS} and len(f.data) == 8 and
            struct.unpack_from('<H', f.data)[0] in MASTER_LOSS]


def run(seconds: float, workdir: Path) -> dict[str, object]:
    return {f'priority_{priority}': run_once(seconds, priority, workdir)
            for priority in PRIORITIES}


def run_once(seconds: float, priority: int, workdir: Path) -> dict[str, object]:
    log = workdir / f'stress-{priority}.log'
    cpu_load = load_tests_module('cpu_load')
    parameters = {'can_log_file': str(log), 'control_thread_priority': priority}
    with cpu_load.BusyLoad(seconds=seconds + LOAD_MARGIN) as load:
        with suite_on_own_domain(Layout.ONE_PROCESS, parameters, workdir) as (suite, probe):
            probe.wait_until_driving(60.0, suite.alive)
            twists = step_twists(probe, seconds, seed=13)
        workers = load.workers
    latencies = analyse(log, twists)
    frames = read_frames(log)
    start, end = twists[0].time, twists[-1].time
    syncs = [t for t in sync_times(frames) if start <= t <= end]
    deviations = [1e3 * abs(b - a - 1.0 / CONTROL_RATE) for a, b in zip(syncs, syncs[1:])]
    losses = master_loss_emcys(frames)
    return {'workers': workers, 'load_seconds': seconds, 'priority': priority,
            'false_master_loss_emcys': len(losses),
            'sync_jitter_ms': stats.summary(deviations), 'samples_ms': deviations,
            'twists': latencies['twists'], 'twists_missed': latencies['missed'],
            'immediate_ms': stats.summary([1e3 * v for v in latencies['immediate']])}
