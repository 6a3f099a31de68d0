"""What the benchmarks ran on: CPU, cores, load, Python and library versions, date."""

from __future__ import annotations

import datetime
import os
import platform
from importlib import metadata

#: Distributions whose versions shape the figures.
VERSIONED = ('ros-jazzy-rclpy', 'python-can', 'canopen', 'numpy', 'psutil')


def cpu_model() -> str:
    """Return the CPU model name from /proc/cpuinfo (Linux), else what platform reports."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as cpuinfo:
            for line in cpuinfo:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or 'unknown'


def load_average() -> tuple[float, float, float]:
    """1, 5 and 15 minute load averages."""
    return os.getloadavg()


def versions() -> dict[str, str]:
    found = {}
    for name in VERSIONED:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = 'not installed'
    return found


def describe() -> dict[str, object]:
    """Return the machine and software, as recorded at the start of a benchmark run."""
    return {
        'date': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'cpu_model': cpu_model(),
        'cores': os.cpu_count(),
        'kernel': platform.release(),
        'python': platform.python_version(),
        'versions': versions(),
        'rmw': os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp (default)'),
        'load_average_start': load_average(),
    }
