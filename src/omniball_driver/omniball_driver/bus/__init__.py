"""The CAN network: opening it, its statistics and log, the frames expected on it, its nodes."""
