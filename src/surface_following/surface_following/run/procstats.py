"""CPU time, memory and shared-memory files of a running process, from ``/proc`` (Linux).

``bringup`` samples every child while the graph runs, so that the numbers survive the
child's exit (``Popen.poll`` reaps it, and with it the kernel's rusage). It also notes the
``/dev/shm`` files each child maps (Fast DDS's shared-memory transport) and removes those
that no process maps any more once the run is over: Fast DDS keeps its port segments after
a clean exit and leaves everything behind after a SIGKILL. ROS-free.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
SHM = Path("/dev/shm")
FAST_DDS_PREFIXES = ("fastrtps_", "sem.fastrtps_")  # the only files remove_unmapped touches


@dataclass(frozen=True)
class ProcSample:
    """One reading of a process: CPU seconds (user + system), RSS and peak RSS [bytes]."""

    cpu_s: float
    rss_bytes: int
    peak_rss_bytes: int


def read(pid: int) -> ProcSample | None:
    """The process's current sample, or None if it has gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    # Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    fields = stat.rsplit(")", 1)[1].split()
    cpu_s = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S
    kib = {}
    for line in status.splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            kib[key] = int(value.split()[0])
    if "VmHWM" not in kib:  # a zombie (exited, not yet reaped): its memory is gone
        return None
    return ProcSample(cpu_s, kib["VmRSS"] * 1024, kib["VmHWM"] * 1024)


def mapped_shm(pid: int) -> set[str]:
    """Names of the ``/dev/shm`` files the process maps (empty if it has gone).

    A mapping of a deleted file does not count: it holds the old file, not a new one that
    took its name (Fast DDS reuses port names, and a long-lived process such as a test
    runner can keep an old port's segment mapped after the port was removed).
    """
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return set()
    names = set()
    for line in maps.splitlines():
        _, found, rest = line.partition(" /dev/shm/")
        if found and not rest.endswith(" (deleted)"):
            names.add(rest.strip())
    return names


def shm_in_use() -> set[str]:
    """``/dev/shm`` files mapped by any live process."""
    in_use: set[str] = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            in_use |= mapped_shm(int(entry.name))
    return in_use


def remove_unmapped(names: set[str]) -> list[str]:
    """Delete the named Fast DDS ``/dev/shm`` files that no live process maps; return the
    deleted (other files, e.g. LTTng's, are never touched)."""
    candidates = {
        name
        for name in names
        if name.startswith(FAST_DDS_PREFIXES) and "/" not in name and (SHM / name).exists()
    }
    if not candidates:
        return []
    removed = []
    for name in sorted(candidates - shm_in_use()):
        try:
            (SHM / name).unlink()
        except FileNotFoundError:
            continue
        removed.append(name)
    return removed


@dataclass
class ProcHistory:
    """Samples of one process over a run (the first and the latest are kept, plus RSS
    readings at most every ``rss_every_s`` for a memory-growth check)."""

    name: str
    pid: int
    first: ProcSample | None = None
    last: ProcSample | None = None
    rss_series: list[tuple[float, int]] = field(default_factory=list)
    rss_every_s: float = 1.0
    shm: set[str] = field(default_factory=set)

    def sample(self, now_s: float) -> None:
        reading = read(self.pid)
        if reading is None:
            return
        if self.first is None:
            self.first = reading
        self.last = reading
        if not self.rss_series or now_s - self.rss_series[-1][0] >= self.rss_every_s:
            self.rss_series.append((now_s, reading.rss_bytes))
            self.shm |= mapped_shm(self.pid)

    def summary(self, wall_s: float) -> dict:
        """CPU seconds between the first and the latest sample and their share of one core
        over ``wall_s``, CPU spent before the first sample (start-up), peak RSS [MB], and
        the RSS growth [MB/min]."""
        if self.first is None or self.last is None:
            return {"node": self.name, "cpu_s": None, "cpu_percent": None, "peak_rss_mb": None}
        growth = rss_growth_mb_per_min(self.rss_series)
        cpu_s = self.last.cpu_s - self.first.cpu_s
        return {
            "node": self.name,
            "cpu_s": cpu_s,
            "cpu_percent": 100.0 * cpu_s / wall_s if wall_s > 0 else None,
            "startup_cpu_s": self.first.cpu_s,
            "peak_rss_mb": self.last.peak_rss_bytes / 1e6,
            "rss_growth_mb_per_min": growth,
        }


def rss_growth_mb_per_min(series: list[tuple[float, int]]) -> float | None:
    """Least-squares slope of RSS over the second half of the series [MB/min].

    The first half is start-up (imports, pybullet, history allocation); a leak shows as a
    steady slope afterwards.
    """
    tail = series[len(series) // 2 :]
    if len(tail) < 3:
        return None
    times = [t for t, _ in tail]
    values = [v / 1e6 for _, v in tail]
    mean_t = sum(times) / len(times)
    mean_v = sum(values) / len(values)
    spread = sum((t - mean_t) ** 2 for t in times)
    if spread == 0.0:
        return None
    slope = sum((t - mean_t) * (v - mean_v) for t, v in zip(times, values, strict=True)) / spread
    return slope * 60.0
