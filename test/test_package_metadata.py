"""The workspace's packages are ament_python packages that colcon and `ros2 run` accept."""

from __future__ import annotations

import ast
import configparser
import subprocess
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

WORKSPACE = Path(__file__).resolve().parents[1]
PACKAGES = {
    "surface_following_core": WORKSPACE / "src" / "surface_following_core",
    "surface_following": WORKSPACE / "src" / "surface_following",
    "surface_following_description": WORKSPACE / "src" / "surface_following_description",
    "surface_following_tests": WORKSPACE / "test",
}


@pytest.mark.parametrize("name", sorted(PACKAGES))
def test_package_xml_is_format_3_ament_python_with_a_valid_maintainer(name: str) -> None:
    package = parse_package(PACKAGES[name] / "package.xml")
    package.validate()  # raises InvalidPackage, e.g. on an email catkin_pkg rejects
    assert package.name == name
    assert package.package_format == 3
    assert [e.content for e in package.exports if e.tagname == "build_type"] == ["ament_python"]
    assert "python3-pytest" in [d.name for d in package.test_depends]


@pytest.mark.parametrize("name", sorted(PACKAGES))
def test_setup_cfg_installs_executables_where_ros2_run_looks(name: str) -> None:
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(PACKAGES[name] / "setup.cfg")
    assert parser["develop"]["script_dir"] == f"$base/lib/{name}"
    assert parser["install"]["install_scripts"] == f"$base/lib/{name}"
    assert (PACKAGES[name] / "resource" / name).is_file()


def test_surface_following_declares_the_runtime_dependencies_of_its_nodes() -> None:
    package = parse_package(PACKAGES["surface_following"] / "package.xml")
    depends = {d.name for d in package.exec_depends}
    needed = {"rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "rosgraph_msgs", "std_srvs"}
    assert needed <= depends


def test_colcon_lists_every_package_as_ros_ament_python() -> None:
    listing = subprocess.run(
        ["colcon", "list"], cwd=WORKSPACE, capture_output=True, text=True, check=True
    ).stdout
    rows = {line.split()[0]: line.split()[-1] for line in listing.splitlines() if line.strip()}
    assert rows == {name: "(ros.ament_python)" for name in PACKAGES}


def test_every_executable_is_installed_where_ros2_run_finds_it() -> None:
    from ament_index_python.packages import get_package_prefix

    prefix = Path(get_package_prefix("surface_following"))
    for name in declared_executables():
        assert (prefix / "lib" / "surface_following" / name).is_file(), name


def declared_executables() -> dict[str, str]:
    """The EXECUTABLES table of surface_following's setup.py, read without running it."""
    tree = ast.parse((PACKAGES["surface_following"] / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
            return ast.literal_eval(node.value)
    raise LookupError("setup.py of surface_following has no EXECUTABLES table")
