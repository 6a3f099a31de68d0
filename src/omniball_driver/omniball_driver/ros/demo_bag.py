"""The demo's run as a rosbag2 (MCAP by default), for ``ros2 bag play`` or Foxglove.

Written by ``identify excite``'s recorder
(:class:`~omniball_dynamics.identification.bag_io.BagRecorder`): each message as it
arrives, still serialised (``raw=True``: no decode and re-encode), stamped with its receive
time as ``ros2 bag record`` does. A topic nobody publishes (``imu`` without use of an IMU,
``sim/ground_truth`` on a real robot) is absent from the bag.
"""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState

from omniball_dynamics.identification.bag_io import BagRecorder

#: (topic, type, ROS type name, sensor-data QoS): what the demo's bag holds. Relative
#: topics, so the bag follows a namespace.
RECORDED = (
    ('cmd_vel', Twist, 'geometry_msgs/msg/Twist', False),
    ('roller_setpoints', JointState, 'sensor_msgs/msg/JointState', False),
    ('joint_states', JointState, 'sensor_msgs/msg/JointState', False),
    ('feedforward_torque', JointState, 'sensor_msgs/msg/JointState', False),
    ('odom', Odometry, 'nav_msgs/msg/Odometry', False),
    ('imu', Imu, 'sensor_msgs/msg/Imu', True),
    ('sim/ground_truth', Odometry, 'nav_msgs/msg/Odometry', False),
    ('/diagnostics', DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray', False),
)


class DemoBag:
    """Records :data:`RECORDED` on ``node`` into a new bag directory ``path``.

    :raises FileExistsError: (from rosbags) when ``path`` exists already.
    """

    def __init__(self, node: Node, path: Path, storage: str = 'mcap') -> None:
        self._node = node
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._recorder = BagRecorder(path, storage)
        self._closed = False
        for topic, msg_type, type_name, sensor in RECORDED:
            qos = qos_profile_sensor_data if sensor else QoSProfile(depth=100)
            node.create_subscription(msg_type, topic, self._writer(
                node.resolve_topic_name(topic), type_name), qos, raw=True)

    def _writer(self, topic: str, type_name: str):
        def write(raw: bytes) -> None:
            if self._closed:
                return
            if topic not in self._recorder.counts:
                self._recorder.add_topic(topic, type_name)
            self._recorder.write(topic, self._node.get_clock().now().nanoseconds, raw)
        return write

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._recorder.counts)

    def close(self) -> None:
        """Finish the bag (its metadata); idempotent."""
        self._closed = True
        self._recorder.close()
