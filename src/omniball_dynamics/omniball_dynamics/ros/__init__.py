"""rclpy nodes of omniball_dynamics."""
