"""bringup with a Twist publisher in its own process, as a composed teleop or planner would be.

The suite's three nodes and :class:`InProcessTeleop` on one executor, as a teleop or
planner composed into bringup would be.

    .venv/bin/python -m benchmarks.bringup_with_teleop --ros-args -p benchmark_seed:=1

The benchmark's probe says when to begin (an Empty on ``benchmark/step_twists``, once the
drives are enabled); the teleop then publishes the same random Twist steps as the probe
does from its own process (``benchmarks.latency.step_twists``), from a thread of its own,
and answers with the wall-clock time and vx of each (JSON on ``benchmark/twists_sent``).
"""

from __future__ import annotations

import json
import sys
import threading

from geometry_msgs.msg import Twist
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Empty, String

from benchmarks.latency import SENT_TOPIC, START_TOPIC, step_twists
from benchmarks.ros_probe import ANSWER_QOS, publish_twist
from omniball_common.ros.process import run_nodes
from omniball_driver.ros.bringup import SUITE
from omniball_driver.shared_config import with_shared_config


class InProcessTeleop(Node):
    """Publishes Twist steps on cmd_vel from its own thread when told to begin."""

    def __init__(self) -> None:
        super().__init__('benchmark_teleop')
        self._duration = self.declare_parameter('benchmark_duration', 20.0).value
        self._seed = self.declare_parameter('benchmark_seed', 0).value
        self._cmd_vel = self.create_publisher(Twist, 'cmd_vel', QoSProfile(depth=10))
        self._sent = self.create_publisher(String, SENT_TOPIC, ANSWER_QOS)
        self._thread: threading.Thread | None = None
        self.create_subscription(Empty, START_TOPIC, self._on_start, QoSProfile(depth=1))

    def send(self, vx: float, vy: float) -> float:
        """Publish one Twist; returns the wall-clock time just before publishing [s]."""
        return publish_twist(self._cmd_vel, vx, vy)

    def _on_start(self, msg: Empty) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._step, name='benchmark-teleop',
                                            daemon=True)
            self._thread.start()

    def _step(self) -> None:
        twists = step_twists(self, self._duration, self._seed)
        self._sent.publish(String(data=json.dumps([[t.time, t.vx] for t in twists])))


def main() -> None:
    run_nodes((*SUITE, InProcessTeleop), with_shared_config(sys.argv))


if __name__ == '__main__':
    main()
