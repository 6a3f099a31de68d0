"""The benchmark's pictures: latency distributions side by side, and SYNC jitter per rate.

``latency.png``: the cumulative distribution of one DDS hop and of Twist → RPDO1 (published
in bringup's process, from another process into bringup, from another process into one
process per node), sent at once, each beside the polled (ros2_control-style) baseline.
``sync_jitter.png``: |T − 1/f| of the SYNC periods at each control rate, and under one busy
process per core. Only what the run measured is drawn.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def _cumulative(axes, samples: list[float], label: str) -> None:
    if not samples:
        return
    values = np.sort(np.asarray(samples))
    axes.plot(values, np.arange(1, len(values) + 1) / len(values), label=label)


def draw(results: dict[str, object], directory: Path) -> list[Path]:
    """Write the pictures the results allow into ``directory``; returns their paths."""
    written = []
    latency = results.get('latency', {})
    hop = results.get('hop', {})
    if latency or hop:
        figure, axes = plt.subplots(figsize=(8, 4.5))
        _cumulative(axes, hop.get('samples_ms', []), 'one DDS hop (one process)')
        for key, label in (('one_process_teleop', 'published in bringup\'s process'),
                           ('one_process', 'from another process into bringup'),
                           ('per_node', 'from another process, one process per node')):
            samples = latency.get(key, {}).get('samples_ms', {})
            _cumulative(axes, samples.get('immediate', []),
                        f'Twist → RPDO1, {label}, sent at once')
            _cumulative(axes, samples.get('polled', []),
                        f'Twist → RPDO1, {label}, polled at SYNC (baseline)')
        _label(axes, 'latency [ms]', 'fraction of samples ≤ latency', legend_size=7)
        written.append(_save(figure, directory / 'latency.png'))
    bus = results.get('bus', {})
    stress = results.get('stress', {})
    if bus or stress:
        figure, axes = plt.subplots(figsize=(8, 4.5))
        for key, figures in bus.items():
            if isinstance(figures, dict) and 'samples_ms' in figures:
                _cumulative(axes, figures['samples_ms'], f'{figures["rate_hz"]:.0f} Hz')
        for figures in stress.values():
            if isinstance(figures, dict) and 'samples_ms' in figures:
                thread = (f'SCHED_FIFO {figures["priority"]}' if figures['priority']
                          else 'ordinary thread')
                _cumulative(axes, figures['samples_ms'],
                            f'100 Hz, one busy process per core, {thread}')
        _label(axes, '|SYNC period − 1/f| [ms]', 'fraction of periods ≤ deviation',
               legend_size=8)
        written.append(_save(figure, directory / 'sync_jitter.png'))
    return written


def _label(axes, xlabel: str, ylabel: str, legend_size: int) -> None:
    """Both pictures alike: a log time axis, a grid, the legend where the curves end."""
    axes.set_xscale('log')
    axes.set_xlabel(xlabel)
    axes.set_ylabel(ylabel)
    axes.grid(True, which='both', alpha=0.3)
    axes.legend(fontsize=legend_size, loc='lower right')


def _save(figure, path: Path) -> Path:
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
