"""A node's report of its matched endpoints on ``/graph/matches`` (see ``matching``).

Every node started through ``node_main.run_node``, the recorder and the test probes carry
a `MatchReporter`; ``bringup`` and ``replay --wait-ready`` read the reports (`MatchReports`)
and start only when every pair has matched.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from surface_following import conversions, topics
from surface_following.matching import Endpoint, MatchReport
from surface_following.qos import LATCHED

# rclpy's own topics and the report itself: nobody waits for their matches
NOT_REPORTED = frozenset({"/rosout", "/parameter_events", topics.MATCHES})
REPORT_PERIOD_S = 0.05
# Also published unchanged this often: a transient-local sample does not always reach a
# late-joining reader (seen here: bringup waited 30 s for one node's report, 1 run in ~10).
REPEAT_AFTER_S = 0.5


class MatchReporter:
    """Publishes ``node``'s matched counts (latched) whenever they change, and every
    ``REPEAT_AFTER_S`` anyway.

    ``pending()`` names subscriptions the node is going to create (a recorder that waits
    for a topic's publisher before it subscribes); they are reported as matched 0.
    Polls on a steady clock: with ``use_sim_time`` a ROS timer would wait for ``/clock``.
    """

    def __init__(
        self,
        node: Node,
        pending: Callable[[], Iterable[str]] = tuple,
        period_s: float = REPORT_PERIOD_S,
    ) -> None:
        self._node = node
        self._pending = pending
        self._last: MatchReport | None = None
        self._repeat_every = max(1, round(REPEAT_AFTER_S / period_s))
        self._unchanged = 0
        self._publisher = node.create_publisher(DiagnosticStatus, topics.MATCHES, LATCHED)
        node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.publish()

    def current(self) -> MatchReport:
        """The node's endpoints now, sorted."""
        node = self._node
        endpoints = [
            Endpoint(p.topic_name, "pub", p.get_subscription_count())
            for p in node.publishers
            if p.topic_name not in NOT_REPORTED
        ]
        subscribed = {s.topic_name for s in node.subscriptions}
        endpoints += [
            Endpoint(s.topic_name, "sub", s.get_publisher_count())
            for s in node.subscriptions
            if s.topic_name not in NOT_REPORTED
        ]
        endpoints += [Endpoint(t, "sub", 0) for t in self._pending() if t not in subscribed]
        return MatchReport(node.get_name(), tuple(sorted(endpoints)))

    def publish(self) -> None:
        report = self.current()
        self._unchanged += 1
        if report != self._last or self._unchanged >= self._repeat_every:
            self._publisher.publish(conversions.match_report(report))
            self._last = report
            self._unchanged = 0


class MatchReports:
    """The latest ``/graph/matches`` report of every node (``matching``)."""

    def __init__(self, node: Node) -> None:
        self.latest: dict[str, MatchReport] = {}
        self._log = node.get_logger()
        node.create_subscription(DiagnosticStatus, topics.MATCHES, self._on_report, LATCHED)

    def _on_report(self, message: DiagnosticStatus) -> None:
        try:
            report = conversions.match_report_from_message(message)
        except conversions.MessageError as error:
            self._log.warning(f"ignored: {error}")
            return
        self.latest[report.node] = report
