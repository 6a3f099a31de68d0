"""The drive controller in a process of its own: its main, driver_node's proxy, the rings."""
