"""Every CAN frame of the driver, both directions, in the file format its extension names.

python-can's writers (``can.Logger``: .log candump, .asc Vector ASCII, .blf Vector binary,
.csv, …) keep the direction in ``Message.is_rx``: .log and .asc write it as R/T and Rx/Tx,
.blf as a flag; .csv has no direction column. Received frames come from the bus notifier
thread, transmitted ones from whichever thread sent them, so writes are serialised here.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import can

from omniball_driver.errors import DriverError

logger = logging.getLogger(__name__)


class CanFrameLog:
    """Writes frames to ``path``; :meth:`close` flushes and closes the file.

    :raises DriverError: if the extension names no format python-can writes, or the file
        cannot be created.
    """

    def __init__(self, path: str) -> None:
        self.path = Path(path)
        try:
            self._writer = can.Logger(path)
        except (ValueError, OSError) as error:
            raise DriverError(f'cannot log CAN frames to {path}: {error}') from error
        self._lock = threading.Lock()
        self._closed = False
        self.frames = 0

    def record(self, msg: can.Message) -> None:
        """Write one frame (``msg.is_rx`` tells its direction)."""
        with self._lock:
            if self._closed:
                return
            self._writer.on_message_received(msg)
            self.frames += 1

    def close(self) -> None:
        """Flush and close; later frames are dropped. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._writer.stop()
        logger.info('%d CAN frames logged to %s', self.frames, self.path)
