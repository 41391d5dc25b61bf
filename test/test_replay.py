"""replay: a recorded run's raw inputs, replayed into fresh nodes, give the recorded phases.

The lockstep contract makes ``ft_sensor`` and ``phase_supervisor`` deterministic functions
of their stamped inputs, so a bag of ``/joint_states``, ``/ft_sensor/raw``,
``/ft_sensor/temperature`` and ``/clock`` replayed into new processes must reproduce the
recorded supervisor output step for step; changing a detector parameter on the replayed
supervisor shows its effect on the same data (how the impact detector is tuned offline).
"""

from __future__ import annotations

import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from geometry_msgs.msg import PointStamped
from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy
from replay_fixtures import (
    PROBE_NAME,
    RAW_INPUTS,
    SHORT_RUN,
    Probe,
    read_topic,
    record_bag,
    start_nodes,
    write_messages,
)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from surface_following.cli import replay
from surface_following.graph import conversions, topics
from surface_following.graph.qos import LATCHED, LOCKSTEP
from surface_following.run import bringup

REPLAY = [sys.executable, "-m", "surface_following.cli.replay"]
NODES = ("ft_sensor", "phase_supervisor")
# one entry per subscription of the two fresh nodes, and their reports that their readers
# matched the replay's writers (a reader that has not yet matched drops what it is sent)
WAIT_FOR_NODES = [
    *("--wait-subscriber", topics.JOINT_STATES) * 2,
    *("--wait-subscriber", topics.FT_RAW),
    *("--wait-subscriber", topics.FT_TEMPERATURE),
    *(argument for node in (*NODES, PROBE_NAME) for argument in ("--wait-ready", node)),
]


@dataclass(frozen=True)
class Recorded:
    bag: Path
    statuses: list[conversions.SupervisorStatus]


def timeline(statuses: list[conversions.SupervisorStatus]) -> list[tuple[int, str]]:
    """Phase after each step: ``(step stamp [ns], phase)``."""
    return [(s.stamp_ns, s.phase.value) for s in statuses]


def first_contact(statuses: list[conversions.SupervisorStatus]) -> conversions.SupervisorStatus:
    """The first status that left FREE."""
    return next(s for s in statuses if s.phase.value != "FREE")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Recorded:
    bag = tmp_path_factory.mktemp("bags") / "short_run"
    capture = record_bag(bag, SHORT_RUN)
    assert capture.returncode == 0, capture.output
    statuses = [
        conversions.status_from_message(m)
        for m in read_topic(
            bag, topics.SUPERVISOR_STATUS, topics.GRAPH[topics.SUPERVISOR_STATUS][0]
        )
    ]
    assert len(statuses) > 2000
    return Recorded(bag, statuses)


