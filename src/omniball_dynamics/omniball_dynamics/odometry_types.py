"""What the odometry is configured with, is given besides samples, and reports back.

Its noise model (:class:`OdometryNoise`, the growth rates of which dynamics_node declares
as parameters), the fused velocity it integrates while the ball slips
(:class:`FusedMotion`), and its pose and twist with their covariances
(:class:`OdometryState`, :class:`HeadingSource`). Kept apart from
:mod:`omniball_dynamics.odometry` so that a reader of its output need not read how it
integrates.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from omniball_common.parameter_spec import ParameterSpec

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
