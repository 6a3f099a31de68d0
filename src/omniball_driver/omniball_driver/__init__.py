"""Driver for the two CANopen CiA 402 roller drives, with the simulator as fallback.

The ``ros`` subpackage holds the rclpy nodes; everything else is free of ROS.
"""
