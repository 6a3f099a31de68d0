"""Where the suite's shared parameter file lives, installed or in a source checkout."""

from __future__ import annotations

from pathlib import Path

SHARED_CONFIG_NAME = 'omniball.yaml'


def shared_config_path() -> Path:
    """share/omniball_driver/config/omniball.yaml from the ament index (colcon install),
    else the copy beside the sources (an editable install, as `make setup` makes)."""
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
    except ImportError:
        pass
    else:
        try:
            share = Path(get_package_share_directory('omniball_driver'))
            return share / 'config' / SHARED_CONFIG_NAME
        except (PackageNotFoundError, OSError):  # OSError: no AMENT_PREFIX_PATH at all
            pass
    return Path(__file__).resolve().parents[1] / 'config' / SHARED_CONFIG_NAME


def with_shared_config(args: list[str]) -> list[str]:
    """Command-line args with the shared file loaded first, unless the user gave one.

    Later ``--params-file`` and ``-p`` arguments override earlier ones in rclpy, so every
    parameter stays overridable with ``--ros-args``.
    """
    if '--params-file' in args:
        return args
    return [args[0], '--ros-args', '--params-file', str(shared_config_path()), *args[1:]]
