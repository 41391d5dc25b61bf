"""A node's report of its matched endpoints on ``/_graph/matches`` (see ``matching``).

Every node started through ``node_main.run_node``, the recorder, ``bringup``, ``replay`` and
the test probes carry a `MatchReporter`; ``bringup``, ``replay --wait-ready`` and an
``arm_sim`` started by hand read the reports (`MatchReports`) and start only when every
pair has matched. (The topic is hidden: ``record --all`` leaves it out.)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile

from surface_following.graph import conversions, matching, topics
from surface_following.graph.matching import Endpoint, Kind, MatchReport
from surface_following.graph.qos import LATCHED

# rclpy's own topics and the report itself: nobody waits for their matches
NOT_REPORTED = frozenset({"/rosout", "/parameter_events", topics.MATCHES})
REPORT_PERIOD_S = 0.05
# Also published unchanged this often, so that a report lost on the way is replaced and a
# reporter that has gone can be told from one that is quiet.
REPEAT_AFTER_S = 0.5
# A report older than this is from a process that has gone (or stalled): it does not count.
REPORT_EXPIRY_S = 4 * REPEAT_AFTER_S
# Every writer's latest report, kept until taken: a depth of 1 on this keyless topic would
# let one node's report overwrite another's before the callback took it.
READER_QOS = QoSProfile(
    history=LATCHED.history,
    depth=100,
    reliability=LATCHED.reliability,
    durability=LATCHED.durability,
)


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
    """The latest, unexpired ``/_graph/matches`` report of every node (``matching``), with
    ``own``'s report of this node itself (its readers count like anyone's)."""

    def __init__(self, node: Node, own: MatchReporter | None = None) -> None:
        self._node = node
        self._own = own
        self._received: dict[str, tuple[float, MatchReport]] = {}
        node.create_subscription(DiagnosticStatus, topics.MATCHES, self._on_report, READER_QOS)

    @property
    def latest(self) -> dict[str, MatchReport]:
        now = time.monotonic()
        reports = {
            name: report
            for name, (arrived, report) in self._received.items()
            if now - arrived <= REPORT_EXPIRY_S
        }
        if self._own is not None:
            report = self._own.current()
            reports[report.node] = report
        return reports

    def missing(
        self, required: Sequence[str], expected: Mapping[str, tuple[int, int]]
    ) -> list[str]:
        """What keeps a start waiting: ``matching.unmatched`` over the latest reports, with
        the endpoints this node's discovery shows for ``required`` on ``expected``'s topics."""
        return matching.unmatched(
            self.latest, required, expected, self.discovered(expected, required)
        )

    def received_at(self, node: str) -> float | None:
        """When ``node``'s latest report arrived (``time.monotonic``), expired or not."""
        entry = self._received.get(node)
        return None if entry is None else entry[0]

    def discovered(
        self, topic_names: Iterable[str], nodes: Iterable[str]
    ) -> list[tuple[str, str, Kind]]:
        """``(node, topic, kind)`` of every endpoint of ``nodes`` on ``topic_names`` that
        this node's discovery shows (a report must hold each of them)."""
        wanted = set(nodes)
        found: list[tuple[str, str, Kind]] = []
        for topic in topic_names:
            for info in self._node.get_publishers_info_by_topic(topic):
                if info.node_name in wanted:
                    found.append((info.node_name, topic, "pub"))
            for info in self._node.get_subscriptions_info_by_topic(topic):
                if info.node_name in wanted:
                    found.append((info.node_name, topic, "sub"))
        return found

    def _on_report(self, message: DiagnosticStatus) -> None:
        try:
            report = conversions.match_report_from_message(message)
        except conversions.MessageError as error:
            self._node.get_logger().warning(f"ignored: {error}")
            return
        self._received[report.node] = (time.monotonic(), report)
