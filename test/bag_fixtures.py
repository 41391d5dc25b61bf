"""Bags of real graph runs for the report tests, written with rosbags' rosbag2 Writer.

`record_run` runs the graph once through `graph_probe.run_graph` and writes every
captured topic into a rosbag2 bag (MCAP storage, metadata version 9), the way a recorder
would: each message keeps its raw CDR payload; its bag timestamp is its header stamp,
the clock value for ``/clock``, and for the unstamped ``/phase_supervisor/phase`` the stamp
of the status step that changed the phase (the phase and the wall estimate are published
together, so it is the paired wall estimate's stamp). The run's merged parameter values go
into the metadata's ``custom_data`` under ``surface_following/params`` (JSON) and/or a
sidecar ``params.yaml``.

The probe is not part of the lockstep, yet loses nothing: bringup starts the run only once
its readers have matched (``--wait-ready``), they are deep enough to hold a whole run
(``graph_probe.probe_qos``), and after the run it waits until it holds the run's end
(``graph_probe.holds_the_end``; ``arm_sim`` exits only when every reader acknowledged its
messages). An incomplete capture is a failure, not a reason to run the graph again:
``record_run`` checks every bag with ``runs.load_run``, which refuses an incomplete recording.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml
from graph_probe import Capture, run_graph
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from surface_following.bags import PARAMS_KEY, load_run
from surface_following.graph import conversions, topics
from surface_following.params import presets
from surface_following.params.overrides import parse_override
from surface_following.run import inprocess

# Machinery tests (bags, recording, replay, report) run one short cycle on the benign plant
# (surface_following.params.presets); the grounded plant of config/paper.yaml is exercised by
# test_graph_lockstep, test_default_outcomes and the property test of the in-process loop.
SHORT_RUN = list(presets.SHORT_RUN)


def ros_type_name(message_type: type) -> str:
    """``pkg/msg/Name`` of a generated rclpy message class."""
    return f"{message_type.__module__.split('.')[0]}/msg/{message_type.__name__}"


def merged_params(overrides: Sequence[str]) -> dict[str, Any]:
    """Every node's parameter values of a run: config/paper.yaml plus ``key:=value`` overrides."""
    values = dict(parse_override(text) for text in overrides)
    return inprocess.values_from_params_file(inprocess.default_params_file(), values)


def bag_stamps(capture: Capture, topic: str) -> list[int]:
    """Bag timestamp of each captured message of ``topic`` [ns] (see the module docstring)."""
    if topic == topics.CLOCK:
        return [conversions.from_time(m.clock) for m in capture.messages(topic)]
    if topic == topics.PHASE:
        walls = capture.stamped(topics.WALL_ESTIMATE).tolist()
        count = len(capture.payloads[topic])
        if len(walls) != count:
            raise ValueError(f"{count} phase messages but {len(walls)} wall estimates")
        return walls
    return capture.stamped(topic).tolist()


def write_bag(
    capture: Capture,
    bag_dir: Path,
    params: dict[str, Any],
    *,
    custom_data: bool = True,
    sidecar: bool = False,
    omit_topics: Iterable[str] = (),
) -> Path:
    """Write the captured topics into a rosbag2 MCAP bag at ``bag_dir`` (must not exist)."""
    typestore = get_typestore(Stores.ROS2_JAZZY)
    omitted = set(omit_topics)
    entries: list[tuple[int, int, str, bytes]] = []
    order = {topic: i for i, topic in enumerate(topics.GRAPH)}
    for topic, payloads in capture.payloads.items():
        if topic in omitted:
            continue
        for stamp, data in zip(bag_stamps(capture, topic), payloads, strict=True):
            entries.append((stamp, order[topic], topic, data))
    entries.sort(key=lambda entry: (entry[0], entry[1]))
    writer = Writer(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
    if custom_data:
        writer.set_custom_data(PARAMS_KEY, json.dumps(params))
    with writer:
        connections = {
            topic: writer.add_connection(topic, ros_type_name(message_type), typestore=typestore)
            for topic, (message_type, _) in topics.GRAPH.items()
            if topic not in omitted
        }
        for stamp, _, topic, data in entries:
            writer.write(connections[topic], stamp, data)
    if sidecar:
        (bag_dir / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=True))
    return bag_dir


def record_run(bag_dir: Path, overrides: Sequence[str], **options: Any) -> tuple[Capture, Path]:
    """Run the graph with ``overrides`` once and write its complete bag to ``bag_dir``."""
    capture = run_graph(list(overrides))
    if capture.returncode != 0:
        raise RuntimeError(f"graph run {list(overrides)} failed:\n{capture.output}")
    write_bag(capture, bag_dir, merged_params(overrides), **options)
    load_run(bag_dir)  # TruncatedBagError names what the probe missed
    return capture, bag_dir
