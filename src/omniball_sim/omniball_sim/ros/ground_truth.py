"""Publishes the simulator's ground truth as nav_msgs/Odometry, and checks odometry against it.

The ground truth is odom → base_link.

Used by ``sim_node`` and by any node that embeds the simulator (the driver's fallback):
give it the node and a function returning :class:`GroundTruth`; it publishes on the
relative topic ``sim/ground_truth`` at ``rate``, so namespaces and remapping apply.
:class:`OdometryCheck` reports in /diagnostics how far ``odom`` is from the truth and
whether the ball slips: only a node that runs the simulator knows either.
"""

from __future__ import annotations

import math
from typing import Callable

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile

from omniball_common.parameter_spec import BASE_FRAME, ODOM_FRAME
from omniball_common.ros import diagnostics
from omniball_common.ros.intra_process import IntraProcessSubscription
from omniball_sim.physics.simulator_records import GroundTruth

TOPIC = 'sim/ground_truth'
#: The odometry is reported as diverging (WARN) when it is further from the ground truth
#: than this plus DIVERGENCE_PER_METRE of the distance travelled [m]: the ball slipped
#: (or the odometry was reset or set elsewhere).
DIVERGENCE_WARN = 0.05
DIVERGENCE_PER_METRE = 0.02


def fill_odometry(msg: Odometry, truth: GroundTruth) -> None:
    """Pose in the parent frame, twist in the child frame (REP 105, nav_msgs convention)."""
    pose = msg.pose.pose
    pose.position.x = truth.x
    pose.position.y = truth.y
    pose.position.z = 0.0
    pose.orientation.x = 0.0
    pose.orientation.y = 0.0
    pose.orientation.z = math.sin(truth.yaw / 2.0)
    pose.orientation.w = math.cos(truth.yaw / 2.0)
    twist = msg.twist.twist
    twist.linear.x = truth.vx
    twist.linear.y = truth.vy
    twist.linear.z = 0.0
    twist.angular.x = 0.0
    twist.angular.y = 0.0
    twist.angular.z = truth.yaw_rate


class GroundTruthPublisher:
    """A timer that publishes ``source()`` on ``sim/ground_truth``.

    :param node: the node that owns the publisher and timer.
    :param source: returns the current ground truth (thread-safe, e.g. VirtualRobot's), or
        None while there is none (nothing is published then).
    :param rate: publications per second.
    :param odom_frame: header frame (the pose's frame).
    :param base_frame: child frame (the twist's frame).
    """

    def __init__(self, node: Node, source: Callable[[], GroundTruth | None], rate: float,
                 odom_frame: str = ODOM_FRAME.default,
                 base_frame: str = BASE_FRAME.default) -> None:
        self._node = node
        self._source = source
        self._msg = Odometry()
        self._msg.header.frame_id = odom_frame
        self._msg.child_frame_id = base_frame
        # Ground truth is exact: the covariances stay zero.
        self._publisher = node.create_publisher(Odometry, TOPIC, QoSProfile(depth=10))
        self._timer = node.create_timer(1.0 / rate, self.publish)

    @property
    def topic(self) -> str:
        return self._publisher.topic_name

    def set_frames(self, odom_frame: str, base_frame: str) -> None:
        self._msg.header.frame_id = odom_frame
        self._msg.child_frame_id = base_frame

    def set_rate(self, rate: float) -> None:
        self._node.destroy_timer(self._timer)
        self._timer = self._node.create_timer(1.0 / rate, self.publish)

    def publish(self) -> None:
        truth = self._source()
        if truth is None:
            return
        msg = self._msg
        fill_odometry(msg, truth)
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(msg)

    def destroy(self) -> None:
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._publisher)


class OdometryCheck:
    """Compares each ``odom`` message with the ground truth of that moment, for /diagnostics.

    :param node: the node that subscribes ``odom`` (relative, so namespaces apply).
    :param source: the current ground truth (thread-safe), or None while there is none.
    :param intra_process: take ``odom`` from a dynamics node of this process directly.
    """

    def __init__(self, node: Node, source: Callable[[], GroundTruth | None],
                 intra_process: bool) -> None:
        self._source = source
        self._error: float | None = None
        self._largest = 0.0
        self._distance = 0.0
        self._last_truth: tuple[float, float] | None = None
        self._slipped = False
        IntraProcessSubscription(node, Odometry, 'odom', self._on_odometry, QoSProfile(depth=10),
                                 intra_process)

    def _on_odometry(self, msg: Odometry) -> None:
        truth = self._source()
        if truth is None:
            return
        position = msg.pose.pose.position
        self._error = math.hypot(position.x - truth.x, position.y - truth.y)
        self._largest = max(self._largest, self._error)
        if self._last_truth is not None:
            self._distance += math.hypot(truth.x - self._last_truth[0],
                                         truth.y - self._last_truth[1])
        self._last_truth = (truth.x, truth.y)
        self._slipped = self._slipped or truth.slipping

    def status(self, name: str) -> DiagnosticStatus:
        """Return the status since the last call: divergence, slip; WARN when either happened."""
        allowed = DIVERGENCE_WARN + DIVERGENCE_PER_METRE * self._distance
        if self._error is None:
            level, message = diagnostics.OK, 'no odom to compare with the ground truth'
        elif self._largest > allowed:
            level = diagnostics.WARN
            message = (f'odometry diverges from the ground truth by {self._error:.3f} m'
                       f'{" (the ball slipped)" if self._slipped else ""}')
        elif self._slipped:
            level, message = diagnostics.WARN, 'the ball slipped'
        else:
            level, message = diagnostics.OK, 'odometry follows the ground truth'
        values = {
            'odometry error [m]': 'n/a' if self._error is None else self._error,
            'largest odometry error [m]': self._largest,
            'allowed odometry error [m]': allowed,
            'distance travelled [m]': self._distance,
            'ball slipped': self._slipped,
        }
        self._largest = 0.0 if self._error is None else self._error
        self._slipped = False
        return diagnostics.status(name, level, message, values)
