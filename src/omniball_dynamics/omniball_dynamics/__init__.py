"""Dynamics of the spherical-wheel platform.

Lagrange model, feedforward torque, traction and odometry. The ``ros`` subpackage holds the
rclpy node; everything else is free of ROS.
"""
