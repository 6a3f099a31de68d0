"""`make bench` keeps working.

Its quick mode, run on the ROS-free scenarios, writes the JSON and prints the table. Speed
itself is never asserted here (doc/benchmarks.md).
"""

from __future__ import annotations

import json
import subprocess
import sys

from support import REPO


def quick_bench(output_dir, scenarios: str, timeout: float) -> tuple[dict, str]:
    """``make bench --quick`` on ``scenarios``: the JSON it wrote, and what it printed."""
    result = subprocess.run(
        [sys.executable, '-m', 'benchmarks', '--quick', '--only', scenarios,
         '--output-dir', str(output_dir)],
        cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stdout + result.stderr
    return json.loads((output_dir / 'latest.json').read_text(encoding='utf-8')), result.stdout


def test_quick_benchmark_succeeds_writing_the_table_and_json(tmp_path):
    record, printed = quick_bench(tmp_path, 'offline,method', 240)
    assert record['machine']['cores'] >= 1 and record['quick'] is True
    measured = {row['measurement'] for row in record['table']}
    assert {'simulator real-time factor', 'kinematics throughput',
            'CAN log time − bus time'} <= measured, measured
    # Every figure that has a target says whether it met it; the table is on stdout.
    assert all(row['met'] in (True, False) for row in record['table'] if row['target'])
    assert 'simulator real-time factor' in printed
    # The method check found every frame the driver logged on the bus. Each is paired with
    # the last identical frame the bus carried by its logged time, so a frame logged out of
    # bus order (two sending threads) leaves none out; only a frame the bus never carried
    # or identical bytes from two threads at once would (log_timestamps.log_offsets).
    method = record['results']['method']
    assert method['frames_logged'] > 0
    assert method['frames_matched'] == method['frames_logged'], method


def test_quick_latency_benchmark_succeeds_for_every_place_the_twist_comes_from(tmp_path):
    """Check that the quick latency benchmark succeeds for every place the Twist comes from.

    The Twist published in bringup's process (benchmarks/bringup_with_teleop.py), from
    another process into bringup, and into one process per node: each run matched Twists to
    RPDO1 frames and the table gives each sent-at-once figure its target, or none.
    """
    record, _ = quick_bench(tmp_path, 'latency', 400)
    latency = {key: figures for key, figures in record['results']['latency'].items()
               if isinstance(figures, dict)}
    assert set(latency) == {'one_process_teleop', 'one_process', 'per_node'}, set(latency)
    assert all(figures['immediate_ms']['n'] > 0 for figures in latency.values()), latency
    targets = {row['setup']: row['target'] for row in record['table']
               if row['measurement'] == 'Twist → RPDO1 latency'
               and row['setup'].endswith('sent at once')}
    assert targets == {
        'bringup, the Twist published in its process, sent at once': 'p99 < 2 ms',
        'bringup, the Twist from another process, sent at once': 'p99 < 3 ms',
        'one process per node, the Twist from another process, sent at once': ''}, targets
    assert (tmp_path / 'latency.png').is_file()
