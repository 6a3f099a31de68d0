"""CPU and memory of the suite's processes at the default rates, and the rclpy floor.

Every node at its default rate (control_rate 100 Hz, publish_rate 50 Hz, odom_rate 50
Hz), the driver on its embedded simulator. CPU is each process's CPU time (every thread:
executor, CAN notifier, control loop, simulator) over a window, as % of one core: first
standing still, then driving the reference path through cmd_vel at the demo's 20 Hz. The
probe has no subscription to the suite meanwhile, so nothing is published for it. At rest,
each process's CPU is also split by thread (named for the OS: benchmarks.suite.thread_group),
so that the emulated drives' share is apart from the suite's own. Peak RSS is the kernel's
high-water mark (VmHWM) at the end of the window. After each run, the
rclpy floor (:mod:`benchmarks.floor`) over a window as long as the idle one.
"""

from __future__ import annotations

import time
from pathlib import Path

from benchmarks import floor, stats
from benchmarks.driving import drive, path_lasting
from benchmarks.suite import SIMULATOR_THREAD, Layout, suite_on_own_domain

IDLE_WINDOW = 5.0


def run_once(layout: Layout, driving_seconds: float, workdir: Path) -> dict[str, object]:
    with suite_on_own_domain(layout, {}, workdir) as (suite, probe):
        probe.wait_until_driving(60.0, suite.alive)
        suite.start_window()
        time.sleep(IDLE_WINDOW)
        idle = suite.end_window()
        suite.start_window()
        drive(probe, path_lasting(driving_seconds))
        driving = suite.end_window()
    # The floor alone, right after, over a window as long as the suite's idle one.
    floor_cpu = floor.cpu_percent(IDLE_WINDOW, workdir)
    return {
        'floor_cpu_percent': floor_cpu,
        'idle_cpu_percent': {name: u.cpu_percent for name, u in idle.items()},
        'idle_thread_cpu_percent': {name: u.thread_cpu_percent for name, u in idle.items()},
        'cpu_percent': {name: u.cpu_percent for name, u in driving.items()},
        'peak_rss_mib': {name: u.peak_rss_bytes / 2 ** 20 for name, u in driving.items()
                         if u.peak_rss_bytes is not None},
    }


def _median_per_process(per_run: list[dict], key: str) -> dict[str, float]:
    return {name: stats.median([r[key][name] for r in per_run]) for name in per_run[0][key]}


def _median_per_thread_group(per_run: list[dict]) -> dict[str, dict[str, float]]:
    """Per process, the median over the runs of each thread group's CPU at rest."""
    key = 'idle_thread_cpu_percent'
    return {name: {group: stats.median([r[key][name].get(group, 0.0) for r in per_run])
                   for group in per_run[0][key][name]}
            for name in per_run[0][key]}


def run(layouts: tuple[Layout, ...], runs: int, driving_seconds: float,
        workdir: Path) -> dict[str, object]:
    """Each layout ``runs`` times; per-process and total medians over the runs."""
    results = {}
    for layout in layouts:
        per_run = [run_once(layout, driving_seconds, workdir) for _ in range(runs)]
        results[layout.name.lower()] = {
            'layout': layout.value,
            'cpu_percent': _median_per_process(per_run, 'cpu_percent'),
            'cpu_total_percent': stats.median([sum(r['cpu_percent'].values())
                                               for r in per_run]),
            'cpu_total_per_run_percent': [sum(r['cpu_percent'].values()) for r in per_run],
            'idle_cpu_percent': _median_per_process(per_run, 'idle_cpu_percent'),
            'idle_cpu_total_percent': stats.median([sum(r['idle_cpu_percent'].values())
                                                    for r in per_run]),
            'idle_thread_cpu_percent': _median_per_thread_group(per_run),
            # The suite without the emulated drives' thread, the figure issue 13 targets.
            'idle_cpu_without_simulator_percent': stats.median([
                sum(r['idle_cpu_percent'].values())
                - sum(groups.get(SIMULATOR_THREAD, 0.0)
                      for groups in r['idle_thread_cpu_percent'].values())
                for r in per_run]),
            'peak_rss_mib': _median_per_process(per_run, 'peak_rss_mib'),
            'floor_cpu_percent': stats.median([r['floor_cpu_percent'] for r in per_run]),
            'runs': runs,
        }
    return results
