"""topics, echo, hz: the graph inspection tools that stand in for ros2cli.

``topics [TOPIC]`` ≈ ``ros2 topic list -v`` / ``ros2 topic info -v``: names, types,
publisher and subscriber counts (the tool's own node is not counted). ``echo TOPIC`` ≈
``ros2 topic echo``: every message as a YAML document followed by ``---``, the type taken
from the graph and the QoS from what the publishers offer. ``hz TOPIC`` ≈ ``ros2 topic hz``:
average rate and the min/max/std of the period over a sliding window, from receive times
(or from header stamps with ``--use-header-stamp``).

Exit codes: 0 done, 1 a topic that did not appear or messages that did not arrive in time,
2 a usage error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import array
import importlib
import math
import os
import struct
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
import yaml
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.topic_endpoint_info import TopicEndpointInfo

from surface_following.graph.match_report import MatchReporter
from surface_following_core.units import NS_PER_S

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
# history depth of echo's and hz's subscriptions (discovery does not report the publisher's)
ECHO_DEPTH = 100
HZ_DEPTH = 1000


class InspectError(RuntimeError):
    """A user-facing failure: unknown topic or type, bad field, nothing received."""


class MessageTypeError(InspectError):
    """A message type name that cannot be imported in this environment."""


# --- message types and values (ROS-free apart from the generated message classes) ---


def message_class(type_name: str) -> type:
    """The Python class of ``pkg/msg/Type`` (or ``pkg/Type``)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise MessageTypeError(f"message type {type_name!r} is not of the form pkg/msg/Type")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError:
        raise MessageTypeError(
            f"message type {type_name!r}: package '{package}' is not installed here"
        ) from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, "get_fields_and_field_types"):
        raise MessageTypeError(f"message type {type_name!r}: '{package}.{kind}' has no {name}")
    return cls


