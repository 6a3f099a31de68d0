"""Both emulated drives on one bus over one platform, the simulator's parameters, bad frames."""
