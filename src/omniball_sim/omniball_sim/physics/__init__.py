"""The plant: DC motor, the drives' velocity loop, the platform, floor features and the IMU."""
