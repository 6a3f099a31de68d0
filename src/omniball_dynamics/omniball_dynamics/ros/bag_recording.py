"""Topics recorded into a rosbag2 as they arrive, as ``ros2 bag record`` does.

Each message is written still serialised (``raw=True``: no decode and re-encode) and
stamped with its receive time on the node's clock. ``identify excite`` and the demo record
this way.
"""

from __future__ import annotations

from typing import Callable, Sequence

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from omniball_dynamics.identification.bag_io import BagRecorder

#: (relative topic, message type, ROS type name, sensor-data QoS): one recorded topic.
#: Relative names, so a bag follows the node's namespace.
RecordedTopic = tuple[str, type, str, bool]
#: The suite's own topics: what identification needs, and what a run of it is.
#: feedforward_hold_torque is left out: the fit does not need it, and recording it as well
#: made identify excite's commands late on a 2-core machine (doc/identify.md).
SUITE_TOPICS: tuple[RecordedTopic, ...] = (
    ('joint_states', JointState, 'sensor_msgs/msg/JointState', False),
    ('roller_setpoints', JointState, 'sensor_msgs/msg/JointState', False),
    ('feedforward_torque', JointState, 'sensor_msgs/msg/JointState', False),
    ('cmd_vel', Twist, 'geometry_msgs/msg/Twist', False),
    ('odom', Odometry, 'nav_msgs/msg/Odometry', False),
    ('imu', Imu, 'sensor_msgs/msg/Imu', True),
)


def record_topics(node: Node, recorder: BagRecorder, topics: Sequence[RecordedTopic],
                  after: Callable[[str, bytes], None] | None = None) -> None:
    """Subscribe ``node`` to each of ``topics`` and write what comes into ``recorder``.

    ``after(resolved topic, serialised message)`` is called once each message is written.
    """
    for topic, msg_type, type_name, sensor in topics:
        qos = qos_profile_sensor_data if sensor else QoSProfile(depth=100)
        node.create_subscription(msg_type, topic, _writer(
            node, recorder, node.resolve_topic_name(topic), type_name, after), qos, raw=True)


def _writer(node: Node, recorder: BagRecorder, topic: str, type_name: str,
            after: Callable[[str, bytes], None] | None) -> Callable[[bytes], None]:
    def write(raw: bytes) -> None:
        recorder.record(topic, type_name, node.get_clock().now().nanoseconds, raw)
        if after is not None:
            after(topic, raw)
    return write
