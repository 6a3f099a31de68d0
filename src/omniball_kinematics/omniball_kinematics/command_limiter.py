"""Speed, roller-speed and acceleration limits on platform velocity commands.

Every limit scales a whole vector, never one component, so the robot keeps the direction
it was told to go: the platform speed limit and the roller speed limit scale the target
velocity, the acceleration limit scales the change of velocity. The result of a step is a
convex combination of the previous command and the limited target, so when both satisfy
the speed limits the output does too. The yaw rate forwarded to an optional yaw axis has
limits of its own (its rate and its acceleration), applied apart: the ball drive cannot
turn the platform, so the yaw axis is another machine.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from omniball_common.parameter_spec import MAX_ROLLER_SPEED, ParameterSpec, Refusal, Value
from omniball_kinematics.roller_kinematics import RollerKinematics

#: Commands faster than this multiple of ``max_linear_speed`` are not scaled but refused:
#: no caller means 10× the robot's top speed, so the message is corrupt or in wrong units.
ABSURD_SPEED_FACTOR = 10.0


class RejectReason(Enum):
    """Why a command never reached the rollers."""

    NON_FINITE = 'non_finite'
    ABSURD = 'absurd'
    STALE = 'stale'
    #: A TwistStamped whose header.stamp is no time (sec < 0 or nanosec ≥ 10⁹).
    MALFORMED_STAMP = 'malformed_stamp'
    #: A TwistStamped stamped ahead of the receiver's clock: its age cannot be judged.
    FUTURE_STAMP = 'future_stamp'


#: The limits as cmd_vel_node declares them; :class:`CommandLimits` takes its defaults from them.
MAX_LINEAR_SPEED = ParameterSpec('max_linear_speed', 3.0, 'platform speed limit (Table 1: 3 m/s)',
                                 'm/s', 0.01, 20.0, runtime=True)
MAX_LINEAR_ACCEL = ParameterSpec('max_linear_accel', 2.0, 'limit on the change of the velocity '
                                 'vector, also used to decelerate', 'm/s^2', 0.01, 50.0,
                                 runtime=True)
MAX_YAW_RATE = ParameterSpec('max_yaw_rate', 1.0, 'speed limit of the yaw axis yaw_joint: a '
                             'faster angular.z is limited to it', 'rad/s', 0.01, 50.0,
                             runtime=True)
MAX_YAW_ACCEL = ParameterSpec('max_yaw_accel', 2.0, 'limit on the change of the yaw rate sent '
                              'to yaw_joint, also used to stop it', 'rad/s^2', 0.01, 100.0,
                              runtime=True)
COMMAND_LIMIT_PARAMETERS: tuple[ParameterSpec, ...] = (MAX_LINEAR_SPEED, MAX_LINEAR_ACCEL,
                                                       MAX_ROLLER_SPEED, MAX_YAW_RATE,
                                                       MAX_YAW_ACCEL)

#: The longest a stop from top speed may take [s]: every stop (the watchdog's, a refused
#: command's) decelerates at the acceleration limit, so a tiny limit beside a high speed
#: limit would turn "stop" into minutes of travel (3 m/s at 0.01 m/s² is 300 s and 450 m).
#: The defaults stop in 1.5 s (3 m/s at 2 m/s²) and 0.5 s (1 rad/s at 2 rad/s²).
MAX_STOP_TIME = 5.0


@dataclass(frozen=True)
class CommandLimits:
    """Speed and acceleration limits on velocity commands.

    :param max_linear_speed: [m/s]
    :param max_linear_accel: [m/s²]
    :param max_roller_speed: [rad/s]
    """

    max_linear_speed: float = MAX_LINEAR_SPEED.default
    max_linear_accel: float = MAX_LINEAR_ACCEL.default
    max_roller_speed: float = MAX_ROLLER_SPEED.default
    max_yaw_rate: float = MAX_YAW_RATE.default
    max_yaw_accel: float = MAX_YAW_ACCEL.default


def stop_time_refusals(values: dict[str, Value]) -> list[Refusal]:
    """Return the rules that keep every stop within :data:`MAX_STOP_TIME` of top speed."""
    refusals = []
    for speed, accel in ((MAX_LINEAR_SPEED, MAX_LINEAR_ACCEL), (MAX_YAW_RATE, MAX_YAW_ACCEL)):
        stop_time = values[speed.name] / values[accel.name]
        if stop_time > MAX_STOP_TIME:
            refusals.append(Refusal((speed.name, accel.name), (
                f'{accel.name} {values[accel.name]} {accel.unit}: a stop from {speed.name} '
                f'{values[speed.name]} {speed.unit} would take {stop_time:.3g} s, more than '
                f'{MAX_STOP_TIME} s (raise {accel.name} to at least '
                f'{values[speed.name] / MAX_STOP_TIME:.3g} {accel.unit} or lower '
                f'{speed.name})')))
    return refusals


def check_command(vx: float, vy: float, wz: float, limits: CommandLimits,
                  yaw_axis: bool = False) -> RejectReason | None:
    """Reason to refuse a twist outright, or None when it may be limited and used.

    :param yaw_axis: ``wz`` drives a yaw axis, so it is held to the same plausibility as
        the linear speed (against ``max_yaw_rate``); otherwise it is only reported, and must
        merely be finite.
    """
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        return RejectReason.NON_FINITE
    if math.hypot(vx, vy) > ABSURD_SPEED_FACTOR * limits.max_linear_speed:
        return RejectReason.ABSURD
    if yaw_axis and abs(wz) > ABSURD_SPEED_FACTOR * limits.max_yaw_rate:
        return RejectReason.ABSURD
    return None


@dataclass(frozen=True)
class LimitedCommand:
    """One limiter output: velocity [m/s], roller speeds [rad/s], which limits acted."""

    vx: float
    vy: float
    w1: float
    w2: float
    speed_limited: bool
    roller_limited: bool
    accel_limited: bool
    #: Yaw rate for the yaw axis [rad/s], and whether its rate or acceleration limit acted.
    wz: float = 0.0
    yaw_limited: bool = False

    @property
    def saturated(self) -> bool:
        return self.speed_limited or self.roller_limited or self.accel_limited or \
            self.yaw_limited


class CommandLimiter:
    """Stateful limiter: remembers the last output to bound the acceleration.

    :param kinematics: roller geometry used to express the roller speed limit.
    :param limits: the limits; replace with :meth:`set_limits`.
    """

    def __init__(self, kinematics: RollerKinematics, limits: CommandLimits) -> None:
        self.kinematics = kinematics
        self.limits = limits
        self.vx = 0.0
        self.vy = 0.0
        self.wz = 0.0

    def set_limits(self, kinematics: RollerKinematics, limits: CommandLimits) -> None:
        """Set new geometry or limits; the next step already obeys them."""
        self.kinematics = kinematics
        self.limits = limits

    def reset(self) -> None:
        """Forget the previous command (the robot is known to be at rest)."""
        self.vx = 0.0
        self.vy = 0.0
        self.wz = 0.0

    def reset_yaw(self) -> None:
        """Forget the previous yaw rate (another yaw axis, known to be at rest, takes over)."""
        self.wz = 0.0

    def _speed_scale(self, vx: float, vy: float) -> tuple[float, bool, bool]:
        """Factor ≤ 1 that brings (vx, vy) inside both speed limits."""
        scale = 1.0
        speed = math.hypot(vx, vy)
        speed_limited = speed > self.limits.max_linear_speed
        if speed_limited:
            scale = self.limits.max_linear_speed / speed
        w1, w2 = self.kinematics.roller_speeds_scalar(vx * scale, vy * scale)
        fastest = max(abs(w1), abs(w2))
        roller_limited = fastest > self.limits.max_roller_speed
        if roller_limited:
            scale *= self.limits.max_roller_speed / fastest
        return scale, speed_limited, roller_limited

    def _step_yaw(self, target_wz: float, dt: float) -> tuple[float, bool]:
        """Return the yaw rate one step of ``dt`` towards ``target_wz``, within both yaw limits."""
        top = self.limits.max_yaw_rate
        goal = min(max(target_wz, -top), top)
        max_change = self.limits.max_yaw_accel * max(dt, 0.0)
        wz = self.wz + min(max(goal - self.wz, -max_change), max_change)
        # As for the speed: a rate limit lowered at runtime holds at once.
        wz = min(max(wz, -top), top)
        limited = goal != target_wz or wz != goal
        self.wz = wz
        return wz, limited

    def step(self, target_vx: float, target_vy: float, dt: float,
             target_wz: float = 0.0) -> LimitedCommand:
        """Advance the command by ``dt`` seconds towards the target.

        :param target_vx: commanded body velocity along x [m/s], finite.
        :param target_vy: commanded body velocity along y [m/s], finite.
        :param dt: time since the previous step [s]; 0 allows no change at all.
        :param target_wz: commanded yaw rate of the yaw axis [rad/s], finite.
        """
        scale, speed_limited, roller_limited = self._speed_scale(target_vx, target_vy)
        goal_vx = target_vx * scale
        goal_vy = target_vy * scale

        dvx = goal_vx - self.vx
        dvy = goal_vy - self.vy
        change = math.hypot(dvx, dvy)
        max_change = self.limits.max_linear_accel * max(dt, 0.0)
        accel_limited = change > max_change
        if accel_limited:
            fraction = max_change / change
            dvx *= fraction
            dvy *= fraction
        vx = self.vx + dvx
        vy = self.vy + dvy

        # A limit lowered at runtime may leave the previous command outside it: enforce the
        # speed limits on the output too, so a lowered limit takes effect at once.
        scale, again_speed, again_roller = self._speed_scale(vx, vy)
        vx *= scale
        vy *= scale
        self.vx = vx
        self.vy = vy
        w1, w2 = self.kinematics.roller_speeds_scalar(vx, vy)
        wz, yaw_limited = self._step_yaw(target_wz, dt)
        return LimitedCommand(vx, vy, w1, w2, speed_limited or again_speed,
                              roller_limited or again_roller, accel_limited, wz, yaw_limited)
