"""replay: publish a rosbag2 bag's messages with their recorded timing (ros2 bag play).

``replay BAG [--rate R] [--topics T ...] [--remap A:=B ...] [--loop] [--clock|--no-clock]``
publishes the serialised messages as recorded (no deserialisation), in the bag's
log-time order, at ``bag time / R`` (``--rate max``: as fast as the pacing below allows).
Each topic is offered with the QoS its recorder saw (``offered_qos_profiles`` of the bag's
metadata; reliable/volatile keep-last 1000 where it holds none).

``/clock``: by default the bag's own ``/clock`` topic is replayed when it is among the
replayed topics; otherwise ``/clock`` is generated from the bag's log timestamps at
``--clock-hz``. ``--clock`` always generates it (and leaves a recorded ``/clock`` out),
``--no-clock`` publishes none.

Reliable keep-last subscribers (the graph's topics: depth 1000) lose messages when they fall
more than ``depth`` behind. Two ways to replay without loss:

- ``--rate R`` low enough for the slowest subscriber, or
- ``--follow TOPIC --follow-lead S``: a message stamped ``s`` (header stamp, or the time of
  a ``/clock`` message) is held until a message stamped at least ``s − S`` has arrived on
  ``TOPIC`` (e.g. the last node's output). The consumers then never fall more than ``S`` of
  stamp time behind, whatever the CPU load: lossless, and as fast as they can go. Only
  the chain that feeds ``TOPIC`` is held back: another subscriber of a fast topic (an echo
  of the 3 kHz wrench) still loses messages if it is slower than that chain.

Acknowledgements are not used for pacing: Fast DDS acknowledges on its heartbeat period
(~2 s measured), so a writer that waited for them would crawl. At the end the replay waits
(``--ack-timeout``) until every reliable subscriber acknowledged everything, so the last
messages are delivered before it exits.

``--wait-subscriber TOPIC`` (repeatable: once per expected subscriber) holds the start until
that many subscriptions matched the replay's publisher of ``TOPIC``. ``--wait-ready NODE``
(repeatable) holds it until NODE has reported (``/_graph/matches``) that its own readers
matched the replay's writers too, and its other endpoints their counterparts: a reader
that has not yet matched a writer drops what that writer sends.

Exit codes: 0 done, 1 timed out waiting (subscribers, the followed topic), 2 bad input (not
a bag, a truncated bag — ``bag repair`` rebuilds it —, ``metadata.yaml`` disagreeing with
the MCAP file, a message type that is not installed, unknown topic, malformed
``--remap``), 130 interrupted. Errors are one ``replay: error:`` line.

The bag is read with the one reader (``bags.open_bag``). This module is ~630 lines: the
three parts of one tool (the bag's topics and QoS, the publishing node with its pacing,
the command line) read best together and none is long.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.validate_full_topic_name import validate_full_topic_name
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosReliability
from rosgraph_msgs.msg import Clock

from surface_following import bags
from surface_following.bags import Bag, BagError, RawMessage
from surface_following.cli import inspect_graph, inspect_tools
from surface_following.cli.inspect_tools import InspectError, MessageTypeError
from surface_following.graph import dds_profile
from surface_following.graph.match_report import MatchReporter, MatchReports
from surface_following_core.units import NS_PER_S

CLOCK_TOPIC = "/clock"
DEFAULT_DEPTH = 1000
EXIT_OK = 0
EXIT_TIMEOUT = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 130
SPIN_EVERY = 200  # messages between two looks at incoming follow messages and shutdown


class ReplayError(RuntimeError):
    """A replay that cannot start or finish; ``code`` is the process exit code."""

    def __init__(self, message: str, code: int = EXIT_INPUT) -> None:
        super().__init__(message)
        self.code = code


# --- the bag ---


@dataclass(frozen=True)
class ReplayTopic:
    """One recorded topic: type, the QoS to offer, its message count in the bag."""

    name: str
    type_name: str
    qos: QoSProfile
    message_count: int


def qos_from_offers(offers: Sequence[Qos]) -> QoSProfile:
    """The profile to offer for a topic recorded with these publishers' offered QoS.

    Reliable unless a recorded publisher was best effort; transient local only if every
    one was; keep-last with the largest recorded depth (1000 when discovery did not tell
    the depth, as for bags recorded from remote publishers).
    """
    if not offers:
        return QoSProfile(
            history=QoSHistoryPolicy.KEEP_LAST,
            depth=DEFAULT_DEPTH,
            reliability=QoSReliabilityPolicy.RELIABLE,
            durability=QoSDurabilityPolicy.VOLATILE,
        )
    best_effort = any(q.reliability == QosReliability.BEST_EFFORT for q in offers)
    latched = all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offers)
    keep_all = all(q.history == QosHistory.KEEP_ALL for q in offers)
    depths = [q.depth for q in offers if q.history == QosHistory.KEEP_LAST and q.depth > 0]
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_ALL if keep_all else QoSHistoryPolicy.KEEP_LAST,
        depth=max(depths) if depths else DEFAULT_DEPTH,
        reliability=(
            QoSReliabilityPolicy.BEST_EFFORT if best_effort else QoSReliabilityPolicy.RELIABLE
        ),
        durability=(
            QoSDurabilityPolicy.TRANSIENT_LOCAL if latched else QoSDurabilityPolicy.VOLATILE
        ),
    )


def open_bag(path: Path) -> tuple[Bag, dict[str, ReplayTopic]]:
    """Open a rosbag2 directory (or a bare ``.mcap`` file) and list its topics.

    The bag must be complete: a truncated one (``bag repair`` rebuilds it), metadata.yaml
    disagreeing with the MCAP file, a topic recorded with several types are refused.
    """
    try:
        bag = bags.open_bag(path, bare_file=True)
    except BagError as error:
        raise ReplayError(f"bag {error}") from None
    topics = {
        name: ReplayTopic(
            name=name,
            type_name=topic.msgtype,
            qos=qos_from_offers(topic.offered_qos),
            message_count=topic.message_count,
        )
        for name, topic in bag.topics.items()
    }
    return bag, topics


def normalise(topic: str) -> str:
    return topic if topic.startswith("/") else f"/{topic}"


def select_topics(requested: Sequence[str] | None, available: Sequence[str]) -> list[str]:
    """The requested topics (all when None), each checked against the bag."""
    if not requested:
        return sorted(available)
    chosen = [normalise(t) for t in requested]
    unknown = [t for t in chosen if t not in available]
    if unknown:
        raise ReplayError(
            f"--topics: {', '.join(unknown)} not in the bag; "
            f"it holds: {', '.join(sorted(available))}"
        )
    return sorted(set(chosen))


def parse_remaps(texts: Sequence[str], replayed: Sequence[str]) -> dict[str, str]:
    """``FROM:=TO`` pairs → {bag topic: published topic}, each one checked."""
    remaps: dict[str, str] = {}
    for text in texts:
        source, sep, target = text.partition(":=")
        if not sep or not source.strip() or not target.strip():
            raise ReplayError(f"--remap {text!r} must be written FROM:=TO, e.g. /a:=/b")
        source, target = normalise(source.strip()), normalise(target.strip())
        if source not in replayed:
            raise ReplayError(
                f"--remap {text!r}: {source} is not a replayed topic; "
                f"replayed: {', '.join(replayed)}"
            )
        try:
            validate_full_topic_name(target)
        except InvalidTopicNameException as error:
            reason = str(error).splitlines()[0].removeprefix("Invalid topic name: ")
            raise ReplayError(
                f"--remap {text!r}: {target} is not a valid topic name: {reason}"
            ) from None
        if source in remaps:
            raise ReplayError(f"--remap {text!r}: {source} is remapped twice")
        remaps[source] = target
    outputs = Counter(remaps.get(topic, topic) for topic in replayed)
    clashes = sorted(name for name, n in outputs.items() if n > 1)
    if clashes:
        raise ReplayError(f"--remap: several replayed topics would publish on {clashes}")
    return remaps


def parse_rate(text: str) -> float | None:
    """``R > 0`` (a factor on the recorded timing) or ``max`` (None: no timing)."""
    if text.strip().lower() == "max":
        return None
    try:
        rate = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--rate must be a number > 0 or 'max', got {text!r}"
        ) from None
    if not math.isfinite(rate) or rate <= 0.0:
        raise argparse.ArgumentTypeError(f"--rate must be a number > 0 or 'max', got {text!r}")
    return rate


# --- the node ---


@dataclass(frozen=True)
class ReplayPlan:
    """What to publish and how; built from the command line and the bag."""

    bag: Path
    topics: tuple[ReplayTopic, ...]
    outputs: dict[str, str]  # bag topic -> published topic
    rate: float | None
    loop: bool
    generate_clock: bool
    clock_hz: float
    wait_subscribers: dict[str, int]  # published topic -> subscriptions to wait for
    wait_ready: tuple[str, ...]  # nodes whose match reports must show every pair matched
    wait_timeout_s: float
    follow: str | None
    follow_type: str | None  # from the bag, when it holds the followed topic
    follow_qos: QoSProfile | None
    follow_lead_ns: int
    follow_timeout_s: float
    ack_timeout_s: float


class ReplayNode(Node):
    """Publishers of a bag's topics (raw bytes), an optional /clock and follow subscription."""

    def __init__(self, plan: ReplayPlan) -> None:
        super().__init__("replay")
        self._plan = plan
        self._bag_publishers: dict[str, Publisher] = {}
        self._stamped: dict[str, bool] = {}
        for topic in plan.topics:
            cls = inspect_tools.message_class(topic.type_name)
            self._bag_publishers[topic.name] = self.create_publisher(
                cls, plan.outputs[topic.name], topic.qos
            )
            self._stamped[topic.name] = inspect_tools.has_leading_stamp(cls)
        self._clock_publisher = (
            self.create_publisher(Clock, CLOCK_TOPIC, 10) if plan.generate_clock else None
        )
        self._followed_ns: int | None = None
        self._followed_at = time.monotonic()
        self._follow_sub = None
        # with --wait-ready the replay reports too, so that its --follow reader counts
        self._reports = MatchReports(self, own=MatchReporter(self)) if plan.wait_ready else None
        if plan.follow is not None and plan.follow_type is not None:
            self._subscribe_follow(plan.follow_type, plan.follow_qos)
        self.published = 0

    # follow ----------------------------------------------------------------------------

    def _subscribe_follow(self, type_name: str, qos: QoSProfile | None) -> None:
        cls = inspect_tools.message_class(type_name)
        if not inspect_tools.has_leading_stamp(cls):
            raise ReplayError(f"--follow {self._plan.follow}: {type_name} has no header stamp")
        profile = QoSProfile(
            history=QoSHistoryPolicy.KEEP_LAST,
            depth=1,  # only the newest stamp matters
            reliability=qos.reliability if qos else QoSReliabilityPolicy.RELIABLE,
            durability=QoSDurabilityPolicy.VOLATILE,
        )
        self._follow_sub = self.create_subscription(
            cls, self._plan.follow, self._on_follow, profile, raw=True
        )

    def _on_follow(self, data: bytes) -> None:
        stamp = inspect_tools.stamp_from_cdr(data)
        if self._followed_ns is None or stamp > self._followed_ns:
            self._followed_ns = stamp
            self._followed_at = time.monotonic()

    def _hold_until_followed(self, stamp_ns: int, origin_ns: int) -> None:
        """Spin until the followed topic reached ``stamp_ns - lead``."""
        plan = self._plan
        while True:
            reached = origin_ns if self._followed_ns is None else self._followed_ns
            if stamp_ns - plan.follow_lead_ns <= reached:
                return
            if time.monotonic() - self._followed_at > plan.follow_timeout_s:
                seen = "nothing" if self._followed_ns is None else f"stamp {self._followed_ns} ns"
                raise ReplayError(
                    f"--follow {plan.follow}: received {seen} for {plan.follow_timeout_s:g} s "
                    f"while holding a message stamped {stamp_ns} ns",
                    EXIT_TIMEOUT,
                )
            inspect_graph.spin(self, 0.01)

    # start -----------------------------------------------------------------------------

    def wait_until_ready(self) -> None:
        """Wait for the requested subscribers and for the followed topic's publisher."""
        plan = self._plan
        deadline = time.monotonic() + plan.wait_timeout_s
        if plan.follow is not None and self._follow_sub is None:
            try:
                row = inspect_tools.wait_for_topic(
                    self, plan.follow, plan.wait_timeout_s, need_publisher=True
                )
            except InspectError as error:
                raise ReplayError(f"--follow: {error}", EXIT_TIMEOUT) from None
            qos = inspect_tools.reader_qos(row.publishers, 1)
            self._subscribe_follow(row.types[0], qos)
        by_output = {plan.outputs[t.name]: self._bag_publishers[t.name] for t in plan.topics}
        if self._clock_publisher is not None:
            by_output[CLOCK_TOPIC] = self._clock_publisher
        while True:
            missing = [
                f"{topic} ({by_output[topic].get_subscription_count()}/{n})"
                for topic, n in plan.wait_subscribers.items()
                if by_output[topic].get_subscription_count() < n
            ]
            if self._follow_sub is not None and self._follow_sub.get_publisher_count() < 1:
                missing.append(f"a publisher of --follow {plan.follow}")
            if self._reports is not None:
                missing += self._reports.missing(
                    plan.wait_ready, self._expected_matches(by_output)
                )
            if not missing:
                self._followed_at = time.monotonic()
                return
            if time.monotonic() > deadline:
                raise ReplayError(
                    f"still waiting after {plan.wait_timeout_s:g} s for: {', '.join(missing)}",
                    EXIT_TIMEOUT,
                )
            inspect_graph.spin(self, 0.05)

    def _expected_matches(self, by_output: dict[str, Publisher]) -> dict[str, tuple[int, int]]:
        """topic -> (publishers, subscribers) a reporting node must have matched at least:
        the replay's own writers (with --wait-subscriber's counts) and its --follow reader."""
        plan = self._plan
        expected = {topic: (1, plan.wait_subscribers.get(topic, 0)) for topic in by_output}
        if plan.follow is not None:
            expected[plan.follow] = (1, 1)
        return expected

    # play ------------------------------------------------------------------------------

    def play(self, messages: Iterator[RawMessage]) -> None:
        """One pass over the bag's messages (in timestamp order)."""
        plan = self._plan
        clock_period_ns = round(NS_PER_S / plan.clock_hz)
        wall_start = time.monotonic()
        bag_start: int | None = None
        origin_ns: int | None = None
        last_clock: int | None = None
        for count, (topic, _, log_ns, data) in enumerate(messages):
            inspect_graph.check_signals()
            bag_start = log_ns if bag_start is None else bag_start
            if plan.rate is not None:
                self._sleep_until(wall_start + (log_ns - bag_start) / (NS_PER_S * plan.rate))
            payload = data if isinstance(data, bytes) else bytes(data)
            if self._follow_sub is not None and self._stamped[topic]:
                stamp = inspect_tools.stamp_from_cdr(payload)
                origin_ns = stamp if origin_ns is None else origin_ns
                self._hold_until_followed(stamp, origin_ns)
            if self._clock_publisher is not None and (
                last_clock is None or log_ns - last_clock >= clock_period_ns
            ):
                self._publish_clock(log_ns)
                last_clock = log_ns
            self._bag_publishers[topic].publish(payload)
            self.published += 1
            if count % SPIN_EVERY == 0:
                if not self.context.ok():
                    raise ExternalShutdownException
                if self._follow_sub is not None:
                    inspect_graph.spin(self, 0.0)
        if self._clock_publisher is not None and last_clock is not None and last_clock != log_ns:
            self._publish_clock(log_ns)  # the bag's last time, even between two clock periods

    def finish(self) -> None:
        """Wait until every reliable subscriber acknowledged everything published."""
        for topic in self._plan.topics:
            if topic.qos.reliability == QoSReliabilityPolicy.RELIABLE:
                self._wait_acked(topic.name)

    def _publish_clock(self, stamp_ns: int) -> None:
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        message = Clock()
        message.clock.sec, message.clock.nanosec = sec, nanosec
        self._clock_publisher.publish(message)

    def _wait_acked(self, topic: str) -> None:
        timeout = Duration(nanoseconds=round(self._plan.ack_timeout_s * NS_PER_S))
        if not self._bag_publishers[topic].wait_for_all_acked(timeout):
            self.get_logger().warning(
                f"subscribers of {self._plan.outputs[topic]} did not acknowledge within "
                f"{self._plan.ack_timeout_s:g} s; a slow subscriber may lose messages"
            )

    def _sleep_until(self, wall_s: float) -> None:
        while (left := wall_s - time.monotonic()) > 0:
            inspect_graph.check_signals()
            if self._follow_sub is not None:
                inspect_graph.spin(self, min(left, 0.01))
            else:
                time.sleep(min(left, 0.05))


