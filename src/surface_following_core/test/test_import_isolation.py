"""The core imports and runs with every ROS and simulator module blocked."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
from pathlib import Path

import surface_following_core

PACKAGE_ROOT = Path(surface_following_core.__file__).resolve().parents[1]

BLOCKER = r"""
import importlib.abc, sys

BLOCKED = ("rclpy", "rosidl", "rosbags", "rosgraph_msgs", "ament_index_python", "pybullet")


class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top in BLOCKED or top.endswith("_msgs") or top.endswith("_srvs"):
            raise ImportError(f"blocked import of {name!r} from the ROS-free core")
        return None


sys.meta_path.insert(0, Blocker())
import importlib
for module in sys.argv[1:]:
    importlib.import_module(module)
print("imported", len(sys.argv) - 1)
"""


def core_modules() -> list[str]:
    return [
        f"surface_following_core.{info.name}"
        for info in pkgutil.iter_modules(surface_following_core.__path__)
    ]


def _import_blocked(modules: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", BLOCKER, *modules],
        capture_output=True,
        text=True,
        cwd=PACKAGE_ROOT,
    )


def test_every_core_module_imports_with_ros_and_pybullet_blocked() -> None:
    modules = core_modules()
    assert "surface_following_core.errors" in modules
    result = _import_blocked(modules)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == f"imported {len(modules)}"


def test_the_blocker_really_blocks_a_ros_import() -> None:
    result = _import_blocked(["std_msgs.msg"])
    assert result.returncode != 0
    assert "blocked import of 'std_msgs'" in result.stderr
