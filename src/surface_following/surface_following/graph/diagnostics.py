"""``/diagnostics``: each node's summary about once a second, as ``diagnostic_updater`` has it.

What ``diagnostic_updater``'s ``Updater`` does, and this module does too: every period
(parameter ``diagnostic_updater.period``, default 1.0 s; here ``diagnostics_period_s``) a node
publishes one ``diagnostic_msgs/DiagnosticArray`` on the absolute ``/diagnostics`` (QoS
depth 1, reliable, volatile), holding one ``DiagnosticStatus`` per task of the node. A
status is named ``"<node name>: <task>"`` (the node's own name, not its fully qualified one:
``diagnostic_updater.use_fqn`` is false by default), carries the node's ``hardware_id``
(``"none"`` for a node without a device), a level (OK, WARN, ERROR), a message and its
values as strings (a bool as ``True``/``False``).

Where it differs, and why: the timer runs on the steady clock (the updater's runs on the
node's clock, which under ``use_sim_time`` waits for ``/clock``, so a paused or stalled sim
would report nothing; diagnostics are about the process); the header stamp is the graph's
sim time (the node's clock, ``/clock``, for the sim-time nodes; ``arm_sim``, which
publishes ``/clock``, gives its latest step's time), so that a bag's stamps are all of one
time base; and a node publishes its summary once more as it ends (``run_nodes``, as
``force_update`` would), so that a bag holds each node's final state.

The summary itself (level, message, values) is ROS-free: :func:`summarize`; each node
gives its own from the state it already keeps (its ``summary()``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Literal

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from surface_following.graph import contract, topics
from surface_following.graph.conversions import to_time

Level = Literal["OK", "WARN", "ERROR"]
# In increasing severity; DiagnosticStatus's byte levels.
LEVELS: dict[Level, bytes] = {
    "OK": DiagnosticStatus.OK,
    "WARN": DiagnosticStatus.WARN,
    "ERROR": DiagnosticStatus.ERROR,
}
SEVERITY: dict[Level, int] = {level: rank for rank, level in enumerate(LEVELS)}
# diagnostic_updater's hardware id of a node that drives no device.
NO_HARDWARE = "none"

# Each node's task (its status is named "<node name>: <task>") and hardware id: the
# simulated arm (its drives; the arm the controller commands), the simulated F/T sensor,
# and none for the supervisor, which drives no device.
TASKS: dict[str, tuple[str, str]] = {
    contract.ARM_SIM: ("drives", "sim_arm"),
    contract.FT_SENSOR: ("F/T pipeline", "sim_ft_sensor"),
    contract.PHASE_SUPERVISOR: ("phase", NO_HARDWARE),
    contract.SURFACE_CONTROLLER: ("servo", "sim_arm"),
}


@dataclass(frozen=True)
class Summary:
    """One node's state for ``/diagnostics``: level, one-line message, ``(key, text)`` pairs."""

    level: Level
    message: str
    values: tuple[tuple[str, str], ...]


def text(value: object) -> str:
    """A value as ``DiagnosticStatusWrapper.add`` writes it: a bool as ``True``/``False``,
    a float with 6 significant digits (a C++ stream's default), anything else by ``str``."""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def summary_of(level: Level, message: str, values: Mapping[str, object]) -> Summary:
    """A summary of ``values`` (in their order, as :func:`text`) at a level set by the node."""
    return Summary(level, message, tuple((key, text(value)) for key, value in values.items()))


def summarize(
    values: Mapping[str, object], ok: str, problems: Iterable[tuple[bool, Level, str]] = ()
) -> Summary:
    """A summary of ``values`` (in their order) and of ``problems``: ``(holds, level, text)``
    for each condition the node checks.

    The level is the worst level of the problems that hold (OK if none does); the message
    is ``ok`` if none holds, else their texts, worst first, joined by "; " (as the updater's
    ``mergeSummary`` joins the messages of non-OK summaries).
    """
    found = [(level, what) for holds, level, what in problems if holds and level != "OK"]
    found.sort(key=lambda problem: -SEVERITY[problem[0]])
    level: Level = found[0][0] if found else "OK"
    return summary_of(level, "; ".join(what for _, what in found) if found else ok, values)


def status_name(node_name: str, task: str) -> str:
    """The status name diagnostic_updater gives a node's task: ``"<node name>: <task>"``."""
    return f"{node_name}: {task}"


def status(node_name: str, task: str, hardware_id: str, summary: Summary) -> DiagnosticStatus:
    """The ``DiagnosticStatus`` of one task's summary."""
    return DiagnosticStatus(
        level=LEVELS[summary.level],
        name=status_name(node_name, task),
        message=summary.message,
        hardware_id=hardware_id,
        values=[KeyValue(key=key, value=value) for key, value in summary.values],
    )


def array(stamp_ns: int, statuses: Iterable[DiagnosticStatus]) -> DiagnosticArray:
    """One ``/diagnostics`` message stamped ``stamp_ns`` [ns]."""
    message = DiagnosticArray(status=list(statuses))
    message.header.stamp = to_time(stamp_ns)
    return message


class Updater:
    """Publishes ``node``'s ``summary()`` on ``/diagnostics`` every ``period_s`` [s] of the
    steady clock, as its contract node ``role``'s task and hardware (:data:`TASKS`).

    ``stamp_ns()``: the header stamp [ns]; by default the node's clock (sim time under
    ``use_sim_time``). :meth:`update` publishes at once (``run_nodes`` calls it at the end).
    """

    def __init__(
        self,
        node: Node,
        role: str,
        summary: Callable[[], Summary],
        period_s: float,
        stamp_ns: Callable[[], int] | None = None,
    ) -> None:
        if role not in TASKS:
            raise ValueError(f"diagnostics: role {role!r} is not one of {sorted(TASKS)}")
        self._node = node
        self.task, self.hardware_id = TASKS[role]
        self._summary = summary
        self._stamp_ns = stamp_ns or (lambda: node.get_clock().now().nanoseconds)
        self._publisher = topics.create_publisher(node, topics.DIAGNOSTICS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(period_s, self.update, clock=steady)

    def update(self) -> None:
        """Publish the node's summary now."""
        entry = status(self._node.get_name(), self.task, self.hardware_id, self._summary())
        self._publisher.publish(array(self._stamp_ns(), [entry]))


def publish_final(node: Node) -> None:
    """Publish ``node``'s summary once more if it has an :class:`Updater` (``diagnostics``)."""
    updater = getattr(node, "diagnostics", None)
    if isinstance(updater, Updater):
        updater.update()
