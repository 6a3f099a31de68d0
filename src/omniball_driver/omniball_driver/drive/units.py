"""Roller units (rad, rad/s, N·m at the roller) ↔ CiA 402 drive units (DESIGN §4).

``encoder_increments_per_rev`` counts one motor revolution and ``gear_ratio`` is motor : roller
turns, so one roller radian is ``gear_ratio · encoder_increments_per_rev / 2π`` increments.
Torques are per mille of ``rated_torque``, which is given at the motor shaft; the gearbox
multiplies the motor torque by ``gear_ratio`` at the roller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omniball_common.parameter_spec import ENCODER_INCREMENTS_PER_REV, GEAR_RATIO, RATED_TORQUE

INT16_MIN, INT16_MAX = -2 ** 15, 2 ** 15 - 1
INT32_MIN, INT32_MAX = -2 ** 31, 2 ** 31 - 1

#: The torque offset (0x60B2) is clamped to twice the rated torque: the peak a DC motor
#: drive gives for short accelerations; a feedforward beyond it is a modelling error.
DEFAULT_TORQUE_OFFSET_LIMIT = 2000


def _round_clamped(value: float, low: int, high: int) -> int:
    """``round(value)`` within [low, high].

    Compared first, so a product that overflowed to ±inf still lands on the bound.
    """
    if value >= high:
        return high
    if value <= low:
        return low
    return round(value)


@dataclass(frozen=True)
class DriveUnits:
    """Scale factors between the roller and one drive; the defaults are the parameters'.

    :param encoder_increments_per_rev: encoder increments per motor revolution.
    :param gear_ratio: motor revolutions per roller revolution.
    :param rated_torque: the drive's rated torque 0x6076 at the motor shaft [N·m].
    :param torque_offset_limit: largest |0x60B2| sent, per mille of the rated torque.
    :raises ValueError: if a factor is not a positive finite number.
    """

    encoder_increments_per_rev: int = ENCODER_INCREMENTS_PER_REV.default
    gear_ratio: float = GEAR_RATIO.default
    rated_torque: float = RATED_TORQUE.default
    torque_offset_limit: int = DEFAULT_TORQUE_OFFSET_LIMIT

    def __post_init__(self) -> None:
        for name in ('encoder_increments_per_rev', 'gear_ratio', 'rated_torque'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a positive finite number, got {value}')
        if not 0 < self.torque_offset_limit <= INT16_MAX:
            raise ValueError(f'torque_offset_limit must be in 1..{INT16_MAX} per mille, '
                             f'got {self.torque_offset_limit}')

    @property
    def increments_per_radian(self) -> float:
        """Motor encoder increments per radian of the roller."""
        return self.gear_ratio * self.encoder_increments_per_rev / (2.0 * math.pi)

    @property
    def roller_rated_torque(self) -> float:
        """The rated motor torque seen at the roller [N·m]."""
        return self.gear_ratio * self.rated_torque

    def target_velocity(self, roller_speed: float) -> int:
        """0x60FF [increments/s] for a roller speed [rad/s], rounded, within int32.

        :raises ValueError: if the speed is not finite (it must never reach the bus).
        """
        if not math.isfinite(roller_speed):
            raise ValueError(f'roller speed {roller_speed} is not finite')
        return _round_clamped(roller_speed * self.increments_per_radian, INT32_MIN, INT32_MAX)

    def roller_speed(self, increments_per_second: int) -> float:
        """Roller speed [rad/s] for 0x606C (or 0x60FF) [increments/s]."""
        return increments_per_second / self.increments_per_radian

    def roller_angle(self, increments: int) -> float:
        """Roller angle [rad] for an (unwrapped) position in increments."""
        return increments / self.increments_per_radian

    def torque_offset(self, roller_torque: float) -> int:
        """0x60B2 [‰ of rated torque] for a roller torque [N·m], rounded and clamped.

        :raises ValueError: if the torque is not finite.
        """
        if not math.isfinite(roller_torque):
            raise ValueError(f'roller torque {roller_torque} is not finite')
        return _round_clamped(1000.0 * roller_torque / self.roller_rated_torque,
                              -self.torque_offset_limit, self.torque_offset_limit)

    def max_roller_torque(self) -> float:
        """Return the largest roller torque [N·m] the torque offset can carry unclamped."""
        return self.torque_offset_limit * self.roller_rated_torque / 1000.0

    def roller_torque(self, permille: int) -> float:
        """Roller torque [N·m] for 0x6077 (or 0x60B2) [‰ of rated torque]."""
        return permille * self.roller_rated_torque / 1000.0