# --- command line ---


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="replay",
        description="Publish a rosbag2 bag's messages with their recorded timing (ros2 bag play).",
    )
    p.add_argument("bag", type=Path, help="rosbag2 directory (or a .mcap file)")
    p.add_argument(
        "--rate",
        type=parse_rate,
        default=1.0,
        metavar="R",
        help="timing factor > 0 (2 = twice as fast), or 'max' (default 1)",
    )
    p.add_argument(
        "--topics", nargs="+", action="extend", default=None, metavar="T", help="only these"
    )
    p.add_argument(
        "--remap",
        nargs="+",
        action="extend",
        default=[],
        metavar="FROM:=TO",
        help="publish bag topic FROM on TO",
    )
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument(
        "--clock",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="--clock: generate /clock from the bag's timestamps; --no-clock: publish no "
        "/clock (default: the bag's /clock if replayed, else generated)",
    )
    p.add_argument(
        "--clock-hz",
        type=_positive_float,
        default=100.0,
        metavar="HZ",
        help="rate of a generated /clock in bag time (default 100)",
    )
    p.add_argument(
        "--wait-subscriber",
        action="append",
        default=[],
        metavar="TOPIC",
        help="before starting, wait for one more subscription on TOPIC (repeat per subscriber)",
    )
    p.add_argument(
        "--wait-ready",
        action="append",
        default=[],
        metavar="NODE",
        help="before starting, wait until NODE reports all its endpoints matched (repeatable)",
    )
    p.add_argument(
        "--wait-timeout",
        type=_positive_float,
        default=30.0,
        metavar="S",
        help="how long to wait for subscribers and --follow's publisher [s] (default 30)",
    )
    p.add_argument(
        "--follow",
        default=None,
        metavar="TOPIC",
        help="hold each stamped message until TOPIC's stamp is within --follow-lead of it",
    )
    p.add_argument(
        "--follow-lead",
        type=_positive_float,
        default=0.1,
        metavar="S",
        help="how far (stamp time) the replay may run ahead of --follow [s] (default 0.1)",
    )
    p.add_argument(
        "--follow-timeout",
        type=_positive_float,
        default=30.0,
        metavar="S",
        help="fail if --follow does not advance for S seconds (default 30)",
    )
    p.add_argument(
        "--ack-timeout",
        type=_positive_float,
        default=10.0,
        metavar="S",
        help="at the end, longest wait for the subscribers' acknowledgements [s] (default 10)",
    )
    return p


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def make_plan(options: argparse.Namespace, topics: dict[str, ReplayTopic]) -> ReplayPlan:
    """Check the options against the bag's topics and settle the clock."""
    selected = select_topics(options.topics, list(topics))
    generate_clock = options.clock is True or (
        options.clock is None and CLOCK_TOPIC not in selected
    )
    if options.clock is not None and CLOCK_TOPIC in selected:
        selected.remove(CLOCK_TOPIC)  # generated instead, or no clock at all
    if not selected and not generate_clock:
        raise ReplayError("nothing to replay: no topic selected and no /clock")
    remaps = parse_remaps(options.remap, selected)
    outputs = {topic: remaps.get(topic, topic) for topic in selected}
    if generate_clock and CLOCK_TOPIC in outputs.values():
        raise ReplayError(f"--clock generates {CLOCK_TOPIC}; no replayed topic may publish on it")
    published = set(outputs.values()) | ({CLOCK_TOPIC} if generate_clock else set())
    wait = Counter(normalise(t) for t in options.wait_subscriber)
    unknown = sorted(set(wait) - published)
    if unknown:
        raise ReplayError(
            f"--wait-subscriber {', '.join(unknown)}: not published by this replay; "
            f"it publishes: {', '.join(sorted(published))}"
        )
    follow = normalise(options.follow) if options.follow else None
    if follow is not None and options.loop:
        raise ReplayError("--follow cannot be combined with --loop (stamps restart each pass)")
    if follow is not None and follow in outputs.values():
        raise ReplayError(f"--follow {follow}: the replay publishes that topic itself")
    recorded = topics.get(follow) if follow else None
    return ReplayPlan(
        bag=options.bag,
        topics=tuple(topics[t] for t in selected),
        outputs=outputs,
        rate=options.rate,
        loop=options.loop,
        generate_clock=generate_clock,
        clock_hz=options.clock_hz,
        wait_subscribers=dict(wait),
        wait_ready=tuple(options.wait_ready),
        wait_timeout_s=options.wait_timeout,
        follow=follow,
        follow_type=recorded.type_name if recorded else None,
        follow_qos=recorded.qos if recorded else None,
        follow_lead_ns=round(options.follow_lead * NS_PER_S),
        follow_timeout_s=options.follow_timeout,
        ack_timeout_s=options.ack_timeout,
    )


