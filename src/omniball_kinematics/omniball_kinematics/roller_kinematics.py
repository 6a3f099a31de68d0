"""Roller-to-body velocity kinematics of the two-roller spherical-wheel drive (paper §4.1).

Two rollers of radius R touch the ball at inclinations -α and +α to the body x axis.
Forward kinematics (Eq. 9 and Eq. 12, with Eq. 10 corrected)::

    v = J w,   J(α) = R [[cos α, cos α], [-sin α, sin α]]

Eq. 10 as printed, ``vy = -w1 R sin(-α) + w2 R sin α``, equals ``R sin α (w1 + w2)``: it makes
vy proportional to vx and J singular. The consistent form, the one Eq. 12 prints at α = π/4,
is ``vy = w1 R sin(-α) + w2 R sin α``; it is the one used here.

``det J = R² sin 2α`` (Eq. 16 gives R², its value at α = π/4), so J is invertible for every
α in (0, π/2); at α = π/4, ``w1 = (vx - vy)/(√2 R)`` and ``w2 = (vx + vy)/(√2 R)``.

Arrays follow numpy broadcasting: a ``(2,)`` vector or an ``(N, 2)`` batch in, the same
shape out. The ``*_scalar`` methods do the same with floats only, for the per-message path
where numpy's call overhead would dominate.
"""

from __future__ import annotations

import math

import numpy as np

#: Below this |sin 2α| the drive is treated as singular (rollers nearly parallel).
MIN_SIN_2ALPHA = 1e-3


class KinematicsError(ValueError):
    """Geometry that gives no invertible roller Jacobian."""


def roller_jacobian(roller_radius: float, roller_angle: float) -> np.ndarray:
    """J(α) of Eq. 12 for any α: body velocity (vx, vy) per roller speed (w1, w2)."""
    c = math.cos(roller_angle)
    s = math.sin(roller_angle)
    return roller_radius * np.array([[c, c], [-s, s]])


def jacobian_determinant(roller_radius: float, roller_angle: float) -> float:
    """Return det J = R² sin 2α (Eq. 16 at α = π/4 reads R²)."""
    return roller_radius ** 2 * math.sin(2.0 * roller_angle)


class RollerKinematics:
    """Forward and inverse kinematics for one roller geometry.

    :param roller_radius: R, radius of the roller at its contact with the ball [m].
    :param roller_angle: α, inclination of each roller to the body x axis [rad].
    :raises KinematicsError: when R is not a positive finite number or J is singular.
    """

    def __init__(self, roller_radius: float, roller_angle: float) -> None:
        if not (math.isfinite(roller_radius) and roller_radius > 0.0):
            raise KinematicsError(f'roller_radius must be a positive finite length, '
                                  f'got {roller_radius!r}')
        if not math.isfinite(roller_angle) or abs(math.sin(2.0 * roller_angle)) < MIN_SIN_2ALPHA:
            raise KinematicsError(f'roller_angle {roller_angle!r} rad makes the rollers parallel: '
                                  f'|sin 2α| must be at least {MIN_SIN_2ALPHA}')
        self.roller_radius = float(roller_radius)
        self.roller_angle = float(roller_angle)
        self.jacobian = roller_jacobian(roller_radius, roller_angle)
        self.determinant = jacobian_determinant(roller_radius, roller_angle)
        s = math.sin(roller_angle)
        c = math.cos(roller_angle)
        # Closed-form J⁻¹ = 1/(R sin 2α) [[sin α, -cos α], [sin α, cos α]].
        self.inverse_jacobian = np.array([[s, -c], [s, c]]) / (roller_radius *
                                                               math.sin(2.0 * roller_angle))
        (self._j11, self._j12), (self._j21, self._j22) = self.jacobian.tolist()
        (self._k11, self._k12), (self._k21, self._k22) = self.inverse_jacobian.tolist()

    def body_velocity(self, roller_speeds: np.ndarray) -> np.ndarray:
        """Forward kinematics v = J w for a (2,) vector or an (N, 2) batch [rad/s → m/s]."""
        return np.asarray(roller_speeds, dtype=float) @ self.jacobian.T

    def roller_speeds(self, body_velocity: np.ndarray) -> np.ndarray:
        """Inverse kinematics w = J⁻¹ v for a (2,) vector or an (N, 2) batch [m/s → rad/s]."""
        return np.asarray(body_velocity, dtype=float) @ self.inverse_jacobian.T

    def body_velocity_scalar(self, w1: float, w2: float) -> tuple[float, float]:
        """Forward kinematics on floats: (vx, vy) in m/s."""
        return (self._j11 * w1 + self._j12 * w2, self._j21 * w1 + self._j22 * w2)

    def roller_speeds_scalar(self, vx: float, vy: float) -> tuple[float, float]:
        """Inverse kinematics on floats: (w1, w2) in rad/s."""
        return (self._k11 * vx + self._k12 * vy, self._k21 * vx + self._k22 * vy)

    def extended_jacobian(self) -> np.ndarray:
        """Return the 3×3 form of Eq. 13–14: (vx, vy, ω) = J₃ (w1, w2, w_k).

        The third row passes the yaw rate w_k through unchanged: the ball drive itself
        cannot turn the platform, so ω comes from a separate yaw axis (the paper's
        manipulator) or not at all.
        """
        extended = np.eye(3)
        extended[:2, :2] = self.jacobian
        return extended

    def extended_inverse_jacobian(self) -> np.ndarray:
        """Inverse of :meth:`extended_jacobian`: (w1, w2, w_k) from (vx, vy, ω)."""
        extended = np.eye(3)
        extended[:2, :2] = self.inverse_jacobian
        return extended


def rotation(theta: float) -> np.ndarray:
    """Rot(θ): planar rotation taking base_link components to odom components (REP 103).

    The paper's rolling constraint (Eq. 17) writes Rot(θ) v_world = J w; with yaw θ measured
    counter-clockwise from odom x to base_link x, the consistent constraint is
    Rot(θ)ᵀ v_world = J w, i.e. v_world = Rot(θ) J w.
    """
    c = math.cos(theta)
    s = math.sin(theta)
    return np.array([[c, -s], [s, c]])
