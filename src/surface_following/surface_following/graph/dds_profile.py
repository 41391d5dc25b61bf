"""The package's Fast DDS defaults (``config/fastdds.xml``), applied before ``rclpy.init``."""

from __future__ import annotations

import os
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

PROFILES_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


def profiles_file() -> Path | None:
    """The installed ``fastdds.xml``, or None when the package is not installed."""
    try:
        path = Path(get_package_share_directory("surface_following")) / "config" / "fastdds.xml"
    except PackageNotFoundError:
        return None
    return path if path.is_file() else None


def apply_default() -> None:
    """Point Fast DDS at the package's profiles unless the user chose a file already.

    Must run before the first participant is created (``rclpy.init`` and node creation);
    child processes inherit the setting.
    """
    if PROFILES_VARIABLE in os.environ:
        return
    path = profiles_file()
    if path is not None:
        os.environ[PROFILES_VARIABLE] = str(path)
