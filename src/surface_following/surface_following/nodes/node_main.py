"""The Jazzy ``main`` shape shared by every node: init, spin, clean shutdown, exit code."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from types import FrameType

import rclpy
import rclpy.signals
from rclpy.duration import Duration
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos_overriding_options import InvalidQosOverridesError

from surface_following.graph import dds_profile, diagnostics
from surface_following.graph.conversions import MessageError
from surface_following.graph.match_report import MatchReporter
from surface_following.nodes import managed
from surface_following.params.parameters import ParameterError
from surface_following_core.errors import SurfaceFollowingError

EXIT_CONFIG_ERROR = 2
# A fault during the run (the node braked and kept answering; see docs/safety.md).
EXIT_RUNTIME_FAULT = 3
EXECUTOR_VARIABLE = "SURFACE_FOLLOWING_EXECUTOR"
EXECUTORS: dict[str, Callable[[], Executor]] = {
    "events": EventsExecutor,
    "single": SingleThreadedExecutor,
}
# Readers acknowledge (and NACK a lost sample) when the writer's heartbeat asks: every
# 0.1 s with config/fastdds.xml, every 3 s with Fast DDS's defaults (a user's own profile),
# when 2 s left a recorder without the last ~80 steps (measured). An upper bound only.
ACK_DEADLINE_S = 10.0
# On a stop request (SIGINT/SIGTERM) the node still waits for its readers' acknowledgements,
# for less than bringup's 5 s before it escalates: a reader killed with SIGKILL stays
# matched (and silent) until its participant's lease runs out, so the wait then always
# lasts this long, and a live reader a queue behind (a loaded machine) gets its tail.
STOP_ACK_DEADLINE_S = 3.0
# Composed: the other nodes answer the run's last step within this long once arm_sim is done
# (a node that stopped answering — a fault — is not waited for longer). An upper bound only.
ANSWER_DEADLINE_S = 2.0


class StopRequest:
    """SIGINT/SIGTERM as a flag the spin loop reads; a second signal ends the process.

    rclpy's own handler shuts the context down at the signal, after which a node can no
    longer wait for its last messages to be acknowledged: a reader a queue behind (a
    recorder, a probe) would lose them. ``arm_sim`` replaces these handlers with its own
    (it brakes first)."""

    def __init__(self) -> None:
        self.requested = False
        rclpy.signals.uninstall_signal_handlers()
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGTERM, self._on_signal)

    def _on_signal(self, _number: int, _frame: FrameType | None) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True


def make_executor() -> Executor:
    """The executor named by ``$SURFACE_FOLLOWING_EXECUTOR`` (default ``events``).

    rclpy's C++ ``EventsExecutor`` spends far less CPU per message than the
    single-threaded executor, which rebuilds its wait set on every spin; the variable
    exists so that ``./sf bench`` can measure both.
    """
    name = os.environ.get(EXECUTOR_VARIABLE, "events")
    if name not in EXECUTORS:
        raise ParameterError(f"{EXECUTOR_VARIABLE}={name!r} is not one of {sorted(EXECUTORS)}")
    return EXECUTORS[name]()


def wait_for_acks(node: Node, deadline_s: float = ACK_DEADLINE_S) -> list[str]:
    """Wait until every reliable subscriber has acknowledged what ``node`` published.

    Returns the topics still unacknowledged when the total deadline ran out, so that a
    node that finishes (``done``) does not exit with its last messages in flight.
    """
    end = time.monotonic() + deadline_s
    late = []
    for publisher in node.publishers:
        left = max(0.0, end - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            late.append(publisher.topic_name)
    return late


def finish_answering(executor: Executor, nodes: Sequence[Node]) -> None:
    """Several nodes in one process: serve the others' callbacks until each has answered the
    run's last step (``answered_ns`` up to the done node's ``final_stamp_ns``), at most
    :data:`ANSWER_DEADLINE_S`.

    Separate processes go on spinning until bringup stops them; in one process the last
    step's inputs may still be queued for a node when ``arm_sim`` finishes.
    """
    final_ns = max((getattr(node, "final_stamp_ns", -1) for node in nodes), default=-1)
    deadline = time.monotonic() + ANSWER_DEADLINE_S
    while any(getattr(node, "answered_ns", final_ns) < final_ns for node in nodes):
        if time.monotonic() > deadline:
            return
        executor.spin_once(timeout_sec=0.01)


def any_done(nodes: Sequence[Node]) -> bool:
    """Whether a node finished its run (``arm_sim`` at the end of the scenario)."""
    return any(getattr(node, "done", False) for node in nodes)


def finished(nodes: Sequence[Node]) -> bool:
    """Whether the process is over: a node finished its run, or every node is a managed
    node that was shut down (one managed node shut down in a composed process leaves the
    others running)."""
    return any_done(nodes) or all(getattr(node, "finalized", False) for node in nodes)


def run_node(
    make_node: Callable[[], Node],
    args: list[str] | None = None,
    before_teardown: Callable[[Node], None] | None = None,
    report_matches: bool = True,
) -> int:
    """Create the node, spin it until shutdown, and return the process exit code.

    A bad parameter exits with code 2 and one line naming the node, key and value
    (no traceback: it is the user's input, not a bug). A core error that escapes the spin
    (a node's callbacks catch their own and brake: ``exit_code`` 3) is a runtime fault:
    one ``fault:`` line and exit code 3. ``before_teardown(node)`` runs when
    a ``done`` node's messages are acknowledged, before the node and its DDS participant
    are destroyed (the transport benchmark reports there and waits for its turn to exit).
    With ``report_matches`` the node reports its matched endpoints for bringup's start
    (``match_report``).
    """
    teardown = None if before_teardown is None else (lambda nodes: before_teardown(nodes[0]))
    return run_nodes([make_node], args, teardown, report_matches)


def run_nodes(
    makers: Sequence[Callable[[], Node]],
    args: list[str] | None = None,
    before_teardown: Callable[[list[Node]], None] | None = None,
    report_matches: bool = True,
) -> int:
    """:func:`run_node` for several nodes in one process and one executor (composed).

    The process ends when any node is ``done`` (``arm_sim`` at the end of the scenario),
    once every node's messages are acknowledged, its last ``/diagnostics`` summary included.
    Its exit code is the first non-zero ``exit_code`` of the nodes in the order made (0 if
    none).
    """
    dds_profile.apply_default()
    rclpy.init(args=args)
    stop = StopRequest()
    nodes: list[Node] = []
    try:
        executor = make_executor()
        for make_node in makers:
            nodes.append(make_node())
            if isinstance(nodes[-1], managed.ManagedNode):  # checks its QoS overrides itself
                managed.autostart(nodes[-1])
            else:
                managed.check_qos_overrides(nodes[-1])
    except (ParameterError, SurfaceFollowingError, InvalidQosOverridesError) as error:
        print(f"error: {error}", file=sys.stderr)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        return EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        rclpy.try_shutdown()
        return 0
    try:
        for node in nodes:
            if report_matches:
                MatchReporter(node)  # its timer keeps it alive as long as the node
            executor.add_node(node)
        while rclpy.ok() and not stop.requested and not finished(nodes):
            executor.spin_once(timeout_sec=0.1)
        if any_done(nodes):
            finish_answering(executor, nodes)
        for node in nodes if rclpy.ok() else ():  # the final state, acknowledged below
            diagnostics.publish_final(node)
        if stop.requested and not finished(nodes):
            for node in nodes:
                wait_for_acks(node, STOP_ACK_DEADLINE_S)
        elif finished(nodes):
            for node in nodes:
                if late := wait_for_acks(node):
                    node.get_logger().warn(f"exiting with unacknowledged messages on {late}")
            if before_teardown is not None:
                before_teardown(nodes)
    except (SurfaceFollowingError, MessageError) as error:
        names = ", ".join(node.get_name() for node in nodes)
        print(f"fault: {names}: {error}", file=sys.stderr)
        return EXIT_RUNTIME_FAULT
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return next((code for node in nodes if (code := getattr(node, "exit_code", 0))), 0)
