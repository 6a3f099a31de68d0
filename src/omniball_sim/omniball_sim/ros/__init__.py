"""rclpy nodes of omniball_sim."""
