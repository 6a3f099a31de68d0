"""dynamics_node's /diagnostics: the odometry status and the traction status.

Each is of one diagnostics period, from the counters the node keeps for it (its window).
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus

from collections import Counter

from omniball_common.ros import diagnostics
from omniball_dynamics.odometry import RollerOdometry
from omniball_dynamics.odometry_types import HeadingSource
from omniball_dynamics.sample_checks import SampleRejection
from omniball_dynamics.slip_status import ImuFault, SlipState, SlipStatus

#: joint_states silent for this long make the odometry stale in /diagnostics.
JOINT_STATES_TIMEOUT = 1.0
#: Diagnostics warn when the traction margin of the demanded motion drops below this.
TRACTION_WARN_MARGIN = 0.2
#: Reasons the node itself refuses a message for, besides the SampleRejection ones: a
#: stamp that is no time, a joint message of the wrong shape (joint_message's rule).
BAD_STAMP = 'bad_stamp'
MALFORMED = 'malformed'
#: What each input can be refused for, as /diagnostics lists them.
TIMING_REJECTIONS = (BAD_STAMP,) + tuple(r.value for r in (
    SampleRejection.NON_FINITE, SampleRejection.FUTURE_STAMP, SampleRejection.OUT_OF_ORDER,
    SampleRejection.DUPLICATE, SampleRejection.REANCHORED))
JOINT_REJECTIONS = TIMING_REJECTIONS + tuple(r.value for r in (
    SampleRejection.IMPOSSIBLE_JUMP, SampleRejection.IMPOSSIBLE_SPEED,
    SampleRejection.IMPOSSIBLE_POSITION)) + (MALFORMED,)
IMU_REJECTIONS = TIMING_REJECTIONS + tuple(r.value for r in (
    SampleRejection.NO_HEADING, SampleRejection.IMPOSSIBLE_YAW_RATE,
    SampleRejection.IMPOSSIBLE_VARIANCE)) + (ImuFault.FROZEN.value,)
SETPOINT_REJECTIONS = TIMING_REJECTIONS + (SampleRejection.IMPOSSIBLE_SPEED.value, MALFORMED)
#: dynamics_node's own (frame, orientation), then sample_checks.InvalidPose's reasons.
SET_POSE_REJECTIONS = ('wrong_frame', 'bad_orientation', 'non_finite', 'impossible_position',
                       'impossible_variance', 'not_symmetric', 'not_positive_semidefinite')


def new_window() -> dict[str, float]:
    """Counters of one diagnostics period, starting now."""
    return {'start': time.monotonic(), 'joints': 0, 'partial joint_states': 0, 'odom': 0,
            'setpoints': 0, 'odometry rejections': 0, 'setpoint rejections': 0,
            'odometry reanchored': 0, 'setpoints reanchored': 0, 'min_margin': math.inf}


def odometry_status(name: str, window: dict[str, float], elapsed: float,
                    odometry: RollerOdometry, joints_silent_for: float | None, use_imu: bool,
                    tf_status: str, rejected: dict[str, Counter[str]]) -> DiagnosticStatus:
    """Report what the odometry integrates, how often, and what it refused.

    :param elapsed: length of the window [s].
    :param joints_silent_for: time since the last accepted joint_states [s]; None: none yet.
    :param tf_status: what happens to the odom → base transform.
    :param rejected: refused messages by source ('joint_states', 'imu', 'set_pose') and
        reason.
    """
    state = odometry.state
    if window['odometry reanchored']:
        level = diagnostics.ERROR
        message = 'stamps refused for long: a stream was taken again (clocks disagree?)'
    elif window['partial joint_states'] and not window['joints']:
        level, message = diagnostics.WARN, 'joint_states of one roller only: odometry stale'
    elif joints_silent_for is None:
        level, message = diagnostics.WARN, 'waiting for joint_states'
    elif joints_silent_for > JOINT_STATES_TIMEOUT:
        level, message = diagnostics.WARN, 'joint_states silent: odometry stale'
    elif window['odometry rejections']:
        level, message = diagnostics.WARN, 'samples rejected'
    elif use_imu and state.heading_source is HeadingSource.HELD:
        level, message = diagnostics.WARN, 'no imu: heading held'
    else:
        level, message = diagnostics.OK, 'integrating roller positions'
    values: dict[str, object] = {
        'joint_states rate [Hz]': window['joints'] / elapsed,
        'partial joint_states rate [Hz]': window['partial joint_states'] / elapsed,
        'odometry rate [Hz]': window['odom'] / elapsed,
        'samples accepted': odometry.accepted_samples,
        'heading source': state.heading_source.value,
        'tf': tf_status,
        'x [m]': state.x, 'y [m]': state.y, 'yaw [rad]': state.theta,
        'distance [m]': state.distance,
    }
    values.update({f'joint_states rejected {reason}': rejected['joint_states'][reason]
                   for reason in JOINT_REJECTIONS})
    if use_imu:
        values.update({f'imu rejected {reason}': rejected['imu'][reason]
                       for reason in IMU_REJECTIONS})
    values['set_pose rejected'] = sum(rejected['set_pose'].values())
    values.update({f'set_pose rejected {reason}': rejected['set_pose'][reason]
                   for reason in SET_POSE_REJECTIONS})
    return diagnostics.status(f'{name}: odometry', level, message, values)


def traction_status(name: str, window: dict[str, float], elapsed: float, margin: float,
                    torque: tuple[float, float], clamped: int, rejected: Counter[str],
                    slip: SlipStatus | None = None, imu_silences: int = 0) -> DiagnosticStatus:
    """Report how close the demanded motion comes to slipping, and whether the ball slips.

    Whether the ball slips is measured. It also reports the feedforward the demanded motion
    gives.

    :param margin: the traction margin of the last setpoint.
    :param torque: the last feedforward torques [N·m].
    :param clamped: accelerations clamped to the grip so far.
    :param rejected: refused roller_setpoints by reason.
    :param slip: the slip detector's status; None without an IMU (use_imu false).
    :param imu_silences: times the IMU fell silent so far.
    """
    lowest = window['min_margin']
    # lowest is +inf without setpoints, so the first two tests need none.
    # Slipping is an operating condition, not a failed component: WARN, as for a robot
    # on ice; the drives and the odometry keep working (with its error reported).
    if window['setpoints reanchored']:
        level = diagnostics.ERROR
        message = 'setpoint stamps refused for long: the stream was taken again'
    elif slip is not None and slip.slipping:
        level = diagnostics.WARN
        message = (f'slip: the ball slips at {slip.slip_speed:.2f} m/s (measured); odometry '
                   'follows the imu')
    elif lowest < 0.0:
        level = diagnostics.WARN
        message = 'ball slips: the demanded floor force exceeds the grip'
    elif lowest < TRACTION_WARN_MARGIN:
        level, message = diagnostics.WARN, 'close to slipping'
    elif window['setpoint rejections']:
        level, message = diagnostics.WARN, 'setpoints rejected'
    elif slip is not None and slip.state is SlipState.NOT_MEASURED:
        level, message = diagnostics.WARN, f'slip cannot be measured: {slip.reason}'
    elif not window['setpoints']:
        level, message = diagnostics.OK, 'no setpoints'
    else:
        level, message = diagnostics.OK, 'feedforward following the setpoints'
    values: dict[str, object] = {
        'traction margin': margin,
        'lowest traction margin': lowest if window['setpoints'] else math.nan,
        'setpoint rate [Hz]': window['setpoints'] / elapsed,
        'roller_1 torque [N*m]': torque[0],
        'roller_2 torque [N*m]': torque[1],
        'accelerations clamped to grip': clamped,
    }
    if slip is None:
        values['slipping'] = SlipState.NOT_MEASURED.value
        values['slip measurement'] = 'no imu (use_imu is false)'
    else:
        values['slipping'] = slip.state.value
        values['slip measurement'] = slip.reason or 'imu accelerations against the rollers'
    values.update({
        'slip speed [m/s]': 0.0 if slip is None else slip.slip_speed,
        'slip events': 0 if slip is None else slip.events,
        'slip time [s]': 0.0 if slip is None else slip.slip_duration,
        'last slip duration [s]': 0.0 if slip is None else slip.last_duration,
    })
    if slip is not None:
        values.update({
            'slip innovation [sigma]': slip.innovation,
            'fused velocity x [m/s]': slip.velocity[0],
            'fused velocity y [m/s]': slip.velocity[1],
            'imu at rest x [m/s^2]': slip.bias[0],
            'imu at rest y [m/s^2]': slip.bias[1],
            'imu silences': imu_silences,
        })
    values.update({f'roller_setpoints rejected {reason}': rejected[reason]
                   for reason in SETPOINT_REJECTIONS})
    return diagnostics.status(f'{name}: traction', level, message, values)
