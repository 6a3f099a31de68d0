"""Planar odometry from roller positions (DESIGN §2, REP 105), with its covariance.

The pose integrates roller POSITIONS, not velocities: each accepted sample moves the
platform by d = J Δφ in base_link, turned into odom with the midpoint heading,

    p ← p + Rot(θ̄) J Δφ,    θ̄ = θ_prev + ½ wrap(θ_now − θ_prev),

so a lost or late message loses no distance, and a constant-heading path is exact whatever
the sample rate. The ball drive cannot yaw, so the heading comes from an IMU — its
orientation when it reports one, else its integrated yaw rate — or is held.

The covariance over (x, y, θ) is propagated to first order at every step,
P ← F P Fᵀ + Q with F = ∂p'/∂(p, θ) = [[1, 0, −d_y], [0, 1, d_x], [0, 0, 1]] (d in odom),
and Q = k_p |d| I₂ (wheel slip grows with distance) plus, while the heading is held,
k_θ |d| on θ: it never shrinks while the robot moves, and it never starts at zero. An
IMU orientation replaces the heading variance with the IMU's (plus the variance it had
when the IMU was first anchored); an integrated yaw rate adds σ_ω² dt² per IMU sample.
The twist variance is not accumulated — a velocity error does not add up — but scales
with speed (slip is proportional to speed), on top of a floor.

While the ball slips, or the slip detector refuses the rollers' velocity before it is
sure (:mod:`omniball_dynamics.slip_detector`), the rollers' motion is not the platform's:
a step then moves by the fused velocity times the step's time (:class:`FusedMotion`), and
the twist is that velocity with its variance. Its error is a velocity error that persists
from step to step, so the position's standard deviation is taken to grow by σ_v Δt at each
step (the steps' errors fully correlated: an upper bound) on x and y, from the slip's
start; with grip back, the rollers' motion is integrated again.

Samples that could not come from a working robot are refused with a reason
(:mod:`omniball_dynamics.sample_checks`). After an impossible jump the odometry re-anchors
on the new position without moving: an encoder reset or a glitch loses the step instead of
teleporting the robot. What it is configured with and reports is in
:mod:`omniball_dynamics.odometry_types`.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from omniball_dynamics.odometry_types import (FusedMotion, HeadingSource, OdometryNoise,
                                              OdometryState)
from omniball_dynamics.sample_checks import (MAX_ROLLER_POSITION, NANOSECONDS, SampleRejection,
                                             StampGate, check_pose, finite, imu_rejection,
                                             pose_covariance)
from omniball_kinematics.roller_kinematics import RollerKinematics

LOGGER = logging.getLogger(__name__)


def wrap_angle(angle: float) -> float:
    """Return the same angle in [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z, REP 103) of a unit quaternion, any roll and pitch."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class RollerOdometry:
    """Integrates roller positions and IMU headings into a pose with covariance.

    :param kinematics: the roller geometry (J).
    :param max_roller_speed: [rad/s] no roller can turn faster: a larger step between two
        samples, or a larger measured speed, is a glitch.
    :param noise: covariance model.
    """

    def __init__(self, kinematics: RollerKinematics, max_roller_speed: float,
                 noise: OdometryNoise = OdometryNoise()) -> None:
        self.kinematics = kinematics
        self.max_roller_speed = float(max_roller_speed)
        self.noise = noise
        self.accepted_samples = 0
        self._last_positions: tuple[float, float] | None = None
        self._joint_stamps = StampGate()
        self._imu_stamps = StampGate()
        self._last_yaw_rate: float | None = None
        self._yaw_rate_variance = noise.yaw_rate_variance
        self._orientation_offset: float | None = None
        self._anchor_variance = 0.0
        self._source = HeadingSource.HELD
        self.set_pose(0.0, 0.0, 0.0)

    # -- configuration -------------------------------------------------------------------
    def configure(self, kinematics: RollerKinematics, max_roller_speed: float,
                  noise: OdometryNoise) -> None:
        """Take a new geometry, bound or noise model; the pose and the roller anchor stay."""
        self.kinematics = kinematics
        self.max_roller_speed = float(max_roller_speed)
        self.noise = noise

    def reset(self) -> None:
        """Back to the origin of odom, heading 0, distance 0 (see :meth:`set_pose`)."""
        self.set_pose(0.0, 0.0, 0.0)

    def set_pose(self, x: float, y: float, theta: float,
                 covariance: np.ndarray | None = None) -> None:
        """Put the platform at (x, y, θ) in odom, with a 3×3 covariance over (x, y, θ).

        Without a covariance, or with one below the floor, each variance is the floor.
        The odometry starts afresh: the last roller and IMU stamps are forgotten (a stamp
        from the future that got in cannot outlive a reset), the next roller sample is the
        new anchor, so motion between the call and that sample is lost, and the next IMU
        orientation is re-anchored to θ.

        :raises InvalidPose: for a non-finite pose, one further than MAX_POSITION from the
            origin, or a covariance that is not a finite symmetric positive semi-definite
            3×3 matrix with entries up to MAX_VARIANCE.
        """
        check_pose(x, y, theta)
        covariance = pose_covariance(covariance, self.noise.minimum_variance)
        self._x, self._y = float(x), float(y)
        self._theta = wrap_angle(float(theta))
        self._theta_at_last_sample = self._theta
        self._covariance = covariance
        self._vx = self._vy = 0.0
        self._distance = 0.0
        #: While fused motion is integrated: the position's standard deviation it added [m]
        #: and the fused velocity's variance [m²/s²] (None: the rollers' motion).
        self._fused_sigma = 0.0
        self._fused_variance: float | None = None
        self._orientation_offset = None
        self._last_positions = None
        self._joint_stamps.clear()
        self._imu_stamps.clear()
        self._last_yaw_rate = None

    # -- roller samples ------------------------------------------------------------------
    def update(self, stamp_ns: int, positions: tuple[float, float],
               velocities: tuple[float, float] | None = None,
               now_ns: int | None = None,
               fused: FusedMotion | None = None) -> SampleRejection | None:
        """Integrate one roller sample; returns why it was refused, or None.

        :param stamp_ns: sample time [ns]; must increase from sample to sample.
        :param positions: (φ1, φ2) roller angles [rad], unwrapped (continuous).
        :param velocities: (w1, w2) measured [rad/s] for the twist; without them the twist
            is Δφ/Δt.
        :param now_ns: the reader's clock [ns], which no stamp may lead (see
            :class:`StampGate`); None for an offline replay.
        :param fused: while the ball slips, the platform's velocity to integrate instead
            of the rollers' (the roller sample still anchors the next step).
        :returns: None, or the reason; after IMPOSSIBLE_JUMP and REANCHORED the sample is
            the new anchor (the pose has not moved).
        """
        reason = self._check_sample(stamp_ns, positions, velocities, now_ns)
        if reason is SampleRejection.IMPOSSIBLE_JUMP:
            LOGGER.debug('roller jump %s rad in %.6f s is impossible: re-anchoring',
                         self._jump(positions), self._dt(stamp_ns))
        if reason in (SampleRejection.IMPOSSIBLE_JUMP, SampleRejection.REANCHORED):
            self._anchor(stamp_ns, positions)
        if reason is not None:
            return reason
        self.accepted_samples += 1
        if self._last_positions is None:
            self._anchor(stamp_ns, positions)
            if velocities is not None:
                self._vx, self._vy = self.kinematics.body_velocity_scalar(*velocities)
            return None
        dt = self._dt(stamp_ns)
        d1 = positions[0] - self._last_positions[0]
        d2 = positions[1] - self._last_positions[1]
        if fused is not None:
            self._step_fused(fused, dt)
        else:
            self._fused_sigma, self._fused_variance = 0.0, None
            self._step(*self.kinematics.body_velocity_scalar(d1, d2))
            if velocities is not None:
                self._vx, self._vy = self.kinematics.body_velocity_scalar(*velocities)
            else:
                self._vx, self._vy = self.kinematics.body_velocity_scalar(d1 / dt, d2 / dt)
        self._anchor(stamp_ns, positions)
        return None

    def _step_fused(self, fused: FusedMotion, dt: float) -> None:
        vx, vy = fused.velocity
        sigma = math.sqrt(max(fused.variance, 0.0))
        grown = self._fused_sigma + sigma * dt
        self._step(vx * dt, vy * dt, grown * grown - self._fused_sigma ** 2)
        self._fused_sigma = grown
        self._vx, self._vy = float(vx), float(vy)
        self._fused_variance = float(fused.variance)

    def _check_sample(self, stamp_ns: int, positions: tuple[float, float],
                      velocities: tuple[float, float] | None,
                      now_ns: int | None) -> SampleRejection | None:
        if not finite(*positions) or (velocities is not None and not finite(*velocities)):
            return SampleRejection.NON_FINITE
        if max(abs(p) for p in positions) > MAX_ROLLER_POSITION:
            return SampleRejection.IMPOSSIBLE_POSITION
        if velocities is not None and max(abs(v) for v in velocities) > self.max_roller_speed:
            return SampleRejection.IMPOSSIBLE_SPEED
        # Values before stamps: a stream of NaNs is broken, not late, and must not count
        # towards re-anchoring.
        reason = self._joint_stamps.check(stamp_ns, now_ns)
        if reason is not None or self._last_positions is None:
            return reason
        if max(self._jump(positions)) > self.max_roller_speed * self._dt(stamp_ns):
            return SampleRejection.IMPOSSIBLE_JUMP
        return None

    def _jump(self, positions: tuple[float, float]) -> tuple[float, float]:
        assert self._last_positions is not None
        return (abs(positions[0] - self._last_positions[0]),
                abs(positions[1] - self._last_positions[1]))

    def _dt(self, stamp_ns: int) -> float:
        assert self._joint_stamps.last_ns is not None
        return (stamp_ns - self._joint_stamps.last_ns) * NANOSECONDS

    def _anchor(self, stamp_ns: int, positions: tuple[float, float]) -> None:
        self._last_positions = (float(positions[0]), float(positions[1]))
        self._joint_stamps.take(stamp_ns)
        self._theta_at_last_sample = self._theta

    def _step(self, body_dx: float, body_dy: float, fused_growth: float = 0.0) -> None:
        """Move by the body displacement with the midpoint heading; propagate P.

        Propagating P adds ``fused_growth`` [m²] on x and y for a displacement not measured
        by the rollers.
        """
        previous = self._theta_at_last_sample
        midpoint = previous + 0.5 * wrap_angle(self._theta - previous)
        c, s = math.cos(midpoint), math.sin(midpoint)
        dx = c * body_dx - s * body_dy
        dy = s * body_dx + c * body_dy
        self._x += dx
        self._y += dy
        length = math.hypot(body_dx, body_dy)
        self._distance += length
        jacobian = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
        growth = np.zeros((3, 3))
        growth[0, 0] = growth[1, 1] = (self.noise.position_variance_per_metre * length +
                                       fused_growth)
        if self._source is HeadingSource.HELD:
            growth[2, 2] = self.noise.heading_variance_per_metre * length
        self._covariance = jacobian @ self._covariance @ jacobian.T + growth

    # -- heading -------------------------------------------------------------------------
    def update_imu(self, stamp_ns: int, yaw: float | None, yaw_variance: float | None,
                   yaw_rate: float | None, yaw_rate_variance: float | None,
                   now_ns: int | None = None) -> SampleRejection | None:
        """Take the heading from one IMU sample; returns why it was refused, or None.

        :param yaw: orientation yaw [rad] when the IMU reports an orientation, else None.
        :param yaw_variance: its variance [rad²]; None or ≤ 0 means not reported.
        :param yaw_rate: angular velocity about z [rad/s], else None.
        :param yaw_rate_variance: its variance [(rad/s)²]; None or ≤ 0 means not reported.
        :param now_ns: the reader's clock [ns], as for :meth:`update`.
        :returns: None, or the reason; after REANCHORED the heading is unchanged and the
            sample's yaw rate is the start of the next integration step.
        """
        last_stamp_ns = self._imu_stamps.last_ns
        reason = imu_rejection(yaw, yaw_variance, yaw_rate, yaw_rate_variance)
        if reason is None:
            reason = self._imu_stamps.check(stamp_ns, now_ns)
        if reason is SampleRejection.REANCHORED:
            self._last_yaw_rate = yaw_rate
        if reason is not None:
            return reason
        self._imu_stamps.take(stamp_ns)
        if yaw is not None:
            self._use_orientation(yaw, yaw_variance)
        else:
            assert yaw_rate is not None
            if last_stamp_ns is not None and self._last_yaw_rate is not None:
                dt = (stamp_ns - last_stamp_ns) * NANOSECONDS
                # Trapezoidal rule between two rate samples.
                self._theta = wrap_angle(self._theta +
                                         0.5 * (self._last_yaw_rate + yaw_rate) * dt)
                rate_variance = self._reported(yaw_rate_variance, self.noise.yaw_rate_variance)
                self._covariance[2, 2] += rate_variance * dt * dt
            self._source = HeadingSource.IMU_YAW_RATE
            self._orientation_offset = None
        self._last_yaw_rate = yaw_rate
        if yaw_rate is not None:
            self._yaw_rate_variance = self._reported(yaw_rate_variance,
                                                     self.noise.yaw_rate_variance)
        return None

    def hold_heading(self) -> None:
        """Stop following the IMU (it went silent or was switched off): hold the heading.

        Its variance grows with distance again, and the next IMU sample re-anchors.
        """
        self._source = HeadingSource.HELD
        self._orientation_offset = None
        self._last_yaw_rate = None

    def _use_orientation(self, yaw: float, yaw_variance: float | None) -> None:
        if self._orientation_offset is None:
            # Anchor: the IMU's yaw now is the odometry's heading now, so the heading stays
            # continuous and a set pose holds.
            self._orientation_offset = self._theta - yaw
            self._anchor_variance = float(self._covariance[2, 2])
        self._theta = wrap_angle(yaw + self._orientation_offset)
        variance = self._anchor_variance + self._reported(yaw_variance,
                                                          self.noise.orientation_variance)
        # A measured heading is independent of the position error: drop the cross terms so
        # that P stays positive semi-definite when its heading variance shrinks.
        self._covariance[2, :2] = 0.0
        self._covariance[:2, 2] = 0.0
        self._covariance[2, 2] = variance
        self._source = HeadingSource.IMU_ORIENTATION

    def _reported(self, variance: float | None, default: float) -> float:
        if variance is None or variance <= 0.0:
            return max(default, self.noise.minimum_variance)
        return max(variance, self.noise.minimum_variance)

    # -- output --------------------------------------------------------------------------
    @property
    def heading(self) -> float:
        """The current heading θ in odom [rad]."""
        return self._theta

    @property
    def heading_source(self) -> HeadingSource:
        return self._source

    @property
    def state(self) -> OdometryState:
        """The current pose, twist and covariances (copies)."""
        noise = self.noise
        speed_squared = self._vx * self._vx + self._vy * self._vy
        twist_covariance = np.zeros((3, 3))
        twist_covariance[0, 0] = twist_covariance[1, 1] = (
            noise.minimum_variance + noise.speed_variance_ratio * speed_squared
            if self._fused_variance is None else
            max(self._fused_variance, noise.minimum_variance))
        held = self._source is HeadingSource.HELD
        twist_covariance[2, 2] = (max(noise.yaw_rate_variance, noise.minimum_variance)
                                  if held else self._yaw_rate_variance)
        yaw_rate = 0.0 if held or self._last_yaw_rate is None else self._last_yaw_rate
        return OdometryState(self._joint_stamps.last_ns or 0, self._x, self._y, self._theta,
                             self._vx, self._vy, yaw_rate, self._covariance.copy(),
                             twist_covariance, self._distance, self._source)
