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

Samples that could not come from a working robot are refused with a reason: a stamp not
after the last one (out of order or duplicate) or ahead of the reader's clock, a NaN or
infinity, a value beyond what any robot or sensor produces (see the bounds below), a
roller that moved faster than any motor could between two samples, or a measured speed
above that bound. After an impossible jump the odometry re-anchors on the new position
without moving: an encoder reset or a glitch loses the step instead of teleporting the
robot. Each stream's stamps pass a :class:`StampGate`, so that one message from the future
cannot become the "last" sample every real one is then older than.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from omniball_common.parameter_spec import ParameterSpec
from omniball_kinematics.roller_kinematics import RollerKinematics

LOGGER = logging.getLogger(__name__)
NANOSECONDS = 1e-9

#: A stamp further ahead of the reader's clock than this is refused [ns]. A measurement
#: cannot come from the future; what can is a sender whose clock is off. Clocks synchronised
#: by NTP or chrony agree within milliseconds, so 0.1 s is a wide margin, and it keeps
#: small what one forged stamp can do: the jump bound allows max_roller_speed × 0.1 s more.
FUTURE_STAMP_TOLERANCE_NS = 100_000_000
#: A stream whose every sample has been refused for its stamp (ahead of the clock, or
#: behind the last sample taken) for this long [ns] is taken again from its next sample:
#: a clock that jumped, or a sender whose clock is off, must not freeze the odometry for
#: good. As long as the diagnostics' joint_states timeout, so the odometry is back as it
#: would be declared stale.
STAMP_REANCHOR_TIMEOUT_NS = 1_000_000_000
#: No roller position [rad] beyond this is a measurement: a double then no longer
#: resolves an encoder increment (≈ 1e-4 rad at the roller; 1e11 · 2⁻⁵² ≈ 2e-5 rad), and a
#: roller turning at 500 rad/s without a stop needs six years to get there.
MAX_ROLLER_POSITION = 1e11
#: No gyro reports a yaw rate [rad/s] beyond this: ±2000 °/s is the widest full scale of
#: common MEMS gyros, and the ball drive itself cannot turn the platform at all.
MAX_YAW_RATE = math.radians(2000.0)
#: No variance [m², rad², (rad/s)²] above this carries information: it is what /odom
#: reports for what it does not observe (σ = 1 km; on a heading, σ = 1000 rad is no
#: knowledge at all). Larger ones are refused: propagated, 1e308 overflows to inf.
MAX_VARIANCE = 1e6
#: No pose [m] set in a planar odom frame is further than this from its origin: 1e7 m is
#: a quarter of the Earth's meridian.
MAX_POSITION = 1e7

#: The growth rates of :class:`OdometryNoise` as dynamics_node declares them.
POSITION_VARIANCE_PER_METRE = ParameterSpec(
    'position_variance_per_metre', 1e-4,
    'growth of the odometry position variance with distance travelled', 'm^2/m', 0.0, 1.0,
    runtime=True)
HEADING_VARIANCE_PER_METRE = ParameterSpec(
    'heading_variance_per_metre', 1e-4,
    'growth of the heading variance with distance while the heading is held', 'rad^2/m',
    0.0, 1.0, runtime=True)
ODOMETRY_NOISE_PARAMETERS: tuple[ParameterSpec, ...] = (POSITION_VARIANCE_PER_METRE,
                                                        HEADING_VARIANCE_PER_METRE)


class SampleRejection(Enum):
    """Why a roller, IMU or setpoint sample was not used."""

    NON_FINITE = 'non_finite'
    FUTURE_STAMP = 'future_stamp'
    OUT_OF_ORDER = 'out_of_order'
    DUPLICATE = 'duplicate'
    #: Not integrated but taken as the new anchor: the stream's stamps had been refused for
    #: longer than STAMP_REANCHOR_TIMEOUT_NS.
    REANCHORED = 'reanchored'
    IMPOSSIBLE_JUMP = 'impossible_jump'
    IMPOSSIBLE_SPEED = 'impossible_speed'
    IMPOSSIBLE_POSITION = 'impossible_position'
    IMPOSSIBLE_YAW_RATE = 'impossible_yaw_rate'
    IMPOSSIBLE_VARIANCE = 'impossible_variance'
    NO_HEADING = 'no_heading'


