"""The shared joint, link and frame names are those of the arm's URDF."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from surface_following_core.names import (
    BASE_FRAME,
    JOINT_NAMES,
    SENSOR_FRAME,
    SENSOR_JOINT,
    TIP_LINK,
)

ARM_URDF = (
    Path(__file__).resolve().parents[2]
    / "surface_following_description"
    / "urdf"
    / "two_link_arm.urdf"
)


def _joints() -> dict[str, ET.Element]:
    return {joint.get("name", ""): joint for joint in ET.parse(ARM_URDF).getroot().iter("joint")}


def _parent_and_child(joint: ET.Element) -> tuple[str | None, str | None]:
    parent, child = joint.find("parent"), joint.find("child")
    assert parent is not None
    assert child is not None
    return parent.get("link"), child.get("link")


def test_joint_names_are_the_revolute_chain_from_the_base_link() -> None:
    joints = _joints()
    first, second = (joints[name] for name in JOINT_NAMES)
    assert first.get("type") == "revolute"
    assert second.get("type") == "revolute"
    assert _parent_and_child(first)[0] == BASE_FRAME
    assert _parent_and_child(second)[0] == _parent_and_child(first)[1]


def test_sensor_frame_is_the_child_of_the_fixed_sensor_joint_on_link_2() -> None:
    joints = _joints()
    sensor = joints[SENSOR_JOINT]
    assert sensor.get("type") == "fixed"
    parent, child = _parent_and_child(sensor)
    assert parent == _parent_and_child(joints[JOINT_NAMES[1]])[1]
    assert child == SENSOR_FRAME


def test_tip_link_hangs_from_the_sensor_frame() -> None:
    children = {_parent_and_child(joint)[1]: joint for joint in _joints().values()}
    assert _parent_and_child(children[TIP_LINK])[0] == SENSOR_FRAME


def test_base_frame_is_the_root_link() -> None:
    children = {_parent_and_child(joint)[1] for joint in _joints().values()}
    links = {link.get("name") for link in ET.parse(ARM_URDF).getroot().iter("link")}
    assert links - children == {BASE_FRAME}
