"""rclpy side of omniball_kinematics: cmd_vel_node, its parameters and its Twist checks."""
