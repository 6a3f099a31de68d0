"""The benchmark's own ROS side: a leased domain, and a probe node in a private context.

Each scenario takes a ROS_DOMAIN_ID of its own through the tests' lock-file lease
(``tests/support.py``), so a benchmark never hears a test run or another benchmark; DDS
stays on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, set by ``__main__`` before
any context exists). The probe plays the rest of the robot: it publishes Twist on cmd_vel
as a teleop or planner process would, and listens to /diagnostics, odom and
sim/ground_truth.
"""

from __future__ import annotations

import importlib.util
import os
import threading
import time
from pathlib import Path
from typing import Callable

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from std_msgs.msg import Empty, String

REPO = Path(__file__).resolve().parents[1]


def load_tests_module(name: str):
    """tests/<name>.py as a module (tests/ is no package).

    The benchmarks share the tests' domain lease, wait and CPU load.
    """
    spec = importlib.util.spec_from_file_location(f'omniball_tests_{name}',
                                                  REPO / 'tests' / f'{name}.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_support = load_tests_module('support')
DomainLease = _support.DomainLease
#: wait_for(condition, timeout, what, event=None): wait for ``condition``, woken by
#: ``event`` (set when its inputs change); fails naming ``what`` after ``timeout`` s.
wait_until = _support.wait_for
#: A message published once, as an answer: a reader that joins later still gets it.
ANSWER_QOS = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def publish_twist(publisher, vx: float, vy: float) -> float:
    """Publish one Twist of (vx, vy); returns the wall-clock time just before [s]."""
    msg = Twist()
    msg.linear.x, msg.linear.y = vx, vy
    sent = time.time()
    publisher.publish(msg)
    return sent


class Probe:
    """A node on ``domain_id`` spun by a background thread of its own.

    :param domain_id: the leased ROS_DOMAIN_ID of the scenario.
    """

    def __init__(self, domain_id: int) -> None:
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self.node = Node('omniball_benchmark', context=self.context)
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self.cmd_vel = self.node.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
        self._changed = threading.Event()
        self._lock = threading.Lock()
        self._enabled = False
        self._recordings: list = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics,
                                      QoSProfile(depth=10))
        self._thread = threading.Thread(target=self._spin, name='benchmark-probe',
                                        daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except Exception:  # noqa: BLE001 - the executor ends when the context shuts down
            if self.context.ok():
                raise

    def env(self) -> dict[str, str]:
        """Environment of a suite process on the probe's domain, loopback only."""
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env.pop('ROS_STATIC_PEERS', None)
        env['PYTHONUNBUFFERED'] = '1'
        return env

    # -- waiting for the suite ------------------------------------------------------------
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.endswith(': CAN bus'):
                values = {kv.key: kv.value for kv in status.values}
                with self._lock:
                    self._enabled = values.get('enabled') == 'True'
                self._changed.set()

    def wait_until_driving(self, timeout: float, alive: Callable[[], bool]) -> None:
        """Until the driver reports both drives enabled and cmd_vel has a subscriber.

        :param alive: False once a suite process died (waiting ends with an error then).
        """
        def ready() -> bool:
            if not alive():
                raise RuntimeError('a suite process ended while starting')
            with self._lock:
                enabled = self._enabled
            return enabled and self.cmd_vel.get_subscription_count() > 0
        wait_until(ready, timeout, 'the drives to be enabled', self._changed)

    # -- commands -------------------------------------------------------------------------
    def send(self, vx: float, vy: float) -> float:
        """Publish one Twist; returns the wall-clock time just before publishing [s]."""
        return publish_twist(self.cmd_vel, vx, vy)

    def signal(self, topic: str, timeout: float) -> None:
        """One std_msgs/Empty on ``topic``, once a subscriber has matched (a start signal)."""
        publisher = self.node.create_publisher(Empty, topic, QoSProfile(depth=1))
        wait_until(lambda: publisher.get_subscription_count() > 0, timeout,
                   f'a subscriber of {topic}', self._changed)
        publisher.publish(Empty())

    def wait_for_text(self, topic: str, timeout: float, alive: Callable[[], bool]) -> str:
        """Return the std_msgs/String published once on ``topic`` with :data:`ANSWER_QOS`.

        Also one published before this call.

        :param alive: False once a suite process died (waiting ends with an error then).
        """
        texts: list[str] = []
        arrived = threading.Event()

        def store(msg: String) -> None:
            texts.append(msg.data)
            arrived.set()
        subscription = self.node.create_subscription(String, topic, store, ANSWER_QOS)

        def answered() -> bool:
            if not alive():
                raise RuntimeError(f'a suite process ended before {topic} was published')
            return bool(texts)
        try:
            wait_until(answered, timeout, f'a message on {topic}', arrived)
        finally:
            self.node.destroy_subscription(subscription)
        return texts[0]

    # -- odometry and ground truth --------------------------------------------------------
    def record_poses(self, topic: str) -> list[tuple[int, float, float]]:
        """Record (stamp [ns], x, y) of every Odometry message on ``topic`` from now on.

        Each is appended to the returned list (read it after :meth:`stop_recording`).
        """
        poses: list[tuple[int, float, float]] = []

        def store(msg: Odometry) -> None:
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            position = msg.pose.pose.position
            with self._lock:
                poses.append((stamp, position.x, position.y))
        self._recordings.append(self.node.create_subscription(Odometry, topic, store,
                                                              QoSProfile(depth=50)))
        return poses

    def wait_for_publishers(self, timeout: float) -> None:
        """Until every recording subscription has matched its publisher."""
        wait_until(lambda: all(s.get_publisher_count() > 0 for s in self._recordings),
                   timeout, 'the odometry publishers')

    def stop_recording(self) -> None:
        for subscription in self._recordings:
            self.node.destroy_subscription(subscription)
        self._recordings.clear()

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self._thread.join(timeout=5.0)