class InvalidPose(ValueError):
    """A pose :meth:`RollerOdometry.set_pose` refuses.

    :ivar reason: the rule it breaks, one word to count it by: ``non_finite``,
        ``impossible_position``, ``bad_shape``, ``impossible_variance``, ``not_symmetric``
        or ``not_positive_semidefinite``.
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


class StampGate:
    """The stamps of one stream: each after the last one taken, none from the future.

    The future is the reader's clock (``now_ns``) plus FUTURE_STAMP_TOLERANCE_NS, plus the
    lead a re-anchored stream showed (below). When every sample has been refused for its
    stamp for STAMP_REANCHOR_TIMEOUT_NS of the reader's clock, the next one refused so is
    taken as the new last stamp instead (:attr:`SampleRejection.REANCHORED`), and the lead
    its clock then has over the reader's is accepted from then on: a sender whose clock
    is off by an hour is followed after a second of refusals, not never.
    """

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Forget the stream: the next stamp is taken as its first."""
        #: The stamp of the last sample taken [ns], None before the first.
        self.last_ns: int | None = None
        #: The accepted lead of the stream's clock over the reader's [ns].
        self.lead_ns = 0
        #: The reader's clock at the first refusal since the last sample taken [ns].
        self.refused_since_ns: int | None = None

    def check(self, stamp_ns: int, now_ns: int | None) -> SampleRejection | None:
        """Why ``stamp_ns`` is refused (REANCHORED: it becomes the last stamp), or None.

        :param now_ns: the reader's clock [ns]; None (an offline replay) orders the stamps
            only, with no future and no re-anchoring.
        """
        if now_ns is not None and stamp_ns - now_ns > self.lead_ns + FUTURE_STAMP_TOLERANCE_NS:
            reason = SampleRejection.FUTURE_STAMP
        elif self.last_ns is not None and stamp_ns < self.last_ns:
            reason = SampleRejection.OUT_OF_ORDER
        elif self.last_ns is not None and stamp_ns == self.last_ns:
            # Taking a repeated stamp as the anchor would change nothing: never re-anchored.
            return SampleRejection.DUPLICATE
        else:
            return None
        if now_ns is None:
            return reason
        if self.refused_since_ns is None or now_ns < self.refused_since_ns:
            self.refused_since_ns = now_ns
        if now_ns - self.refused_since_ns < STAMP_REANCHOR_TIMEOUT_NS:
            return reason
        self.take(stamp_ns)
        self.lead_ns = max(stamp_ns - now_ns, 0)
        return SampleRejection.REANCHORED

    def take(self, stamp_ns: int) -> None:
        """Record that the sample stamped ``stamp_ns`` was used: it is the last one."""
        self.last_ns = stamp_ns
        self.refused_since_ns = None


class HeadingSource(Enum):
    """Where the heading of the last step came from."""

    HELD = 'held'
    IMU_ORIENTATION = 'imu_orientation'
    IMU_YAW_RATE = 'imu_yaw_rate'


@dataclass(frozen=True)
class OdometryNoise:
    """Growth rates and floors of the covariance; assumptions, documented as such.

    :param position_variance_per_metre: [m²/m] slip at the rollers and the floor;
        1e-4 is 1 cm standard deviation after 1 m.
    :param heading_variance_per_metre: [rad²/m] drift of a held heading (caster scrub
        turns the platform a little); 1e-4 is 0.57° after 1 m.
    :param speed_variance_ratio: [-] twist variance per (m/s)² of speed; 1e-3 is 3 % slip.
    :param minimum_variance: floor of every variance, so none is ever zero.
    :param yaw_rate_variance: [(rad/s)²] of an IMU that does not report its own, and of the
        yaw rate assumed 0 while the heading is held.
    :param orientation_variance: [rad²] of an IMU orientation that reports none.
    """

    position_variance_per_metre: float = POSITION_VARIANCE_PER_METRE.default
    heading_variance_per_metre: float = HEADING_VARIANCE_PER_METRE.default
    speed_variance_ratio: float = 1e-3
    minimum_variance: float = 1e-9
    yaw_rate_variance: float = 1e-4
    orientation_variance: float = 1e-4


