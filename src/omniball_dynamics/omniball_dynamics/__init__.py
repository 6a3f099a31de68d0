"""Dynamics of the spherical-wheel platform.

Lagrange model, feedforward torque, traction, odometry, slip detection and the
identification of a robot from a recorded run (``identification/``). The ``ros``
subpackage holds the rclpy nodes; everything else is free of ROS.
"""

from omniball_dynamics.feedforward import SetpointFeedforward
from omniball_dynamics.odometry import RollerOdometry
from omniball_dynamics.platform_model import PlatformModel, PlatformParameters
from omniball_dynamics.slip_detector import SlipDetector

__all__ = ['PlatformModel', 'PlatformParameters', 'RollerOdometry', 'SetpointFeedforward',
           'SlipDetector']
