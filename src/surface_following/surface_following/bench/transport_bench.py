"""transport_bench: the transport ceiling of the node graph, in servo cycles per second.

Four worker processes named ``arm_sim``, ``ft_sensor``, ``phase_supervisor`` and
``surface_controller`` (rclpy nodes with those names) exchange exactly the real graph's
per-step messages — same topics, types, QoS (the contract), per-step counts and
stamp gating (``surface_following.graph.lockstep``) — with no computation in the callbacks:
every message is prebuilt once and only its stamp changes. The rate the lockstep reaches
this way bounds what the real graph can reach with the same middleware and executor.

The per-step traffic is the table :data:`FLOWS` (``transport_flows``), built from the
graph's contract (``graph/contract.py``) that the real nodes create their endpoints from;
the workers (``transport_worker``) publish and subscribe from it. ``--lever NAME`` runs a
variant of that traffic with fewer messages per step (:data:`LEVERS`: merged topics,
batched F/T samples) so that a change to the real graph can be chosen by its measured
effect before it is made. A merged or batched message keeps the prebuilt message of its
carrier topic: the variants measure the cost per message, not per byte.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from surface_following.bench.transport_flows import (
    ARM_SIM,
    FLOWS,
    LEVERS,
    WORKER_NAMES,
    expected_counts,
    expected_matches,
    lever_flows,
    messages_per_step,
)
from surface_following.bench.transport_worker import LINE_PREFIX, worker_main
from surface_following.graph import topics
from surface_following.nodes.node_main import EXECUTOR_VARIABLE, EXECUTORS
from surface_following.run.procstats import mapped_shm, remove_unmapped

__all__ = [
    "FLOWS",
    "LEVERS",
    "WORKER_NAMES",
    "TransportBenchError",
    "expected_counts",
    "expected_matches",
    "lever_flows",
    "main",
    "messages_per_step",
    "run_ceiling",
]

DEFAULT_WARMUP_STEPS = 200
LOG_TAIL_LINES = 15
EXIT_GAP_S = 0.2  # between one worker's exit and telling the next to exit
EXIT_TIMEOUT_S = 15.0  # for a worker to tear down once told to exit
MODULE = "surface_following.bench.transport_bench"  # the workers run `python -m MODULE --worker`


class TransportBenchError(RuntimeError):
    """The ceiling run failed: a worker died, timed out, or the recorder failed."""


# ------------------------------------------------------------------ the parent


@dataclass
class _Process:
    """A started child: its Popen, log file and, once reaped, exit code and rusage."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    log: IO[str]
    exit_code: int | None = None
    rusage: Any = None

    def reap(self, block: bool = False) -> bool:
        """Collect the exit status with ``os.wait4``; True once it has exited."""
        if self.exit_code is not None:
            return True
        pid, status, rusage = os.wait4(self.popen.pid, 0 if block else os.WNOHANG)
        if pid == 0:
            return False
        self.exit_code = os.waitstatus_to_exitcode(status)
        self.popen.returncode = self.exit_code
        self.rusage = rusage
        return True

    def kill(self) -> None:
        if self.exit_code is None:
            # os.kill, not Popen.kill: Popen would reap the child before os.wait4 can
            self.signal(signal.SIGKILL)
            self.reap(block=True)

    def signal(self, number: int) -> None:
        """Send signal ``number`` to the (unreaped, so still ours) child."""
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.popen.pid, number)

    def usage(self) -> dict:
        """CPU seconds (user + system) and peak RSS [MiB] of the exited process."""
        if self.rusage is None:
            return {}
        return {
            "exit_code": self.exit_code,
            "cpu_s": self.rusage.ru_utime + self.rusage.ru_stime,
            "user_s": self.rusage.ru_utime,
            "system_s": self.rusage.ru_stime,
            "peak_rss_mib": self.rusage.ru_maxrss / 1024.0,
        }

    def tail(self) -> str:
        self.log.flush()
        lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        return "\n".join(f"  [{self.name}] {line}" for line in lines[-LOG_TAIL_LINES:])


def _read_lines(name: str, stream: IO[str], lines: queue.Queue) -> None:
    for line in stream:
        if line.startswith(LINE_PREFIX):
            kind, _, payload = line[len(LINE_PREFIX) :].rstrip("\n").partition(" ")
            lines.put((name, kind, payload))
    lines.put((name, "eof", ""))


def _environment(domain_id: int, executor: str) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env[EXECUTOR_VARIABLE] = executor
    return env


