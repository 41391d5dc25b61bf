"""`experiment` end to end on a shortened sweep: graph + recorder → bags → report.

The bags are read back with the independent `mcap` reader; the report's claims are
whatever the simulation shows (the report says which claims it reproduces). The sweep's
bags are timed in sim time (the default ``--bag-stamps sim``); one more short run with
``--bag-stamps wall`` checks the system-clock option.
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from surface_following.bags import STAMP_CLOCK_KEY
from surface_following.graph import topics
from surface_following.params import presets
from surface_following.run.bringup import executable

SHORT = list(presets.QUICK_SEGMENTS)
RUNS = ("zeta_0mm_direct", "zeta_0mm_transition", "zeta_5mm_direct", "zeta_5mm_transition")
# How far a sim-time bag's span may fall short of the simulated time [ns]: its log times
# are /clock values (100 Hz, config/paper.yaml); the recorder may not have seen the last
# one or two of them when it took the last messages.
SIM_SPAN_TOLERANCE_NS = 50_000_000


def run_experiment(bags: Path, arguments: list[str]) -> subprocess.CompletedProcess:
    """``experiment ARGUMENTS`` on the shortened cycle into ``bags``, checked for exit 0."""
    command = [str(executable("experiment")), *arguments, "--cycles", "1", "--bags", str(bags)]
    for override in SHORT:
        command += ["-p", override]
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID")  # the experiment claims a domain of its own
    result = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    bags = tmp_path_factory.mktemp("bags")
    result = run_experiment(bags, ["--zeta-mm", "0", "5", "--name", "short"])
    return bags / "short", result.stdout


@pytest.fixture(scope="module")
def wall_stamped(tmp_path_factory) -> tuple[Path, int, int]:
    """One short run with ``--bag-stamps wall``: its bag and the system time [ns] before the
    experiment started and after it ended."""
    bags = tmp_path_factory.mktemp("wall_bags")
    arguments = ["--zeta-mm", "0", "--modes", "direct", "--no-report"]
    before_ns = time.time_ns()
    run_experiment(bags, [*arguments, "--bag-stamps", "wall", "--name", "wall"])
    after_ns = time.time_ns()
    return bags / "wall" / "zeta_0mm_direct", before_ns, after_ns


def log_times_and_clock(bag: Path) -> tuple[list[int], list[int]]:
    """Every message's log time [ns] and the values of the bag's ``/clock`` messages [ns]."""
    (path,) = bag.glob("*.mcap")
    log_times, clock = [], []
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            log_times.append(message.log_time)
            if channel.topic == topics.CLOCK:
                value = deserialize_message(message.data, topics.GRAPH[topics.CLOCK][0]).clock
                clock.append(value.sec * 10**9 + value.nanosec)
    return log_times, clock


def stamp_clock(bag: Path) -> str:
    metadata = yaml.safe_load((bag / "metadata.yaml").read_text())
    return metadata["rosbag2_bagfile_information"]["custom_data"][STAMP_CLOCK_KEY]


def test_every_run_is_a_rosbag2_mcap_bag_with_version_9_metadata(sweep) -> None:
    sweep_dir, _ = sweep
    for run in RUNS:
        metadata = yaml.safe_load((sweep_dir / run / "metadata.yaml").read_text())
        info = metadata["rosbag2_bagfile_information"]
        assert info["version"] == 9
        assert info["storage_identifier"] == "mcap"
        recorded = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
        assert set(topics.GRAPH) <= set(recorded), set(topics.GRAPH) - set(recorded)
        for entry in recorded.values():
            assert entry["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
            assert entry["topic_metadata"]["offered_qos_profiles"]


def test_bags_read_back_with_the_independent_mcap_reader(sweep) -> None:
    sweep_dir, _ = sweep
    (path,) = (sweep_dir / "zeta_5mm_transition").glob("*.mcap")
    stamps = []
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages(
            topics=[topics.JOINT_COMMANDS]
        ):
            command = deserialize_message(message.data, topics.GRAPH[channel.topic][0])
            stamps.append(command.header.stamp.sec * 10**9 + command.header.stamp.nanosec)
    assert len(stamps) > 1500
    assert stamps == sorted(set(stamps))
    assert stamps[0] == 0


def test_the_run_parameters_are_stored_with_the_bag(sweep) -> None:
    sweep_dir, _ = sweep
    params = yaml.safe_load((sweep_dir / "zeta_5mm_transition" / "params.yaml").read_text())
    assert params["zeta_mm"] == 5.0
    assert params["mode"] == "transition"
    assert params["cycles"] == 1
    assert params["software_version"]


def test_the_report_covers_every_run_and_states_each_claim(sweep) -> None:
    sweep_dir, stdout = sweep
    metrics = json.loads((sweep_dir / "report" / "metrics.json").read_text())
    text = json.dumps(metrics)
    for run in RUNS:
        assert run in text
    report = (sweep_dir / "report" / "report.md").read_text()
    for claim in ("(a)", "(b)", "(c)"):
        assert claim in report
    for figure in ("fig4", "fig5", "fig6", "fig7"):
        (png,) = (sweep_dir / "report").glob(f"{figure}*.png")
        assert png.stat().st_size > 10_000
    assert "run 4/4" in stdout
    assert "real-time factor" in stdout


def test_experiment_bags_last_the_simulated_time_of_their_run(sweep) -> None:
    sweep_dir, _ = sweep
    for run in RUNS:
        log_times, clock = log_times_and_clock(sweep_dir / run)
        simulated_ns = max(clock)  # the last /clock arm_sim published: the run's sim time
        assert simulated_ns > 1_000_000_000, run
        assert min(log_times) >= 0, run
        assert max(log_times) <= simulated_ns, run  # log times are /clock values
        span_ns = max(log_times) - min(log_times)
        assert span_ns >= simulated_ns - SIM_SPAN_TOLERANCE_NS, (run, span_ns, simulated_ns)
        assert stamp_clock(sweep_dir / run) == "receive time, sim time (/clock)"


def test_bag_stamps_wall_keeps_the_system_receive_time(wall_stamped) -> None:
    bag, before_ns, after_ns = wall_stamped
    log_times, clock = log_times_and_clock(bag)
    assert min(log_times) >= before_ns  # system-clock times of this test's run
    assert max(log_times) <= after_ns
    assert max(clock) > 1_000_000_000  # the run itself went as in the sim-time sweep
    assert stamp_clock(bag) == "receive time, system time"
