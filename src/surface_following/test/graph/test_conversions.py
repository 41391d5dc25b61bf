"""Messages ↔ core types round-trip exactly and reject what they cannot convert."""

from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState

from surface_following.graph import conversions
from surface_following.graph.matching import Endpoint, MatchReport
from surface_following_core.phase import Phase
from surface_following_core.task import SupervisorOutput


def test_integer_nanosecond_stamps_round_trip() -> None:
    for stamp in (0, 1, 999_999_999, 1_000_000_000, 123_456_789_012):
        assert conversions.from_time(conversions.to_time(stamp)) == stamp


def test_joint_state_round_trips_in_any_name_order() -> None:
    message = conversions.joint_state(5_000_000, np.array([0.1, 0.2]), np.zeros(2), np.ones(2))
    message.name = list(reversed(message.name))
    message.position = list(reversed(message.position))
    sample = conversions.joint_sample(message)
    assert sample.stamp_ns == 5_000_000
    np.testing.assert_array_equal(sample.position, [0.1, 0.2])  # values follow their names


def test_joint_state_with_unknown_names_is_rejected() -> None:
    message = JointState(name=["shoulder", "elbow"], position=[0.0, 0.0])
    with pytest.raises(conversions.MessageError, match=r"names must be \['joint1', 'joint2'\]"):
        conversions.joint_sample(message)


def test_joint_state_with_nan_effort_is_rejected() -> None:
    message = conversions.joint_state(0, np.zeros(2), np.zeros(2), np.array([math.nan, 0.0]))
    with pytest.raises(conversions.MessageError, match="effort is not finite"):
        conversions.joint_sample(message)


def test_joint_state_with_a_short_field_is_rejected() -> None:
    message = conversions.joint_state(0, np.zeros(2), np.zeros(2), np.zeros(2))
    message.velocity = [0.0]
    with pytest.raises(conversions.MessageError, match="velocity has 1 values for 2 names"):
        conversions.joint_sample(message)


def test_wrench_round_trips() -> None:
    values = np.array([1.0, -2.0, 3.5, 0.1, -0.2, 0.3])
    stamp, back = conversions.wrench_values(conversions.wrench(42, values, "base_link"))
    assert stamp == 42
    np.testing.assert_array_equal(back, values)


def test_wall_pose_round_trips_distance_and_angle() -> None:
    d, alpha = conversions.wall_from_pose(conversions.wall_pose(0, 0.545, 0.3))
    assert d == 0.545
    assert alpha == pytest.approx(0.3, abs=1e-15)


@pytest.mark.parametrize("impact", [None, 2_117_000_000])
def test_supervisor_status_round_trips_through_diagnostics(impact: int | None) -> None:
    output = SupervisorOutput(
        stamp_ns=2_200_000_000,
        phase=Phase.TRANSITION,
        reason="impact: f_n=6.5 N > 5.0 N for 3 samples",
        changed=True,
        wall_shift_m=-0.0047353675781249,
        impact_stamp_ns=impact,
        normal_force_n=6.5,
        normal_velocity_mps=0.05,
    )
    status = conversions.status_from_message(conversions.supervisor_status(output))
    assert status.stamp_ns == output.stamp_ns
    assert status.phase is Phase.TRANSITION
    assert status.reason == output.reason
    assert status.wall_shift_m == output.wall_shift_m  # exact: repr round-trips a float
    assert status.impact_stamp_ns == impact


def test_status_without_the_supervisor_entry_is_rejected() -> None:
    message = conversions.supervisor_status(
        SupervisorOutput(0, Phase.FREE, "start", False, 0.0, None, 0.0, 0.0)
    )
    message.status[0].name = "something_else"
    with pytest.raises(conversions.MessageError, match="holds 0 'phase_supervisor' entries"):
        conversions.status_from_message(message)


def test_match_report_round_trips_through_a_diagnostic_status() -> None:
    report = MatchReport(
        "record",
        (Endpoint("/clock", "sub", 0), Endpoint("/joint_states", "pub", 4)),
    )
    message = conversions.match_report(report)
    assert [kv.key for kv in message.values] == ["sub /clock", "pub /joint_states"]
    assert conversions.match_report_from_message(message) == report


@pytest.mark.parametrize(
    ("key", "value"),
    [("get /clock", "1"), ("pub clock", "1"), ("pub /clock", "-1"), ("pub /clock", "x")],
)
def test_match_report_with_a_foreign_entry_is_rejected(key: str, value: str) -> None:
    message = DiagnosticStatus(name="tool", values=[KeyValue(key=key, value=value)])
    with pytest.raises(conversions.MessageError, match=f"'tool': bad entry '{key}'"):
        conversions.match_report_from_message(message)
