"""A 6-axis MEMS IMU on the simulated platform: what sensor_msgs/Imu carries (REP 145).

From the platform's true motion (velocity in base_link and yaw rate, sampled at the IMU's
times) and the floor's slope, each :meth:`ImuModel.measure` gives, in ``imu_link``:

- the specific force f = a − g at the IMU's point (:mod:`omniball_dynamics.imu_frame`:
  lever arm included), plus a bias and white noise. a is the mean acceleration over the
  sample period, Δv/Δt in base_link plus the frame's turn ω ẑ × v: the mean is what an IMU's
  digital low-pass filter reports, and it keeps a step of the velocity (a hit obstacle)
  in the readings rather than between two of them. On a slope β, base_link tilts with the
  floor, so at rest f = (g sin β u, g cos β) with u the uphill unit vector in base_link.
- the angular velocity (0, 0, ω) plus a bias and white noise;
- the variance of each axis's white noise per sample, σ² = N² f_s for a noise spectral
  density N sampled at f_s (a discrete white sequence with the continuous one's density).

Orientation is not estimated (a 6-axis part): the message's orientation covariance[0] is
−1. The biases start at values drawn uniformly within ± their bound (a datasheet's offset
figure is such a bound) and walk at their random-walk rates. Defaults: the TDK InvenSense
ICM-42688-P (datasheet DS-000347): gyro rate noise spectral density 0.0028 °/s/√Hz,
zero-rate offset ±0.5 °/s; the accelerometer's are in :mod:`omniball_dynamics.imu_frame`.
Every draw comes from one generator seeded by ``imu_seed``: a run repeats exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omniball_common.parameter_spec import ParameterSpec, defaults
from omniball_dynamics.imu_frame import IMU_ACCEL_PARAMETERS, IMU_MOUNTING_PARAMETERS, ImuMounting
from omniball_dynamics.platform_model import GRAVITY

#: ICM-42688-P gyro rate noise spectral density, 0.0028 °/s/√Hz, in rad/s/√Hz (rounded).
ICM42688_GYRO_NOISE_DENSITY = 4.887e-5
#: ICM-42688-P gyro zero-rate offset, ±0.5 °/s, in rad/s (rounded).
ICM42688_GYRO_OFFSET = 0.008727

#: What only the simulated IMU needs, besides its mounting and accelerometer errors.
IMU_SENSOR_ONLY_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('imu_rate', 200.0, 'rate of the simulated imu', 'Hz', 1.0, 1000.0),
    ParameterSpec('imu_frame', 'imu_link', 'frame of the simulated imu (REP 145)'),
    ParameterSpec('imu_gyro_noise_density', ICM42688_GYRO_NOISE_DENSITY,
                  'white noise of each gyro axis (ICM-42688-P: 0.0028 °/s/√Hz)',
                  'rad/s/sqrt(Hz)', 0.0, 1.0),
    ParameterSpec('imu_gyro_bias', ICM42688_GYRO_OFFSET,
                  'bound of the gyro bias at start, each axis (ICM-42688-P zero-rate offset: '
                  '±0.5 °/s)', 'rad/s', 0.0, 1.0),
    # Not on the datasheet: 1e-5 rad/s per √s moves a bias by 0.1 °/s in about 30 min.
    ParameterSpec('imu_gyro_bias_random_walk', 1e-5,
                  'random walk of the gyro bias, each axis (an assumption: no datasheet gives '
                  'it)', 'rad/s/sqrt(s)', 0.0, 1.0),
    ParameterSpec('imu_seed', 0, 'seed of the simulated imu\'s noise and biases: a run '
                  'repeats exactly', '', 0, 1_000_000_000),
)
#: Everything the simulated IMU reads.
IMU_SENSOR_PARAMETERS: tuple[ParameterSpec, ...] = (
    IMU_MOUNTING_PARAMETERS + IMU_ACCEL_PARAMETERS + IMU_SENSOR_ONLY_PARAMETERS)


@dataclass(frozen=True)
class ImuErrors:
    """Noise spectral densities, bias bounds and bias random walks of both sensors."""

    accel_noise_density: float = 0.0
    accel_bias: float = 0.0
    accel_bias_random_walk: float = 0.0
    gyro_noise_density: float = 0.0
    gyro_bias: float = 0.0
    gyro_bias_random_walk: float = 0.0

    @classmethod
    def from_values(cls, values: dict[str, object]) -> ImuErrors:
        return cls(*(float(values[f'imu_{name}']) for name in (
            'accel_noise_density', 'accel_bias', 'accel_bias_random_walk',
            'gyro_noise_density', 'gyro_bias', 'gyro_bias_random_walk')))


#: The defaults, ICM-42688-P figures.
DEFAULT_ERRORS = ImuErrors.from_values(defaults(IMU_SENSOR_PARAMETERS))


@dataclass(frozen=True)
class ImuReading:
    """One sample in imu_link: specific force, angular velocity and noise variances.

    Specific force [m/s²], angular velocity [rad/s], and the variance of each axis's white
    noise [(m/s²)², (rad/s)²].
    """

    specific_force: tuple[float, float, float]
    angular_velocity: tuple[float, float, float]
    accel_variance: float
    gyro_variance: float


class ImuModel:
    """The IMU's readings from the true motion.

    :param mounting: imu_link in base_link.
    :param errors: noise and biases; all zero gives the exact specific force.
    :param rate: nominal sample rate [Hz], which sets the noise per sample.
    :param seed: of the generator behind every draw.
    """

    def __init__(self, mounting: ImuMounting = ImuMounting(),
                 errors: ImuErrors = DEFAULT_ERRORS, rate: float = 200.0,
                 seed: int = 0) -> None:
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f'rate must be positive, got {rate!r}')
        self.mounting = mounting
        self.errors = errors
        self._rng = np.random.default_rng(seed)
        self.accel_bias = self._rng.uniform(-errors.accel_bias, errors.accel_bias, 3)
        self.gyro_bias = self._rng.uniform(-errors.gyro_bias, errors.gyro_bias, 3)
        self._accel_sigma = errors.accel_noise_density * math.sqrt(rate)
        self._gyro_sigma = errors.gyro_noise_density * math.sqrt(rate)
        self._last: tuple[float, np.ndarray, float] | None = None

    def measure(self, time: float, velocity: tuple[float, float], yaw_rate: float,
                heading: float, slope_angle: float = 0.0,
                slope_direction: float = 0.0) -> ImuReading:
        """Return the reading at ``time`` [s] of a platform moving on a floor.

        The platform moves at ``velocity`` (base_link, m/s) and ``yaw_rate`` [rad/s] with
        heading ``heading`` [rad] in odom, on a floor of slope β = ``slope_angle`` whose
        uphill heading in odom is ``slope_direction``.

        The first call, and one whose time is not after the last, takes the platform as not
        accelerating (there is no period to average over).
        """
        v = np.array(velocity, dtype=float)
        acceleration = np.zeros(2)
        yaw_acceleration = 0.0
        if self._last is not None and time > self._last[0]:
            last_time, last_v, last_rate = self._last
            dt = time - last_time
            mean_rate = 0.5 * (yaw_rate + last_rate)
            mean_v = 0.5 * (v + last_v)
            acceleration = (v - last_v) / dt + mean_rate * np.array([-mean_v[1], mean_v[0]])
            yaw_acceleration = (yaw_rate - last_rate) / dt
            self._walk_biases(dt)
        self._last = (time, v, yaw_rate)
        m = self.mounting
        at_imu = acceleration + yaw_acceleration * np.array([-m.y, m.x]) - \
            yaw_rate * yaw_rate * np.array([m.x, m.y])
        relative = slope_direction - heading
        gravity = GRAVITY * math.sin(slope_angle) * np.array([math.cos(relative),
                                                              math.sin(relative)])
        force_base = np.array([*(at_imu + gravity), GRAVITY * math.cos(slope_angle)])
        c, s = math.cos(m.yaw), math.sin(m.yaw)
        # Rot_z(yaw)ᵀ: base_link axes into imu_link's.
        force = np.array([c * force_base[0] + s * force_base[1],
                          -s * force_base[0] + c * force_base[1], force_base[2]])
        rate = np.array([0.0, 0.0, yaw_rate])
        force = force + self.accel_bias + self._rng.normal(0.0, 1.0, 3) * self._accel_sigma
        rate = rate + self.gyro_bias + self._rng.normal(0.0, 1.0, 3) * self._gyro_sigma
        return ImuReading(tuple(float(f) for f in force), tuple(float(w) for w in rate),
                          self._accel_sigma ** 2, self._gyro_sigma ** 2)

    def _walk_biases(self, dt: float) -> None:
        root = math.sqrt(dt)
        self.accel_bias = self.accel_bias + self._rng.normal(0.0, 1.0, 3) * \
            self.errors.accel_bias_random_walk * root
        self.gyro_bias = self.gyro_bias + self._rng.normal(0.0, 1.0, 3) * \
            self.errors.gyro_bias_random_walk * root
