"""procstats reads /proc and removes only unmapped Fast DDS shared-memory files."""

from __future__ import annotations

import mmap
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from surface_following.run import procstats

SHM = Path("/dev/shm")


def test_reading_this_process_gives_cpu_and_memory() -> None:
    deadline = time.process_time() + 0.05
    while time.process_time() < deadline:  # burn a little CPU
        pass
    sample = procstats.read(os.getpid())
    assert sample is not None
    assert sample.cpu_s >= 0.05
    assert 0 < sample.rss_bytes <= sample.peak_rss_bytes


def test_a_reaped_process_reads_as_gone() -> None:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert procstats.read(child.pid) is None


def test_growth_is_the_slope_of_the_second_half() -> None:
    start_up = [(float(t), 100_000_000 + 5_000_000 * t) for t in range(10)]
    steady = [(float(t), 200_000_000 + 1_000_000 * (t - 10) / 60.0) for t in range(10, 30)]
    growth = procstats.rss_growth_mb_per_min(start_up + steady)
    assert growth == pytest.approx(1.0, rel=1e-9)
    assert procstats.rss_growth_mb_per_min([(0.0, 1), (1.0, 2)]) is None


def test_only_unmapped_fast_dds_files_are_removed() -> None:
    tag = f"sftest_{os.getpid()}"
    unmapped = SHM / f"fastrtps_{tag}_a"
    mapped = SHM / f"fastrtps_{tag}_b"
    foreign = SHM / f"lttng-{tag}"
    for path in (unmapped, mapped, foreign):
        path.write_bytes(b"\0" * 4096)
    try:
        with open(mapped, "r+b") as file, mmap.mmap(file.fileno(), 4096) as _view:
            assert mapped.name in procstats.mapped_shm(os.getpid())
            removed = procstats.remove_unmapped({unmapped.name, mapped.name, foreign.name})
            assert removed == [unmapped.name]
            assert not unmapped.exists()
            assert mapped.exists()
            assert foreign.exists()
    finally:
        for path in (unmapped, mapped, foreign):
            path.unlink(missing_ok=True)


def test_a_mapping_of_a_deleted_file_does_not_keep_a_new_file_of_that_name() -> None:
    reused = SHM / f"fastrtps_sftest_{os.getpid()}_port"
    reused.write_bytes(b"\0" * 4096)
    try:
        with open(reused, "r+b") as file, mmap.mmap(file.fileno(), 4096) as _view:
            reused.unlink()
            reused.write_bytes(b"\0" * 4096)  # a new file with the old name, mapped by none
            assert reused.name not in procstats.mapped_shm(os.getpid())
            assert procstats.remove_unmapped({reused.name}) == [reused.name]
            assert not reused.exists()
    finally:
        reused.unlink(missing_ok=True)
