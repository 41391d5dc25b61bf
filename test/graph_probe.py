"""Run the real node graph through `bringup` and capture every message it publishes.

A probe node in the test process (`GraphProbe`) subscribes, without deserialising, to every
topic of the graph; `bringup` waits for the probe's readers to match before it starts the
run (``--wait-ready``), so the capture begins at step 0. Its readers hold a whole short run
(`probe_qos`), so a probe that falls behind loses nothing. Messages are decoded afterwards,
by topic, in arrival order (per topic, the order of publication: every lockstep topic is
reliable).

When bringup has exited, the probe waits for an event, not for a quiet interval: the run's
end (`holds_the_end`). ``arm_sim`` exits only once every reader acknowledged what it
published, and its last ``/arm_sim/safety`` report names its terminal state and last step;
then the probe takes what its readers still hold.
"""

from __future__ import annotations

import os
import subprocess
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from surface_following.graph import contract, conversions, topics
from surface_following.graph.match_report import MatchReporter
from surface_following.run.bringup import executable

TOPIC_TYPES = {topic: message_type for topic, (message_type, _) in topics.GRAPH.items()}
PROBE_NAME = "graph_probe"
PROBE_DEPTH = 20_000
LATCHED_TOPICS = {topics.PHASE, topics.WALL_ESTIMATE, topics.ARM_SAFETY}
# arm_sim publishes nothing after a safety report in one of these states.
TERMINAL_STATES = frozenset({"done", "stopped"})
SERVO_TOPICS = tuple(t.name for t in contract.TOPICS if t.rate == "servo")
# Published on each node's steady-clock timer, not per step (/diagnostics): how many a run
# holds, and what they say between the steps, depend on the machine.
UNSTEPPED_TOPICS = frozenset(t.name for t in contract.EVERY_NODE_TOPICS)
ARM_SIM_SERVO_TOPICS = tuple(
    t.name for t in contract.published_by(contract.ARM_SIM) if t.rate == "servo"
)
# A failure guard only: the end is normally there when bringup exits.
END_GUARD_S = 60.0


