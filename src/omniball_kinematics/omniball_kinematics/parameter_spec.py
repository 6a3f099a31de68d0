"""Declarative parameter tables shared by every omniball node (no ROS import).

Each node owns one tuple of :class:`ParameterSpec`; ``omniball_kinematics.ros.parameters``
turns it into rclpy descriptors with ranges. The checks that rclpy descriptors cannot
express (finiteness, string choices, integer-array bounds) live in
:meth:`ParameterSpec.reason_invalid`, so the same reason is given at start and at
``ros2 param set``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Value = bool | int | float | str | list


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its default fixes its type; bounds are inclusive.

    :param minimum: lower bound (numbers and every element of an integer array).
    :param maximum: upper bound, likewise.
    :param choices: allowed values of a string parameter; empty means any string.
    :param length: required length of an array parameter; None means any.
    """

    name: str
    default: Value
    description: str
    unit: str = ''
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = field(default=())
    length: int | None = None

    def summary(self) -> str:
        """Description with unit, range and choices, as ``ros2 param describe`` shows it."""
        parts = [self.description]
        if self.unit:
            parts.append(f'[{self.unit}]')
        if self.minimum is not None or self.maximum is not None:
            parts.append(f'range [{self.minimum}, {self.maximum}]')
        if self.choices:
            parts.append('one of: ' + ', '.join(self.choices))
        return ' '.join(parts)

    def reason_invalid(self, value: Value) -> str | None:
        """Why ``value`` cannot be used for this parameter, or None when it can."""
        if isinstance(self.default, bool) or isinstance(self.default, str):
            if self.choices and value not in self.choices:
                return f'{value!r} is not one of {", ".join(self.choices)}'
            return None
        if isinstance(self.default, list):
            items = list(value)
            if self.length is not None and len(items) != self.length:
                return f'needs exactly {self.length} values, got {len(items)}'
            for item in items:
                reason = self._reason_out_of_range(item)
                if reason:
                    return f'element {reason}'
            return None
        return self._reason_out_of_range(value)

    def _reason_out_of_range(self, value: float) -> str | None:
        if isinstance(value, float) and not math.isfinite(value):
            return f'{value} is not a finite number'
        if self.minimum is not None and value < self.minimum:
            return f'{value} is below the minimum {self.minimum}'
        if self.maximum is not None and value > self.maximum:
            return f'{value} is above the maximum {self.maximum}'
        return None


def defaults(specs: tuple[ParameterSpec, ...]) -> dict[str, Value]:
    """Name → default value of a table."""
    return {spec.name: spec.default for spec in specs}


#: The roller geometry every node must agree on (DESIGN §1). R and r are not given in the
#: paper: 25 mm rollers on a 75 mm ball are assumptions sized for the 3 m/s of Table 1.
GEOMETRY_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('roller_radius', 0.025, 'radius R of each roller at its contact with the ball',
                  'm', 1e-3, 1.0),
    ParameterSpec('roller_angle', math.pi / 4,
                  'inclination α of the rollers to the body x axis (π/4 in the paper)',
                  'rad', 0.05, math.pi / 2 - 0.05),
    ParameterSpec('ball_radius', 0.075, 'radius r of the active spherical wheel', 'm',
                  1e-3, 1.0),
)
