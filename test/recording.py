"""Run the real graph through `bringup` while `record` writes a bag (and a probe listens).

The recorder runs as its own process (``python -m surface_following.cli.record --all``); the
probe is graph_probe's capture, in the test process. `bringup` waits for both (one
``--wait-subscriber`` per subscriber and topic) before it starts the run, so neither misses
a message. A killed recording is read back with the `mcap` library only (complete chunks;
no summary, no footer, no metadata.yaml).
"""

from __future__ import annotations

import io
import os
import signal
import struct
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from graph_probe import END_GUARD_S, LATCHED_TOPICS, TOPIC_TYPES, Capture, GraphProbe
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from surface_following.graph import topics
from surface_following.params import presets, settings
from surface_following.params.overrides import parse_override
from surface_following.run import inprocess
from surface_following.run.bringup import EXPECTED_MATCHES, executable
from surface_following.sim import description
from surface_following_core.trajectory import CdabcTrajectory

# One short CDABC cycle (≈ 2.2 s simulated) on the plant of config/paper.yaml.
SHORT_RUN = ["cycles:=1", *presets.SHORT_SEGMENTS, "tail_s:=0.1"]
PROBE_NAME = "record_probe"
RECORDER_NAME = "record"  # the recorder's node name: bringup waits for its match report
RUN_TIMEOUT_S = 600.0  # the short run takes 20-60 s of wall time on the 2-core machine
STREAMED_TOPICS = [topic for topic in TOPIC_TYPES if topic not in LATCHED_TOPICS]


def servo_steps(overrides: Sequence[str]) -> int:
    """Number of servo steps arm_sim runs for these overrides (steps 0 … last)."""
    values = run_values(overrides)
    trajectory = CdabcTrajectory(
        settings.trajectory_config(values), description.arm(), settings.nominal_wall(values)
    )
    period_ns = settings.timing(values).servo_period_ns
    return round((trajectory.duration_s + values["tail_s"]) * 1e9) // period_ns + 1


def run_values(overrides: Sequence[str]) -> dict:
    """Every node's parameter values of a bringup run with these ``key:=value`` overrides."""
    return inprocess.values_from_params_file(
        inprocess.default_params_file(), dict(parse_override(text) for text in overrides)
    )


def start_recorder(
    bag: Path,
    log_path: Path,
    extra: Sequence[str] = (),
    *,
    prefix: Sequence[str] = (),
    env: Mapping[str, str] | None = None,
) -> subprocess.Popen:
    """``record --all -o bag`` as a separate process, its output in ``log_path``.

    ``prefix`` goes before the command (``ip netns exec HOST``); ``env`` replaces the
    environment (None: this process's).
    """
    command = [
        *prefix,
        sys.executable,
        "-m",
        "surface_following.cli.record",
        "--all",
        "-o",
        str(bag),
        *extra,
    ]
    log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - the child owns it
    try:
        return subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=env)
    finally:
        log.close()


def stop_recorder(process: subprocess.Popen, sig: int = signal.SIGINT) -> int:
    """Signal the recorder and wait until it closed the bag; returns its exit code."""
    process.send_signal(sig)
    return process.wait(timeout=120.0)


def sim_time_nodes() -> int:
    """Graph nodes that run on sim time, each with a /clock subscription (config/paper.yaml)."""
    document = yaml.safe_load(inprocess.default_params_file().read_text()) or {}

    def sim_time(section: str) -> bool | None:
        return ((document.get(section) or {}).get("ros__parameters") or {}).get("use_sim_time")

    shared = bool(sim_time("/**"))
    return sum(
        1
        for node in settings.NODE_NAMES
        if (sim_time(node) if sim_time(node) is not None else shared)
    )


def bringup_command(
    overrides: Sequence[str], subscribers_per_topic: int, ready: Sequence[str] = (RECORDER_NAME,)
) -> list[str]:
    """bringup waiting for ``subscribers_per_topic`` extra subscribers on every streamed topic
    and for the match reports of the ``ready`` nodes (the recorder, a probe).

    bringup's own table expects no /clock subscriber, but the sim-time nodes have one each,
    so waiting for "N more" would be satisfied by them: /clock gets its waits topped up.
    """
    command = [str(executable("bringup")), "--domain-id", os.environ["ROS_DOMAIN_ID"]]
    for name in ready:
        command += ["--wait-ready", name]
    for override in overrides:
        command += ["-p", override]
    for topic in STREAMED_TOPICS:
        waits = subscribers_per_topic
        if topic == topics.CLOCK:
            counted = EXPECTED_MATCHES.get(topics.CLOCK, (1, 0))[1]
            waits = max(waits, sim_time_nodes() + subscribers_per_topic - counted)
        command += ["--wait-subscriber", topic] * waits
    return command


