"""Where a package's shipped files are, installed or in a source checkout (no rclpy)."""

from __future__ import annotations

from pathlib import Path


def shipped_file(package: str, relative: str, source_package_dir: Path) -> Path:
    """Return share/``package``/``relative`` from the ament index, else the copy by the sources.

    The ament index is a colcon install's; the copy beside the sources serves an editable
    install, as ``make setup`` makes.

    :param source_package_dir: the package's folder in the source tree (the one holding
        package.xml), where ``relative`` lies in a checkout.
    """
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
    except ImportError:
        pass
    else:
        try:
            return Path(get_package_share_directory(package)) / relative
        except (PackageNotFoundError, OSError):  # OSError: no AMENT_PREFIX_PATH at all
            pass
    return source_package_dir / relative
