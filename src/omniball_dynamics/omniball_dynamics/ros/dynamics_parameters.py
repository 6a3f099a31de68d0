"""dynamics_node's parameter table and the rules between its parameters.

The table gathers the geometry every node shares, the platform the model needs, the
odometry's and feedforward's own, and the IMU's mounting and the slip detector's;
:func:`cross_check` is the one place for rules that involve several of them, its reasons
what the node logs at start and ``ros2 param set`` answers.
"""

from __future__ import annotations

from omniball_common.parameter_spec import (BALL_RADIUS, FRAME_PARAMETERS, GEOMETRY_PARAMETERS,
                                            ROLLER_ANGLE, ROLLER_RADIUS, USE_INTRA_PROCESS_COMMS,
                                            ParameterSpec, Refusal, Value, frame_refusals)
from omniball_dynamics.imu_frame import IMU_MOUNTING_PARAMETERS
from omniball_dynamics.odometry_types import ODOMETRY_NOISE_PARAMETERS
from omniball_dynamics.platform_model import (PLATFORM_PARAMETERS, PlatformParameters,
                                              reason_invalid)
from omniball_dynamics.slip_detector import SLIP_DETECTOR_PARAMETERS
from omniball_kinematics.roller_kinematics import KinematicsError, RollerKinematics

#: What only dynamics_node declares.
DYNAMICS_ONLY_PARAMETERS: tuple[ParameterSpec, ...] = (
    ParameterSpec('use_imu', False,
                  'take the heading from imu: its orientation when given, else its yaw rate; '
                  'without it the heading is held (the ball drive cannot turn); and measure '
                  'slip from its accelerations', runtime=True),
    ParameterSpec('publish_tf', True, 'broadcast odom_frame → base_frame on /tf '
                  '(needs tf2_ros)', runtime=True),
    ParameterSpec('odom_rate', 50.0, 'rate of odom (and /tf)', 'Hz', 1.0, 1000.0,
                  runtime=True),
    ParameterSpec('max_measured_roller_speed', 500.0,
                  'no roller turns faster: a larger measured speed or setpoint, or a position '
                  'step needing one, is refused as a glitch', 'rad/s', 1.0, 100000.0,
                  runtime=True),
    ParameterSpec('feedforward_accel_time_constant', 0.02,
                  'first-order filter on the setpoint derivative ẇ (0 disables)', 's',
                  0.0, 1.0, runtime=True),
    ParameterSpec('feedforward_ramp_period', 0.0,
                  'the drives reach each setpoint in a straight line over this period: '
                  '1/control_rate where they run cyclic synchronous velocity; ẇ is the '
                  'step over it, at the line\'s middle speed; 0: ẇ over the setpoints\' stamps',
                  's', 0.0, 1.0, runtime=True),
    USE_INTRA_PROCESS_COMMS,
)

DYNAMICS_PARAMETERS: tuple[ParameterSpec, ...] = (GEOMETRY_PARAMETERS + PLATFORM_PARAMETERS +
                                                  FRAME_PARAMETERS + DYNAMICS_ONLY_PARAMETERS +
                                                  ODOMETRY_NOISE_PARAMETERS +
                                                  IMU_MOUNTING_PARAMETERS +
                                                  SLIP_DETECTOR_PARAMETERS)


#: What a model built from the parameters depends on: a refusal of it names them all.
MODEL_NAMES = (BALL_RADIUS.name, *(spec.name for spec in PLATFORM_PARAMETERS))


def cross_check(values: dict[str, Value]) -> list[Refusal]:
    """Rules between parameters: distinct frames, and a model that can be built."""
    refusals = frame_refusals(values)
    try:
        RollerKinematics(values['roller_radius'], values['roller_angle'])
    except KinematicsError as error:
        refusals.append(Refusal((ROLLER_RADIUS.name, ROLLER_ANGLE.name), str(error)))
    reason = reason_invalid(PlatformParameters.from_values(values))
    if reason:
        refusals.append(Refusal(MODEL_NAMES, reason))
    return refusals
