"""Where the suite's shared parameter file lives, installed or in a source checkout."""

from __future__ import annotations

from pathlib import Path

from omniball_common.package_files import shipped_file

SHARED_CONFIG_NAME = 'omniball.yaml'


def shared_config_path() -> Path:
    """share/omniball_driver/config/omniball.yaml, installed or beside the sources."""
    return shipped_file('omniball_driver', f'config/{SHARED_CONFIG_NAME}',
                        Path(__file__).resolve().parents[1])


def with_shared_config(args: list[str]) -> list[str]:
    """Command-line args with the shared file loaded first, unless the user gave one.

    Later ``--params-file`` and ``-p`` arguments override earlier ones in rclpy, so every
    parameter stays overridable with ``--ros-args``.
    """
    if '--params-file' in args:
        return args
    return [args[0], '--ros-args', '--params-file', str(shared_config_path()), *args[1:]]
