"""``/diagnostics`` summaries: levels, messages, value texts, and the updater's message.

The updater is run on a stand-in node that records what it is asked for (publisher, timer,
clock), so that its topic, QoS, steady clock and message are checked without DDS; the graph
test (test/test_diagnostics.py) shows the four real nodes publishing.
"""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import ClockType
from rclpy.qos import QoSDurabilityPolicy, QoSHistoryPolicy, QoSReliabilityPolicy

from surface_following.graph import contract, diagnostics

VALUES = {"state": "running", "tared": True, "sim_time_s": 1.23456789, "steps": 1234}


class FakeNode:
    """What the Updater uses of a node: its name and clock, one publisher and one timer."""

    def __init__(self, name: str = "ft_sensor", now_ns: int = 7_000_000) -> None:
        self.name = name
        self.now_ns = now_ns
        self.published: list[DiagnosticArray] = []
        self.publisher_args: tuple = ()
        self.timer: tuple[float, Callable[[], None], object] | None = None

    def get_name(self) -> str:
        return self.name

    def get_clock(self) -> SimpleNamespace:
        return SimpleNamespace(now=lambda: SimpleNamespace(nanoseconds=self.now_ns))

    def create_publisher(self, message_type, topic, qos, **_options) -> SimpleNamespace:
        self.publisher_args = (message_type, topic, qos)
        return SimpleNamespace(publish=self.published.append)

    def create_timer(self, period_s, callback, clock=None) -> object:
        self.timer = (period_s, callback, clock)
        return object()


def summary_warn() -> diagnostics.Summary:
    return diagnostics.summarize({"tared": False}, "tared", [(True, "WARN", "not tared")])


# ------------------------------------------------------------------ ROS-free summaries


def test_values_are_written_as_diagnostic_updater_writes_them() -> None:
    assert diagnostics.text(True) == "True"
    assert diagnostics.text(False) == "False"
    assert diagnostics.text(1.23456789) == "1.23457"  # 6 significant digits
    assert diagnostics.text(0.0) == "0"
    assert diagnostics.text(1234) == "1234"
    assert diagnostics.text("CONSTRAINED") == "CONSTRAINED"


def test_without_a_problem_the_summary_is_ok_with_the_ok_message_and_every_value() -> None:
    summary = diagnostics.summarize(VALUES, "running", [(False, "ERROR", "fault")])
    assert summary.level == "OK"
    assert summary.message == "running"
    assert summary.values == (
        ("state", "running"),
        ("tared", "True"),
        ("sim_time_s", "1.23457"),
        ("steps", "1234"),
    )


def test_the_worst_problem_that_holds_sets_the_level_and_leads_the_message() -> None:
    summary = diagnostics.summarize(
        VALUES,
        "running",
        [
            (True, "WARN", "2 unplanned contacts"),
            (False, "ERROR", "not this one"),
            (True, "ERROR", "SAFE_STOP: force limit"),
        ],
    )
    assert summary.level == "ERROR"
    assert summary.message == "SAFE_STOP: force limit; 2 unplanned contacts"


def test_warnings_alone_give_warn() -> None:
    summary = diagnostics.summarize({}, "ok", [(True, "WARN", "a"), (True, "WARN", "b")])
    assert (summary.level, summary.message) == ("WARN", "a; b")


def test_a_level_the_node_sets_is_kept() -> None:
    summary = diagnostics.summary_of("ERROR", "braking: fault command_timeout", {"step": 3})
    assert summary == diagnostics.Summary(
        "ERROR", "braking: fault command_timeout", (("step", "3"),)
    )


# ------------------------------------------------------------------ the message


def test_the_status_is_named_node_colon_task_with_its_level_hardware_and_values() -> None:
    entry = diagnostics.status("ft_sensor", "F/T pipeline", "sim_ft_sensor", summary_warn())
    assert entry.name == "ft_sensor: F/T pipeline"  # diagnostic_updater's "<node>: <task>"
    assert entry.level == DiagnosticStatus.WARN == b"\x01"
    assert entry.message == "not tared"
    assert entry.hardware_id == "sim_ft_sensor"
    assert [(kv.key, kv.value) for kv in entry.values] == [("tared", "False")]


def test_the_levels_are_diagnostic_status_bytes_in_increasing_severity() -> None:
    assert list(diagnostics.LEVELS.values()) == [b"\x00", b"\x01", b"\x02"]


def test_every_node_of_the_graph_has_a_task_and_a_hardware_id() -> None:
    assert set(diagnostics.TASKS) == set(contract.NODES)
    for task, hardware_id in diagnostics.TASKS.values():
        assert task
        assert hardware_id
    assert diagnostics.TASKS[contract.PHASE_SUPERVISOR][1] == "none"  # no device


# ------------------------------------------------------------------ the updater


def test_the_updater_publishes_on_diagnostics_with_diagnostic_updaters_qos() -> None:
    node = FakeNode()
    diagnostics.Updater(node, contract.FT_SENSOR, summary_warn, 1.0)
    message_type, topic, qos = node.publisher_args
    assert message_type is DiagnosticArray
    assert topic == "/diagnostics"  # absolute: not moved by a namespace
    assert qos.depth == 1
    assert qos.history == QoSHistoryPolicy.KEEP_LAST
    assert qos.reliability == QoSReliabilityPolicy.RELIABLE
    assert qos.durability == QoSDurabilityPolicy.VOLATILE


def test_the_updater_runs_on_the_steady_clock_at_the_period_given() -> None:
    node = FakeNode()
    diagnostics.Updater(node, contract.FT_SENSOR, summary_warn, 2.5)
    period_s, _callback, clock = node.timer
    assert period_s == 2.5
    assert clock.clock_type == ClockType.STEADY_TIME  # a paused /clock still reports


def test_each_tick_publishes_one_status_named_after_the_node_stamped_by_its_clock() -> None:
    node = FakeNode(name="ft_sensor_left", now_ns=3_000_000_007)
    diagnostics.Updater(node, contract.FT_SENSOR, summary_warn, 1.0)
    node.timer[1]()  # the timer fires
    (message,) = node.published
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (3, 7)
    (entry,) = message.status
    assert entry.name == "ft_sensor_left: F/T pipeline"  # the node's own (remapped) name
    assert entry.hardware_id == "sim_ft_sensor"
    assert entry.level == DiagnosticStatus.WARN


def test_a_given_stamp_replaces_the_nodes_clock() -> None:
    node = FakeNode(now_ns=5)
    diagnostics.Updater(node, contract.ARM_SIM, summary_warn, 1.0, stamp_ns=lambda: 2_500_000)
    node.timer[1]()
    assert node.published[0].header.stamp.nanosec == 2_500_000


def test_publish_final_publishes_once_for_a_node_with_an_updater_and_skips_others() -> None:
    node = FakeNode()
    node.diagnostics = diagnostics.Updater(node, contract.FT_SENSOR, summary_warn, 1.0)
    diagnostics.publish_final(node)
    assert len(node.published) == 1
    bare = FakeNode()
    diagnostics.publish_final(bare)
    assert bare.published == []


def test_an_unknown_role_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="'camera'"):
        diagnostics.Updater(FakeNode(), "camera", summary_warn, 1.0)
