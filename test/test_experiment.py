"""`experiment` end to end on a shortened sweep: graph + recorder → bags → report.

The bags are read back with the independent `mcap` reader; the report's claims are
whatever the simulation shows (the report says which claims it reproduces).
"""

from __future__ import annotations

import json
import os
import subprocess

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from surface_following.graph import topics
from surface_following.params import presets
from surface_following.run.bringup import executable

SHORT = list(presets.QUICK_SEGMENTS)
RUNS = ("zeta_0mm_direct", "zeta_0mm_transition", "zeta_5mm_direct", "zeta_5mm_transition")


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    bags = tmp_path_factory.mktemp("bags")
    command = [str(executable("experiment")), "--zeta-mm", "0", "5", "--cycles", "1"]
    command += ["--name", "short", "--bags", str(bags)]
    for override in SHORT:
        command += ["-p", override]
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID")  # the experiment claims a domain of its own
    result = subprocess.run(command, capture_output=True, text=True, timeout=900, env=env)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return bags / "short", result.stdout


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
