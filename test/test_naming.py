"""The graph under a namespace and with a remapped topic: names resolve as in any ROS node.

`bringup --namespace /robot1` runs every node in ``/robot1`` (``/joint_states`` becomes
``/robot1/joint_states``; ``/clock`` stays global), and `bringup --remap
/ft_sensor/raw:=/driver/ft/raw` moves the raw F/T stream where a real driver would publish
it. The start gate must resolve its names through the same rules, or the run would wait
for endpoints that never appear. The probe (`graph_probe`) is given the same rules, so it
subscribes under the resolved names; bringup waits for its readers (``--wait-subscriber``
by contract path, resolved by bringup) before the start, so it receives every step.
The namespaced run also names its frames as a robot's prefixed TF tree would
(``base_frame``, ``sensor_frame``).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from graph_probe import Capture, run_graph

from surface_following import bags
from surface_following.bags.format import TOPIC_NAMES_KEY
from surface_following.graph import conversions, topics
from surface_following.params import presets
from surface_following.run.bringup import executable, naming_args

# the namespaced run's frame ids
FRAMES = {"base_frame": "robot1/base_link", "sensor_frame": "robot1/ft_sensor_link"}
CASES = {
    # bringup's words, and where four topics are expected
    "namespace": (
        ("--namespace", "/robot1"),
        {
            topics.JOINT_STATES: "/robot1/joint_states",
            topics.FT_RAW: "/robot1/ft_sensor/raw",
            topics.SUPERVISOR_STATUS: "/robot1/phase_supervisor/status",
            topics.CLOCK: "/clock",
        },
    ),
    "remapped": (
        ("--remap", "/ft_sensor/raw:=/driver/ft/raw"),
        {
            topics.JOINT_STATES: "/joint_states",
            topics.FT_RAW: "/driver/ft/raw",
            topics.SUPERVISOR_STATUS: "/phase_supervisor/status",
            topics.CLOCK: "/clock",
        },
    ),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def named_run(request) -> tuple[dict[str, str], Capture]:
    words, expected = CASES[request.param]
    namespace = words[1] if words[0] == "--namespace" else None
    remaps = [words[1]] if words[0] == "--remap" else []
    frames = [f"{key}:={value}" for key, value in FRAMES.items()] if namespace else []
    capture = run_graph(
        [*presets.SHORT_RUN, *frames], bringup_args=words, naming=naming_args(namespace, remaps)
    )
    return expected, capture


def stamps_ns(capture: Capture, topic: str) -> np.ndarray:
    return np.array(
        [conversions.from_time(m.header.stamp) for m in capture.messages(topic)], dtype=np.int64
    )


def test_the_run_completes_under_the_resolved_names(named_run) -> None:
    _expected, capture = named_run
    assert capture.returncode == 0, capture.output[-3000:]
    assert "bringup: run complete" in capture.output


def test_the_probe_listened_under_the_resolved_names(named_run) -> None:
    expected, capture = named_run
    assert {topic: capture.names[topic] for topic in expected} == expected


def test_the_run_arrives_under_the_resolved_names(named_run) -> None:
    """From step 0 (bringup waited for the probe's readers) to the last step (arm_sim waits
    for every reader's acknowledgement before it exits), on the servo and F/T grids. Not
    necessarily every step: the probe is not in the loop, and a reader more than the
    writer's depth (1000 messages) behind loses a block on a loaded machine."""
    _expected, capture = named_run
    joints = stamps_ns(capture, topics.JOINT_STATES)
    assert len(joints) > 100
    period_ns = int(joints[1] - joints[0])
    assert joints[0] == 0
    assert np.isin(joints, np.arange(0, joints[-1] + 1, period_ns)).all()
    assert (np.diff(joints) > 0).all()
    raw = np.unique(stamps_ns(capture, topics.FT_RAW))
    grid = np.arange(1, 3 * (joints[-1] // period_ns) + 1) * period_ns // 3
    assert raw[0] == grid[0]
    assert raw[-1] == joints[-1]
    assert np.isin(raw, grid).all()
    status = np.unique(stamps_ns(capture, topics.SUPERVISOR_STATUS))
    assert status[0] == 0
    assert np.isin(status, np.arange(0, joints[-1] + 1, period_ns)).all()


def test_every_message_carries_the_frame_ids_of_its_parameters(named_run) -> None:
    expected, capture = named_run
    namespaced = expected[topics.JOINT_STATES].startswith("/robot1/")
    base = FRAMES["base_frame"] if namespaced else "base_link"
    sensor = FRAMES["sensor_frame"] if namespaced else "ft_sensor_link"
    in_sensor = {topics.FT_RAW, topics.FT_TEMPERATURE}
    in_base = {
        topics.JOINT_STATES,
        topics.TRUE_CONTACT,
        topics.TRUE_TIP,
        topics.FT_WRENCH,
        topics.FT_WRENCH_SERVO,
        topics.WALL_ESTIMATE,
        topics.JOINT_COMMANDS,
        topics.DESIRED_TIP,
        topics.TRACKING_ERROR,
        topics.NORMAL,
    }
    for topic in in_sensor | in_base:
        frame_ids = {m.header.frame_id for m in capture.messages(topic)}
        assert frame_ids == {sensor if topic in in_sensor else base}, topic


@pytest.mark.parametrize(
    ("words", "message"),
    [
        (["--namespace", "robot1"], "--namespace 'robot1': Invalid namespace"),
        (["--remap", "/ft_sensor/raw"], "--remap '/ft_sensor/raw': expected FROM:=TO"),
        (["--remap", "/ft sensor:=/x"], "--remap '/ft sensor:=/x': Invalid topic name"),
    ],
)
def test_a_bad_name_is_refused_before_anything_starts(words: list[str], message: str) -> None:
    done = subprocess.run(
        [str(executable("bringup")), *words], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 1
    assert message in done.stderr
    assert "Traceback" not in done.stderr
    assert "ROS_DOMAIN_ID" not in done.stdout  # refused before a domain was claimed


# ------------------------------------------------------------------ a recorded run


@pytest.fixture(scope="module")
def namespaced_bag(tmp_path_factory) -> Path:
    """One short `experiment` run under ``/robot1`` with the raw F/T remapped too."""
    out = tmp_path_factory.mktemp("named_bags")
    command = [str(executable("experiment")), "--zeta-mm", "0", "--modes", "direct"]
    command += ["--cycles", "1", "--no-report", "--bags", str(out), "--name", "named"]
    command += ["--namespace", "/robot1", "--remap", "ft_sensor/raw:=/driver/ft/raw"]
    for override in presets.QUICK_SEGMENTS:
        command += ["-p", override]
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID")  # the experiment claims a domain of its own
    done = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return out / "named" / "zeta_0mm_direct"


def test_the_recorder_records_the_resolved_names(namespaced_bag) -> None:
    with bags.open_bag(namespaced_bag) as bag:
        recorded = set(bag.topics)
        names = json.loads(bag.custom_data[TOPIC_NAMES_KEY])
    assert {"/robot1/joint_states", "/driver/ft/raw", "/clock"} <= recorded
    assert not {topics.JOINT_STATES, topics.FT_RAW} & recorded
    assert names[topics.FT_RAW] == "/driver/ft/raw"
    assert names[topics.SUPERVISOR_STATUS] == "/robot1/phase_supervisor/status"


def test_the_loader_reads_the_namespaced_bag_under_the_contract_paths(namespaced_bag) -> None:
    run = bags.load_run(namespaced_bag)  # refuses a run with a gap or a missing topic
    assert len(run.joint_states.stamp_ns) == len(run.joint_commands.stamp_ns)
    assert run.joint_states.stamp_ns[0] == 0