@dataclass(frozen=True)
class FusedMotion:
    """The platform's velocity from elsewhere than the rollers (the slip detector's).

    :param velocity: (v_x, v_y) in base_link [m/s].
    :param variance: of each component [m²/s²].
    """

    velocity: tuple[float, float]
    variance: float


@dataclass(frozen=True)
class OdometryState:
    """Pose in odom, twist in base_link, their 3×3 covariances over (x, y, θ), (vx, vy, ω).

    :ivar stamp_ns: time of the last accepted roller sample [ns], 0 before the first.
    :ivar distance: path length travelled since the last reset [m].
    """

    stamp_ns: int
    x: float
    y: float
    theta: float
    vx: float
    vy: float
    yaw_rate: float
    pose_covariance: np.ndarray
    twist_covariance: np.ndarray
    distance: float
    heading_source: HeadingSource


def wrap_angle(angle: float) -> float:
    """Return the same angle in [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z, REP 103) of a unit quaternion, any roll and pitch."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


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
        if not _finite(x, y, theta):
            raise InvalidPose('non_finite', f'pose ({x!r}, {y!r}, {theta!r}) is not finite')
        if max(abs(x), abs(y)) > MAX_POSITION:
            raise InvalidPose('impossible_position', f'pose ({x:.6g}, {y:.6g}) m is further '
                              f'than {MAX_POSITION:g} m from the origin of odom')
        covariance = self._pose_covariance(covariance)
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

    def _pose_covariance(self, covariance: np.ndarray | None) -> np.ndarray:
        """Return the covariance set_pose takes, its variances floored.

        :raises InvalidPose: if none can be taken.
        """
        if covariance is None:
            return self.noise.minimum_variance * np.eye(3)
        covariance = np.array(covariance, dtype=float)
        if covariance.shape != (3, 3):
            raise InvalidPose('bad_shape', 'the pose covariance must be a 3×3 matrix over '
                              '(x, y, θ)')
        if not np.all(np.isfinite(covariance)):
            raise InvalidPose('non_finite', 'the pose covariance is not finite')
        largest = float(np.max(np.abs(covariance)))
        if largest > MAX_VARIANCE:
            raise InvalidPose('impossible_variance', f'the pose covariance has an entry of '
                              f'{largest:.6g}, above {MAX_VARIANCE:g}: no variance so large '
                              'carries information')
        # Rounding in the sender may leave ~1e-16 relative asymmetry or negative eigenvalues.
        tolerance = 1e-9 * max(largest, self.noise.minimum_variance)
        if np.max(np.abs(covariance - covariance.T)) > tolerance:
            raise InvalidPose('not_symmetric', 'the pose covariance is not symmetric')
        lowest = float(np.linalg.eigvalsh(covariance)[0])
        if lowest < -tolerance:
            raise InvalidPose('not_positive_semidefinite', f'the pose covariance is not '
                              f'positive semi-definite (eigenvalue {lowest:.6g}): no '
                              'distribution has it')
        covariance = 0.5 * (covariance + covariance.T)
        np.fill_diagonal(covariance, np.maximum(np.diag(covariance),
                                                self.noise.minimum_variance))
        return covariance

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
        if not _finite(*positions) or (velocities is not None and not _finite(*velocities)):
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
        reason = self._check_imu(yaw, yaw_variance, yaw_rate, yaw_rate_variance)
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

    @staticmethod
    def _check_imu(yaw: float | None, yaw_variance: float | None, yaw_rate: float | None,
                   yaw_rate_variance: float | None) -> SampleRejection | None:
        given = [v for v in (yaw, yaw_variance, yaw_rate, yaw_rate_variance) if v is not None]
        if not _finite(*given):
            return SampleRejection.NON_FINITE
        if yaw is None and yaw_rate is None:
            return SampleRejection.NO_HEADING
        if yaw_rate is not None and abs(yaw_rate) > MAX_YAW_RATE:
            return SampleRejection.IMPOSSIBLE_YAW_RATE
        if any(v is not None and v > MAX_VARIANCE for v in (yaw_variance, yaw_rate_variance)):
            return SampleRejection.IMPOSSIBLE_VARIANCE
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
