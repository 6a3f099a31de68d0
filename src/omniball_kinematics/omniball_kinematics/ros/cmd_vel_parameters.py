"""cmd_vel_node's parameter table and the rules between its parameters.

The table gathers the geometry every node shares, the command limits, and the node's own
watchdog, rate, message type and yaw axis; :func:`cross_check` is the one place for rules
that involve several of them, its reasons what the node logs at start and
``ros2 param set`` answers.

Run-time changes that would weaken a stop are handled per parameter:

- ``max_linear_accel`` / ``max_linear_speed`` (and ``max_yaw_accel`` / ``max_yaw_rate``):
  refused when a stop from the speed limit would take longer than
  :data:`~omniball_kinematics.command_limiter.MAX_STOP_TIME`. Every stop decelerates at
  the acceleration limit, so the reliability bound of the watchdog stop is
  ``cmd_vel_timeout`` + speed / accel: a pair that makes it minutes is no stop.
- ``cmd_vel_timeout`` 0: taken (disabling the watchdog is a documented choice, e.g. for
  senders whose clock is not synchronised), with one WARN, at start or at the set, saying
  that a silent sender is then not caught at all and the TwistStamped age goes unchecked.
- ``publish_rate``: its range starts at 5 Hz, so that the setpoints, this node's sign of
  life to the driver, come at least 2.5 times within the driver's default
  ``setpoint_timeout`` (0.5 s) while no command arrives; slower, the driver would time
  them out between two ticks, stop the rollers and warn twice a second.
- ``yaw_joint``: never a roller joint (the yaw setpoint would bypass every roller limit),
  and only printable ASCII without spaces (a hidden character makes a name look like
  another); at start a refused name falls back to '' (angular.z reported and ignored).
"""

from __future__ import annotations

from omniball_common.joint_message import JOINT_NAMES, quote
from omniball_common.parameter_spec import (GEOMETRY_PARAMETERS, USE_INTRA_PROCESS_COMMS,
                                            ParameterSpec, Refusal, Value)
from omniball_kinematics.command_limiter import COMMAND_LIMIT_PARAMETERS, stop_time_refusals

CMD_VEL_PARAMETERS: tuple[ParameterSpec, ...] = GEOMETRY_PARAMETERS + COMMAND_LIMIT_PARAMETERS + (
    ParameterSpec('cmd_vel_timeout', 0.5,
                  'stop when no command arrives for this long (a WARN when commands had been '
                  'arriving for at least this long, an INFO after a single command or a '
                  'shorter burst); TwistStamped older than this are dropped; 0 disables both',
                  's', 0.0, 60.0, runtime=True),
    ParameterSpec('publish_rate', 50.0, 'rate of roller_setpoints while no command arrives; '
                  'at least 5 Hz, so that the driver (setpoint_timeout 0.5 s by default) sees '
                  'a setpoint 2.5 times within its timeout', 'Hz', 5.0, 1000.0, runtime=True),
    ParameterSpec('cmd_vel_type', 'auto',
                  'message type on cmd_vel; auto follows the publishers on the topic', '',
                  choices=('auto', 'twist', 'twist_stamped'), runtime=True),
    ParameterSpec('yaw_joint', '',
                  'if set, angular.z is forwarded as a third setpoint of this joint (a yaw '
                  'axis such as the paper\'s manipulator), within max_yaw_rate and '
                  'max_yaw_accel; never a roller joint; if empty it is reported and ignored',
                  runtime=True),
    USE_INTRA_PROCESS_COMMS,
)


def yaw_joint_problem(name: str) -> str | None:
    """Why ``name`` cannot be the yaw axis's joint, or None (also for '', no yaw axis)."""
    if name in JOINT_NAMES:
        return (f'yaw_joint {name!r} is a roller joint: the yaw rate would drive that roller '
                'directly, past every roller and platform limit; name the yaw axis\'s own '
                'joint, or leave it empty')
    if name and not (name.isascii() and name.isprintable() and ' ' not in name):
        return (f'yaw_joint {quote(name)} has a space or a character that is not '
                'printable ASCII: such a name can look like another joint\'s')
    return None


def cross_check(values: dict[str, Value]) -> list[Refusal]:
    """Rules between (and beyond the ranges of) cmd_vel_node's parameters.

    Stops that end within MAX_STOP_TIME, and a yaw joint that is not a roller.
    """
    refusals = stop_time_refusals(values)
    reason = yaw_joint_problem(values['yaw_joint'])
    if reason:
        refusals.append(Refusal(('yaw_joint',), reason))
    return refusals
