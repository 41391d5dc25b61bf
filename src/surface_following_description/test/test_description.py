"""The installed URDF carries the paper's motor limits and the F/T sensor joint."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from ament_index_python.packages import get_package_share_directory


def installed_urdf(name: str) -> Path:
    return Path(get_package_share_directory("surface_following_description")) / "urdf" / name


def test_urdf_files_are_found_through_the_ament_index() -> None:
    assert installed_urdf("two_link_arm.urdf").is_file()
    assert installed_urdf("wall.urdf").is_file()


def test_joint_limits_are_the_nsk_motors_of_the_paper() -> None:
    robot = ET.parse(installed_urdf("two_link_arm.urdf")).getroot()
    limits = {
        joint.get("name"): joint.find("limit")
        for joint in robot.iter("joint")
        if joint.get("type") == "revolute"
    }
    assert set(limits) == {"joint1", "joint2"}
    assert float(limits["joint1"].get("effort")) == 245.0
    assert float(limits["joint2"].get("effort")) == 40.0
    for limit in limits.values():
        assert math.isclose(float(limit.get("velocity")), 3 * 2 * math.pi, rel_tol=1e-3)


def test_ft_sensor_is_a_fixed_joint_between_link2_and_the_tool() -> None:
    robot = ET.parse(installed_urdf("two_link_arm.urdf")).getroot()
    joints = {joint.get("name"): joint for joint in robot.iter("joint")}
    sensor = joints["ft_sensor_joint"]
    assert sensor.get("type") == "fixed"
    assert sensor.find("parent").get("link") == "link2"
    assert sensor.find("child").get("link") == "ft_sensor_link"
