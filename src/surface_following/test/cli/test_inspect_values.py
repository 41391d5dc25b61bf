"""Tests of the inspection tools' message helpers: YAML, field paths, types, stamps, rates."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import ByteMultiArray, String, UInt8MultiArray

from surface_following.cli.inspect_values import (
    InspectError,
    MessageTypeError,
    RateWindow,
    check_field_path,
    has_leading_stamp,
    message_class,
    parse_field_path,
    select_field,
    stamp_from_cdr,
    to_plain,
    to_yaml,
    type_name_of,
)
from surface_following.graph import conversions


def joint_state() -> JointState:
    return conversions.joint_state(
        1_500_000_000, np.array([0.1, -0.2]), np.array([0.0, 1.5]), np.array([2.0, 3.0])
    )


def test_a_joint_state_prints_as_ros2_topic_echo_prints_it() -> None:
    assert to_yaml(joint_state()) == (
        "header:\n"
        "  stamp:\n"
        "    sec: 1\n"
        "    nanosec: 500000000\n"
        "  frame_id: base_link\n"
        "name:\n"
        "- joint1\n"
        "- joint2\n"
        "position:\n"
        "- 0.1\n"
        "- -0.2\n"
        "velocity:\n"
        "- 0.0\n"
        "- 1.5\n"
        "effort:\n"
        "- 2.0\n"
        "- 3.0\n"
    )


def test_flow_style_puts_a_message_on_one_line() -> None:
    assert to_yaml(joint_state(), flow_style=True) == (
        "{header: {stamp: {sec: 1, nanosec: 500000000}, frame_id: base_link}, "
        "name: [joint1, joint2], position: [0.1, -0.2], velocity: [0.0, 1.5], "
        "effort: [2.0, 3.0]}\n"
    )


def test_nested_messages_and_sequences_of_messages_become_mappings_in_field_order() -> None:
    array = DiagnosticArray()
    array.header.stamp = conversions.to_time(3)
    array.status = [
        DiagnosticStatus(level=DiagnosticStatus.WARN, name="x", values=[KeyValue(key="a")])
    ]
    plain = to_plain(array)
    assert list(plain) == ["header", "status"]
    assert plain["status"] == [
        {
            "level": 1,
            "name": "x",
            "message": "",
            "hardware_id": "",
            "values": [{"key": "a", "value": ""}],
        }
    ]
    assert yaml.safe_load(to_yaml(array)) == plain


def test_numeric_arrays_become_lists_of_python_numbers() -> None:
    covariance = to_plain(Imu(orientation_covariance=np.arange(9.0)))["orientation_covariance"]
    assert covariance == [float(i) for i in range(9)]
    assert all(type(value) is float for value in covariance)
    assert to_plain(UInt8MultiArray(data=[1, 255]))["data"] == [1, 255]
    assert to_plain(ByteMultiArray(data=[b"\x01", b"\xff"]))["data"] == [1, 255]


def test_scalars_print_without_a_document_end_marker() -> None:
    assert to_yaml("hello") == "hello\n"
    assert to_yaml(5) == "5\n"
    assert to_yaml(String(data="1.5")) == "data: '1.5'\n"


def test_a_field_path_selects_a_nested_field() -> None:
    message = WrenchStamped()
    message.wrench.force.x = 4.5
    path = parse_field_path("wrench.force")
    check_field_path(WrenchStamped, path)
    assert to_plain(select_field(message, path)) == {"x": 4.5, "y": 0.0, "z": 0.0}
    check_field_path(WrenchStamped, ["header", "stamp", "sec"])
    assert select_field(message, ["wrench", "force", "x"]) == 4.5


def test_an_unknown_field_names_the_fields_there_are() -> None:
    with pytest.raises(InspectError, match=r"wrench of type geometry_msgs/msg/Wrench has no "):
        check_field_path(WrenchStamped, ["wrench", "forces"])
    with pytest.raises(InspectError, match="fields: force, torque"):
        check_field_path(WrenchStamped, ["wrench", "forces"])


def test_a_field_path_cannot_go_below_a_scalar_or_into_a_sequence() -> None:
    with pytest.raises(InspectError, match=r"'header\.stamp\.sec' is not a message"):
        check_field_path(WrenchStamped, ["header", "stamp", "sec", "x"])
    with pytest.raises(InspectError, match="'status' is not a message"):
        check_field_path(DiagnosticArray, ["status", "name"])


@pytest.mark.parametrize("text", ["a..b", ".a", "a.", "a.1b", "a-b"])
def test_a_malformed_field_path_is_refused(text: str) -> None:
    with pytest.raises(InspectError, match="field names separated by dots"):
        parse_field_path(text)


def test_message_types_load_by_their_ros_names() -> None:
    assert message_class("sensor_msgs/msg/JointState") is JointState
    assert message_class("sensor_msgs/JointState") is JointState
    assert type_name_of(JointState) == "sensor_msgs/msg/JointState"


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("JointState", "is not of the form pkg/msg/Type"),
        ("no_such_msgs/msg/X", "package 'no_such_msgs' is not installed"),
        ("sensor_msgs/msg/NoSuchType", "'sensor_msgs.msg' has no NoSuchType"),
    ],
)
def test_an_unknown_message_type_is_named(name: str, message: str) -> None:
    with pytest.raises(MessageTypeError, match=message):
        message_class(name)


def test_stamps_are_read_from_serialised_messages_without_deserialising() -> None:
    wrench = WrenchStamped()
    wrench.header.stamp = conversions.to_time(7_000_000_009)
    assert stamp_from_cdr(serialize_message(wrench)) == 7_000_000_009
    clock = conversions.clock(123_456_789_012)
    assert stamp_from_cdr(serialize_message(clock)) == 123_456_789_012
    assert has_leading_stamp(WrenchStamped)
    assert has_leading_stamp(Clock)
    assert not has_leading_stamp(String)
    with pytest.raises(InspectError, match="holds no stamp"):
        stamp_from_cdr(b"\x00\x01\x00\x00")


def test_a_regular_stream_has_its_rate_and_no_spread() -> None:
    window = RateWindow(100)
    for k in range(41):
        window.add(k * 50_000_000)
    stats = window.stats()
    assert stats.rate_hz == pytest.approx(20.0)
    assert stats.min_s == pytest.approx(0.05)
    assert stats.max_s == pytest.approx(0.05)
    assert stats.std_s == pytest.approx(0.0, abs=1e-12)
    assert stats.window == 41


def test_the_rate_window_keeps_only_the_last_messages() -> None:
    window = RateWindow(3)
    for t_ns in (0, 100_000_000, 300_000_000, 400_000_000):  # periods 0.1, 0.2, 0.1
        window.add(t_ns)
    stats = window.stats()  # window: 0.1, 0.3, 0.4 s -> periods 0.2, 0.1
    assert stats.window == 3
    assert stats.rate_hz == pytest.approx(1.0 / 0.15)
    assert (stats.min_s, stats.max_s) == pytest.approx((0.1, 0.2))
    assert stats.std_s == pytest.approx(0.05)
    assert "average rate: 6.667" in stats.format()


def test_no_rate_before_two_messages_or_from_repeated_stamps() -> None:
    window = RateWindow(10)
    assert window.stats() is None
    window.add(5)
    assert window.stats() is None
    window.add(5)
    assert window.stats() is None
    with pytest.raises(InspectError, match="at least 2 messages"):
        RateWindow(1)
