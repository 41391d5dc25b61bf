"""topics, echo, hz, lifecycle: the graph inspection tools that stand in for ros2cli.

``topics [TOPIC]`` ≈ ``ros2 topic list -v`` / ``ros2 topic info -v``: names, types,
publisher and subscriber counts (the tool's own node is not counted). ``echo TOPIC`` ≈
``ros2 topic echo``: every message as a YAML document followed by ``---``, the type taken
from the graph and the QoS from what the publishers offer. ``hz TOPIC`` ≈ ``ros2 topic hz``:
average rate and the min/max/std of the period over a sliding window, from receive times
(or from header stamps with ``--use-header-stamp``). ``lifecycle NODE [TRANSITION]`` ≈
``ros2 lifecycle get`` / ``set``: a managed node's state, or the state a transition left.

Each line is flushed as it is printed, so a pipe or a file gets it at once. Exit codes: 0
done, 1 a topic (or node) that did not appear, messages that did not arrive in time or a
transition that failed, 2 a usage error, 130 interrupted (SIGINT or SIGTERM, without a
traceback).

This module holds the four tools (arguments, the loop of each); their helpers are in
:mod:`.inspect_values` (message types, YAML, field paths, stamps, rates) and
:mod:`.inspect_graph` (topics and endpoints, reader QoS, discovery, the hidden node).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

from rclpy.node import Node

from surface_following.cli.inspect_graph import (
    EXIT_OK,
    EXIT_USAGE,
    TopicRow,
    absolute,
    is_hidden,
    qos_text,
    reader_qos,
    run_tool,
    settle_graph,
    spin,
    wait_for_topic,
)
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
    to_yaml,
    type_name_of,
)
from surface_following.graph import lifecycle
from surface_following.graph.match_report import MatchReporter

# The three tools, and the helpers replay (and the replay tests) import from here.
__all__ = [
    "InspectError",
    "MessageTypeError",
    "echo_main",
    "format_info",
    "format_table",
    "has_leading_stamp",
    "hz_main",
    "main",
    "message_class",
    "reader_qos",
    "stamp_from_cdr",
    "topics_main",
    "type_name_of",
    "wait_for_topic",
]

# history depth of echo's and hz's subscriptions (discovery does not report the publisher's)
ECHO_DEPTH = 100
HZ_DEPTH = 1000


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

    return run_tool("topics", body)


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
            spin(node)
        return EXIT_OK

    return run_tool("echo", body)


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
                _print_line(stats.format() if stats and received > reported else "no new messages")
                reported = received
                next_report = now + 1.0
            spin(node)
        stats = window.stats()
        if stats is None:
            raise InspectError(f"{received} message(s) on {topic} give no rate")
        _print_line(stats.format())
        return EXIT_OK

    return run_tool("hz", body)


def _print_line(text: str) -> None:
    """``text`` and its newline, flushed: a pipe or a file gets the line now."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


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


# --- lifecycle ---


def lifecycle_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lifecycle",
        description="Print a managed node's lifecycle state, or take it through a transition "
        "(ros2 lifecycle get / set).",
    )
    parser.add_argument("node", help="the managed node, e.g. /arm_sim")
    parser.add_argument(
        "transition", nargs="?", choices=sorted(lifecycle.GOALS), help="the transition to ask for"
    )
    parser.add_argument(
        "--timeout",
        type=_positive_float,
        default=10.0,
        metavar="S",
        help="how long to wait for the node and its answer [s] (default 10)",
    )
    return parser


def lifecycle_main(args: list[str] | None = None) -> int:
    """Get or set a managed node's lifecycle state (≈ ros2 lifecycle get / set)."""
    options = lifecycle_parser().parse_args(args)

    def body(node: Node) -> int:
        client = lifecycle.LifecycleClient(node, absolute(options.node), lambda t: spin(node, t))
        try:
            client.wait_for_services(options.timeout)
            if options.transition is None:
                _print_line(client.state(options.timeout))
                return EXIT_OK
            reached = client.change(options.transition, options.timeout)
        except lifecycle.LifecycleError as error:
            raise InspectError(str(error)) from error
        if reached != lifecycle.GOALS[options.transition]:
            raise InspectError(f"{client.target}: {options.transition} left it {reached}")
        _print_line(f"{options.transition}: {reached}")
        return EXIT_OK

    return run_tool("lifecycle", body)


TOOLS = {"topics": topics_main, "echo": echo_main, "hz": hz_main, "lifecycle": lifecycle_main}


def main(args: list[str] | None = None) -> int:
    """``python -m surface_following.cli.inspect_tools {topics|echo|hz} ...``."""
    argv = sys.argv[1:] if args is None else list(args)
    if not argv or argv[0] not in TOOLS:
        print(f"usage: inspect_tools {{{'|'.join(TOOLS)}}} ...", file=sys.stderr)
        return EXIT_USAGE
    return TOOLS[argv[0]](argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