def run_bringup(command: Sequence[str], timeout_s: float = RUN_TIMEOUT_S) -> tuple[int, str]:
    """Run bringup to the end; after ``timeout_s`` SIGINT it (it then stops its nodes)."""
    bringup = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        output, _ = bringup.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        bringup.send_signal(signal.SIGINT)
        output, _ = bringup.communicate(timeout=120.0)
        output += f"\n(test: bringup did not finish in {timeout_s} s: the lockstep stalled)"
    return bringup.returncode, output


@dataclass
class RecordedRun:
    """A graph run recorded to ``bag`` while the probe captured the same topics."""

    bag: Path
    capture: Capture
    steps: int
    bringup_returncode: int = 0
    bringup_output: str = ""
    recorder_returncode: int | None = None
    recorder_log: str = ""


def record_graph(bag: Path, overrides: Sequence[str], extra: Sequence[str] = ()) -> RecordedRun:
    """Run the graph once: recorder process + in-process probe, then SIGINT the recorder.

    The recorder is stopped once the probe holds the run's end (``arm_sim`` exited after
    every reader, the recorder's too, acknowledged its messages); on SIGINT it takes what
    its readers still hold before it closes the bag.
    """
    log_path = bag.parent / f"{bag.name}.record.log"
    recorder = start_recorder(bag, log_path, extra)
    probe = GraphProbe(PROBE_NAME)
    run = RecordedRun(bag, probe.capture, servo_steps(overrides))
    try:
        run.bringup_returncode, run.bringup_output = run_bringup(
            bringup_command(overrides, 2, ready=(PROBE_NAME, RECORDER_NAME))
        )
        if run.bringup_returncode == 0 and not probe.wait_for_end():
            run.bringup_output += (
                f"\n(test: the probe had not received the run's end {END_GUARD_S} s later)"
            )
    finally:
        probe.close()
        if recorder.poll() is None:
            run.recorder_returncode = stop_recorder(recorder)
        else:
            run.recorder_returncode = recorder.returncode
        run.recorder_log = log_path.read_text(errors="replace")
    return run


@dataclass
class Salvage:
    """What the complete chunks of an unfinished MCAP file hold."""

    messages: list[tuple[str, int, bytes]] = field(default_factory=list)  # topic, log time, data
    complete_chunks: int = 0
    stopped_at: str = ""

    def topic(self, name: str) -> list[tuple[int, bytes]]:
        return [(stamp, data) for topic, stamp, data in self.messages if topic == name]


def salvage_mcap(path: Path) -> Salvage:
    """Messages of every complete chunk of ``path`` (read with the `mcap` library only)."""
    salvage = Salvage()
    channels: dict[int, str] = {}
    reader = StreamReader(io.BytesIO(path.read_bytes()), emit_chunks=True, skip_magic=False)
    try:
        for record in reader.records:
            if isinstance(record, Chunk):
                if len(record.data) != record.uncompressed_size:
                    salvage.stopped_at = "partial chunk"
                    break
                for inner in breakup_chunk(record):
                    if isinstance(inner, Channel):
                        channels[inner.id] = inner.topic
                    elif isinstance(inner, Message):
                        salvage.messages.append(
                            (channels[inner.channel_id], inner.log_time, inner.data)
                        )
                salvage.complete_chunks += 1
            elif isinstance(record, Channel):
                channels[record.id] = record.topic
    except (McapError, struct.error) as error:  # the file ends inside a record
        salvage.stopped_at = type(error).__name__
    return salvage


def wait_until(condition, timeout_s: float, poll_s: float = 0.2) -> bool:
    """Poll ``condition()`` until it holds or ``timeout_s`` passed; returns whether it held."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(poll_s)
    return condition()
