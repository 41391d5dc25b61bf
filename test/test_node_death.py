"""Fault injection: a node killed with SIGKILL mid-run fails the experiment cleanly.

An `experiment` run (graph + recorder) is started; once `arm_sim` logs that the run has
started, one process is killed with SIGKILL. The experiment must notice, stop the others,
close the bag (readable, with its metadata), exit non-zero naming the dead process, and
leave no process of the run behind.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from surface_following import bagio
from surface_following.bringup import executable

SHORT = [
    "cycles:=1",
    "rest_s:=0.1",
    "cd_duration_s:=0.3",
    "da_duration_s:=0.4",
    "a_dwell_s:=0.1",
    "ab_duration_s:=0.3",
    "bc_duration_s:=0.3",
    "tail_s:=0.2",
]
VICTIMS = ("ft_sensor", "phase_supervisor", "surface_controller", "arm_sim", "record")


def run_processes(log_dir: Path) -> dict[str, int]:
    """PIDs of this run's node and recorder processes, found by their command lines."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except (FileNotFoundError, ProcessLookupError, PermissionError):
            continue
        words = [a.decode(errors="replace") for a in argv if a]
        if not any(str(log_dir) in w for w in words):
            continue
        for name in VICTIMS:
            if any(w.endswith(f"/surface_following/{name}") for w in words):
                found[name] = int(entry.name)
    return found


def wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


@pytest.mark.parametrize("victim", VICTIMS)
def test_sigkill_of_a_process_stops_the_run_and_names_it(victim: str, tmp_path: Path) -> None:
    command = [str(executable("experiment")), "--zeta-mm", "5", "--modes", "transition"]
    command += ["--name", "kill", "--bags", str(tmp_path), "--no-report"]
    for override in SHORT:
        command += ["-p", override]
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)  # the experiment claims a domain of its own
    experiment = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    run_dir = tmp_path / "kill" / "zeta_5mm_transition"
    log_dir = tmp_path / "kill" / "logs" / "zeta_5mm_transition"
    arm_log = log_dir / "arm_sim.log"
    try:
        wait_for(
            lambda: arm_log.exists() and "run starts" in arm_log.read_text(),
            120.0,
            "the run to start",
        )
        time.sleep(1.0)  # mid-run
        pids = run_processes(log_dir)
        assert victim in pids, pids
        os.kill(pids[victim], signal.SIGKILL)
        killed_at = time.monotonic()
        stdout, stderr = experiment.communicate(timeout=60)
        stopped_s = time.monotonic() - killed_at
    finally:
        if experiment.poll() is None:
            experiment.kill()
            experiment.wait()
    assert experiment.returncode != 0, stdout[-2000:]
    assert f"'{victim}' exited early (signal SIGKILL)" in stderr, stderr[-2000:]
    assert "Traceback" not in stderr
    assert stopped_s < 30.0, f"the run took {stopped_s:.1f} s to stop"
    assert run_processes(log_dir) == {}, "processes of the run are left behind"
    if victim != "record":
        info = bagio.inspect(run_dir)  # closed cleanly: metadata written, data readable
        assert info.message_count > 0
