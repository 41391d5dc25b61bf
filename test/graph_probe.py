"""Run the real node graph through `bringup` and capture every message it publishes.

A probe node in the test process subscribes, without deserialising, to every topic of the
graph; `bringup` waits for the probe's subscriptions before it starts the run, so nothing
is missed. Messages are decoded afterwards, by topic, in arrival order (per topic, the
order of publication: every lockstep topic is reliable).
"""

from __future__ import annotations

import os
import subprocess
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from surface_following.graph import conversions, topics
from surface_following.graph.match_report import MatchReporter
from surface_following.run.bringup import executable

TOPIC_TYPES = {topic: message_type for topic, (message_type, _) in topics.GRAPH.items()}
PROBE_NAME = "graph_probe"
PROBE_DEPTH = 20_000
LATCHED_TOPICS = {topics.PHASE, topics.WALL_ESTIMATE, topics.ARM_SAFETY}


@dataclass
class Capture:
    """Serialised messages of one run, by topic, in order of arrival."""

    payloads: dict[str, list[bytes]] = field(default_factory=dict)
    returncode: int = 0
    output: str = ""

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


def run_graph(
    overrides: list[str], timeout_s: float = 600.0, bringup_args: Sequence[str] = ()
) -> Capture:
    """Run `bringup` with ``-p`` overrides (and ``bringup_args``, e.g. ``--composed``)
    while a probe captures every topic."""
    capture = Capture(payloads={topic: [] for topic in TOPIC_TYPES})
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node(PROBE_NAME, context=context, start_parameter_services=False)
    for topic, message_type in TOPIC_TYPES.items():
        # deep readers: a latched topic's depth of 1 would let "running" replace "waiting"
        # before the probe's thread took it
        node.create_subscription(
            message_type, topic, capture.payloads[topic].append, probe_qos(topic), raw=True
        )
    MatchReporter(node)  # bringup waits until the probe's readers have matched (--wait-ready)
    executor = EventsExecutor(context=context)  # keeps up with the graph under load
    executor.add_node(node)
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.05)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    command = [str(executable("bringup")), "--domain-id", os.environ["ROS_DOMAIN_ID"]]
    command += ["--wait-ready", PROBE_NAME]
    command += list(bringup_args)
    for override in overrides:
        command += ["-p", override]
    for topic in TOPIC_TYPES:
        if topic not in LATCHED_TOPICS:
            command += ["--wait-subscriber", topic]
    try:
        result = subprocess.run(
            command, capture_output=True, text=True, timeout=timeout_s, check=False
        )
        capture.returncode = result.returncode
        capture.output = result.stdout + result.stderr
        # let the last reliable messages arrive before the probe goes away
        drain_until = len(capture.payloads[topics.JOINT_COMMANDS])
        for _ in range(40):
            stop.wait(0.05)
            if len(capture.payloads[topics.JOINT_COMMANDS]) == drain_until:
                break
            drain_until = len(capture.payloads[topics.JOINT_COMMANDS])
    finally:
        stop.set()
        thread.join(timeout=5.0)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return capture


def workspace() -> Path:
    return Path(__file__).resolve().parents[1]
