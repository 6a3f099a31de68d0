"""The driver libraries' Python logging, forwarded to a node's rclpy logger.

The libraries below ros/ log with :mod:`logging` (they do not import rclpy); forwarded,
their lines reach /rosout under the node's name like the node's own.
"""

from __future__ import annotations

import logging

from rclpy.node import Node


class ToNodeLogger(logging.Handler):
    """Forwards the libraries' Python logging to the node's rclpy logger.

    rclpy fixes one severity per call site, so each level has its own call; canopen's
    complaints about malformed frames (already counted here) are throttled.
    """

    LOGGERS = ('omniball_driver', 'omniball_sim', 'canopen')

    def __init__(self, node: Node) -> None:
        super().__init__(logging.INFO)
        self._logger = node.get_logger()
        for name in self.LOGGERS:
            library = logging.getLogger(name)
            library.addHandler(self)
            library.propagate = False
            library.setLevel(logging.WARNING if name == 'canopen' else logging.INFO)

    def emit(self, record: logging.LogRecord) -> None:
        text = f'{record.name}: {record.getMessage()}'
        if record.name.startswith('canopen'):
            self._logger.warn(text, throttle_duration_sec=5.0)
        elif record.levelno >= logging.ERROR:
            self._logger.error(text)
        elif record.levelno >= logging.WARNING:
            self._logger.warn(text)
        else:
            self._logger.info(text)

    def close(self) -> None:
        for name in self.LOGGERS:
            logging.getLogger(name).removeHandler(self)
        super().close()
