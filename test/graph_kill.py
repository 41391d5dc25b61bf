"""Kill one node of a real graph run at a moment chosen by what the probe sees.

`run_and_kill` starts `bringup` with a probe that captures every topic (as
`graph_probe.run_graph` does: bringup waits for the probe's readers, so the capture starts
at step 0), decodes each ``/phase_supervisor/status`` as it arrives and, on the first one
that satisfies the caller's predicate (an event of the run, never a wall-clock delay),
sends SIGKILL to the victim. The lockstep halts at once (every node of the loop waits for
the dead one), so the kill lands within the probe's latency of the event, a few servo
steps at the graph's ~0.3x real time. Timeouts only guard against a run that never
reaches the event.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from graph_probe import END_GUARD_S, PROBE_NAME, TOPIC_TYPES, Capture, GraphProbe, graph_command
from rclpy.serialization import deserialize_message

from surface_following.graph import conversions, topics
from surface_following.run.bringup import NODES


@dataclass(frozen=True)
class StatusView:
    """One decoded ``/phase_supervisor/status``: stamp [ns], phase, and its key values."""

    stamp_ns: int
    phase: str
    values: dict[str, str]

    @property
    def normal_force_n(self) -> float:
        return float(self.values["normal_force_n"])

    @property
    def segment(self) -> str:
        return self.values["segment"]


def status_view(message) -> StatusView:
    """The supervisor's entry of a status DiagnosticArray, decoded."""
    (entry,) = [e for e in message.status if e.name == conversions.STATUS_NAME]
    return StatusView(
        stamp_ns=conversions.from_time(message.header.stamp),
        phase=entry.message,
        values={kv.key: kv.value for kv in entry.values},
    )


def statuses(capture: Capture) -> list[StatusView]:
    return [status_view(m) for m in capture.messages(topics.SUPERVISOR_STATUS)]


def node_processes(log_dir: Path, names: tuple[str, ...] = NODES) -> dict[str, int]:
    """PIDs of the run's processes named ``names``, found by their command lines: every
    node of a run gets its parameter files from ``log_dir``."""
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
        for name in names:
            if any(w.endswith(f"/surface_following/{name}") for w in words):
                found[name] = int(entry.name)
    return found


@dataclass
class KillRun:
    """A run whose ``victim`` got SIGKILL when ``trigger`` arrived at the probe.

    Attributes:
        capture: everything the probe received, and bringup's exit code and output.
        trigger: the status that fired the kill.
        victim: the killed node's name.
        log_dir: the node logs of the run.
    """

    capture: Capture
    trigger: StatusView
    victim: str
    log_dir: Path


class EventNeverCameError(AssertionError):
    """The run ended, or a guard timeout passed, before the triggering status arrived."""


def run_and_kill(
    overrides: list[str],
    victim: str,
    fires: Callable[[StatusView], bool],
    log_dir: Path,
    event_timeout_s: float = 240.0,
    stop_timeout_s: float = 90.0,
) -> KillRun:
    """Run `bringup` with ``-p`` overrides; SIGKILL ``victim`` on the first status that
    ``fires``. Both timeouts are failure guards, not triggers."""
    if victim not in NODES:
        raise ValueError(f"victim must be one of {NODES}, got {victim!r}")
    probe = GraphProbe(PROBE_NAME)
    capture = probe.capture
    command = graph_command(overrides, bringup_args=["--log-dir", str(log_dir)])
    bringup = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        trigger = wait_for_event(capture, fires, bringup, event_timeout_s)
        pids = node_processes(log_dir)
        if victim not in pids:
            raise EventNeverCameError(f"no live process '{victim}' at the event: {pids}")
        os.kill(pids[victim], signal.SIGKILL)
        output, _ = bringup.communicate(timeout=stop_timeout_s)
        capture.returncode = bringup.returncode
        capture.output = output
        # a live arm_sim brakes and reports 'stopped' with its last step (the brake's joint
        # states); a killed one leaves only what the readers hold (taken by probe.close)
        if victim != "arm_sim" and not probe.wait_for_end():
            capture.output += (
                f"\n(test: the probe had not received arm_sim's end {END_GUARD_S} s later)"
            )
    finally:
        stop_process(bringup)
        probe.close()
    return KillRun(capture=capture, trigger=trigger, victim=victim, log_dir=log_dir)


def stop_process(process: subprocess.Popen, guard_s: float = 30.0) -> None:
    """End a process still running (a bringup after a failed test, a node): SIGINT, on
    which it stops cleanly (bringup stops its nodes); SIGKILL if it has not ended
    ``guard_s`` later."""
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout=guard_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def wait_for_event(
    capture: Capture,
    fires: Callable[[StatusView], bool],
    bringup: subprocess.Popen,
    timeout_s: float,
) -> StatusView:
    """Decode new statuses as they arrive until one ``fires``."""
    payloads = capture.payloads[topics.SUPERVISOR_STATUS]
    seen = 0
    deadline = time.monotonic() + timeout_s
    while True:
        while seen < len(payloads):
            message = deserialize_message(payloads[seen], TOPIC_TYPES[topics.SUPERVISOR_STATUS])
            seen += 1
            view = status_view(message)
            if fires(view):
                return view
        if bringup.poll() is not None:
            output = bringup.stdout.read() if bringup.stdout else ""
            raise EventNeverCameError(
                f"bringup exited ({bringup.returncode}) after {seen} statuses before the "
                f"event:\n{output[-3000:]}"
            )
        if time.monotonic() > deadline:
            raise EventNeverCameError(f"no triggering status in {timeout_s} s ({seen} seen)")
        time.sleep(0.005)
