"""The driver's command-line tools: check_drives and robot_description."""
