"""Kinematics of the two-roller spherical-wheel platform (no ROS import).

Roller kinematics (Eq. 9–16), the Sheth–Uicker frames (Eq. 1–8), the command limiter and
reference paths. The ``ros`` subpackage holds cmd_vel_node; everything else is pure numpy.
"""

from omniball_kinematics.command_limiter import CommandLimiter, CommandLimits
from omniball_kinematics.roller_kinematics import KinematicsError, RollerKinematics

__all__ = ['CommandLimiter', 'CommandLimits', 'KinematicsError', 'RollerKinematics']