def is_message(value: Any) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def to_plain(value: Any) -> Any:
    """A message (or field value) as dicts, lists and Python scalars, in field order."""
    if is_message(value):
        return {
            name: to_plain(getattr(value, name)) for name in value.get_fields_and_field_types()
        }
    if isinstance(value, bytes):  # byte / octet fields
        return value[0] if len(value) == 1 else list(value)
    if isinstance(value, array.array | np.ndarray):
        return [to_plain(item) for item in value.tolist()]
    if isinstance(value, list | tuple):
        return [to_plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def to_yaml(value: Any, flow_style: bool = False) -> str:
    """YAML text of a message or field value, as ``ros2 topic echo`` prints it."""
    text = yaml.safe_dump(
        to_plain(value),
        default_flow_style=flow_style,
        sort_keys=False,
        allow_unicode=True,
        width=sys.maxsize,
    )
    # a bare scalar is dumped as a document with an explicit end marker
    return text.removesuffix("...\n")


def nested_type(field_type: str) -> str | None:
    """``pkg/Type`` of a field that holds one nested message, else None."""
    if "/" in field_type and "<" not in field_type and "[" not in field_type:
        return field_type
    return None


def parse_field_path(text: str) -> list[str]:
    names = text.split(".")
    if not all(name.isidentifier() for name in names):
        raise InspectError(f"--field {text!r} must be field names separated by dots, e.g. a.b")
    return names


def check_field_path(cls: type, path: Sequence[str]) -> None:
    """Raise InspectError unless ``path`` names a field chain of ``cls``."""
    current: type | None = cls
    walked: list[str] = []
    for name in path:
        if current is None:
            raise InspectError(
                f"field '{'.'.join(walked)}' is not a message, so it has no field '{name}'"
            )
        fields = current.get_fields_and_field_types()
        if name not in fields:
            where = ".".join(walked) or "the message"
            raise InspectError(
                f"{where} of type {type_name_of(current)} has no field '{name}'; "
                f"fields: {', '.join(fields)}"
            )
        walked.append(name)
        inner = nested_type(fields[name])
        current = message_class(inner) if inner else None


def select_field(message: Any, path: Sequence[str]) -> Any:
    for name in path:
        message = getattr(message, name)
    return message


def type_name_of(cls: type) -> str:
    module = cls.__module__.split(".")
    return f"{module[0]}/{module[1]}/{cls.__name__}"


def has_leading_stamp(cls: type) -> bool:
    """True if the type's first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``.

    Their stamp is then the first 8 bytes after the CDR encapsulation header.
    """
    fields = list(cls.get_fields_and_field_types().values())
    return bool(fields) and fields[0] in ("std_msgs/Header", "builtin_interfaces/Time")


def stamp_from_cdr(data: bytes) -> int:
    """The leading ``sec``/``nanosec`` of a serialised message [ns], without deserialising."""
    if len(data) < 12:
        raise InspectError(f"serialised message of {len(data)} bytes holds no stamp")
    little = data[1] & 0x01 == 0x01  # CDR_LE / PL_CDR_LE encapsulation
    sec, nanosec = struct.unpack("<iI" if little else ">iI", data[4:12])
    return sec * NS_PER_S + nanosec


# --- rates ---


@dataclass(frozen=True)
class RateStats:
    """Rate over a window: average rate [Hz] and the period's min, max, std [s]."""

    rate_hz: float
    min_s: float
    max_s: float
    std_s: float
    window: int

    def format(self) -> str:
        return (
            f"average rate: {self.rate_hz:.3f}\n"
            f"\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s "
            f"std dev: {self.std_s:.5f}s window: {self.window}"
        )


class RateWindow:
    """The last ``size`` message times [ns] and the statistics of their periods."""

    def __init__(self, size: int) -> None:
        if size < 2:
            raise InspectError(f"a rate window needs at least 2 messages, got {size}")
        self._times: deque[int] = deque(maxlen=size)

    def add(self, time_ns: int) -> None:
        self._times.append(time_ns)

    def __len__(self) -> int:
        return len(self._times)

    def stats(self) -> RateStats | None:
        """None until two messages are in the window or while their times do not advance."""
        if len(self._times) < 2:
            return None
        periods = np.diff(np.array(self._times, dtype=np.int64)) * 1e-9
        mean = float(periods.mean())
        if mean <= 0.0:
            return None
        return RateStats(
            rate_hz=1.0 / mean,
            min_s=float(periods.min()),
            max_s=float(periods.max()),
            std_s=float(periods.std()),
            window=len(self._times),
        )


# --- the graph ---


def is_hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/") if part)


@dataclass(frozen=True)
class TopicRow:
    name: str
    types: tuple[str, ...]
    publishers: tuple[TopicEndpointInfo, ...]
    subscribers: tuple[TopicEndpointInfo, ...]


def _node_name() -> str:
    return f"_sf_inspect_{os.getpid()}"


def _others(infos: Iterable[TopicEndpointInfo], own_name: str) -> tuple[TopicEndpointInfo, ...]:
    return tuple(info for info in infos if info.node_name != own_name)


def graph_rows(node: Node, include_hidden: bool = False) -> list[TopicRow]:
    """Every topic other nodes publish or subscribe, sorted by name."""
    rows = []
    for name, types in node.get_topic_names_and_types():
        if is_hidden(name) and not include_hidden:
            continue
        publishers = _others(node.get_publishers_info_by_topic(name), node.get_name())
        subscribers = _others(node.get_subscriptions_info_by_topic(name), node.get_name())
        if publishers or subscribers:
            rows.append(TopicRow(name, tuple(types), publishers, subscribers))
    return sorted(rows, key=lambda row: row.name)


def reader_qos(publishers: Sequence[TopicEndpointInfo], depth: int) -> QoSProfile:
    """A subscription that matches every publisher and gets a latched topic's history.

    Reliable only if every publisher is; transient local only if every publisher is.
    """
    offers = [info.qos_profile for info in publishers]
    reliable = bool(offers) and all(q.reliability == QoSReliabilityPolicy.RELIABLE for q in offers)
    latched = bool(offers) and all(
        q.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for q in offers
    )
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=(
            QoSReliabilityPolicy.RELIABLE if reliable else QoSReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            QoSDurabilityPolicy.TRANSIENT_LOCAL if latched else QoSDurabilityPolicy.VOLATILE
        ),
    )


