"""The fields of dynamics_node's messages turned into the library's numbers, and back.

Stamps into nanoseconds (a stamp no clock gives is None, not an exception later), a
quaternion into a yaw (one that is no rotation is None), the odometry's 3×3 covariances
into ROS's 6×6 ones, and a stamp into the text its log lines quote.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time as TimeMsg
from geometry_msgs.msg import Quaternion

from omniball_dynamics.odometry import yaw_from_quaternion
from omniball_dynamics.sample_checks import MAX_VARIANCE

#: Variance reported for what this odometry does not observe (z, roll, pitch and their
#: rates): large, so that a filter fusing /odom gives them no weight. The largest variance
#: an input may carry, so that none claims to know less than "nothing".
UNOBSERVED_VARIANCE = MAX_VARIANCE
#: An orientation quaternion this far from unit norm is not an orientation (an IMU that
#: leaves it zero without setting covariance[0] = -1).
QUATERNION_NORM_TOLERANCE = 0.1


def stamp_nanoseconds(stamp: TimeMsg) -> int | None:
    """Return a header stamp [ns]; None for one no clock gives.

    A clock gives nanosec below 10⁹ (builtin_interfaces/Time) and no time before 1970
    (rclpy's Time); any other stamp would raise in a conversion later.
    """
    if stamp.sec < 0 or not 0 <= stamp.nanosec < 1_000_000_000:
        return None
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def seconds(nanoseconds: int) -> str:
    """Format a stamp for a log line, to the nanosecond (a float of 1.7e9 s keeps only µs)."""
    return f'{nanoseconds // 1_000_000_000}.{nanoseconds % 1_000_000_000:09d} s'


def quaternion_yaw(q: Quaternion) -> float | None:
    """Yaw of a quaternion message; NaN if it is not finite, None if it is no rotation."""
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not math.isfinite(norm):
        return math.nan
    if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
        return None
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def planar_covariance(covariance: np.ndarray) -> list[float]:
    """Spread a 3×3 covariance over (x, y, yaw) into ROS's 6×6 row-major list."""
    full = np.zeros((6, 6))
    np.fill_diagonal(full, UNOBSERVED_VARIANCE)
    index = (0, 1, 5)
    full[np.ix_(index, index)] = covariance
    return full.reshape(-1).tolist()
