"""The demo's run as a rosbag2 (MCAP by default), for ``ros2 bag play`` or Foxglove.

Written as ``identify excite`` writes its bag
(:func:`~omniball_dynamics.ros.bag_recording.record_topics`): each message as it arrives,
still serialised, stamped with its receive time as ``ros2 bag record`` does. A topic nobody
publishes (``imu`` without use of an IMU,
``sim/ground_truth`` on a real robot) is absent from the bag.
"""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from rclpy.node import Node

from omniball_dynamics.identification.bag_io import BagRecorder
from omniball_dynamics.ros.bag_recording import SUITE_TOPICS, RecordedTopic, record_topics

#: What the demo's bag holds: the suite's topics, the simulator's truth and /diagnostics.
RECORDED: tuple[RecordedTopic, ...] = SUITE_TOPICS + (
    ('sim/ground_truth', Odometry, 'nav_msgs/msg/Odometry', False),
    ('/diagnostics', DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray', False),
)


class DemoBag:
    """Records :data:`RECORDED` on ``node`` into a new bag directory ``path``.

    :raises FileExistsError: (from rosbags) when ``path`` exists already.
    """

    def __init__(self, node: Node, path: Path, storage: str = 'mcap') -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._recorder = BagRecorder(path, storage)
        record_topics(node, self._recorder, RECORDED)

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._recorder.counts)

    def close(self) -> None:
        """Finish the bag (its metadata); idempotent."""
        self._recorder.close()
