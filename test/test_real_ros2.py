"""The ros2cli tier: what a user of a real Jazzy install types, against this package.

``ros2 bag info`` and ``ros2 bag play`` on a bag that ``record`` wrote, ``ros2 param
describe`` against a running ``arm_sim``, and ``ros2 launch surface_following
paper.launch.py`` run to its end. These run only where ``ros2`` is on PATH (ros2cli, launch
and rosbag2 are no PyPI wheels: this machine has none, and the tier is skipped with that
reason); the bag layout and the launch file are checked without them elsewhere
(``test_record.py``, ``src/surface_following/test/test_launch_file.py``).
"""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import threading
from collections import Counter
from pathlib import Path

import pytest
import yaml
from graph_kill import stop_process
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message
from recording import RUN_TIMEOUT_S, RecordedRun, record_graph, wait_until
from sensor_msgs.msg import JointState
from spinner import Spinner

from surface_following.graph import contract, conversions, qos
from surface_following.params import presets, settings
from surface_following.params.overrides import overrides_yaml
from surface_following.run.bringup import default_params_file, executable

pytestmark = pytest.mark.skipif(
    shutil.which("ros2") is None,
    reason="ros2cli is not installed on this machine: ros2 bag/param/launch need a ROS 2 "
    "Jazzy install (or the docker/Dockerfile image)",
)

CLI_TIMEOUT_S = 120.0  # a guard against a hanging command, not a measure
BAG_INFO_TOPIC = re.compile(r"Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \|")
FINISHED_CLEANLY = re.compile(r"\[(\w+)-\d+\]: process has finished cleanly")


def ros2(*args: str, timeout_s: float = CLI_TIMEOUT_S) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["ros2", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def mcap_topics(bag: Path) -> dict[str, tuple[str, int]]:
    """``topic → (type, message count)`` read from the MCAP file with the mcap library
    (a channel without messages too: ``ros2 bag info`` lists it with count 0)."""
    (path,) = bag.glob("*.mcap")
    counts: Counter[str] = Counter()
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None, f"{path} has no summary section"
        types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] += 1
    return {topic: (msgtype, counts[topic]) for topic, msgtype in types.items()}


def joint_state_stamps(bag: Path) -> list[int]:
    """The header stamps [ns] of /joint_states in the bag's timestamp order."""
    (path,) = bag.glob("*.mcap")
    with path.open("rb") as stream:
        messages = make_reader(stream).iter_messages(topics=[contract.JOINT_STATES])
        return [
            conversions.from_time(deserialize_message(m.data, JointState).header.stamp)
            for _, _, m in messages
        ]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> RecordedRun:
    bag = tmp_path_factory.mktemp("ros2_tier") / "short_run"
    run = record_graph(bag, presets.SHORT_RUN, ["--params-file", str(default_params_file())])
    assert run.bringup_returncode == 0, run.bringup_output
    assert run.recorder_returncode == 0, run.recorder_log
    return run


def test_ros2_bag_info_lists_every_topic_with_the_files_type_and_count(
    recorded: RecordedRun,
) -> None:
    result = ros2("bag", "info", str(recorded.bag))
    assert result.returncode == 0, result.stdout
    listed = {m[1]: (m[2], int(m[3])) for m in BAG_INFO_TOPIC.finditer(result.stdout)}
    assert listed == mcap_topics(recorded.bag)
    assert listed[contract.JOINT_STATES][1] >= recorded.steps


def test_ros2_bag_play_publishes_the_recorded_joint_states_in_order(
    recorded: RecordedRun,
) -> None:
    from rosbag2_interfaces.srv import Resume

    received: list[int] = []
    lock = threading.Lock()

    def on_joint_states(message: JointState) -> None:
        with lock:
            received.append(conversions.from_time(message.header.stamp))

    spinner = Spinner()
    try:
        node = spinner.node("play_probe")
        reader = node.create_subscription(
            JointState, contract.JOINT_STATES, on_joint_states, qos.LOCKSTEP
        )
        command = ["ros2", "bag", "play", str(recorded.bag), "--start-paused"]
        command += ["--disable-keyboard-controls", "--topics", contract.JOINT_STATES]
        command += ["--wait-for-all-acked", "10000"]  # [ms]: every message reached us
        play = subprocess.Popen(
            command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            # paused until our reader has matched, so that no message goes before it
            assert wait_until(lambda: reader.get_publisher_count() >= 1, CLI_TIMEOUT_S)
            resume = node.create_client(Resume, "/rosbag2_player/resume")
            assert resume.wait_for_service(timeout_sec=CLI_TIMEOUT_S)
            future = resume.call_async(Resume.Request())
            assert wait_until(future.done, CLI_TIMEOUT_S)
            output, _ = play.communicate(timeout=RUN_TIMEOUT_S)
        finally:
            if play.poll() is None:
                play.send_signal(signal.SIGINT)
                play.communicate(timeout=CLI_TIMEOUT_S)
        assert play.returncode == 0, output
        expected = joint_state_stamps(recorded.bag)
        assert wait_until(lambda: len(received) >= len(expected), CLI_TIMEOUT_S)
        with lock:
            assert received == expected
    finally:
        spinner.close()


def test_ros2_param_describe_shows_the_spec_of_a_running_arm_sims_parameter(
    tmp_path: Path,
) -> None:
    # alone, arm_sim waits for the other three nodes: it keeps running and answering
    log = (tmp_path / "arm_sim.log").open("w", encoding="utf-8")
    arm_sim = subprocess.Popen(
        [str(executable("arm_sim")), "--ros-args", "--params-file", str(default_params_file())],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        result = ros2("param", "describe", "/arm_sim", "zeta_mm", "--no-daemon", "--timeout", "60")
    finally:
        stop_process(arm_sim, CLI_TIMEOUT_S)
        log.close()
    assert result.returncode == 0, result.stdout
    (spec,) = (s for s in settings.ARM_SIM if s.name == "zeta_mm")
    assert "Parameter name: zeta_mm" in result.stdout
    assert "Type: double" in result.stdout
    assert f"Description: {spec.description}" in result.stdout
    assert f"Min value: {spec.low}" in result.stdout
    assert f"Max value: {spec.high}" in result.stdout


def test_ros2_launch_runs_the_paper_launch_file_to_its_end(tmp_path: Path) -> None:
    short = tmp_path / "short_run.yaml"
    short.write_text(yaml.safe_dump(overrides_yaml(list(presets.SHORT_RUN))))
    command = ["ros2", "launch", "surface_following", "paper.launch.py"]
    command += [f"params_file:={short}", "zeta_mm:=2.5", "mode:=direct"]
    launch = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        output, _ = launch.communicate(timeout=RUN_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        launch.send_signal(signal.SIGINT)  # launch then stops its nodes
        output, _ = launch.communicate(timeout=CLI_TIMEOUT_S)
        pytest.fail(f"ros2 launch did not end in {RUN_TIMEOUT_S} s:\n{output}")
    assert launch.returncode == 0, output
    # arm_sim started by itself (no /arm_sim/start under launch), ran the scenario and
    # exited; the launch then stopped the other three, which ended cleanly too
    assert "run starts" in output, output
    assert sorted(FINISHED_CLEANLY.findall(output)) == sorted(contract.NODES), output