def _record_command(bag: Path) -> list[str]:
    from surface_following.run.bringup import executable  # ament lookup only when recording

    return [str(executable("record")), "-o", str(bag), *topics.GRAPH]


def _stop_recorder(recorder: _Process, timeout_s: float = 30.0) -> None:
    """SIGINT (the recorder closes its bag) and reap; kill after ``timeout_s``."""
    if recorder.exit_code is None:
        recorder.signal(signal.SIGINT)
    end = time.monotonic() + timeout_s
    while not recorder.reap():
        if time.monotonic() > end:
            recorder.kill()
            raise TransportBenchError(f"the recorder did not stop within {timeout_s} s")
        time.sleep(0.02)


def _recorded_counts(bag: Path) -> dict[str, int]:
    from surface_following import bags

    return {topic.name: topic.message_count for topic in bags.inspect(bag).topics}


_claimed: list[int] = []


def _own_domain() -> int:
    """A ROS domain claimed for this process (once; ``isolation.claim_domain_id``)."""
    if not _claimed:
        from surface_following.run.isolation import claim_domain_id

        _claimed.append(claim_domain_id(set_environment=False))
    return _claimed[0]


def run_ceiling(
    cycles: int,
    executor: str = "events",
    recorder: bool = False,
    domain_id: int | None = None,
    timeout_s: float = 300.0,
    warmup: int = DEFAULT_WARMUP_STEPS,
    levers: Sequence[str] = (),
) -> dict:
    """Run the four message-only workers for ``cycles`` servo steps; return the measurements.

    ``cycles_per_s`` is measured over steps ``warmup … cycles−1`` (wall clock of
    ``arm_sim``, from publishing step ``warmup`` to receiving the last command).
    ``executor``: ``events`` (rclpy.experimental.EventsExecutor) or ``single``
    (SingleThreadedExecutor), via ``$SURFACE_FOLLOWING_EXECUTOR``. ``recorder`` also runs
    the project's ``record`` on every topic of ``topics.GRAPH`` (into a temporary bag).
    Raises TransportBenchError if a worker fails or the run exceeds ``timeout_s`` [s]
    (every child is killed first). ``levers``: names of :data:`LEVERS` applied to the
    per-step traffic (default: the real graph's :data:`FLOWS`).
    """
    flows = lever_flows(levers)
    if executor not in EXECUTORS:
        raise ValueError(f"executor {executor!r} is not one of {sorted(EXECUTORS)}")
    if cycles < 2:
        raise ValueError(f"cycles must be >= 2, got {cycles}")
    if not 0 <= warmup < cycles - 1:
        warmup = cycles // 4
    if domain_id is None:
        domain_id = _own_domain()
    env = _environment(domain_id, executor)
    expected = expected_matches(recorder, flows)
    load_before = os.getloadavg()
    started = time.monotonic()
    deadline = started + timeout_s
    children: dict[str, _Process] = {}
    recorder_process: _Process | None = None
    lines: queue.Queue = queue.Queue()
    results: dict[str, dict] = {}
    recorded: dict[str, int] = {}
    shm_seen: set[str] = set()
    with tempfile.TemporaryDirectory(prefix="transport_bench_") as tmp:
        tmp_dir = Path(tmp)
        bag = tmp_dir / "bag"
        try:
            if recorder:
                log_path = tmp_dir / "record.log"
                log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed below
                popen = subprocess.Popen(
                    _record_command(bag), stdout=log, stderr=subprocess.STDOUT, env=env
                )
                recorder_process = _Process("record", popen, log_path, log)
            for name in WORKER_NAMES:
                log_path = tmp_dir / f"{name}.log"
                log = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed below
                command = [sys.executable, "-m", MODULE, "--worker", name]
                command += ["--cycles", str(cycles), "--warmup", str(warmup)]
                command += ["--expected", json.dumps(expected)]
                command += [f"--lever={lever}" for lever in levers]
                popen = subprocess.Popen(
                    command,
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    stderr=log,
                    env=env,
                    text=True,
                )
                children[name] = _Process(name, popen, log_path, log)
                threading.Thread(
                    target=_read_lines, args=(name, popen.stdout, lines), daemon=True
                ).start()
            stage = _wait_run(
                children, recorder_process, lines, results, deadline, started, shm_seen
            )
            logs = {name: process.tail() for name, process in children.items()}
            if recorder_process is not None:
                _stop_recorder(recorder_process)
                if recorder_process.exit_code != 0:
                    raise TransportBenchError(
                        f"the recorder exited with code {recorder_process.exit_code}\n"
                        f"{recorder_process.tail()}"
                    )
                recorded = _recorded_counts(bag)
        finally:
            everything = [*children.values(), *([recorder_process] if recorder_process else [])]
            for process in everything:
                if process.exit_code is None:
                    shm_seen |= mapped_shm(process.popen.pid)
                process.kill()
                process.log.close()
                if process.popen.stdin is not None:
                    with contextlib.suppress(OSError):
                        process.popen.stdin.close()
            remove_unmapped(shm_seen)  # what a killed process could not remove itself
    total_wall_s = time.monotonic() - started
    arm = results[ARM_SIM]
    steady_steps = cycles - warmup
    workers = {
        name: {**children[name].usage(), **{k: v for k, v in results[name].items() if k != "name"}}
        for name in WORKER_NAMES
    }
    summary = {
        "cycles": cycles,
        "warmup_steps": warmup,
        "executor": executor,
        "recorder": recorder,
        "levers": list(levers),
        "messages_per_step": messages_per_step(cycles, flows),
        "domain_id": domain_id,
        "cycles_per_s": steady_steps / arm["wall_steady_s"],
        "steady_wall_s": arm["wall_steady_s"],
        "run_wall_s": arm["run_wall_s"],
        "startup_s": stage["startup_s"],
        "ready_s": stage["ready_s"],
        "exited_s": stage["exited_s"],
        "total_wall_s": total_wall_s,
        "cpu_s_total": sum(w["cpu_s"] for w in workers.values()),
        "cpu_ms_per_cycle_steady": {
            name: 1e3 * w["cpu_steady_s"] / steady_steps for name, w in workers.items()
        },
        "workers": workers,
        "worker_logs": logs,
        "expected_published": expected_counts(cycles, flows),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpus": os.cpu_count(),
    }
    if recorder_process is not None:
        summary["recorder_process"] = recorder_process.usage()
        summary["recorded"] = recorded
    return summary


