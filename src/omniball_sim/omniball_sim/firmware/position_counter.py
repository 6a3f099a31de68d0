"""The drive's position counter: 0x6064 position actual in encoder increments, an int32.

The encoder counts whole increments of the motor shaft angle (a partial increment does not
count, in either direction: the floor), plus an offset that a homing preset sets. Like a
32-bit hardware counter it wraps at ±2³¹ rather than saturating: one increment past
2³¹ − 1 reads −2³¹, so that the master, which unwraps it, sees no jump (DESIGN §4).
"""

from __future__ import annotations

import math

INT32_MIN = -2 ** 31
INT32_RANGE = 2 ** 32


def wrap_int32(value: int) -> int:
    """Two's-complement wrap into int32, as a 32-bit position counter overflows."""
    return (value - INT32_MIN) % INT32_RANGE + INT32_MIN


class PositionCounter:
    """0x6064 from the motor shaft angle.

    :param increments_per_radian: encoder increments per radian of the motor shaft.
    """

    def __init__(self, increments_per_radian: float) -> None:
        self._increments_per_radian = increments_per_radian
        self._offset = 0

    def read(self, angle: float) -> int:
        """0x6064 [increments] at motor shaft angle ``angle`` [rad]."""
        return wrap_int32(self._counted(angle) + self._offset)

    def preset(self, angle: float, increments: int) -> None:
        """Make :meth:`read` give ``increments`` at ``angle`` (a homing offset)."""
        self._offset = increments - self._counted(angle)

    def _counted(self, angle: float) -> int:
        return math.floor(angle * self._increments_per_radian)
