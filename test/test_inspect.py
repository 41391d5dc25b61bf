"""topics, echo, hz against live publishers over Fast DDS, in this session's own domain.

A publisher node in the test process offers a 20 Hz stamped topic and a latched one; the
tools run as separate processes, as a user runs them.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator

import pytest
import rclpy
import yaml
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSProfile, QoSReliabilityPolicy
from std_msgs.msg import String

from surface_following.cli.smoke import payload
from surface_following.graph import conversions
from surface_following.graph.qos import LATCHED

TOOLS = [sys.executable, "-m", "surface_following.cli.inspect_tools"]
POINT = "/inspect_test/point"
LATCHED_TOPIC = "/inspect_test/latched"
RATE_HZ = 20.0
PERIOD_NS = 50_000_000
POINT_QOS = QoSProfile(depth=10, reliability=QoSReliabilityPolicy.RELIABLE)


class Publishers:
    """``POINT`` at 20 Hz (stamp k·50 ms, x = k, y = 2k) and ``LATCHED_TOPIC`` once."""

    def __init__(self) -> None:
        self._context = rclpy.Context()
        rclpy.init(context=self._context, args=[])
        self.node = rclpy.create_node(
            "inspect_test_publisher", context=self._context, start_parameter_services=False
        )
        self._points = self.node.create_publisher(PointStamped, POINT, POINT_QOS)
        latched = self.node.create_publisher(String, LATCHED_TOPIC, LATCHED)
        latched.publish(String(data="latched hello"))
        # a subscriber of the latched topic, so that `topics` has one to count
        self.node.create_subscription(String, LATCHED_TOPIC, lambda _: None, LATCHED)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._publish, daemon=True)
        self._thread.start()

    def _publish(self) -> None:
        start = time.monotonic()
        k = 0
        while not self._stop.is_set():
            message = PointStamped()
            message.header.stamp = conversions.to_time(k * PERIOD_NS)
            message.point.x, message.point.y = float(k), 2.0 * k
            self._points.publish(message)
            k += 1
            # an absolute schedule: a late message does not delay the ones after it
            self._stop.wait(max(0.0, start + k / RATE_HZ - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)


@pytest.fixture(scope="module")
def publishers() -> Iterator[Publishers]:
    running = Publishers()
    yield running
    running.close()


def tool(*arguments: str, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*TOOLS, *arguments], capture_output=True, text=True, timeout=timeout_s)


def documents(text: str) -> list:
    assert text.endswith("---\n"), text
    return [yaml.safe_load(part) for part in text.split("---\n")[:-1]]


def test_echo_once_prints_the_first_smoke_message_as_a_yaml_document() -> None:
    talker = subprocess.Popen(
        [sys.executable, "-m", "surface_following.cli.smoke", "talk", "--count", "1"],
        stdout=subprocess.DEVNULL,
    )
    try:
        result = tool("echo", "/smoke/chatter", "--once", "--timeout", "30", "--max-wait", "60")
    finally:
        talker.wait(timeout=60)
    assert result.returncode == 0, result.stderr
    assert talker.returncode == 0
    # the talker starts once echo's subscription matched: echo sees message 0 first
    assert result.stdout == f"data: {payload(0)}\n---\n"


def test_echo_prints_a_selected_field_of_consecutive_messages(publishers) -> None:
    result = tool(
        "echo", POINT, "--count", "3", "--field", "point", "--timeout", "30", "--max-wait", "60"
    )
    assert result.returncode == 0, result.stderr
    points = documents(result.stdout)
    assert len(points) == 3
    first = points[0]["x"]
    assert points == [{"x": first + i, "y": 2.0 * (first + i), "z": 0.0} for i in range(3)]


def test_echo_takes_the_publishers_durability_and_gets_a_latched_message(publishers) -> None:
    result = tool("echo", LATCHED_TOPIC, "--once", "--timeout", "30", "--max-wait", "60")
    assert result.returncode == 0, result.stderr
    assert result.stdout == "data: latched hello\n---\n"


def test_echo_refuses_a_field_the_type_does_not_have(publishers) -> None:
    result = tool("echo", POINT, "--field", "point.w", "--timeout", "30")
    assert result.returncode == 1
    assert "point of type geometry_msgs/msg/Point has no field 'w'; fields: x, y, z" in (
        result.stderr
    )


def test_an_unknown_topic_fails_listing_the_topics_there_are(publishers) -> None:
    for name in ("echo", "hz"):
        result = tool(name, "/inspect_test/nope", "--timeout", "5")
        assert result.returncode == 1, result.stdout
        assert f"{name}: error: topic /inspect_test/nope did not appear within 5 s" in (
            result.stderr
        )
        assert POINT in result.stderr
        assert "Traceback" not in result.stderr


def table(text: str) -> dict[str, tuple[str, int, int]]:
    lines = text.splitlines()
    assert lines[0].split() == ["TOPIC", "TYPE", "PUBS", "SUBS"]
    rows = {}
    for line in lines[1:]:
        name, type_name, pubs, subs = line.split()
        rows[name] = (type_name, int(pubs), int(subs))
    return rows


def test_topics_lists_types_and_counts_without_counting_itself(publishers) -> None:
    result = tool("topics", "--spin-time", "10")
    assert result.returncode == 0, result.stderr
    rows = table(result.stdout)
    assert rows[POINT] == ("geometry_msgs/msg/PointStamped", 1, 0)
    assert rows[LATCHED_TOPIC] == ("std_msgs/msg/String", 1, 1)
    # one node publishes parameter events: the publisher fixture's, not the tool's own
    assert rows["/parameter_events"] == ("rcl_interfaces/msg/ParameterEvent", 1, 0)


def test_topics_with_a_name_shows_each_endpoint_and_its_qos(publishers) -> None:
    result = tool("topics", LATCHED_TOPIC, "--spin-time", "10")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[:3] == [f"Topic: {LATCHED_TOPIC}", "Type: std_msgs/msg/String", "Publishers: 1"]
    endpoint = "/inspect_test_publisher  reliability=reliable durability=transient_local"
    assert lines[3:] == [f"  {endpoint}", "Subscribers: 1", f"  {endpoint}"]


def test_hz_from_header_stamps_measures_the_stamped_rate_exactly(publishers) -> None:
    result = tool(
        "hz", POINT, "--use-header-stamp", "--messages", "21", "--window", "21", "--max-wait", "60"
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[-2:] == [
        "average rate: 20.000",
        "\tmin: 0.050s max: 0.050s std dev: 0.00000s window: 21",
    ]


def test_hz_from_receive_times_reports_a_rate_over_the_whole_window(publishers) -> None:
    # Receive times depend on the machine's load, so the value is not asserted here; the
    # statistics from given times are tested in test_inspect_tools (RateWindow).
    result = tool("hz", POINT, "--messages", "41", "--window", "41", "--max-wait", "60")
    assert result.returncode == 0, result.stderr
    rate, spread = result.stdout.splitlines()[-2:]
    assert rate.startswith("average rate: ")
    assert float(rate.removeprefix("average rate: ")) > 0.0
    assert spread.endswith("window: 41")
