"""Kinematics of the two-roller spherical-wheel platform (no ROS import).

The ``ros`` subpackage holds the rclpy node; everything else is pure numpy.
"""
