"""Bags of real graph runs for the replay tests, and fresh nodes to replay them into.

`record_bag` runs the graph through `graph_probe.run_graph` and writes what the probe
captured as a rosbag2 bag (metadata version 9, MCAP storage) with `rosbags`: every topic
with its type hash and offered QoS, each message logged at its own stamp (the header stamp,
or the time a ``/clock`` message carries), so the bag's timeline is sim time. The project's
recorder writes receive times instead; replay handles both.

`start_nodes` starts ``ft_sensor`` and ``phase_supervisor`` from the install space with the
run's parameters, and `Probe` captures their output in the test process.
"""

from __future__ import annotations

import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path

import yaml
from graph_probe import TOPIC_TYPES, Capture, run_graph
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message, serialize_message
from recording import wait_until
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime as RosbagsTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from spinner import Spinner

from surface_following.cli.inspect_tools import type_name_of
from surface_following.graph import conversions, topics
from surface_following.graph.match_report import MatchReporter
from surface_following.params import presets
from surface_following.params.overrides import overrides_yaml
from surface_following.run import bringup

# One short CDABC cycle on the benign plant (surface_following.params.presets) that still
# lands on a 5 mm closer wall (~2.6 s of sim time: the default tail).
SHORT_RUN = [
    *presets.BENIGN_PLANT,
    "cycles:=1",
    "zeta_mm:=5.0",
    "mode:=transition",
    *presets.SHORT_SEGMENTS,
]
PROBE_NAME = "replay_probe"
RAW_INPUTS = (topics.CLOCK, topics.JOINT_STATES, topics.FT_RAW, topics.FT_TEMPERATURE)
# rmw's "infinite" duration, as Jazzy's recorder writes it into offered_qos_profiles
INFINITE = RosbagsTime(sec=9223372036, nsec=854775807)


def rosbags_qos(profile: QoSProfile) -> Qos:
    """The offered-QoS entry of a topic published with ``profile``."""
    return Qos(
        history=QosHistory[profile.history.name],
        depth=profile.depth,
        reliability=QosReliability[profile.reliability.name],
        durability=QosDurability[profile.durability.name],
        deadline=INFINITE,
        lifespan=INFINITE,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=INFINITE,
        avoid_ros_namespace_conventions=False,
    )


def log_times(capture: Capture) -> dict[str, list[int]]:
    """Each message's stamp [ns]; a phase message takes its wall estimate's stamp."""
    times: dict[str, list[int]] = {}
    for topic in capture.payloads:
        if topic == topics.PHASE:
            continue
        if topic == topics.CLOCK:
            times[topic] = [conversions.from_time(m.clock) for m in capture.messages(topic)]
        else:
            times[topic] = [int(s) for s in capture.stamped(topic)]
    walls, phases = times[topics.WALL_ESTIMATE], capture.payloads[topics.PHASE]
    if len(walls) != len(phases):
        raise ValueError(f"{len(phases)} phase messages but {len(walls)} wall estimates")
    times[topics.PHASE] = list(walls)
    return times


def write_bag(path: Path, capture: Capture) -> Path:
    """Write a captured run as a rosbag2 (v9, MCAP) bag at ``path`` (a new directory)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    times = log_times(capture)
    entries = [
        (stamp, topic, data)
        for topic in TOPIC_TYPES
        for stamp, data in zip(times[topic], capture.payloads[topic], strict=True)
    ]
    entries.sort(key=lambda entry: entry[0])  # stable: per-topic order is kept
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {
            topic: writer.add_connection(
                topic,
                type_name_of(message_type),
                typestore=typestore,
                offered_qos_profiles=[rosbags_qos(topics.GRAPH[topic][1])],
            )
            for topic, message_type in TOPIC_TYPES.items()
        }
        for stamp, topic, data in entries:
            writer.write(connections[topic], stamp, data)
    return path


def write_messages(
    path: Path, entries: Sequence[tuple[str, int, object]], qos: dict[str, QoSProfile]
) -> Path:
    """A small bag of ``(topic, log time [ns], message)`` entries, offered with ``qos``."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for topic, _, message in entries:
            if topic not in connections:
                connections[topic] = writer.add_connection(
                    topic,
                    type_name_of(type(message)),
                    typestore=typestore,
                    offered_qos_profiles=[rosbags_qos(qos[topic])],
                )
        for topic, stamp, message in sorted(entries, key=lambda entry: entry[1]):
            writer.write(connections[topic], stamp, serialize_message(message))
    return path


