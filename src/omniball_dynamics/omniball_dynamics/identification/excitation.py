"""A persistently exciting platform velocity: a sum of sines in x and in y.

Each axis sums sines at its own frequencies (none a multiple of another, and x's apart from
y's, so that the two axes and the terms stay uncorrelated over a run). Every term has the
same acceleration amplitude, so slow terms give the speed, which excites friction and the
rolling resistance, and fast ones the acceleration, which excites the inertia. The rollers
turn both ways at changing speeds, and the direction of travel sweeps all headings, which
tells the rolling resistance (a function of the direction) from the rollers' own friction.

The whole is faded in and out (a raised cosine over ``ramp`` seconds) and then held at
zero for ``stop`` seconds, and it is scaled, after sampling, so that its speed and its
acceleration stay within the given shares of the limits: the platform's speed and
acceleration limits, each roller's speed limit, and the acceleration the floor passes with
the wanted traction margin, (1 − margin) μ_T λ g − C_rr g (DESIGN §3: with F_f = M a +
F_res on a level floor).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omniball_dynamics.platform_model import GRAVITY, PlatformParameters
from omniball_kinematics.roller_kinematics import RollerKinematics

#: [Hz] of the terms in x and in y: 0.1-2 Hz, within what the drives follow and far below
#: the velocity loop's and the 8 Hz filter's bandwidth.
FREQUENCIES_X = (0.11, 0.23, 0.47, 0.89, 1.73)
FREQUENCIES_Y = (0.13, 0.29, 0.53, 1.07, 1.91)
#: Rate [Hz] at which the scaling checks the trajectory.
CHECK_RATE = 200.0
#: Fade-in and fade-out [s], and the stop at the end [s].
RAMP = 3.0
STOP = 2.0
#: The shortest motion [s]: both ramps and a second between them.
MIN_DURATION = 2.0 * RAMP + 1.0


@dataclass(frozen=True)
class Limits:
    """What the trajectory stays within.

    Platform speed [m/s] and acceleration [m/s²], roller speed [rad/s], and the traction
    margin [-] it keeps.
    """

    max_linear_speed: float
    max_linear_accel: float
    max_roller_speed: float
    traction_margin: float


class Excitation:
    """v(t) in base_link [m/s] for t in [0, duration + stop].

    :param duration: [s] of motion, ramps included.
    :param limits: the limits it keeps.
    :param platform: μ_T, λ and C_rr for the traction bound.
    :param kinematics: for the rollers' speed limit.
    :param speed_share: of the speed limits it may use (0, 1].
    :param accel_share: of the acceleration limits it may use (0, 1].
    :param ramp: fade-in and fade-out [s]; stop: zero command at the end [s].
    :raises ValueError: for a duration too short for the ramps or limits that leave no
        acceleration.
    """

    def __init__(self, duration: float, limits: Limits, platform: PlatformParameters,
                 kinematics: RollerKinematics, speed_share: float = 0.6,
                 accel_share: float = 0.6, ramp: float = RAMP, stop: float = STOP) -> None:
        if duration < 2.0 * ramp + 1.0:
            raise ValueError(f'the excitation needs at least {2.0 * ramp + 1.0:g} s '
                             f'(two {ramp:g} s ramps), got {duration:g} s')
        grip = ((1.0 - limits.traction_margin) * platform.traction_coefficient *
                platform.active_wheel_load_share - platform.rolling_resistance) * GRAVITY
        accel_limit = accel_share * min(limits.max_linear_accel, grip)
        if accel_limit <= 0.0:
            raise ValueError(f'no acceleration is left within the traction margin '
                             f'{limits.traction_margin} (grip bound {grip:.3g} m/s²)')
        self.duration = float(duration)
        self.stop = float(stop)
        self.ramp = float(ramp)
        self._kinematics = kinematics
        self._scale = 1.0
        t = np.arange(0.0, duration, 1.0 / CHECK_RATE)
        velocity = self.velocity(t)
        acceleration = np.gradient(velocity, 1.0 / CHECK_RATE, axis=0)
        speed = float(np.max(np.hypot(velocity[:, 0], velocity[:, 1])))
        accel = float(np.max(np.hypot(acceleration[:, 0], acceleration[:, 1])))
        roller = float(np.max(np.abs(kinematics.roller_speeds(velocity))))
        self._scale = min(speed_share * limits.max_linear_speed / speed,
                          speed_share * limits.max_roller_speed / roller,
                          accel_limit / accel)
        #: The extremes after scaling: |v| [m/s], |a| [m/s²], |w| [rad/s].
        self.peak_speed = speed * self._scale
        self.peak_accel = accel * self._scale
        self.peak_roller_speed = roller * self._scale

    @property
    def total(self) -> float:
        """[s] from start to the end of the final stop."""
        return self.duration + self.stop

    def velocity(self, t: np.ndarray | float) -> np.ndarray:
        """v(t) [m/s]: shape (2,) for a float, (N, 2) for an array; 0 outside the run."""
        times = np.atleast_1d(np.asarray(t, dtype=float))
        result = np.column_stack((self._axis(times, FREQUENCIES_X, 0.0),
                                  self._axis(times, FREQUENCIES_Y, 1.0)))
        result *= (self._envelope(times) * self._scale)[:, None]
        return result[0] if np.ndim(t) == 0 else result

    @staticmethod
    def _axis(t: np.ndarray, frequencies: tuple[float, ...], offset: float) -> np.ndarray:
        # Equal acceleration amplitude per term: velocity amplitude 1 / (2π f); phases
        # spread so the terms do not peak together.
        total = np.zeros_like(t)
        for k, f in enumerate(frequencies):
            phase = offset + 2.0 * math.pi * k * k / len(frequencies)
            total += np.sin(2.0 * math.pi * f * t + phase) / (2.0 * math.pi * f)
        return total

    def _envelope(self, t: np.ndarray) -> np.ndarray:
        rising = np.clip(t / self.ramp, 0.0, 1.0)
        falling = np.clip((self.duration - t) / self.ramp, 0.0, 1.0)
        return 0.5 * (1.0 - np.cos(math.pi * np.minimum(rising, falling)))