def qos_text(profile: QoSProfile) -> str:
    reliability = profile.reliability.name.lower()
    return f"reliability={reliability} durability={profile.durability.name.lower()}"


def absolute(topic: str) -> str:
    return topic if topic.startswith("/") else f"/{topic}"


def wait_for_topic(
    node: Node, topic: str, timeout_s: float, need_publisher: bool = False
) -> TopicRow:
    """The topic's row once it appears in the graph with one type, or InspectError.

    With ``need_publisher`` it waits for a publisher too (echo and hz take its QoS).
    """
    deadline = time.monotonic() + timeout_s
    while True:
        rows = {row.name: row for row in graph_rows(node, include_hidden=True)}
        row = rows.get(topic)
        if row is not None and len(row.types) > 1:
            raise InspectError(f"topic {topic} has several types: {', '.join(row.types)}")
        if row is not None and (row.publishers or not need_publisher):
            return row
        if time.monotonic() >= deadline:
            if row is not None:
                raise InspectError(
                    f"topic {topic} has {len(row.subscribers)} subscriber(s) but no publisher "
                    f"appeared within {timeout_s:g} s"
                )
            visible = [name for name in rows if not is_hidden(name)]
            listing = ", ".join(visible) if visible else "(none)"
            raise InspectError(
                f"topic {topic} did not appear within {timeout_s:g} s; "
                f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} has: {listing}"
            )
        rclpy.spin_once(node, timeout_sec=0.05)


def settle_graph(node: Node, max_s: float, quiet_s: float = 1.0) -> list[TopicRow]:
    """The graph once discovery went quiet for ``quiet_s`` (at most ``max_s`` of waiting).

    Without a ros2 daemon every run discovers the graph afresh: 0.1–2 s measured on the
    loaded 2-core development machine, the remote nodes appearing close together.
    """
    start = time.monotonic()
    last_change = start
    seen: tuple = ()
    rows: list[TopicRow] = []
    while True:
        rclpy.spin_once(node, timeout_sec=0.05)
        rows = graph_rows(node, include_hidden=True)
        signature = tuple((r.name, r.types, len(r.publishers), len(r.subscribers)) for r in rows)
        now = time.monotonic()
        if signature != seen:
            seen, last_change = signature, now
        if (rows and now - last_change >= quiet_s) or now - start >= max_s:
            return rows


def _run(tool: str, body: Callable[[Node], int]) -> int:
    """Init rclpy, run ``body`` with a hidden node, map errors to exit codes."""
    rclpy.init(args=[])
    node: Node | None = None
    try:
        node = rclpy.create_node(_node_name(), start_parameter_services=False, enable_rosout=False)
        return body(node)
    except InspectError as error:
        print(f"{tool}: error: {error}", file=sys.stderr)
        return EXIT_FAILED
    except (KeyboardInterrupt, ExternalShutdownException):
        return EXIT_INTERRUPTED
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


# --- topics ---


def topics_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="topics",
        description="List the graph's topics with type and publisher/subscriber counts "
        "(ros2 topic list -v); with TOPIC, its endpoints and QoS (ros2 topic info -v).",
    )
    parser.add_argument("topic", nargs="?", help="show this topic's endpoints")
    parser.add_argument(
        "--spin-time",
        type=_positive_float,
        default=3.0,
        metavar="S",
        help="longest discovery wait before listing [s] (default 3); listing starts once "
        "the graph has not changed for 1 s",
    )
    parser.add_argument(
        "--timeout",
        type=_positive_float,
        default=5.0,
        metavar="S",
        help="with TOPIC: how long to wait for it to appear [s] (default 5)",
    )
    parser.add_argument(
        "--include-hidden", action="store_true", help="also list topics whose names start with _"
    )
    return parser