def main(args: list[str] | None = None) -> int:
    options = parser().parse_args(args)
    bag: Bag | None = None
    try:
        bag, topics = open_bag(options.bag)
        plan = make_plan(options, topics)
        for topic in plan.topics:  # fail before any ROS setup
            try:
                inspect_tools.message_class(topic.type_name)
            except MessageTypeError as error:
                raise ReplayError(f"bag {options.bag}: topic {topic.name}: {error}") from None
    except (ReplayError, MessageTypeError) as error:
        if bag is not None:
            bag.close()
        print(f"replay: error: {error}", file=sys.stderr)
        return error.code if isinstance(error, ReplayError) else EXIT_INPUT
    dds_profile.apply_default()
    previous = inspect_graph.note_signals()  # SIGINT/SIGTERM: 130 at the next message
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node: ReplayNode | None = None
    try:
        node = ReplayNode(plan)
        node.wait_until_ready()
        replayed = [t.name for t in plan.topics]
        total = sum(t.message_count for t in plan.topics)
        print(
            f"replay: {plan.bag}: {total} messages on {len(plan.topics)} topic(s), "
            f"rate {'max' if plan.rate is None else f'{plan.rate:g}'}"
            + (f", following {plan.follow}" if plan.follow else ""),
            flush=True,
        )
        start = time.monotonic()
        while True:
            node.play(bag.messages(replayed))
            if not plan.loop:
                break
        node.finish()
        print(
            f"replay: published {node.published} messages in {time.monotonic() - start:.2f} s",
            flush=True,
        )
        return EXIT_OK
    except (ReplayError, InspectError) as error:
        print(f"replay: error: {error}", file=sys.stderr)
        return error.code if isinstance(error, ReplayError) else EXIT_INPUT
    except BagError as error:  # a damaged chunk found while playing
        print(f"replay: error: bag {error}", file=sys.stderr)
        return EXIT_INPUT
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    finally:
        bag.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        inspect_graph.restore_signals(previous)


if __name__ == "__main__":
    raise SystemExit(main())
