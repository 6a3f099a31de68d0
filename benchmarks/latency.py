"""Twist on cmd_vel → the RPDO1 frame carrying it on the CAN bus, beside a polled baseline.

Method. The probe (another process, as a teleop or planner would be; or, for the layout
``ONE_PROCESS_TELEOP``, a node in bringup's own process, ``benchmarks.bringup_with_teleop``)
publishes Twists that step vx between two speeds at random intervals of 100–130 ms (so
they meet the 100 Hz SYNC and the 50 Hz cmd_vel_node timer at every phase, and each ramp
of the acceleration limiter has ended before the next step); it notes the wall clock just before
each ``publish``. The driver logs every CAN frame with its bus time (``can_log_file``; its
embedded simulator lives on a virtual bus inside the driver's process, which no other
process can tap). Both clocks are the same CLOCK_REALTIME.

For each Twist and each drive, the RPDO1 target velocity is steady before it; the first
RPDO1 after the Twist whose 0x60FF differs is the one carrying it (the limiter ramps, so
its value is part-way; it is the first consequence of the Twist on the bus). The latency
of the Twist is the later of the two drives'.

Polled baseline: a ros2_control-style loop samples the latest setpoint once per update
and writes it before SYNC. That is exactly the driver's cyclic RPDO1 (sent just before its
SYNC, carrying the setpoint held at that instant), so the first *cyclic* RPDO1 that
carries the new value, in the same run, is when a polled loop would have put it on the
bus: both figures see the same Twists, the same DDS path and the same bus.
"""

from __future__ import annotations

import bisect
import json
import random
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks import stats
from benchmarks.can_log import Rpdo1, read_frames, rpdo1_frames
from benchmarks.suite import Layout, suite_on_own_domain

SPEEDS = (0.10, 0.12)              # m/s: vx alternates between these
INTERVAL = (0.100, 0.130)          # s between Twists, uniform
STEADY_BEFORE = 0.030              # s the RPDO1 value must have been constant before a Twist
ANSWER_WITHIN = 0.100              # s: a Twist with no RPDO1 change by then counts as missed
NODE_IDS = (1, 2)
#: The in-process teleop (benchmarks.bringup_with_teleop): told to begin, answering with the
#: Twists it sent.
START_TOPIC = 'benchmark/step_twists'
SENT_TOPIC = 'benchmark/twists_sent'


@dataclass(frozen=True)
class TwistSent:
    time: float
    vx: float


def _first_change(frames: list[Rpdo1], times: list[float], after: float,
                  cyclic_only: bool) -> float | None:
    """Return the time of the first frame after ``after`` whose target leaves the steady value.

    The target differs from the steady value; None if the value was not steady before or
    nothing changed in time.
    """
    index = bisect.bisect_right(times, after)
    if index == 0:
        return None
    steady = frames[index - 1].target_velocity
    start = bisect.bisect_left(times, after - STEADY_BEFORE)
    if any(frame.target_velocity != steady for frame in frames[start:index]):
        return None
    for frame in frames[index:]:
        if frame.timestamp - after > ANSWER_WITHIN:
            return None
        if frame.target_velocity != steady and (frame.cyclic or not cyclic_only):
            return frame.timestamp
    return None


def analyse(log: Path, twists: list[TwistSent]) -> dict[str, object]:
    """Latencies [s] per Twist: immediate (any RPDO1) and polled (cyclic RPDO1 only)."""
    frames = read_frames(log)
    per_node = {node: rpdo1_frames(frames, node) for node in NODE_IDS}
    times = {node: [f.timestamp for f in per_node[node]] for node in NODE_IDS}
    immediate, polled = [], []
    missed = 0
    for twist in twists:
        answers = [_first_change(per_node[n], times[n], twist.time, False) for n in NODE_IDS]
        cyclic = [_first_change(per_node[n], times[n], twist.time, True) for n in NODE_IDS]
        if None in answers or None in cyclic:
            missed += 1
            continue
        immediate.append(max(answers) - twist.time)
        polled.append(max(cyclic) - twist.time)
    return {'immediate': immediate, 'polled': polled, 'missed': missed,
            'twists': len(twists)}


def step_twists(probe, duration: float, seed: int) -> list[TwistSent]:
    """``duration`` seconds of vx steps at random intervals, as the method above says."""
    twists: list[TwistSent] = []
    probe.send(SPEEDS[0], 0.0)
    time.sleep(0.5)  # the first ramp: from rest to SPEEDS[0]
    rng = random.Random(seed)
    end = time.monotonic() + duration
    next_time = time.monotonic()
    step = 1
    while next_time < end:
        time.sleep(max(0.0, next_time - time.monotonic()))
        vx = SPEEDS[step % 2]
        twists.append(TwistSent(probe.send(vx, 0.0), vx))
        step += 1
        next_time += rng.uniform(*INTERVAL)
    probe.send(0.0, 0.0)
    return twists


def run_once(layout: Layout, duration: float, workdir: Path, seed: int) -> dict[str, object]:
    """One start of the suite: ``duration`` seconds of Twist steps, then the analysis."""
    log = workdir / f'latency-{layout.name.lower()}-{seed}.log'
    parameters = {'can_log_file': str(log), 'benchmark_duration': duration,
                  'benchmark_seed': seed}
    with suite_on_own_domain(layout, parameters, workdir) as (suite, probe):
        probe.wait_until_driving(60.0, suite.alive)
        if layout is Layout.ONE_PROCESS_TELEOP:
            probe.signal(START_TOPIC, 30.0)
            sent = json.loads(probe.wait_for_text(SENT_TOPIC, duration + 30.0, suite.alive))
            twists = [TwistSent(time, vx) for time, vx in sent]
        else:
            twists = step_twists(probe, duration, seed)
    return analyse(log, twists)


def run(layouts: tuple[Layout, ...], runs: int, duration: float,
        workdir: Path) -> dict[str, object]:
    """Every layout ``runs`` times; pooled percentiles and each run's p99 [ms]."""
    results = {}
    for layout in layouts:
        per_run = [run_once(layout, duration, workdir, seed) for seed in range(runs)]
        pooled = {kind: [1e3 * v for r in per_run for v in r[kind]]
                  for kind in ('immediate', 'polled')}
        results[layout.name.lower()] = {
            'layout': layout.value,
            'immediate_ms': stats.summary(pooled['immediate']),
            'polled_ms': stats.summary(pooled['polled']),
            'samples_ms': pooled,
            'p99_per_run_ms': {kind: [stats.percentile([1e3 * v for v in r[kind]], 99.0)
                                      for r in per_run] for kind in ('immediate', 'polled')},
            'twists': sum(r['twists'] for r in per_run),
            'missed': sum(r['missed'] for r in per_run),
            'runs': runs,
        }
    return results
