"""The rclpy floor's CPU, for the ratio every CPU figure is also given as.

:mod:`benchmarks.floor_process` moves the suite's topics at the suite's rates with no
omniball code; its CPU over the same window as the suite's idle window is what rclpy and
DDS cost for that message pattern on this machine, in this run.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

from benchmarks.ros_probe import DomainLease, Probe

WARM_UP = 2.0
STOP_TIMEOUT = 15.0


def cpu_percent(window: float, workdir: Path) -> float:
    """Return the floor process's CPU over ``window`` seconds after a warm-up [% of one core]."""
    lease = DomainLease()
    probe = Probe(lease.domain_id)
    output = open(workdir / 'floor.out', 'w', encoding='utf-8')
    process = subprocess.Popen([sys.executable, '-m', 'benchmarks.floor_process'],
                               env=probe.env(), stdout=output, stderr=subprocess.STDOUT,
                               cwd=Path(__file__).resolve().parents[1])
    try:
        measured = psutil.Process(process.pid)
        time.sleep(WARM_UP)       # discovery and first matches: not the steady pattern
        if process.poll() is not None:
            raise RuntimeError(f'the floor process ended: {(workdir / "floor.out").read_text()}')
        before, started = sum(measured.cpu_times()[:2]), time.monotonic()
        time.sleep(window)
        used = sum(measured.cpu_times()[:2]) - before
        return 100.0 * used / (time.monotonic() - started)
    finally:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        output.close()
        probe.close()
        lease.release()