def _wait_run(
    children: dict[str, _Process],
    recorder: _Process | None,
    lines: queue.Queue,
    results: dict[str, dict],
    deadline: float,
    started: float,
    shm_seen: set[str],
) -> dict:
    """Start ``arm_sim`` once every worker is ready; fill ``results``; let the workers exit
    one at a time and reap them. The Fast DDS ``/dev/shm`` files the processes map once
    ready are added to ``shm_seen``.

    The workers tear down one after another, :data:`EXIT_GAP_S` apart: a Fast DDS 2.14
    participant destroyed while discovery callbacks about a participant that is leaving at
    the same moment are still running can spin for minutes in ``set_listener`` (seen here
    with all four workers exiting at once).
    """
    ready: set[str] = set()
    exit_order: list[str] = []
    exit_deadline = 0.0
    ready_s: dict[str, float] = {}
    exited_s: dict[str, float] = {}
    eof: set[str] = set()
    stage = "waiting for every pair to match"
    progress = -1
    startup_s = 0.0
    while True:
        with contextlib.suppress(queue.Empty):
            while True:
                name, kind, payload = lines.get(timeout=0.02)
                if kind == "ready":
                    ready.add(name)
                    ready_s[name] = time.monotonic() - started
                elif kind == "progress":
                    progress = int(payload)
                elif kind == "result":
                    results[name] = json.loads(payload)
                elif kind == "eof":
                    eof.add(name)
        if stage.startswith("waiting") and ready == set(children):
            startup_s = time.monotonic() - started
            stage = "running"
            _tell(children[ARM_SIM], "start")
            for process in [*children.values(), *([recorder] if recorder else [])]:
                shm_seen |= mapped_shm(process.popen.pid)
        if stage == "running" and set(results) == set(children):
            stage = "exiting"
            exit_order = list(WORKER_NAMES)
        for process in children.values():
            if process.exit_code is None and process.reap():
                exited_s[process.name] = time.monotonic() - started
            if process.exit_code not in (None, 0):
                raise TransportBenchError(
                    f"{process.name} exited with code {process.exit_code} while {stage}\n"
                    f"{process.tail()}"
                )
        if stage == "exiting" and exit_order:
            current = children[exit_order[0]]
            if current.popen.stdin is not None and not current.popen.stdin.closed:
                with contextlib.suppress(BrokenPipeError):  # it has exited already
                    _tell(current, "exit")
                    current.popen.stdin.close()
                exit_deadline = time.monotonic() + EXIT_TIMEOUT_S
            elif current.exit_code is not None:  # reaped above
                exit_order.pop(0)
                if exit_order:
                    time.sleep(EXIT_GAP_S)
            elif time.monotonic() > exit_deadline:
                raise TransportBenchError(
                    f"{current.name} did not exit within {EXIT_TIMEOUT_S} s of being told to "
                    f"(stuck destroying its DDS participant?)\n{current.tail()}"
                )
        if recorder is not None and recorder.reap():
            raise TransportBenchError(
                f"the recorder exited early with code {recorder.exit_code}\n{recorder.tail()}"
            )
        if all(p.exit_code is not None for p in children.values()) and eof == set(children):
            break
        if time.monotonic() > deadline:
            not_ready = sorted(set(children) - ready)
            detail = f"not ready: {not_ready}" if not_ready else f"last progress step {progress}"
            tails = "\n".join(p.tail() for p in children.values())
            raise TransportBenchError(f"timed out while {stage} ({detail})\n{tails}")
    missing = sorted(set(children) - set(results))
    if missing:
        raise TransportBenchError(f"no result from {missing}")
    return {"startup_s": startup_s, "ready_s": ready_s, "exited_s": exited_s}


