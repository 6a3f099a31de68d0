"""Bus load, SYNC period jitter, and the gaps between received frames.

The bus load is computed from the frames actually sent and received.

Frame length with worst-case bit stuffing (Davis, Burns, Bril, Lukkien, "Controller Area
Network (CAN) schedulability analysis: refuted, revisited and revised", 2007, Eq. 1):
``g + 8n + 13 + ⌊(g + 8n − 1) / 4⌋`` bits for n data bytes, where g = 34 (11-bit id) or 54
(29-bit id) bits are exposed to stuffing and 13 are not (CRC delimiter, ACK, end of frame,
intermission). A data-less 11-bit frame is 55 bits, an 8-byte one 135 bits.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import can

STUFFED_HEADER_BITS = {False: 34, True: 54}
UNSTUFFED_TRAILER_BITS = 13


def frame_bits(data_bytes: int, extended_id: bool = False) -> int:
    """Worst-case length of a classic CAN data frame on the wire [bits]."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f'a classic CAN frame carries 0..8 data bytes, not {data_bytes}')
    stuffed = STUFFED_HEADER_BITS[extended_id] + 8 * data_bytes
    return stuffed + UNSTUFFED_TRAILER_BITS + (stuffed - 1) // 4


def message_bits(msg: can.Message) -> int:
    """Worst-case wire length of a python-can message; error frames count as none.

    A remote frame carries its DLC but no data bytes.
    """
    if msg.is_error_frame:
        return 0
    data_bytes = 0 if msg.is_remote_frame else min(len(msg.data), 8)
    return frame_bits(data_bytes, msg.is_extended_id)


class BusLoadMeter:
    """Share of the bit rate used over a sliding window, from every frame recorded.

    Thread-safe: transmit and receive paths record from different threads.

    :param bitrate: the bus bit rate [bit/s].
    :param window: length of the averaging window [s].
    """

    def __init__(self, bitrate: int, window: float = 1.0) -> None:
        if bitrate <= 0 or window <= 0:
            raise ValueError('bitrate and window must be positive')
        self._bitrate = bitrate
        self._window = window
        self._frames: deque[tuple[float, int]] = deque()
        self._bits = 0
        self._lock = threading.Lock()

    def record(self, bits: int, now: float) -> None:
        """One frame of ``bits`` on the wire at monotonic time ``now``."""
        with self._lock:
            self._frames.append((now, bits))
            self._bits += bits
            self._expire(now)

    def load_percent(self, now: float) -> float:
        """Bits in the window ending at ``now`` as a percentage of the bit rate."""
        with self._lock:
            self._expire(now)
            return 100.0 * self._bits / (self._bitrate * self._window)

    def _expire(self, now: float) -> None:
        start = now - self._window
        while self._frames and self._frames[0][0] <= start:
            self._bits -= self._frames.popleft()[1]


@dataclass(frozen=True)
class JitterSummary:
    """Statistics of the periods in the window.

    :param count: number of periods.
    :param mean_period: their mean [s] (NaN without any).
    :param std: their standard deviation [s].
    :param max_deviation: the largest |period − nominal| [s].
    """

    count: int
    mean_period: float
    std: float
    max_deviation: float


class PeriodJitterMeter:
    """Periods between successive events (SYNC transmissions) against a nominal period.

    Deviations from the nominal period are kept, not the periods, so the variance does not
    lose its digits to cancellation. Thread-safe.

    :param nominal_period: the intended period [s].
    :param window: how many of the latest periods the statistics cover.
    """

    def __init__(self, nominal_period: float, window: int = 500) -> None:
        self.nominal_period = nominal_period
        self._deviations: deque[float] = deque(maxlen=window)
        self._last: float | None = None
        self._lock = threading.Lock()

    def record(self, now: float) -> None:
        """Record an event at monotonic time ``now``."""
        with self._lock:
            if self._last is not None:
                self._deviations.append(now - self._last - self.nominal_period)
            self._last = now

    def restart(self) -> None:
        """Mark a pause of the events (bus reconnect): the gap is not a period."""
        with self._lock:
            self._last = None

    def summary(self) -> JitterSummary:
        with self._lock:
            deviations = list(self._deviations)
        count = len(deviations)
        if count == 0:
            return JitterSummary(0, math.nan, math.nan, math.nan)
        mean = sum(deviations) / count
        variance = sum((d - mean) ** 2 for d in deviations) / count
        return JitterSummary(count, self.nominal_period + mean, math.sqrt(variance),
                             max(abs(d) for d in deviations))


class ReceiveGapMeter:
    """The longest time without a received frame, between two readings.

    The control loop reads it once per cycle: a frame received shows that this process could
    receive at that moment, so only a stretch without any can have hidden a drive's
    heartbeat (a stall of the whole process, its frames queued or never sent). Recorded on
    the bus notifier thread, read on the control thread; its own lock.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._last: float | None = None
        self._longest = 0.0

    def record(self, now: float) -> None:
        """Record a frame received at ``now`` (monotonic) [s]."""
        with self._lock:
            if self._last is not None:
                self._longest = max(self._longest, now - self._last)
            self._last = now

    def take_longest(self, now: float) -> float:
        """Return the longest gap since the last reading; the next reading starts afresh.

        The gap still open at ``now`` is included; the longest is infinite before any frame.
        """
        with self._lock:
            if self._last is None:
                return math.inf
            longest = max(self._longest, now - self._last)
            self._longest = 0.0
            return longest
