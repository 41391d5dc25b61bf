"""MatchReports: a report counts until it is REPORT_EXPIRY_S old, measured on an injected clock.

The integration test (test/test_match_report.py) shows a gone node's report expiring over
real DDS; when it expires is tested here, where time is a number the test sets.
"""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import pytest

from surface_following.graph import conversions, match_report
from surface_following.graph.match_report import REPEAT_AFTER_S, REPORT_EXPIRY_S, MatchReports
from surface_following.graph.matching import Endpoint, MatchReport

REPORT = MatchReport("leaves", (Endpoint("/joint_states", "sub", 1),))


class FakeNode:
    """What MatchReports uses of a node: one subscription, whose callback the test calls."""

    def __init__(self) -> None:
        self.deliver: Callable | None = None

    def create_subscription(self, _type, _topic, callback, _qos) -> None:
        self.deliver = callback


@pytest.fixture
def clock(monkeypatch) -> SimpleNamespace:
    """``clock.now`` [s] is what ``time.monotonic()`` returns inside match_report."""
    clock = SimpleNamespace(now=100.0)
    monkeypatch.setattr(match_report, "time", SimpleNamespace(monotonic=lambda: clock.now))
    return clock


def test_a_report_counts_until_it_is_report_expiry_s_old(clock) -> None:
    node = FakeNode()
    reports = MatchReports(node)
    node.deliver(conversions.match_report(REPORT))
    clock.now += REPORT_EXPIRY_S
    assert reports.latest == {"leaves": REPORT}
    clock.now += 1e-6
    assert reports.latest == {}
    assert reports.received_at("leaves") == pytest.approx(100.0)  # kept, expired or not


def test_a_missed_repeat_does_not_expire_a_report(clock) -> None:
    assert REPORT_EXPIRY_S > 2 * REPEAT_AFTER_S  # one repeat lost in transit is survived
    node = FakeNode()
    reports = MatchReports(node)
    node.deliver(conversions.match_report(REPORT))
    clock.now += 2 * REPEAT_AFTER_S  # the repeat after REPEAT_AFTER_S never came
    assert "leaves" in reports.latest


def test_each_repeat_restarts_the_expiry(clock) -> None:
    node = FakeNode()
    reports = MatchReports(node)
    node.deliver(conversions.match_report(REPORT))
    clock.now += REPEAT_AFTER_S
    node.deliver(conversions.match_report(REPORT))
    clock.now += REPORT_EXPIRY_S
    assert "leaves" in reports.latest
    clock.now += 1e-6
    assert "leaves" not in reports.latest
