"""Soak: 30 CDABC cycles on the real graph with the recorder.

Short segments (1.5 s per cycle, contact in every cycle) keep the 45 s of sim time within
a few minutes of wall time. Asserted: no lockstep step is lost on any servo-rate topic (the
bag loads as a complete run), no process's memory grows after start-up, every process of
the run is gone afterwards, and no Fast DDS shared-memory file the run created is left.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from surface_following.bags import load_run
from surface_following.params import presets
from surface_following.run import bringup, experiment
from surface_following.run.procstats import shm_in_use

CYCLES = int(os.environ.get("SURFACE_FOLLOWING_SOAK_CYCLES", "30"))
SHORT = [f"cycles:={CYCLES}", *presets.QUICK_SEGMENTS, "tail_s:=0.2"]
SHM = Path("/dev/shm")
GROWTH_LIMIT_MB_PER_MIN = 2.0
PEAK_RSS_LIMIT_MB = 150.0


def run_pids(sweep: Path) -> list[int]:
    """PIDs of the processes whose command line names a file of this sweep."""
    pids = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if str(sweep).encode() in (entry / "cmdline").read_bytes():
                    pids.append(int(entry.name))
            except (FileNotFoundError, ProcessLookupError, PermissionError):
                continue
    return pids


def mapped_shm(pid: int) -> set[str]:
    try:
        maps = (Path("/proc") / str(pid) / "maps").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return set()
    return {
        line.split("/dev/shm/", 1)[1].split()[0]
        for line in maps.splitlines()
        if "/dev/shm/" in line
    }


@pytest.fixture(scope="module")
def soak(tmp_path_factory):
    sweep = tmp_path_factory.mktemp("soak")
    seen: set[str] = set()
    running = threading.Event()
    running.set()

    def watch() -> None:  # the shared-memory files the run's processes map
        while running.is_set():
            for pid in run_pids(sweep):
                seen.update(mapped_shm(pid))
            time.sleep(0.5)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        summary = experiment.run_one(
            experiment.Run(5.0, "transition"),
            sweep,
            bringup.default_params_file(),
            SHORT,
            "soak",
        )
    finally:
        running.clear()
        watcher.join()
    seen = {name for name in seen if name.startswith(("fastrtps_", "sem.fastrtps_"))}
    # a file another live process maps is not the run's to remove (bringup keeps it by the
    # same rule, procstats.shm_in_use): Fast DDS's port segments (fastrtps_port7000) are
    # shared by every participant of the host that listens on that port
    left = {name for name in seen if (SHM / name).exists()} - shm_in_use()
    return summary, sweep, seen, left


def test_soak_loses_no_lockstep_step(soak) -> None:
    summary = soak[0]
    run = load_run(summary["bag"])  # refuses a run with a gap on any servo-rate topic
    assert len(run.joint_states.stamp_ns) == len(run.joint_commands.stamp_ns)
    assert summary["sim_s"] > CYCLES * 1.5


def test_soak_memory_stays_flat(soak) -> None:
    summary = soak[0]
    for process in summary["processes"]:
        assert process["peak_rss_mb"] < PEAK_RSS_LIMIT_MB, process
        growth = process["rss_growth_mb_per_min"]
        assert growth is not None, process
        assert growth < GROWTH_LIMIT_MB_PER_MIN, process


def test_soak_leaves_no_process_and_no_shared_memory_file(soak) -> None:
    _, sweep, seen, left = soak
    assert run_pids(sweep) == []
    assert any(name.startswith("fastrtps_") for name in seen)  # the watcher saw the run's
    assert left == set(), f"shared-memory files left behind: {sorted(left)}"