def record_bag(path: Path, overrides: Sequence[str]) -> Capture:
    """Run the graph with ``overrides`` and write its bag at ``path``."""
    capture = run_graph(list(overrides))
    if capture.returncode == 0:
        write_bag(path, capture)
    return capture


def read_topic(path: Path, topic: str, message_type: type) -> list:
    """Every message of ``topic`` in the bag at ``path``, decoded, in log-time order."""
    reader = Reader(path)
    reader.open()
    try:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise ValueError(f"bag {path} has no topic {topic}")
        return [
            deserialize_message(bytes(data), message_type)
            for _, _, data in reader.messages(connections=connections)
        ]
    finally:
        reader.close()


def node_arguments(node: str, overrides: Sequence[str]) -> list[str]:
    """``--ros-args --params-file paper.yaml -p k:=v ...`` with the overrides ``node`` declares.

    The same routing as `bringup` (shared keys go to every node, a node's own keys only to
    it), written as ``-p`` arguments.
    """
    document = overrides_yaml(list(overrides))
    values = {
        **document.get("/**", {}).get("ros__parameters", {}),
        **document.get(node, {}).get("ros__parameters", {}),
    }
    arguments = ["--ros-args", "--params-file", str(bringup.default_params_file())]
    for key, value in values.items():
        arguments += ["-p", f"{key}:={yaml.safe_dump(value, default_flow_style=True).strip()}"]
    return arguments


def start_nodes(
    names: Sequence[str], overrides: Sequence[str], log_dir: Path
) -> list[bringup.Child]:
    """Start each named node's installed executable with the run's parameters."""
    children = []
    for name in names:
        log_path = log_dir / f"{name}.log"
        log_file = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed by bringup.stop
        process = subprocess.Popen(
            [str(bringup.executable(name)), *node_arguments(name, overrides)],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        children.append(bringup.Child(name, process, log_path, log_file))
    return children


class Probe:
    """Raw subscriptions in the test process, spun in a thread; payloads in arrival order.

    ``subscriptions`` maps topic -> (message type, QoS); they are created in that order.
    """

    def __init__(self, subscriptions: Mapping[str, tuple[type, QoSProfile]]) -> None:
        self.types = {topic: spec[0] for topic, spec in subscriptions.items()}
        self.payloads: dict[str, list[bytes]] = {topic: [] for topic in subscriptions}
        self._spinner = Spinner()
        self.node = self._spinner.node(PROBE_NAME)
        for topic, (message_type, qos) in subscriptions.items():
            self.node.create_subscription(
                message_type, topic, self.payloads[topic].append, qos, raw=True
            )
        MatchReporter(self.node)  # a replay --wait-ready PROBE_NAME counts its readers too

    @classmethod
    def of_graph(cls, topic_names: Sequence[str]) -> Probe:
        """Subscriptions to graph topics with the QoS the graph publishes them with."""
        return cls({topic: topics.GRAPH[topic] for topic in topic_names})

    def messages(self, topic: str) -> list:
        return [deserialize_message(data, self.types[topic]) for data in self.payloads[topic]]

    def wait_for(self, condition, timeout_s: float) -> bool:
        return wait_until(condition, timeout_s, poll_s=0.05)

    def statuses(self) -> list[conversions.SupervisorStatus]:
        return [
            conversions.status_from_message(m) for m in self.messages(topics.SUPERVISOR_STATUS)
        ]

    def close(self) -> None:
        self._spinner.close()
