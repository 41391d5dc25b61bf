"""A short transport-ceiling run end to end: four worker processes, every step completed."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from surface_following.bench import transport_bench as tb
from surface_following.bench import transport_flows as tf
from surface_following.graph import topics
from surface_following.run import procstats

CYCLES = 300


def children_of(pid: int) -> list[int]:
    """Live (or zombie) processes whose parent is ``pid``, except multiprocessing's own
    helpers (a forkserver or resource tracker that another test's process pool left)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            command = (stat.parent / "cmdline").read_bytes()
        except OSError:
            continue
        if int(fields[1]) == pid and b"multiprocessing" not in command:
            found.append(int(stat.parent.name))
    return found


def fast_dds_files() -> set[str]:
    return {p.name for p in procstats.SHM.iterdir() if p.name.startswith("fastrtps_")}


@pytest.fixture(scope="module")
def result() -> dict:
    before = fast_dds_files()
    run = tb.run_ceiling(CYCLES, executor="events", timeout_s=60.0, warmup=100)
    return {**run, "new_shm_files": fast_dds_files() - before}


def test_every_step_completes_and_every_worker_exits_zero(result: dict) -> None:
    assert set(result["workers"]) == set(tb.WORKER_NAMES)
    expected = tf.expected_counts(CYCLES)
    for name, worker in result["workers"].items():
        assert worker["exit_code"] == 0, name
        assert worker["steps"] == CYCLES, name
        assert worker["repeats"] == 0, name
        for topic, count in worker["published"].items():
            assert count == expected[topic], (name, topic)
        assert sorted(worker["published"]) == sorted(f.topic for f in tf.flows_of(name))
    arm, ft = result["workers"]["arm_sim"], result["workers"]["ft_sensor"]
    assert arm["received"] == {topics.JOINT_COMMANDS: CYCLES}
    assert ft["received"] == {
        topics.JOINT_STATES: CYCLES,
        topics.FT_RAW: expected[topics.FT_RAW],
        topics.FT_TEMPERATURE: expected[topics.FT_TEMPERATURE],
        topics.PHASE: expected[topics.PHASE],  # for its ~/tare rule
    }
    assert result["workers"]["phase_supervisor"]["received"] == {
        topics.JOINT_STATES: CYCLES,
        topics.FT_WRENCH_SERVO: CYCLES,
    }
    # the controller may stop before the last status and wrench (step N−1 needs N−2's)
    controller = result["workers"]["surface_controller"]["received"]
    assert controller[topics.JOINT_STATES] == CYCLES
    assert controller[topics.SUPERVISOR_STATUS] >= CYCLES - 1
    assert controller[topics.FT_WRENCH_SERVO] >= CYCLES - 1


def test_the_result_fields_are_sane(result: dict) -> None:
    assert result["cycles"] == CYCLES
    assert result["warmup_steps"] == 100
    assert result["executor"] == "events"
    assert result["recorder"] is False
    assert result["cycles_per_s"] > 0.0
    assert result["cycles_per_s"] == pytest.approx(200 / result["steady_wall_s"])
    assert 0.0 < result["steady_wall_s"] < result["run_wall_s"] < result["total_wall_s"]
    assert result["startup_s"] > 0.0
    for name, worker in result["workers"].items():
        assert 0.0 < worker["cpu_steady_s"] < worker["cpu_s"], name
        assert 10.0 < worker["peak_rss_mib"] < 2000.0, name
        assert result["cpu_ms_per_cycle_steady"][name] > 0.0
    assert len(result["load_average_before"]) == 3


def test_the_workers_exit_one_at_a_time_and_leave_no_shared_memory(result: dict) -> None:
    # the order in which they were reaped: each is told to exit only once the one before it
    # has been reaped (the EXIT_GAP_S pause between them is the bench's own sleep)
    exited = result["exited_s"]
    assert sorted(exited, key=exited.get) == list(tb.WORKER_NAMES)
    assert not result["new_shm_files"] - procstats.shm_in_use()


def test_a_timeout_kills_every_worker_and_says_where_it_stopped() -> None:
    with pytest.raises(tb.TransportBenchError, match="timed out while waiting"):
        tb.run_ceiling(CYCLES, timeout_s=0.3)
    assert children_of(os.getpid()) == []


def test_a_lever_run_publishes_the_variant_traffic_and_completes_every_step() -> None:
    levers = ["merge_controller_plots", "merge_ground_truth", "batch_ft"]
    run = tb.run_ceiling(CYCLES, timeout_s=60.0, warmup=100, levers=levers)
    flows = tf.lever_flows(levers)
    expected = tf.expected_counts(CYCLES, flows)
    assert run["levers"] == levers
    assert run["messages_per_step"] == pytest.approx(tf.messages_per_step(CYCLES, flows))
    for name, worker in run["workers"].items():
        assert worker["exit_code"] == 0, name
        assert worker["steps"] == CYCLES, name
        assert worker["repeats"] == 0, name
        mine = tf.flows_of(name, flows)
        assert worker["published"] == {f.topic: expected[f.topic] for f in mine}, name
    ft = run["workers"]["ft_sensor"]["received"]
    assert ft[topics.FT_RAW] == CYCLES - 1  # one batch per step after step 0
