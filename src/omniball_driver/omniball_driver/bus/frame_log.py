"""Every CAN frame of the driver, both directions, in the file format its extension names.

python-can's writers (``can.Logger``: .log candump, .asc Vector ASCII, .blf Vector binary,
.csv, …) keep the direction in ``Message.is_rx``: .log and .asc write it as R/T and Rx/Tx,
.blf as a flag; .csv has no direction column. Received frames come from the bus notifier
thread, transmitted ones from whichever thread sent them, so writes are serialised here.

Every frame is logged on one channel name. The .asc and .blf writers number channels by
the name's trailing digits, and .blf stores that number in 16 bits, so a name whose
trailing number does not fit is logged as the writer's default channel instead.
"""

from __future__ import annotations

import copy
import logging
import threading
from pathlib import Path

import can
from can.util import channel2int

from omniball_driver.errors import DriverError

logger = logging.getLogger(__name__)


#: Largest channel number a .blf file holds (python-can adds 1 to it).
BLF_MAX_CHANNEL = 0xFFFE


class CanFrameLog:
    """Writes frames to ``path``; :meth:`close` flushes and closes the file.

    :param channel: the channel name every frame is logged with (None: the writer's).
    :raises DriverError: if the extension names no format python-can writes, or the file
        cannot be created.
    """

    def __init__(self, path: str, channel: str | None = None) -> None:
        self.path = Path(path)
        number = channel2int(channel)
        self._channel = None if number is not None and number > BLF_MAX_CHANNEL else channel
        try:
            self._writer = can.Logger(path)
        except (ValueError, OSError) as error:
            raise DriverError(f'cannot log CAN frames to {path}: {error}') from error
        self._lock = threading.Lock()
        self._closed = False
        self.frames = 0
        #: Why logging stopped early (a writer that refused a frame), or None.
        self.error: str | None = None

    def record(self, msg: can.Message) -> None:
        """Write one frame (``msg.is_rx`` tells its direction); never raises.

        A writer that fails stops the log (the bus goes on without it).
        """
        record = copy.copy(msg)
        record.channel = self._channel
        with self._lock:
            if self._closed:
                return
            try:
                self._writer.on_message_received(record)
            except Exception as error:  # noqa: BLE001 - the log must never stop the bus
                self.error = f'{type(error).__name__}: {error}'
                logger.error('CAN log %s stopped after %d frames: %s', self.path, self.frames,
                             self.error)
                self._closed = True
                self._stop_writer()
                return
            self.frames += 1

    def close(self) -> None:
        """Flush and close; later frames are dropped. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop_writer()
        logger.info('%d CAN frames logged to %s', self.frames, self.path)

    def _stop_writer(self) -> None:
        try:
            self._writer.stop()
        except (OSError, ValueError) as error:
            logger.error('CAN log %s: closing failed: %s', self.path, error)
