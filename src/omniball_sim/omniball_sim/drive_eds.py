"""The electronic data sheet (EDS) of the emulated drive, shipped as package data."""

from __future__ import annotations

from importlib import resources

EDS_FILE_NAME = 'omniball_drive.eds'


def eds_path() -> str:
    """Absolute path of the drive's EDS (usable by canopen's LocalNode and RemoteNode)."""
    return str(resources.files('omniball_sim').joinpath('data', EDS_FILE_NAME))
