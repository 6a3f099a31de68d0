"""rclpy nodes of omniball_driver."""
