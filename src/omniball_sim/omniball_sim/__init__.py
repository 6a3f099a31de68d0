"""Virtual CAN simulator of the omniball robot.

Emulated CiA 402 drives over DC motor and platform physics, plus the validation that reproduces
the paper's figures.

The ``ros`` subpackage holds the rclpy node; everything else is free of ROS.
"""