def replay_into_fresh_nodes(
    bag: Path, overrides: list[str], expected_steps: int, log_dir: Path
) -> list[conversions.SupervisorStatus]:
    """Start ft_sensor and phase_supervisor, replay the bag's raw inputs, collect the status."""
    probe = Probe.of_graph([topics.SUPERVISOR_STATUS, topics.PHASE])
    children: list[bringup.Child] = []
    try:
        children = start_nodes(NODES, overrides, log_dir)
        # The latched phase arrives once the supervisor's writers matched the probe (its
        # status subscription was announced first), so no status can be missed.
        assert probe.wait_for(lambda: probe.payloads[topics.PHASE], 60.0), [
            child.tail() for child in children
        ]
        command = [
            *REPLAY,
            str(bag),
            "--rate",
            "max",
            "--topics",
            *RAW_INPUTS,
            "--follow",
            topics.SUPERVISOR_STATUS,
            *WAIT_FOR_NODES,
        ]
        result = subprocess.run(command, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stdout + result.stderr
        probe.wait_for(
            lambda: len(probe.payloads[topics.SUPERVISOR_STATUS]) >= expected_steps, 60.0
        )
        dead = bringup.first_dead(children)
        assert dead is None, bringup.failure(dead)
        return probe.statuses()
    finally:
        bringup.stop(children)
        probe.close()


def test_replayed_raw_inputs_reproduce_the_recorded_phase_timeline(recorded, tmp_path) -> None:
    replayed = replay_into_fresh_nodes(recorded.bag, SHORT_RUN, len(recorded.statuses), tmp_path)
    assert timeline(replayed) == timeline(recorded.statuses)
    assert [s.phase.value for s in recorded.statuses][-1] == "FREE"
    assert {s.phase.value for s in recorded.statuses} == {"FREE", "TRANSITION", "CONSTRAINED"}
    # not only the phase: reason, wall estimate and impact stamp are the recorded ones too
    assert replayed == recorded.statuses


@pytest.mark.parametrize(
    ("thresholds", "direction"),
    [
        (["impact_force_threshold_n:=8.0"], "later"),
        (["impact_force_threshold_n:=1.5", "contact_force_threshold_n:=1.0"], "earlier"),
    ],
    ids=["8N", "1.5N"],
)
def test_the_impact_threshold_moves_the_detected_impact_on_replayed_data(
    recorded, tmp_path, thresholds, direction
) -> None:
    # The recorded run used 5 N. Its filtered force reads 1.7, 5.2, 7.2, 8.4, 9.5, 10.1 N on
    # the first steps of the contact (the damper's c·v makes the true force jump to 8 N):
    # 8 N fires two steps later, 1.5 N one step earlier (2.5 N would cross on the same step).
    overrides = [*SHORT_RUN, *thresholds]
    replayed = replay_into_fresh_nodes(recorded.bag, overrides, len(recorded.statuses), tmp_path)
    assert len(replayed) == len(recorded.statuses)
    before, after = first_contact(recorded.statuses), first_contact(replayed)
    assert after.reason.startswith("impact: f_n="), after.reason
    if direction == "later":
        assert after.stamp_ns > before.stamp_ns
        assert after.impact_stamp_ns > before.impact_stamp_ns
    else:
        assert after.stamp_ns < before.stamp_ns
        assert after.impact_stamp_ns < before.impact_stamp_ns
    # the same inputs, the same answers until either supervisor detects the impact
    cut = min(recorded.statuses.index(before), replayed.index(after))
    assert timeline(replayed[:cut]) == timeline(recorded.statuses[:cut])


# --- a small bag: selection, remapping, QoS, generated /clock ---

POINTS = "/demo/point"
STATE = "/demo/state"
STEP_NS = 10_000_000


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    entries: list[tuple[str, int, object]] = []
    for k in range(20):
        point = PointStamped()
        point.header.stamp = conversions.to_time(1_000_000_000 + k * STEP_NS)
        point.point.x = float(k)
        entries.append((POINTS, 1_000_000_000 + k * STEP_NS, point))
    entries.append((STATE, 1_000_000_000, String(data="recorded state")))
    path = tmp_path_factory.mktemp("bags") / "small"
    return write_messages(path, entries, {POINTS: LOCKSTEP, STATE: LATCHED})


def test_replay_offers_each_topic_the_qos_recorded_in_the_bag(small_bag) -> None:
    probe = Probe({POINTS: (PointStamped, LOCKSTEP), STATE: (String, LATCHED)})
    # --loop keeps the publishers alive until the test has looked at them
    replayer = subprocess.Popen(
        [*REPLAY, str(small_bag), "--loop", "--rate", "1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert probe.wait_for(
            lambda: probe.node.count_publishers(POINTS) and probe.node.count_publishers(STATE),
            30.0,
        )
        offered = {
            topic: probe.node.get_publishers_info_by_topic(topic)[0].qos_profile
            for topic in (POINTS, STATE)
        }
    finally:
        replayer.send_signal(signal.SIGINT)
        out, err = replayer.communicate(timeout=30)
        probe.close()
    assert replayer.returncode == 130, out.decode() + err.decode()
    assert offered[STATE].durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    assert offered[STATE].reliability == QoSReliabilityPolicy.RELIABLE
    assert offered[POINTS].durability == QoSDurabilityPolicy.VOLATILE
    assert offered[POINTS].reliability == QoSReliabilityPolicy.RELIABLE


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_while_publishing_ends_replay_with_130_and_no_traceback(
    small_bag, signum: signal.Signals
) -> None:
    """At ``--rate max --loop`` a signal lands between two publishes: with rclpy's handler
    the context was shut down at once and the next publish raised an RCLError (exit 1)."""
    probe = Probe({POINTS: (PointStamped, LOCKSTEP)})
    replayer = subprocess.Popen(
        [*REPLAY, str(small_bag), "--loop", "--rate", "max"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert probe.wait_for(lambda: len(probe.payloads[POINTS]) >= 200, 60.0)  # looping
    finally:
        replayer.send_signal(signum)
        out, err = replayer.communicate(timeout=30)
        probe.close()
    assert replayer.returncode == 130, out.decode() + err.decode()
    assert "Traceback" not in err.decode()


def test_replay_remaps_a_topic_and_generates_the_clock_from_the_bag(small_bag) -> None:
    remapped = "/remapped/point"
    probe = Probe(
        {
            remapped: (PointStamped, LOCKSTEP),
            POINTS: (PointStamped, LOCKSTEP),
            topics.CLOCK: (Clock, LOCKSTEP),
        }
    )
    try:
        command = [
            *REPLAY,
            str(small_bag),
            "--rate",
            "4",
            "--remap",
            f"{POINTS}:={remapped}",
            *("--wait-subscriber", remapped, "--wait-subscriber", topics.CLOCK),
        ]
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stdout + result.stderr
        probe.wait_for(lambda: len(probe.payloads[remapped]) == 20, 10.0)
    finally:
        probe.close()
    assert [m.point.x for m in probe.messages(remapped)] == [float(k) for k in range(20)]
    assert probe.payloads[POINTS] == []
    clock = [conversions.from_time(m.clock) for m in probe.messages(topics.CLOCK)]
    # no /clock in the bag: generated from its log times, at 100 Hz of bag time
    assert clock == [1_000_000_000 + k * STEP_NS for k in range(20)]


def test_replay_of_a_topic_subset_publishes_only_those(small_bag) -> None:
    probe = Probe({STATE: (String, LATCHED)})
    try:
        command = [*REPLAY, str(small_bag), "--topics", STATE, "--no-clock"]
        command += ["--wait-subscriber", STATE]
        result = subprocess.run(command, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stdout + result.stderr
        probe.wait_for(lambda: probe.payloads[STATE], 10.0)
    finally:
        probe.close()
    assert "1 messages on 1 topic(s)" in result.stdout
    assert [m.data for m in probe.messages(STATE)] == ["recorded state"]


# --- input errors: a clear message naming the thing, exit code 2, no traceback ---


def run_replay(arguments: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = replay.main(arguments)
    return code, capsys.readouterr().err


def test_a_missing_bag_is_named(tmp_path, capsys) -> None:
    code, err = run_replay([str(tmp_path / "nope")], capsys)
    assert code == 2
    assert err == f"replay: error: bag {tmp_path / 'nope'}: no such file or directory\n"


def test_a_directory_without_metadata_is_not_a_bag(tmp_path, capsys) -> None:
    code, err = run_replay([str(tmp_path)], capsys)
    assert code == 2
    assert f"{tmp_path} is not a rosbag2 bag: metadata.yaml is missing" in err


def test_a_bare_mcap_file_opens_with_the_topics_of_its_bag_directory(small_bag) -> None:
    (mcap_file,) = small_bag.glob("*.mcap")
    bag, topics = replay.open_bag(small_bag)
    bare, bare_topics = replay.open_bag(mcap_file)
    try:
        assert bare_topics == topics
        assert topics[POINTS].message_count == 20
        assert [m.data for m in bare.messages()] == [m.data for m in bag.messages()]
    finally:
        bag.close()
        bare.close()


def test_an_unknown_topic_lists_the_bag_topics(small_bag, capsys) -> None:
    code, err = run_replay([str(small_bag), "--topics", "/demo/nope"], capsys)
    assert code == 2
    assert "/demo/nope not in the bag; it holds: /demo/point, /demo/state" in err


@pytest.mark.parametrize(
    ("remap", "message"),
    [
        ("/demo/point", "must be written FROM:=TO"),
        (":=/x", "must be written FROM:=TO"),
        ("/demo/other:=/x", "/demo/other is not a replayed topic"),
        ("/demo/point:=/bad name", "/bad name is not a valid topic name"),
        ("/demo/point:=/demo/state", "several replayed topics would publish on ['/demo/state']"),
    ],
)
def test_a_malformed_remap_is_refused(small_bag, capsys, remap, message) -> None:
    code, err = run_replay([str(small_bag), "--remap", remap], capsys)
    assert code == 2
    assert message in err


@pytest.mark.parametrize("rate", ["0", "-1", "fast", "nan"])
def test_a_rate_must_be_positive_or_max(small_bag, capsys, rate) -> None:
    with pytest.raises(SystemExit) as exit_info:
        replay.main([str(small_bag), "--rate", rate])
    assert exit_info.value.code == 2
    assert "--rate must be a number > 0 or 'max'" in capsys.readouterr().err


def test_waiting_for_a_subscriber_of_an_unpublished_topic_is_refused(small_bag, capsys) -> None:
    code, err = run_replay([str(small_bag), "--wait-subscriber", "/other"], capsys)
    assert code == 2
    assert "--wait-subscriber /other: not published by this replay" in err


def test_follow_and_loop_do_not_combine(small_bag, capsys) -> None:
    code, err = run_replay([str(small_bag), "--loop", "--follow", "/status"], capsys)
    assert code == 2
    assert "--follow cannot be combined with --loop" in err
