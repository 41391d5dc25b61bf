"""The bench reads arm_sim's free-running summary back from a run's log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from surface_following.bench.bench_graph import free_running_counts
from surface_following.nodes.arm_sim import free_running_summary
from surface_following.sim.deadline import CommandDeadline


def _log(tmp_path: Path, name: str, deadline: CommandDeadline, latencies_s: list[float]) -> None:
    line = free_running_summary(deadline, latencies_s)
    (tmp_path / name).write_text(
        f"[INFO] [1.0] [arm_sim]: scenario complete\n[INFO] [1.1] [arm_sim]: {line}\n"
    )


def _deadline(on_time: int, missed: int) -> CommandDeadline:
    deadline = CommandDeadline(max_held_steps=1)
    for _ in range(on_time):
        deadline.tick(False)
        deadline.at_tick(np.zeros(2))
    for _ in range(missed):
        deadline.tick(True)
        deadline.at_tick(None)
    return deadline


def test_the_counts_rate_and_latencies_come_back_from_the_log(tmp_path: Path) -> None:
    _log(tmp_path, "arm_sim.log", _deadline(6, 2), [0.0005, 0.001, 0.002])
    counts = free_running_counts(tmp_path)
    assert counts["ticks"] == 8
    assert counts["deadline_misses"] == 2
    assert counts["held_steps"] == 1
    assert counts["braked_steps"] == 1
    assert counts["tick_overruns"] == 2
    assert counts["miss_rate"] == pytest.approx(0.25)
    assert counts["latency_p50_us"] == 1000
    assert counts["latency_max_us"] == 2000
    assert counts["latency_count"] == 3


def test_a_composed_run_is_read_from_the_containers_log(tmp_path: Path) -> None:
    _log(tmp_path, "container.log", _deadline(1, 0), [])
    counts = free_running_counts(tmp_path)
    assert counts["ticks"] == 1
    assert "latency_p50_us" not in counts


def test_a_log_without_the_summary_is_an_error_naming_the_folder(tmp_path: Path) -> None:
    (tmp_path / "arm_sim.log").write_text("[INFO] [1.0] [arm_sim]: run starts\n")
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        free_running_counts(tmp_path)
