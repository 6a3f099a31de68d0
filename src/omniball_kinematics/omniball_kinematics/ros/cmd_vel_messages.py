"""The messages cmd_vel_node takes on cmd_vel, and when a TwistStamped's stamp is refused.

cmd_vel carries geometry_msgs Twist or TwistStamped; the node subscribes with one of the two
(``cmd_vel_type`` fixes which, or the publishers on the topic decide). A TwistStamped is
refused when its stamp is no time, is older than ``cmd_vel_timeout``, or lies too far ahead
of the node's clock; a zero stamp is taken as sent now.
"""

from __future__ import annotations

from geometry_msgs.msg import Twist, TwistStamped

from omniball_kinematics.command_limiter import RejectReason

TWIST_TYPE = 'geometry_msgs/msg/Twist'
TWIST_STAMPED_TYPE = 'geometry_msgs/msg/TwistStamped'
MESSAGE_CLASSES = {TWIST_TYPE: Twist, TWIST_STAMPED_TYPE: TwistStamped}
#: The type each ``cmd_vel_type`` choice but auto subscribes with.
FIXED_TYPES = {'twist': TWIST_TYPE, 'twist_stamped': TWIST_STAMPED_TYPE}
#: A TwistStamped stamped further than this ahead of the node's clock [s] is refused: the
#: clocks of one robot agree to milliseconds (chrony, NTP, or one machine), so such a stamp
#: comes from a clock that is wrong or is no time at all, and its age cannot be judged.
STAMP_AHEAD_TOLERANCE = 0.25
NANOSECONDS_PER_SECOND = 1_000_000_000


def stamp_refusal(sec: int, nanosec: int, now: int,
                  timeout: float) -> tuple[RejectReason, str] | None:
    """Why a TwistStamped stamped ``sec``, ``nanosec`` is refused at ``now`` [ns], or None.

    The age is not checked for a zero stamp (taken as sent now) or a ``timeout`` of 0 (the
    watchdog off); the reason's detail quotes numbers only, as the node's warning wants.
    """
    # builtin_interfaces/Time allows what no time is (rclpy's Time.from_msg raises on a
    # negative sec, and takes nanosec ≥ 10⁹ as more seconds): check the fields first.
    if sec < 0 or nanosec >= NANOSECONDS_PER_SECOND:
        return (RejectReason.MALFORMED_STAMP,
                f'TwistStamped header.stamp sec={sec} nanosec={nanosec} is no time '
                '(sec must be ≥ 0, nanosec < 1000000000)')
    stamp = sec * NANOSECONDS_PER_SECOND + nanosec
    if stamp == 0 or timeout <= 0.0:
        return None
    age = (now - stamp) * 1e-9
    if age > timeout:
        return RejectReason.STALE, f'TwistStamped is {age:.3f} s old (cmd_vel_timeout {timeout} s)'
    if -age > STAMP_AHEAD_TOLERANCE:
        return (RejectReason.FUTURE_STAMP,
                f'TwistStamped is stamped {-age:.3f} s ahead of this node\'s clock (more than '
                f'{STAMP_AHEAD_TOLERANCE} s), so its age cannot be checked: is the sender\'s '
                'clock synchronised?')
    return None
