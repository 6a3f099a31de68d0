"""Paper §5.1 (Fig. 8 and Fig. 9).

The path to follow, and the platform displacement obtained by integrating the roller-speed
kinematics of Eq. 9–12.

The roller speeds that should drive the path are found with the inverse kinematics; the
displacement is then integrated twice over: with the corrected Eq. 10 (it reproduces the
path) and with Eq. 10 as printed (which maps every roller command onto one diagonal line,
so the platform cannot follow any path that is not on it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omniball_kinematics.reference_path import Segment, command_at, commanded_positions
from omniball_kinematics.roller_kinematics import RollerKinematics


def printed_eq10_jacobian(roller_radius: float, roller_angle: float) -> np.ndarray:
    """Eq. 9 and Eq. 10 exactly as printed: vy = -w1 R sin(-α) + w2 R sin α."""
    c = math.cos(roller_angle)
    s = math.sin(roller_angle)
    # -w1 R sin(-α) = +w1 R sin α: both rows are multiples of (1, 1).
    return roller_radius * np.array([[c, c], [s, s]])


@dataclass(frozen=True)
class KinematicValidation:
    """Time series of the commanded path and of its reconstruction from roller speeds.

    :ivar times: [s], shape (N,).
    :ivar commanded: the path to follow (Fig. 8), (x, y) [m], shape (N, 2).
    :ivar roller_speeds: w = J⁻¹ v along the path [rad/s], shape (N, 2).
    :ivar corrected: displacement from Eq. 9 + corrected Eq. 10 (Fig. 9) [m], shape (N, 2).
    :ivar printed: displacement from Eq. 9 + Eq. 10 as printed [m], shape (N, 2).
    """

    times: np.ndarray
    commanded: np.ndarray
    roller_speeds: np.ndarray
    corrected: np.ndarray
    printed: np.ndarray

    def max_deviation(self, which: str) -> float:
        """Largest distance [m] between the path and one reconstruction."""
        positions = getattr(self, which)
        return float(np.max(np.hypot(*(positions - self.commanded).T)))


def _integrate(times: np.ndarray, velocities: np.ndarray) -> np.ndarray:
    positions = np.zeros_like(velocities)
    positions[1:] = np.cumsum(velocities[:-1] * np.diff(times)[:, None], axis=0)
    return positions


def validate_kinematics(segments: tuple[Segment, ...], kinematics: RollerKinematics,
                        rate: float = 100.0) -> KinematicValidation:
    """Integrate Eq. 9–12 for the roller speeds that drive ``segments``."""
    times, commanded = commanded_positions(segments, rate)
    velocities = np.array([command_at(segments, t) for t in times])
    roller_speeds = kinematics.roller_speeds(velocities)
    corrected = _integrate(times, kinematics.body_velocity(roller_speeds))
    printed_jacobian = printed_eq10_jacobian(kinematics.roller_radius, kinematics.roller_angle)
    printed = _integrate(times, roller_speeds @ printed_jacobian.T)
    return KinematicValidation(times, commanded, roller_speeds, corrected, printed)
