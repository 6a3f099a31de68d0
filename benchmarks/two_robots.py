"""Two robots in one domain on a loaded machine: whether either control loop stalls.

As ``omniball_multi.launch.py robots:=robot1,robot2 sim:=true`` deploys them: each robot's
three nodes in a process each, under its namespace, each driver on its embedded simulator;
one busy process per core (``tests/cpu_load.py``) beside them. The probe steps vx on both
``cmd_vel`` topics, as :mod:`benchmarks.latency` does, and records both ``joint_states``.

Counted per robot: the longest SYNC period in its driver's CAN log (a stalled control loop
sends no SYNC; the drives stop for a lost master after ``master_timeout``, so a stall of
half of it is the margin the target keeps); the master-loss EMCYs (0x8130, 0x8250), each a
false stop; the joint_states samples stamped at or before the sample before them.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from benchmarks.can_log import read_frames, sync_times
from benchmarks.ros_probe import DomainLease, Probe, load_tests_module, publish_twist, wait_until
from benchmarks.stress import LOAD_MARGIN, master_loss_emcys
from benchmarks.suite import Layout, Suite

ROBOTS = ('robot1', 'robot2')
SPEEDS = (0.10, 0.12)
STEP_PERIOD = 0.115
MASTER_TIMEOUT = 0.3


class _Robots:
    """What the probe hears of both robots: enabled or not, and each joint_states stamp."""

    def __init__(self, probe: Probe) -> None:
        self.changed = threading.Event()
        self._lock = threading.Lock()
        self.enabled = {robot: False for robot in ROBOTS}
        self.stamps: dict[str, list[int]] = {robot: [] for robot in ROBOTS}
        self.cmd_vel = {robot: probe.node.create_publisher(Twist, f'/{robot}/cmd_vel',
                                                           QoSProfile(depth=10))
                        for robot in ROBOTS}
        probe.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                       QoSProfile(depth=10))
        for robot in ROBOTS:
            probe.node.create_subscription(
                JointState, f'/{robot}/joint_states',
                lambda msg, robot=robot: self._on_joint_states(robot, msg), QoSProfile(depth=50))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            for robot in ROBOTS:
                if status.name.startswith(f'/{robot}/') and status.name.endswith(': CAN bus'):
                    values = {kv.key: kv.value for kv in status.values}
                    with self._lock:
                        self.enabled[robot] = values.get('enabled') == 'True'
                    self.changed.set()

    def _on_joint_states(self, robot: str, msg: JointState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self._lock:
            self.stamps[robot].append(stamp)

    def ready(self) -> bool:
        with self._lock:
            enabled = all(self.enabled.values())
        return enabled and all(p.get_subscription_count() for p in self.cmd_vel.values())


def run(seconds: float, workdir: Path, parameters: dict[str, object] | None = None
        ) -> dict[str, object]:
    cpu_load = load_tests_module('cpu_load')
    lease = DomainLease()
    probe = Probe(lease.domain_id)
    suites: list[Suite] = []
    logs = {robot: workdir / f'two-robots-{robot}.log' for robot in ROBOTS}
    try:
        robots = _Robots(probe)
        for robot in ROBOTS:
            suites.append(Suite(Layout.PER_NODE, probe.env(),
                                {**(parameters or {}), 'can_log_file': str(logs[robot])},
                                workdir, namespace=robot))

        def ready() -> bool:
            if not all(suite.alive() for suite in suites):
                raise RuntimeError('a suite process ended while starting')
            return robots.ready()
        # Started on a quiet machine, as a robot is before it drives; loaded from then on.
        wait_until(ready, 90.0, 'both robots to be enabled', robots.changed)
        with cpu_load.BusyLoad(seconds=seconds + LOAD_MARGIN) as load:
            start = time.time()
            step = 0
            while time.time() - start < seconds:
                for publisher in robots.cmd_vel.values():
                    publish_twist(publisher, SPEEDS[step % 2], 0.0)
                step += 1
                time.sleep(STEP_PERIOD)
            end = time.time()
            for publisher in robots.cmd_vel.values():
                publish_twist(publisher, 0.0, 0.0)
            workers = load.workers
    except Exception:
        for suite in suites:
            print(suite.output_tail())
        raise
    finally:
        for suite in suites:
            suite.stop()
        probe.close()
        lease.release()
    results = {'workers': workers, 'load_seconds': seconds, 'robots': {}}
    for robot in ROBOTS:
        frames = read_frames(logs[robot])
        syncs = [t for t in sync_times(frames) if start <= t <= end]
        periods = [b - a for a, b in zip(syncs, syncs[1:])]
        losses = master_loss_emcys(frames)
        stamps = robots.stamps[robot]
        output = (workdir / f'{robot}-driver_node.out').read_text(errors='replace')
        results['robots'][robot] = {
            # The master's stops too: a drive it declared lost, a bus it took for failed.
            'master_stops': output.count('stopping the drives'),
            'longest_sync_period_s': max(periods, default=float('nan')),
            'syncs': len(syncs),
            'false_master_loss_emcys': len(losses),
            'joint_states': len(stamps),
            'joint_states_out_of_order': sum(1 for a, b in zip(stamps, stamps[1:]) if b <= a)}
    return results
