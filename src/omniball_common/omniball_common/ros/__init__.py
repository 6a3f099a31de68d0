"""rclpy plumbing every omniball node shares: executors, intra-process, parameters, process."""
