"""The ROS graph as the inspection tools see it: topics and their endpoints (the tool's own
hidden node left out), a reader QoS that matches every publisher, waiting for a topic or for
discovery to settle, and :func:`run_tool`, which runs a tool's body on a hidden node and maps
its failures to exit codes.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_endpoint_info import TopicEndpointInfo

from surface_following.cli.inspect_values import InspectError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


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
        spin(node)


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
        spin(node)
        rows = graph_rows(node, include_hidden=True)
        signature = tuple((r.name, r.types, len(r.publishers), len(r.subscribers)) for r in rows)
        now = time.monotonic()
        if signature != seen:
            seen, last_change = signature, now
        if (rows and now - last_change >= quiet_s) or now - start >= max_s:
            return rows


_signals_received: list[int] = []


def _note_signal(signum: int, _frame: object) -> None:
    _signals_received.append(signum)


def note_signals() -> dict[int, Any]:
    """Note SIGINT and SIGTERM for :func:`check_signals` instead of acting on them; returns
    the handlers replaced (for :func:`restore_signals`). rclpy's own handlers must then be
    off (``SignalHandlerOptions.NO``): they shut the context down at once, and whatever
    rclpy call came next (a publish) failed with an RCLError."""
    _signals_received.clear()
    return {s: signal.signal(s, _note_signal) for s in (signal.SIGINT, signal.SIGTERM)}


def restore_signals(previous: dict[int, Any]) -> None:
    for signum, handler in previous.items():
        signal.signal(signum, handler)


def check_signals() -> None:
    """KeyboardInterrupt if SIGINT or SIGTERM has arrived since :func:`note_signals`."""
    if _signals_received:
        raise KeyboardInterrupt(signal.Signals(_signals_received[0]).name)


def spin(node: Node, timeout_s: float = 0.05) -> None:
    """``rclpy.spin_once``, then KeyboardInterrupt if SIGINT or SIGTERM has arrived.

    Every loop of the tools spins through here, so a signal ends a tool within one
    ``timeout_s`` [s]. The handlers only note the signal: an exception raised inside a
    handler can land in rclpy's C++ code, which turns it into a RuntimeError.
    """
    rclpy.spin_once(node, timeout_sec=timeout_s)
    check_signals()


def run_tool(tool: str, body: Callable[[Node], int]) -> int:
    """Init rclpy, run ``body`` with a hidden node, map errors to exit codes.

    SIGINT and SIGTERM end the tool at its next :func:`spin` (exit 130). rclpy's own
    handlers are not installed: they shut the context down at once, and whatever rclpy
    call came next (the tool busy with messages, not waiting) failed with an RCLError.
    """
    previous = note_signals()
    node: Node | None = None
    try:
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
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
        restore_signals(previous)