def format_table(rows: Sequence[TopicRow]) -> str:
    header = ("TOPIC", "TYPE", "PUBS", "SUBS")
    lines = [
        (row.name, ", ".join(row.types), str(len(row.publishers)), str(len(row.subscribers)))
        for row in rows
    ]
    widths = [max(len(line[i]) for line in [header, *lines]) for i in range(4)]

    def fmt(line: tuple[str, ...]) -> str:
        return (
            f"{line[0]:<{widths[0]}}  {line[1]:<{widths[1]}}  "
            f"{line[2]:>{widths[2]}}  {line[3]:>{widths[3]}}"
        )

    return "\n".join(fmt(line) for line in [header, *lines])


def format_info(row: TopicRow) -> str:
    lines = [f"Topic: {row.name}", f"Type: {', '.join(row.types)}"]
    for title, infos in (("Publishers", row.publishers), ("Subscribers", row.subscribers)):
        lines.append(f"{title}: {len(infos)}")
        for info in infos:
            node = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
            lines.append(f"  {node}  {qos_text(info.qos_profile)}")
    return "\n".join(lines)


def topics_main(args: list[str] | None = None) -> int:
    """List the graph's topics with types and endpoint counts (≈ ros2 topic list -v)."""
    options = topics_parser().parse_args(args)

    def body(node: Node) -> int:
        if options.topic is not None:
            row = wait_for_topic(node, absolute(options.topic), options.timeout)
            rows = settle_graph(node, options.spin_time)  # let its other endpoints show up
            print(format_info(next((r for r in rows if r.name == row.name), row)))
            return EXIT_OK
        rows = settle_graph(node, options.spin_time)
        if not options.include_hidden:
            rows = [row for row in rows if not is_hidden(row.name)]
        print(format_table(rows) if rows else "(no topics)")
        return EXIT_OK

    return _run("topics", body)


# --- echo ---


def echo_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="echo",
        description="Print a topic's messages as YAML documents separated by --- "
        "(ros2 topic echo).",
    )
    parser.add_argument("topic")
    count = parser.add_mutually_exclusive_group()
    count.add_argument("--once", action="store_true", help="print one message and exit")
    count.add_argument(
        "--count", type=_positive_int, default=None, metavar="N", help="exit after N messages"
    )
    parser.add_argument("--field", default=None, metavar="A.B", help="print only this field")
    parser.add_argument("--flow-style", action="store_true", help="YAML flow style")
    parser.add_argument(
        "--timeout",
        type=_positive_float,
        default=5.0,
        metavar="S",
        help="how long to wait for the topic to appear [s] (default 5)",
    )
    parser.add_argument(
        "--max-wait",
        type=_positive_float,
        default=None,
        metavar="S",
        help="with --once/--count: fail if the messages did not arrive within S seconds "
        "(default: wait forever)",
    )
    return parser


def echo_main(args: list[str] | None = None) -> int:
    """Print a topic's messages as YAML (≈ ros2 topic echo)."""
    parser = echo_parser()
    options = parser.parse_args(args)
    limit = 1 if options.once else options.count
    if options.max_wait is not None and limit is None:
        parser.error("--max-wait needs --once or --count")
    try:
        path = parse_field_path(options.field) if options.field else []
    except InspectError as error:
        parser.error(str(error))
    topic = absolute(options.topic)

    def body(node: Node) -> int:
        row = wait_for_topic(node, topic, options.timeout, need_publisher=True)
        cls = message_class(row.types[0])
        check_field_path(cls, path)
        printed = 0

        def on_message(message: Any) -> None:
            nonlocal printed
            if limit is not None and printed >= limit:
                return
            sys.stdout.write(to_yaml(select_field(message, path), options.flow_style) + "---\n")
            sys.stdout.flush()
            printed += 1

        node.create_subscription(cls, topic, on_message, reader_qos(row.publishers, ECHO_DEPTH))
        MatchReporter(node)  # a run that starts meanwhile waits for this reader to match
        deadline = None if options.max_wait is None else time.monotonic() + options.max_wait
        while limit is None or printed < limit:
            if deadline is not None and time.monotonic() >= deadline:
                raise InspectError(
                    f"received {printed} of {limit} message(s) on {topic} "
                    f"within {options.max_wait:g} s"
                )
            rclpy.spin_once(node, timeout_sec=0.05)
        return EXIT_OK

    return _run("echo", body)


