"""A position counter continuous across the int32 wrap of 0x6064 and across drive reboots."""

from __future__ import annotations

from omniball_driver.drive.units import INT32_MAX, INT32_MIN

_SPAN = 2 ** 32
_HALF_SPAN = 2 ** 31


class PositionUnwrapper:
    """Accumulates the signed difference between successive int32 position samples.

    Between two samples the drive moves far less than half the int32 range (2³¹ increments
    in one SYNC period would be millions of turns), so the shortest signed difference modulo
    2³² is the true motion, also when the counter wraps from 2³¹ − 1 to −2³¹.
    """

    def __init__(self) -> None:
        self._last_raw: int | None = None
        self._total: int | None = None

    @property
    def position(self) -> int | None:
        """The unwrapped position [increments], or None before the first sample."""
        return self._total

    def update(self, raw: int) -> int:
        """Take a 0x6064 sample; return the unwrapped position [increments].

        :raises ValueError: if ``raw`` is not an int32.
        """
        if not INT32_MIN <= raw <= INT32_MAX:
            raise ValueError(f'position {raw} is not an int32')
        if self._total is None:
            self._total = raw
        elif self._last_raw is not None:
            self._total += (raw - self._last_raw + _HALF_SPAN) % _SPAN - _HALF_SPAN
        self._last_raw = raw
        return self._total

    def rebase(self) -> None:
        """Continue from the current position: the drive's counter restarts (it rebooted).

        The next sample becomes the new reference without moving the unwrapped position,
        so odometry built on it does not jump by the counter's reset.
        """
        self._last_raw = None
