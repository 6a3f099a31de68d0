"""When a roller, IMU or setpoint sample, or a set pose, is refused, and for what reason.

Samples that could not come from a working robot are refused with a reason: a stamp not
after the last one (out of order or duplicate) or ahead of the reader's clock, a NaN or
infinity, a value beyond what any robot or sensor produces (see the bounds below), a
roller that moved faster than any motor could between two samples, or a measured speed
above that bound. Each stream's stamps pass a :class:`StampGate`, so that one message from
the future cannot become the "last" sample every real one is then older than.

The odometry (:mod:`omniball_dynamics.odometry`) and the feedforward
(:mod:`omniball_dynamics.feedforward`) refuse by these rules, so that a reason means the
same on every stream dynamics_node counts it for.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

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
    """A pose :meth:`~omniball_dynamics.odometry.RollerOdometry.set_pose` refuses.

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


def finite(*values: float) -> bool:
    """Whether every one of ``values`` is a number: no NaN, no infinity."""
    return all(math.isfinite(v) for v in values)


def imu_rejection(yaw: float | None, yaw_variance: float | None, yaw_rate: float | None,
                  yaw_rate_variance: float | None) -> SampleRejection | None:
    """Why the values of an IMU sample are refused, or None; its stamp is the gate's.

    The arguments are those of :meth:`~omniball_dynamics.odometry.RollerOdometry.update_imu`.
    """
    given = [v for v in (yaw, yaw_variance, yaw_rate, yaw_rate_variance) if v is not None]
    if not finite(*given):
        return SampleRejection.NON_FINITE
    if yaw is None and yaw_rate is None:
        return SampleRejection.NO_HEADING
    if yaw_rate is not None and abs(yaw_rate) > MAX_YAW_RATE:
        return SampleRejection.IMPOSSIBLE_YAW_RATE
    if any(v is not None and v > MAX_VARIANCE for v in (yaw_variance, yaw_rate_variance)):
        return SampleRejection.IMPOSSIBLE_VARIANCE
    return None


def check_pose(x: float, y: float, theta: float) -> None:
    """Refuse a pose that is not finite or further than MAX_POSITION from odom's origin.

    :raises InvalidPose: naming the rule it breaks.
    """
    if not finite(x, y, theta):
        raise InvalidPose('non_finite', f'pose ({x!r}, {y!r}, {theta!r}) is not finite')
    if max(abs(x), abs(y)) > MAX_POSITION:
        raise InvalidPose('impossible_position', f'pose ({x:.6g}, {y:.6g}) m is further '
                          f'than {MAX_POSITION:g} m from the origin of odom')


def pose_covariance(covariance: np.ndarray | None, minimum_variance: float) -> np.ndarray:
    """Return the covariance of a pose to be set, its variances floored at ``minimum_variance``.

    Without one, each variance is the floor.

    :raises InvalidPose: if none can be taken: not a finite symmetric positive semi-definite
        3×3 matrix with entries up to MAX_VARIANCE.
    """
    if covariance is None:
        return minimum_variance * np.eye(3)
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
    tolerance = 1e-9 * max(largest, minimum_variance)
    if np.max(np.abs(covariance - covariance.T)) > tolerance:
        raise InvalidPose('not_symmetric', 'the pose covariance is not symmetric')
    lowest = float(np.linalg.eigvalsh(covariance)[0])
    if lowest < -tolerance:
        raise InvalidPose('not_positive_semidefinite', f'the pose covariance is not '
                          f'positive semi-definite (eigenvalue {lowest:.6g}): no '
                          'distribution has it')
    covariance = 0.5 * (covariance + covariance.T)
    np.fill_diagonal(covariance, np.maximum(np.diag(covariance), minimum_variance))
    return covariance