def _tell(process: _Process, line: str) -> None:
    """One protocol line to a worker's stdin."""
    process.popen.stdin.write(line + "\n")
    process.popen.stdin.flush()


def _print_summary(result: dict) -> None:
    recorder = "with recorder" if result["recorder"] else "no recorder"
    levers = ", ".join(result["levers"]) or "the graph's traffic"
    print(
        f"transport ceiling ({result['executor']}, {recorder}, {levers}: "
        f"{result['messages_per_step']:.2f} messages/step): "
        f"{result['cycles_per_s']:,.0f} cycles/s over steps "
        f"{result['warmup_steps']}..{result['cycles'] - 1} "
        f"(steady {result['steady_wall_s']:.2f} s, run {result['run_wall_s']:.2f} s, "
        f"start-up {result['startup_s']:.2f} s, total {result['total_wall_s']:.2f} s)"
    )
    print(f"{'worker':<20} {'cpu s':>7} {'steady ms/cycle':>16} {'peak RSS MiB':>13}")
    for name, worker in result["workers"].items():
        print(
            f"{name:<20} {worker['cpu_s']:>7.2f} "
            f"{result['cpu_ms_per_cycle_steady'][name]:>16.3f} {worker['peak_rss_mib']:>13.1f}"
        )
    if "recorder_process" in result:
        usage = result["recorder_process"]
        print(f"{'record':<20} {usage['cpu_s']:>7.2f} {'':>16} {usage['peak_rss_mib']:>13.1f}")
    before, after = result["load_average_before"], result["load_average_after"]
    print(
        f"load average {before[0]:.2f} -> {after[0]:.2f} on {result['cpus']} CPUs "
        "(other load on the machine lowers the numbers)"
    )


def main(args: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="transport_bench", description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=3000, help="servo steps of the run")
    parser.add_argument("--executor", choices=sorted(EXECUTORS), default="events")
    parser.add_argument("--recorder", action="store_true", help="also run the recorder")
    parser.add_argument("--warmup", type=int, default=DEFAULT_WARMUP_STEPS, help="steps skipped")
    parser.add_argument("--domain-id", type=int, default=None)
    parser.add_argument("--timeout", type=float, default=300.0, help="[s]")
    parser.add_argument("--json", type=Path, default=None, help="also write the result here")
    parser.add_argument(
        "--lever",
        action="append",
        default=[],
        choices=sorted(LEVERS),
        help="apply this variant of the per-step traffic (repeatable): "
        + "; ".join(f"{name}: {lever.description}" for name, lever in LEVERS.items()),
    )
    parser.add_argument("--worker", choices=WORKER_NAMES, help=argparse.SUPPRESS)
    parser.add_argument("--expected", default="{}", help=argparse.SUPPRESS)
    options = parser.parse_args(args)
    if options.worker:
        return worker_main(
            options.worker, options.cycles, options.warmup, options.expected, options.lever
        )
    try:
        result = run_ceiling(
            options.cycles,
            options.executor,
            options.recorder,
            options.domain_id,
            options.timeout,
            options.warmup,
            options.lever,
        )
    except (TransportBenchError, ValueError) as error:
        print(f"transport_bench: error: {error}", file=sys.stderr)
        return 1
    _print_summary(result)
    if options.json is not None:
        options.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