@dataclass
class Capture:
    """Serialised messages of one run, by topic, in order of arrival."""

    payloads: dict[str, list[bytes]] = field(default_factory=dict)
    returncode: int = 0
    output: str = ""
    # contract path -> the name the probe subscribed under (its namespace and remappings)
    names: dict[str, str] = field(default_factory=dict)

    def messages(self, topic: str) -> list:
        return [deserialize_message(data, TOPIC_TYPES[topic]) for data in self.payloads[topic]]

    def status(self) -> list[conversions.SupervisorStatus]:
        return [
            conversions.status_from_message(m) for m in self.messages(topics.SUPERVISOR_STATUS)
        ]

    def phases(self) -> list[str]:
        """Phase after each step, collapsed to the sequence of distinct phases."""
        sequence: list[str] = []
        for status in self.status():
            if not sequence or sequence[-1] != status.phase.value:
                sequence.append(status.phase.value)
        return sequence

    def stamped(self, topic: str) -> np.ndarray:
        return np.array(
            [conversions.from_time(m.header.stamp) for m in self.messages(topic)], dtype=np.int64
        )

    def true_normal_force(self, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(t_s, f_n)`` of the simulator's ground-truth contact force along ``-n``."""
        messages = self.messages(topics.TRUE_CONTACT)
        t = np.array([conversions.from_time(m.header.stamp) for m in messages]) * 1e-9
        force = np.array([[m.wrench.force.x, m.wrench.force.y] for m in messages])
        return t, -(force @ normal)

    def torques(self) -> tuple[np.ndarray, np.ndarray]:
        messages = self.messages(topics.JOINT_COMMANDS)
        stamps = np.array([conversions.from_time(m.header.stamp) for m in messages])
        return stamps, np.array([list(m.effort) for m in messages])


def probe_qos(topic: str) -> QoSProfile:
    """The graph's QoS for ``topic``, with a reader deep enough to hold a whole short run
    (a probe that falls behind must not lose the oldest messages)."""
    qos = topics.GRAPH[topic][1]
    return QoSProfile(
        history=qos.history,
        depth=PROBE_DEPTH,
        reliability=qos.reliability,
        durability=qos.durability,
    )


def run_end(payloads: Mapping[str, Sequence[bytes]]) -> tuple[str, int] | None:
    """arm_sim's terminal state and the stamp of its last step [ns], from its latest
    ``/arm_sim/safety`` report; None while that report is not a terminal one."""
    reports = payloads.get(topics.ARM_SAFETY) or []
    if not reports:
        return None
    stamp_ns, values = safety_report(deserialize_message(reports[-1], DiagnosticArray))
    state = values.get("state")
    if state not in TERMINAL_STATES:
        return None
    return state, stamp_ns


def safety_report(message: DiagnosticArray) -> tuple[int, dict[str, str]]:
    """One ``/arm_sim/safety`` report: its stamp [ns] and its key values."""
    (status,) = message.status
    return conversions.from_time(message.header.stamp), {kv.key: kv.value for kv in status.values}


def brake_began_ns(stamp_ns: int, values: Mapping[str, str], period_ns: int) -> int:
    """The plant's time [ns] at which arm_sim began to brake, from any ``/arm_sim/safety``
    report of the brake or after it (``stamp_ns``, its key ``values``): the report's stamp
    less its ``brake_steps`` servo periods of ``period_ns`` (each brake step advances the
    plant one period, and nothing else does while it brakes).

    A reader may not hold the 'braking' report itself: the topic is latched with a writer
    history of one, so a newer report replaces one not yet delivered (a drop the writer
    would otherwise repair), and only the latest is certain to arrive."""
    return stamp_ns - int(values["brake_steps"]) * period_ns


def _holds_stamp(payloads: Sequence[bytes], topic: str, stamp_ns: int) -> bool:
    """Whether one of the last messages of ``topic`` is stamped ``stamp_ns`` (a repeat of the
    step before, answering a retransmission, may follow it)."""
    message_type = TOPIC_TYPES[topic]
    return any(
        conversions.from_time(deserialize_message(data, message_type).header.stamp) == stamp_ns
        for data in payloads[-4:]
    )


def holds_the_end(payloads: Mapping[str, Sequence[bytes]]) -> bool:
    """Whether ``payloads`` hold what the end of a run guarantees.

    That is arm_sim's terminal safety report and, on each of arm_sim's servo-rate topics,
    the message of the report's step. After a completed scenario ("done": arm_sim took the
    last step's command) also every other node's message of that step: ft_sensor and
    phase_supervisor answer a step before the controller can, and the controller publishes
    its other topics right after the command. After a brake ("stopped") the other nodes
    may not have answered the last steps before they were stopped.
    """
    end = run_end(payloads)
    if end is None:
        return False
    state, stamp_ns = end
    needed = SERVO_TOPICS if state == "done" else ARM_SIM_SERVO_TOPICS
    return all(_holds_stamp(payloads[topic], topic, stamp_ns) for topic in needed)


class GraphProbe:
    """A node of the test process capturing every graph topic (raw), spun in a thread.

    Its `MatchReporter` lets bringup's ``--wait-ready NAME`` hold the start until the
    probe's readers have matched. ``naming``: the ``-r`` rules the graph's nodes run with
    (a namespace, remappings); the probe resolves the contract's names as they do, and its
    capture is keyed by the contract's paths.
    """

    def __init__(self, name: str = PROBE_NAME, naming: Sequence[str] = ()) -> None:
        self.capture = Capture(payloads={topic: [] for topic in TOPIC_TYPES})
        self._context = rclpy.Context()
        rclpy.init(context=self._context, args=[])
        self.node = rclpy.create_node(
            name,
            context=self._context,
            cli_args=["--ros-args", *naming] if naming else None,
            start_parameter_services=False,
        )
        # deep readers: a latched topic's depth of 1 would let "running" replace "waiting"
        # before the probe's thread took it
        self._subscriptions = {
            topic: self.node.create_subscription(
                message_type,
                topics.relative(topic),
                self.capture.payloads[topic].append,
                probe_qos(topic),
                raw=True,
            )
            for topic, message_type in TOPIC_TYPES.items()
        }
        self.capture.names = {t: sub.topic_name for t, sub in self._subscriptions.items()}
        MatchReporter(self.node)
        self._executor = EventsExecutor(context=self._context)  # keeps up under load
        self._executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def wait_for_end(self, guard_s: float = END_GUARD_S) -> bool:
        """Wait until the capture `holds_the_end` of the run; False if the guard ran out."""
        deadline = time.monotonic() + guard_s
        while not holds_the_end(self.capture.payloads):
            if time.monotonic() > deadline:
                return False
            self._stop.wait(0.02)
        return True

    def close(self) -> None:
        """Stop spinning, take what the readers still hold, destroy the node and context."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        for topic, subscription in self._subscriptions.items():
            message_type = TOPIC_TYPES[topic]
            while (taken := subscription.handle.take_message(message_type, True)) is not None:
                self.capture.payloads[topic].append(taken[0])
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def graph_command(
    overrides: Sequence[str], probe_name: str = PROBE_NAME, bringup_args: Sequence[str] = ()
) -> list[str]:
    """bringup with ``-p`` overrides, waiting for the probe's readers on every topic."""
    command = [str(executable("bringup")), "--domain-id", os.environ["ROS_DOMAIN_ID"]]
    command += ["--wait-ready", probe_name, *bringup_args]
    for override in overrides:
        command += ["-p", override]
    for topic in TOPIC_TYPES:
        if topic not in LATCHED_TOPICS:
            command += ["--wait-subscriber", topic]
    return command


def run_graph(
    overrides: list[str],
    timeout_s: float = 600.0,
    bringup_args: Sequence[str] = (),
    naming: Sequence[str] = (),
) -> Capture:
    """Run `bringup` with ``-p`` overrides (and ``bringup_args``, e.g. ``--composed``)
    while a probe captures every topic; a completed run's capture holds its end.
    ``naming``: the probe's ``-r`` rules, those ``bringup_args`` give the graph."""
    probe = GraphProbe(naming=naming)
    capture = probe.capture
    try:
        result = subprocess.run(
            graph_command(overrides, bringup_args=bringup_args),
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )
        capture.returncode = result.returncode
        capture.output = result.stdout + result.stderr
        if result.returncode == 0 and not probe.wait_for_end():
            capture.output += (
                f"\n(test: the probe had not received the run's end {END_GUARD_S} s later)"
            )
    finally:
        probe.close()
    return capture


def workspace() -> Path:
    return Path(__file__).resolve().parents[1]
