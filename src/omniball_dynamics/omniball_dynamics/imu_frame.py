"""The IMU as both the simulator and the slip detector see it (DESIGN §3b, REP 145).

``imu_link`` sits at (imu_x, imu_y, imu_z) in base_link, turned by imu_yaw about z (the
platform is planar, so no roll or pitch of the mount is modelled). An accelerometer at a
point r of a body turning at ω about z with ω̇ measures, in base_link,

    f_p = a_o + ω̇ ẑ × r + ω ẑ × (ω ẑ × r) − g
        = a_o + ω̇ (−r_y, r_x, 0) − ω² (r_x, r_y, 0) − g,

a_o the acceleration of base_link's origin, g gravity (REP 145: at rest on a level floor
f = (0, 0, +g)), and reports it turned into its own axes. :func:`base_specific_force`
undoes that for the in-plane part.

The accelerometer's errors are parameters both declare: the simulator makes them, the
detector expects them. Defaults are those of the TDK InvenSense ICM-42688-P, a common MEMS
IMU (datasheet DS-000347): accelerometer noise spectral density 70 µg/√Hz and zero-g offset
±20 mg. The datasheet gives no bias random walk; the default is an assumption (see its spec).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from omniball_common.parameter_spec import ParameterSpec

from omniball_dynamics.platform_model import GRAVITY

#: ICM-42688-P accelerometer noise spectral density, 70 µg/√Hz = 70e-6 g, in m/s²/√Hz
#: (rounded to 4 digits: the default a user reads in the README and the YAML files).
ICM42688_ACCEL_NOISE_DENSITY = 6.865e-4
#: ICM-42688-P accelerometer zero-g offset, ±20 mg, in m/s².
ICM42688_ACCEL_OFFSET = 0.1961

IMU_MOUNTING_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('imu_x', 0.1, 'x of imu_link in base_link', 'm', -1.0, 1.0),
    ParameterSpec('imu_y', 0.0, 'y of imu_link in base_link', 'm', -1.0, 1.0),
    ParameterSpec('imu_z', 0.11, 'z of imu_link in base_link (the top of the body plate)',
                  'm', -1.0, 1.0),
    ParameterSpec('imu_yaw', 0.0, 'yaw of imu_link in base_link', 'rad', -math.pi, math.pi),
)
IMU_ACCEL_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('imu_accel_noise_density', ICM42688_ACCEL_NOISE_DENSITY,
                  'white noise of each accelerometer axis (ICM-42688-P: 70 µg/√Hz)',
                  'm/s^2/sqrt(Hz)', 0.0, 1.0),
    ParameterSpec('imu_accel_bias', ICM42688_ACCEL_OFFSET,
                  'bound of the accelerometer bias at start, each axis (ICM-42688-P zero-g '
                  'offset: ±20 mg)', 'm/s^2', 0.0, 10.0),
    # Not on the datasheet: 1e-3 m/s² per √s moves a bias by 1 mg in about 100 s, far
    # faster than a warmed-up MEMS part drifts, so the detector never trusts a stale bias.
    ParameterSpec('imu_accel_bias_random_walk', 1e-3,
                  'random walk of the accelerometer bias, each axis (an assumption: no '
                  'datasheet gives it)', 'm/s^2/sqrt(s)', 0.0, 1.0),
)


@dataclass(frozen=True)
class ImuMounting:
    """Where imu_link is in base_link [m] and how it is turned about z [rad]."""

    x: float = IMU_MOUNTING_PARAMETERS[0].default
    y: float = IMU_MOUNTING_PARAMETERS[1].default
    z: float = IMU_MOUNTING_PARAMETERS[2].default
    yaw: float = IMU_MOUNTING_PARAMETERS[3].default

    @classmethod
    def from_values(cls, values: dict[str, object]) -> ImuMounting:
        return cls(float(values['imu_x']), float(values['imu_y']), float(values['imu_z']),
                   float(values['imu_yaw']))


def base_specific_force(force: tuple[float, float], yaw_rate: float, yaw_acceleration: float,
                        mounting: ImuMounting) -> tuple[float, float]:
    """Return the in-plane specific force at base_link's origin [m/s²].

    From an accelerometer's x and y in imu_link: turned into base_link, the lever-arm terms
    taken off.
    """
    c, s = math.cos(mounting.yaw), math.sin(mounting.yaw)
    fx = c * force[0] - s * force[1]
    fy = s * force[0] + c * force[1]
    omega_squared = yaw_rate * yaw_rate
    return (fx + yaw_acceleration * mounting.y + omega_squared * mounting.x,
            fy - yaw_acceleration * mounting.x + omega_squared * mounting.y)


def planar_gravity(slope_angle: float, slope_direction: float, heading: float
                   ) -> tuple[float, float]:
    """Return what gravity adds to an in-plane specific force on the slope [m/s², base_link].

    g sin β along the uphill direction u = Rot(θ)ᵀ (cos ψ, sin ψ) (DESIGN §3).
    """
    relative = slope_direction - heading
    along = GRAVITY * math.sin(slope_angle)
    return along * math.cos(relative), along * math.sin(relative)
