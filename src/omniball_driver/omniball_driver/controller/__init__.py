"""Both drives as one machine: the facade, its drive table and the loops that act on it."""
