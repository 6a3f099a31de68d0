"""Publishes the simulator's ground truth as nav_msgs/Odometry (odom → base_link).

Used by ``sim_node`` and by any node that embeds the simulator (the driver's fallback):
give it the node and a function returning :class:`GroundTruth`; it publishes on the
relative topic ``sim/ground_truth`` at ``rate``, so namespaces and remapping apply.
"""

from __future__ import annotations

import math
from typing import Callable

from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile

from omniball_sim.platform_simulator import GroundTruth

TOPIC = 'sim/ground_truth'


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
                 odom_frame: str = 'odom', base_frame: str = 'base_link') -> None:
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
