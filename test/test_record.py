"""`record` against the real graph: every topic, every servo step, every message a live
probe received, Jazzy's metadata; and what SIGKILL, SIGTERM and sim time give.

The bag is read back with the independent `mcap` library and decoded with rclpy. arm_sim
republishes the last steps when a command is overdue (the nodes answer a repeat again), so
a topic may hold repeats of a stamp; the assertions count each stamp once.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from graph_probe import LATCHED_TOPICS, TOPIC_TYPES, UNSTEPPED_TOPICS
from mcap.reader import make_reader
from rclpy.duration import Duration
from rclpy.qos import QoSDurabilityPolicy, QoSProfile, QoSReliabilityPolicy
from rclpy.serialization import deserialize_message
from recording import (
    SHORT_RUN,
    RecordedRun,
    Salvage,
    bringup_command,
    record_graph,
    run_values,
    salvage_mcap,
    start_recorder,
    stop_recorder,
    wait_until,
)
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

import surface_following
from surface_following import bags as bagio
from surface_following.cli import bag as bag_cli
from surface_following.cli.record import (
    RecordError,
    RecordOptions,
    parse_args,
    parse_custom_data,
    subscription_qos,
    topic_selected,
)
from surface_following.graph import contract, conversions, topics
from surface_following.params import settings
from surface_following.run.bringup import default_params_file, executable

NS_PER_MS = 1_000_000
KILL_TOPIC = "/kill_test/data"
FLUSHED = 500  # messages the recorder has written before it is SIGKILLed
KILLED_AMID = 500  # messages published around the SIGKILL (it comes after half of them)
MID_RUN_STEPS = 500  # joint states flushed before the graph run's recorder is SIGKILLed
# Topics with one message per servo step (arm_sim, controller, supervisor outputs).
PER_STEP = [
    topics.JOINT_STATES,
    topics.SUPERVISOR_STATUS,
    topics.JOINT_COMMANDS,
    topics.DESIRED_TIP,
    topics.TRACKING_ERROR,
    topics.BETA_HAT,
    topics.NORMAL,
    topics.TRUE_CONTACT,
    topics.TRUE_TIP,
]


def type_name(message_type: type) -> str:
    return f"{message_type.__module__.split('.')[0]}/msg/{message_type.__name__}"


def mcap_file(bag: Path) -> Path:
    (path,) = bag.glob("*.mcap")
    return path


def string_text(data: bytes) -> str:
    """The text of a serialised std_msgs/String."""
    return deserialize_message(data, String).data


def bag_payloads(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """``topic → [(log time, data)]`` in file (= receive) order, via the mcap library."""
    payloads: dict[str, list[tuple[int, bytes]]] = {}
    with mcap_file(bag).open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            payloads.setdefault(channel.topic, []).append((message.log_time, message.data))
    return payloads


def header_stamps(payloads: dict[str, list[tuple[int, bytes]]], topic: str) -> np.ndarray:
    """Header stamps [ns] of ``topic`` in receive order (``/clock``: its clock value)."""
    message_type = TOPIC_TYPES[topic]
    stamps = []
    for _, data in payloads[topic]:
        message = deserialize_message(data, message_type)
        stamp = message.clock if topic == topics.CLOCK else message.header.stamp
        stamps.append(conversions.from_time(stamp))
    return np.array(stamps, dtype=np.int64)


def first_occurrences(stamps: np.ndarray) -> np.ndarray:
    """The stamps without repeats (a republished step repeats an earlier stamp)."""
    seen: set[int] = set()
    kept = []
    for stamp in stamps.tolist():
        if stamp not in seen:
            seen.add(stamp)
            kept.append(stamp)
    return np.array(kept, dtype=np.int64)


def tail_diagnosis(topic: str, stamps: np.ndarray) -> str:
    """Name the known failure: a publisher that exits before its last messages were acked."""
    ns = NS_PER_MS
    if len(stamps) and np.array_equal(stamps, np.arange(len(stamps), dtype=np.int64) * ns):
        return (
            f"{topic}: the bag has steps 0..{len(stamps) - 1} and lacks the last ones: their "
            "publisher exited before the recorder's reader acknowledged them"
        )
    return topic


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    bag = tmp_path_factory.mktemp("record") / "short_run"
    extra = ["--custom-data", "experiment=test_record"]
    run = record_graph(bag, SHORT_RUN, [*extra, "--params-file", str(default_params_file())])
    assert run.bringup_returncode == 0, run.bringup_output
    assert run.recorder_returncode == 0, run.recorder_log
    return run


# --------------------------------------------------------------------------- graph run


def test_every_graph_topic_is_in_the_bag_with_its_type(recorded: RecordedRun) -> None:
    info = bagio.inspect(recorded.bag)
    for topic, (message_type, _) in topics.GRAPH.items():
        assert info.topic(topic).msgtype == type_name(message_type), topic
        assert info.topic(topic).serialization_format == "cdr"


def test_lockstep_topics_hold_every_servo_step(recorded: RecordedRun) -> None:
    # arm_sim republishes the last steps when a command is overdue (and the nodes answer a
    # repeat again), so a topic may hold repeats: each step's stamp is there, in order.
    payloads = bag_payloads(recorded.bag)
    timing = settings.timing(run_values(SHORT_RUN))
    steps = recorded.steps
    assert steps > 2000
    step_stamps = np.arange(steps, dtype=np.int64) * timing.servo_period_ns
    for topic in PER_STEP:
        stamps = first_occurrences(header_stamps(payloads, topic))
        np.testing.assert_array_equal(stamps, step_stamps, err_msg=tail_diagnosis(topic, stamps))
    clock_every = settings.clock_every_steps("arm_sim", run_values(SHORT_RUN))
    clock_steps = [k for k in range(steps) if k % clock_every == 0 or k == steps - 1]
    np.testing.assert_array_equal(
        first_occurrences(header_stamps(payloads, topics.CLOCK)),
        np.array(clock_steps, dtype=np.int64) * timing.servo_period_ns,
    )
    samples = timing.ft_per_servo * (steps - 1)  # step 0 has no F/T sample
    assert len(first_occurrences(header_stamps(payloads, topics.FT_RAW))) == samples
    wrenches = first_occurrences(header_stamps(payloads, topics.FT_WRENCH))
    assert len(wrenches) == samples + 1  # + the zero wrench of step 0
    last_stamp = timing.step_stamp(steps - 1)
    temperatures = first_occurrences(header_stamps(payloads, topics.FT_TEMPERATURE))
    assert len(temperatures) == last_stamp // timing.temperature_period_ns + 1
    info = bagio.inspect(recorded.bag)
    for topic in TOPIC_TYPES:
        assert info.topic(topic).message_count == len(payloads[topic]), topic


def test_the_bag_holds_every_message_the_probe_received(recorded: RecordedRun) -> None:
    payloads = bag_payloads(recorded.bag)
    for topic, message_type in TOPIC_TYPES.items():
        in_bag = {repr(deserialize_message(data, message_type)) for _, data in payloads[topic]}
        probed = [
            repr(deserialize_message(data, message_type))
            for data in recorded.capture.payloads[topic]
        ]
        assert probed, topic
        if topic in UNSTEPPED_TOPICS:
            # a summary sent before the run may come before the recorder's match; each node's
            # last one (sent as it ends, acknowledged by every reader) is in the bag
            last = {}
            for data in recorded.capture.payloads[topic]:
                message = deserialize_message(data, message_type)
                last[message.status[0].name] = repr(message)
            assert len(last) == len(contract.NODES), sorted(last)
            assert set(last.values()) <= in_bag, topic
            continue
        assert set(probed) <= in_bag, topic


def test_receive_stamps_are_ordered_and_header_stamps_untouched(recorded: RecordedRun) -> None:
    payloads = bag_payloads(recorded.bag)
    commands = payloads[topics.JOINT_COMMANDS]
    log_times = np.array([log_time for log_time, _ in commands], dtype=np.int64)
    assert np.all(np.diff(log_times) >= 0)
    command_type = TOPIC_TYPES[topics.JOINT_COMMANDS]
    messages = [deserialize_message(data, command_type) for _, data in commands]
    stamps = np.array([conversions.from_time(m.header.stamp) for m in messages], dtype=np.int64)
    steps = np.arange(recorded.steps, dtype=np.int64) * NS_PER_MS
    np.testing.assert_array_equal(first_occurrences(stamps), steps)
    efforts = np.array([list(m.effort) for m in messages])
    assert efforts.shape == (len(messages), 2)
    assert np.all(np.isfinite(efforts))


def test_metadata_records_the_offered_qos_and_type_hash(recorded: RecordedRun) -> None:
    info = bagio.inspect(recorded.bag)
    with mcap_file(recorded.bag).open("rb") as stream:
        channels = {c.topic: c for c in make_reader(stream).get_summary().channels.values()}
    for topic in topics.GRAPH:
        entry = info.topic(topic)
        # /diagnostics: the publishers the recorder had seen when it subscribed (1 to 4)
        publishers = len(contract.NODES) if topic in UNSTEPPED_TOPICS else 1
        assert 1 <= len(entry.offered_qos) <= publishers, topic
        for offered in entry.offered_qos:
            assert offered["reliability"] == "reliable", topic
            expected = "transient_local" if topic in LATCHED_TOPICS else "volatile"
            assert offered["durability"] == expected, topic
        _, computed_hash = bagio.message_definition(entry.msgtype)
        assert entry.type_hash == computed_hash, topic
        assert channels[topic].metadata["topic_type_hash"] == entry.type_hash


def test_custom_data_holds_version_parameters_and_user_pairs(recorded: RecordedRun) -> None:
    data = bagio.inspect(recorded.bag).custom_data
    params = default_params_file()
    assert data["experiment"] == "test_record"
    assert data["surface_following.version"].startswith(surface_following.__version__)
    assert data[f"surface_following.params.{params.name}"] == params.read_text()
    assert (recorded.bag / params.name).read_text() == params.read_text()
    assert data["surface_following.stamp_clock"] == "receive time, system time"
    assert data["surface_following.lost_messages"] == "0"


def test_bag_info_lists_every_graph_topic(recorded: RecordedRun, capsys) -> None:
    assert bag_cli.main(["info", str(recorded.bag)]) == 0
    out = capsys.readouterr().out
    assert "Storage id:        mcap" in out
    for topic, (message_type, _) in topics.GRAPH.items():
        assert f"Topic: {topic} | Type: {type_name(message_type)} | Count: " in out


# --------------------------------------------------------------------------- interruptions


def test_recorder_killed_with_sigkill_keeps_what_it_flushed_readable(tmp_path: Path) -> None:
    """The recorder flushes on its own while it records (no signal needed); a SIGKILL
    loses nothing of what it had flushed, and `bag repair` keeps all of it."""
    bag = tmp_path / "killed"
    recorder = start_recorder(bag, tmp_path / "record.log")
    bringup = subprocess.Popen(
        bringup_command(SHORT_RUN, 1), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    flushed = Salvage()
    try:

        def mid_run() -> bool:
            nonlocal flushed
            files = list(bag.glob("*.mcap"))
            if files:
                flushed = salvage_mcap(files[0])
            return len(flushed.topic(topics.JOINT_STATES)) >= MID_RUN_STEPS

        assert wait_until(mid_run, timeout_s=300.0), (tmp_path / "record.log").read_text()
        assert bringup.poll() is None  # the graph is still running
        kill_ns = time.time_ns()
        recorder.send_signal(signal.SIGKILL)
        recorder.wait(timeout=30.0)
    finally:
        if recorder.poll() is None:
            recorder.kill()
        bringup.send_signal(signal.SIGINT)
        bringup.communicate(timeout=120.0)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(bagio.BagError, match=r"metadata\.yaml is missing"):
        bagio.inspect(bag)
    salvage = salvage_mcap(mcap_file(bag))
    # what was flushed before the kill is still there, unchanged (the file only grows)
    assert salvage.messages[: len(flushed.messages)] == flushed.messages
    assert all(stamp <= kill_ns for _, stamp, _ in salvage.messages)  # received before it
    salvaged = {topics.JOINT_STATES: salvage.topic(topics.JOINT_STATES)}
    stamps = first_occurrences(header_stamps(salvaged, topics.JOINT_STATES))
    assert len(stamps) >= MID_RUN_STEPS
    np.testing.assert_array_equal(stamps, np.arange(len(stamps), dtype=np.int64) * NS_PER_MS)
    # bag repair rebuilds it with every salvaged message, each topic with its type and QoS
    assert bagio.repair(bag).repaired
    info = bagio.inspect(bag)
    assert info.message_count == len(salvage.messages)
    for topic in PER_STEP:
        assert info.topic(topic).msgtype == type_name(TOPIC_TYPES[topic]), topic
        assert info.topic(topic).offered_qos[0]["reliability"] == "reliable", topic
    repaired = [
        (m.stamp_ns, bytes(m.data)) for m in bagio.read_raw(bag) if m.topic == topics.JOINT_STATES
    ]
    assert sorted(repaired) == sorted((t, bytes(d)) for t, d in salvaged[topics.JOINT_STATES])


def test_repair_after_sigkill_keeps_every_message_the_recorder_had_flushed(
    tmp_path: Path,
) -> None:
    """A live publisher; the recorder SIGKILLed while messages still arrive; `bag repair`.

    First ``FLUSHED`` numbered messages: once the recorder's reader has acknowledged them
    and a flush (its own, on its period) has put them in the file, ``KILLED_AMID`` more
    follow and the recorder is SIGKILLed halfway through them (the rest go out once it is
    dead). The repaired bag must hold every one of the first batch, each once, and nothing
    published after the kill.
    """
    bag = tmp_path / "killed_publisher"
    log = tmp_path / "record.log"
    recorder = start_recorder(bag, log)
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node("kill_test_publisher", context=context)
    published_before_kill = 0
    try:
        qos = QoSProfile(depth=FLUSHED + KILLED_AMID, reliability=QoSReliabilityPolicy.RELIABLE)
        publisher = node.create_publisher(String, KILL_TOPIC, qos)
        assert wait_until(lambda: f"recording {KILL_TOPIC}" in log.read_text(), 60.0), (
            log.read_text()
        )
        assert wait_until(lambda: publisher.get_subscription_count() >= 1, timeout_s=60.0)
        for k in range(FLUSHED):
            publisher.publish(String(data=str(k)))
        assert publisher.wait_for_all_acked(Duration(seconds=60.0)), "no acknowledgement"

        def flushed() -> bool:
            return len(salvage_mcap(mcap_file(bag)).topic(KILL_TOPIC)) >= FLUSHED

        assert wait_until(flushed, timeout_s=60.0), log.read_text()
        for k in range(FLUSHED, FLUSHED + KILLED_AMID):
            if k == FLUSHED + KILLED_AMID // 2:
                published_before_kill = k
                kill_ns = time.time_ns()
                recorder.send_signal(signal.SIGKILL)
                assert recorder.wait(timeout=30.0) == -signal.SIGKILL
            publisher.publish(String(data=str(k)))  # the publisher outlives its reader
    finally:
        if recorder.poll() is None:
            recorder.kill()
            recorder.wait(timeout=30.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert not (bag / "metadata.yaml").exists()
    original = mcap_file(bag).read_bytes()
    repair = subprocess.run(
        [str(executable("bag")), "repair", str(bag)], capture_output=True, text=True, timeout=120
    )
    assert repair.returncode == 0, repair.stderr
    assert (bag / f"{mcap_file(bag).name}.orig").read_bytes() == original  # kept as it was
    in_bag = [m for m in bagio.read_raw(bag) if m.topic == KILL_TOPIC]
    received = [int(string_text(m.data)) for m in in_bag]
    assert len(received) == len(set(received))
    missing = sorted(set(range(FLUSHED)) - set(received))
    assert not missing, f"{len(missing)} flushed messages are lost, e.g. {missing[:5]}"
    assert max(received) < published_before_kill  # nothing published after the kill
    assert all(m.stamp_ns <= kill_ns for m in in_bag)  # receive times, before the kill
    custom = bagio.inspect(bag).custom_data
    assert "truncated recording" in custom[bagio.REPAIRED_KEY]
    assert custom["surface_following.record_command"].startswith("record --all")
    refused = subprocess.run(
        [str(executable("report")), str(bag), "--out", str(tmp_path / "report")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert refused.returncode == 1
    assert "Traceback" not in refused.stderr
    (line,) = refused.stderr.strip().splitlines()
    assert line.startswith(f"report: error: {bag}: truncated bag: repaired by `bag repair`")
    assert "--accept-truncated" in line
    assert not (tmp_path / "report").exists()


def test_recorder_closes_the_bag_on_sigterm(tmp_path: Path) -> None:
    bag = tmp_path / "idle"
    log = tmp_path / "record.log"
    recorder = start_recorder(bag, log, ["--custom-data", "why=sigterm"])
    try:
        assert wait_until(lambda: "recording /rosout" in log.read_text(), timeout_s=60.0)
    finally:
        returncode = stop_recorder(recorder, signal.SIGTERM)
    assert returncode == 0, log.read_text()
    info = bagio.inspect(bag)
    assert info.custom_data["why"] == "sigterm"
    assert info.topic("/rosout").msgtype == "rcl_interfaces/msg/Log"


def test_recorder_on_sim_time_stamps_messages_with_clock_time(tmp_path: Path) -> None:
    bag = tmp_path / "sim"
    log = tmp_path / "record.log"
    recorder = start_recorder(
        bag, log, ["-e", "^/sim_test", "--ros-args", "-p", "use_sim_time:=true"]
    )
    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    node = rclpy.create_node("sim_test_publisher", context=context)
    clock_values = [k * 1_000_000_000 for k in range(1, 6)]
    try:
        clock = node.create_publisher(Clock, topics.CLOCK, 10)
        data = node.create_publisher(String, "/sim_test/data", 10)
        assert wait_until(lambda: data.get_subscription_count() >= 1, timeout_s=60.0)
        assert wait_until(lambda: clock.get_subscription_count() >= 1, timeout_s=60.0)
        for k, value in enumerate(clock_values):
            # in sequence: each message is in the recorder's reader before the next goes out
            clock.publish(Clock(clock=conversions.to_time(value)))
            assert clock.wait_for_all_acked(Duration(seconds=30.0))
            data.publish(String(data=str(k)))
            assert data.wait_for_all_acked(Duration(seconds=30.0))
    finally:
        returncode = stop_recorder(recorder)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert returncode == 0, log.read_text()
    stamps = [t for t, _ in bag_payloads(bag)["/sim_test/data"]]
    assert len(stamps) == len(clock_values)
    assert stamps == sorted(stamps)
    assert set(stamps) <= {0, *clock_values}  # ROS time from /clock, not the system clock
    assert stamps[-1] > 0
    custom = bagio.inspect(bag).custom_data
    assert custom["surface_following.stamp_clock"] == "receive time, sim time (/clock)"


def test_recorder_refuses_an_existing_output_directory(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "surface_following.cli.record", "--all", "-o", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60.0,
    )
    assert result.returncode == 1
    assert f"output {tmp_path} exists already" in result.stderr
    assert "Traceback" not in result.stderr


# --------------------------------------------------------------------------- options


def test_topic_selection_by_name_regex_all_and_hidden() -> None:
    by_name = RecordOptions(output=Path("x"), topics=["/joint_states"])
    assert topic_selected("/joint_states", by_name)
    assert not topic_selected("/clock", by_name)
    by_regex = RecordOptions(output=Path("x"), regex="^/ft_sensor/")
    assert topic_selected("/ft_sensor/raw", by_regex)
    assert not topic_selected("/arm_sim/tip", by_regex)
    everything = RecordOptions(output=Path("x"), all_topics=True, exclude_regex="rosout")
    assert topic_selected("/arm_sim/tip", everything)
    assert not topic_selected("/rosout", everything)
    assert not topic_selected("/_hidden/topic", everything)


def test_custom_data_pairs_are_parsed_and_reserved_keys_refused() -> None:
    assert parse_custom_data(["a=1", "b=x=y"]) == {"a": "1", "b": "x=y"}
    with pytest.raises(RecordError, match="KEY=VALUE"):
        parse_custom_data(["novalue"])
    with pytest.raises(RecordError, match="reserved"):
        parse_custom_data(["surface_following.version=1"])


@pytest.mark.parametrize("name", ["metadata.yaml", "run_0.mcap"])
def test_parse_args_refuses_a_params_file_named_like_the_bags_own_files(
    tmp_path: Path, name: str
) -> None:
    (tmp_path / name).write_text("{}")
    with pytest.raises(RecordError, match=f"--params-file {name}: the bag's own files"):
        parse_args(["--all", "-o", str(tmp_path / "b"), "--params-file", str(tmp_path / name)])


def test_parse_args_refuses_a_missing_params_file(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match="does not exist"):
        parse_args(["--all", "-o", str(tmp_path / "b"), "--params-file", str(tmp_path / "no")])


def test_subscription_qos_follows_what_every_publisher_offers() -> None:
    latched = QoSProfile(
        depth=1,
        reliability=QoSReliabilityPolicy.RELIABLE,
        durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
    )
    best_effort = QoSProfile(depth=5, reliability=QoSReliabilityPolicy.BEST_EFFORT)
    both = subscription_qos([latched, latched])
    assert both.reliability == QoSReliabilityPolicy.RELIABLE
    assert both.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    mixed = subscription_qos([latched, best_effort])
    assert mixed.reliability == QoSReliabilityPolicy.BEST_EFFORT
    assert mixed.durability == QoSDurabilityPolicy.VOLATILE