# --- hz ---


def hz_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hz",
        description="Print a topic's average rate and the min/max/std of its period "
        "(ros2 topic hz), once a second.",
    )
    parser.add_argument("topic")
    parser.add_argument(
        "--window",
        type=_positive_int,
        default=10000,
        metavar="N",
        help="messages in the sliding window (default 10000)",
    )
    parser.add_argument(
        "--messages",
        type=_positive_int,
        default=None,
        metavar="N",
        help="exit after N messages, printing the window's statistics",
    )
    parser.add_argument(
        "--use-header-stamp",
        action="store_true",
        help="periods from the messages' header stamps instead of receive times",
    )
    parser.add_argument(
        "--timeout",
        type=_positive_float,
        default=5.0,
        metavar="S",
        help="how long to wait for the topic to appear [s] (default 5)",
    )
    parser.add_argument(
        "--max-wait",
        type=_positive_float,
        default=None,
        metavar="S",
        help="with --messages: fail if they did not arrive within S seconds",
    )
    return parser


def hz_main(args: list[str] | None = None) -> int:
    """Measure a topic's publishing rate (≈ ros2 topic hz)."""
    parser = hz_parser()
    options = parser.parse_args(args)
    if options.window < 2:
        parser.error(f"--window must be >= 2, got {options.window}")
    if options.max_wait is not None and options.messages is None:
        parser.error("--max-wait needs --messages")
    topic = absolute(options.topic)

    def body(node: Node) -> int:
        row = wait_for_topic(node, topic, options.timeout, need_publisher=True)
        cls = message_class(row.types[0])
        if options.use_header_stamp and not has_leading_stamp(cls):
            raise InspectError(f"{row.types[0]} has no header stamp (--use-header-stamp)")
        window = RateWindow(options.window)
        received = 0

        def on_message(data: bytes) -> None:
            nonlocal received
            if options.messages is not None and received >= options.messages:
                return
            window.add(stamp_from_cdr(data) if options.use_header_stamp else time.monotonic_ns())
            received += 1

        node.create_subscription(
            cls, topic, on_message, reader_qos(row.publishers, HZ_DEPTH), raw=True
        )
        MatchReporter(node)
        start = time.monotonic()
        next_report = start + 1.0
        reported = 0
        while options.messages is None or received < options.messages:
            now = time.monotonic()
            if options.max_wait is not None and now - start >= options.max_wait:
                raise InspectError(
                    f"received {received} of {options.messages} message(s) on {topic} "
                    f"within {options.max_wait:g} s"
                )
            if now >= next_report:
                stats = window.stats()
                print(stats.format() if stats and received > reported else "no new messages")
                sys.stdout.flush()
                reported = received
                next_report = now + 1.0
            rclpy.spin_once(node, timeout_sec=0.05)
        stats = window.stats()
        if stats is None:
            raise InspectError(f"{received} message(s) on {topic} give no rate")
        print(stats.format(), flush=True)
        return EXIT_OK

    return _run("hz", body)


# --- argument types ---


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return value


TOOLS = {"topics": topics_main, "echo": echo_main, "hz": hz_main}


def main(args: list[str] | None = None) -> int:
    """``python -m surface_following.cli.inspect_tools {topics|echo|hz} ...``."""
    argv = sys.argv[1:] if args is None else list(args)
    if not argv or argv[0] not in TOOLS:
        print(f"usage: inspect_tools {{{'|'.join(TOOLS)}}} ...", file=sys.stderr)
        return EXIT_USAGE
    return TOOLS[argv[0]](argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
