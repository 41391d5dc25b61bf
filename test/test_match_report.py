"""Match reports travel over real DDS: every node's arrives, counts are true, gone ones expire."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from recording import wait_until
from spinner import Spinner
from std_msgs.msg import String

from surface_following.graph.match_report import REPORT_EXPIRY_S, MatchReporter, MatchReports
from surface_following.graph.matching import Endpoint
from surface_following.graph.qos import LOCKSTEP

TOPIC = "/match_report_test/data"


@pytest.fixture
def spinner() -> Iterator[Spinner]:
    spinner = Spinner()
    yield spinner
    spinner.close()


def test_every_nodes_report_reaches_the_reader_with_its_true_counts(spinner) -> None:
    reader = MatchReports(spinner.node("reader"))
    writer = spinner.node("writer")
    writer.create_publisher(String, TOPIC, LOCKSTEP)
    MatchReporter(writer)
    for k in range(4):
        node = spinner.node(f"listener_{k}")
        node.create_subscription(String, TOPIC, lambda _m: None, LOCKSTEP)
        MatchReporter(node, pending=lambda: ["/match_report_test/later"])
    expected = {
        "writer": (Endpoint(TOPIC, "pub", 4),),
        **{
            f"listener_{k}": (
                Endpoint(TOPIC, "sub", 1),
                Endpoint("/match_report_test/later", "sub", 0),
            )
            for k in range(4)
        },
    }

    def reported() -> dict:
        return {name: r.endpoints for name, r in reader.latest.items() if name in expected}

    assert wait_until(lambda: reported() == expected, 20.0), reported()


def test_the_report_of_a_node_that_has_gone_expires(spinner) -> None:
    reader = MatchReports(spinner.node("reader"))
    stays, leaves = spinner.node("stays"), spinner.node("leaves")
    MatchReporter(stays)
    MatchReporter(leaves)
    assert wait_until(lambda: {"stays", "leaves"} <= set(reader.latest), 20.0)
    spinner.executor.remove_node(leaves)
    leaves.destroy_node()
    # when it expires (REPORT_EXPIRY_S after its last report, not at a missed repeat) is
    # tested with an injected clock in src/surface_following/test/graph/test_match_reports.py
    assert wait_until(lambda: "leaves" not in reader.latest, timeout_s=REPORT_EXPIRY_S + 30.0)
    assert "stays" in reader.latest  # repeated every REPEAT_AFTER_S, so never stale


def test_a_reader_with_its_own_reporter_includes_itself(spinner) -> None:
    node = spinner.node("tool")
    topic = "/match_report_test/nobody_publishes"  # not TOPIC: an earlier test's writer
    node.create_subscription(String, topic, lambda _m: None, LOCKSTEP)  # may linger
    reports = MatchReports(node, own=MatchReporter(node))
    assert reports.latest["tool"].endpoints == (Endpoint(topic, "sub", 0),)
