"""rclpy side of omniball_kinematics: the cmd_vel node."""
