"""driver_node's roller speed limit: setpoints above ``max_roller_speed`` scaled together.

cmd_vel_node limits its setpoints to its own ``max_roller_speed``; driver_node has one of its
own, which a user may set lower (``ros2 param set /driver_node max_roller_speed 50``) to slow
the robot without touching the other nodes. A setpoint above the driver's limit is scaled,
both rollers by one factor, so the platform keeps the direction it was sent in (limiting the
faster roller alone would turn it; DESIGN §4: "a limit scales both rollers together") and
goes on at the limit instead of stopping. A speed beyond :data:`REFUSED_ABOVE` comes from no
node that limits its output by the shared spec, and a non-finite one from no computation
that worked: both are refused, for the driver to stop as for any bad setpoint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from omniball_common.parameter_spec import MAX_ROLLER_SPEED

#: [rad/s] the largest ``max_roller_speed`` any node may be given: a setpoint beyond it is a
#: fault of its sender, not a speed that another node's limit let through.
REFUSED_ABOVE = float(MAX_ROLLER_SPEED.maximum)


def scaled_to_limit(speeds: Sequence[float], limit: float) -> tuple[float, ...] | None:
    """Return the roller speeds [rad/s] scaled by one factor so none exceeds ``limit`` [rad/s].

    Unchanged when none does; None when one is not finite or beyond :data:`REFUSED_ABOVE`.
    The fastest comes out at exactly ±``limit``.
    """
    if not all(math.isfinite(speed) for speed in speeds):
        return None
    fastest = max((abs(speed) for speed in speeds), default=0.0)
    if fastest > REFUSED_ABOVE:
        return None
    if fastest <= limit:
        return tuple(speeds)
    scale = limit / fastest
    # The fastest is set, not multiplied: the rounded product could land an ulp above it.
    return tuple(math.copysign(limit, speed) if abs(speed) == fastest else speed * scale
                 for speed in speeds)


@dataclass(frozen=True)
class LimitedSetpoint:
    """One setpoint after :meth:`RollerSpeedLimit.apply`.

    :param speeds: what goes to the drives [rad/s].
    :param scale: ``speeds`` / the sent speeds; 1.0 when within the limit.
    :param announce: the first scaled setpoint since the last one within the limit: the
        moment to say so, once for the whole run of them.
    """

    speeds: tuple[float, ...]
    scale: float
    announce: bool

    def message(self, sent: Sequence[float], limit: float) -> str:
        """Return what the driver logs when :attr:`announce` is set."""
        return (f'roller setpoints {tuple(sent)} rad/s above max_roller_speed {limit} rad/s: '
                f'both scaled by {self.scale:.4g}, the direction of travel kept (driver_node\'s '
                'limit is below that of the node sending them); said once until the setpoints '
                'are within it again')


class RollerSpeedLimit:
    """:func:`scaled_to_limit` and when to say so; counts the scaled setpoints.

    .. attribute:: scaled_count

        Setpoints scaled since start, for /diagnostics.
    """

    def __init__(self) -> None:
        self._scaling = False
        self.scaled_count = 0

    def apply(self, speeds: Sequence[float], limit: float) -> LimitedSetpoint | None:
        """Return the setpoint within ``limit`` [rad/s], or None to refuse it.

        See :func:`scaled_to_limit`; a refusal leaves the episode as it was.
        """
        limited = scaled_to_limit(speeds, limit)
        if limited is None:
            return None
        fastest = max((abs(speed) for speed in speeds), default=0.0)
        if fastest <= limit:
            self._scaling = False
            return LimitedSetpoint(limited, 1.0, False)
        announce = not self._scaling
        self._scaling = True
        self.scaled_count += 1
        return LimitedSetpoint(limited, limit / fastest, announce)
