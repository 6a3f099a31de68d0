"""Building /diagnostics messages the same way in every omniball node."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE

HARDWARE_ID = 'omniball'


def status(name: str, level: int, message: str, values: dict[str, object]) -> DiagnosticStatus:
    """One DiagnosticStatus; values are shown with ``str`` (floats to 4 significant digits)."""
    def text(value: object) -> str:
        return f'{value:.4g}' if isinstance(value, float) else str(value)

    return DiagnosticStatus(
        level=level, name=name, message=message, hardware_id=HARDWARE_ID,
        values=[KeyValue(key=key, value=text(value)) for key, value in values.items()])


class DiagnosticsPublisher:
    """Publishes a node's statuses on the absolute /diagnostics topic, as aggregators expect."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._publisher = node.create_publisher(DiagnosticArray, '/diagnostics',
                                                QoSProfile(depth=10))

    def publish(self, statuses: list[DiagnosticStatus]) -> None:
        array = DiagnosticArray(status=statuses)
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)
