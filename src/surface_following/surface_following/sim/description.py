"""Where the arm's URDF and the wall fixture are installed (through the ament index)."""

from __future__ import annotations

from functools import cache
from pathlib import Path

from ament_index_python.packages import get_package_share_directory

from surface_following_core.params import ArmParams
from surface_following_core.urdf import arm_from_urdf

PACKAGE = "surface_following_description"


def urdf_path(name: str = "two_link_arm.urdf") -> Path:
    """Installed path of one of the description package's URDF files."""
    return Path(get_package_share_directory(PACKAGE)) / "urdf" / name


@cache
def arm() -> ArmParams:
    """Lengths and true inertial parameters of the arm, read from its URDF."""
    return arm_from_urdf(urdf_path())
