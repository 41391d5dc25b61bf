"""Graph and in-process measurements for ``bench`` (the real nodes, no test asserts).

``graph_run`` runs the four nodes in lockstep through ``bringup.run_graph``, optionally
with the recorder (through ``experiment.run_one``, as a sweep would), and returns cycles/s,
real-time factor and each process's CPU and peak RSS. ``hop_latencies`` reads a recorded
bag's receive stamps to time each hop of the loop. ``inprocess_rate`` is the ceiling of the
same core code and pybullet stepping in one process without ROS.
"""

from __future__ import annotations

import re
import struct
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import yaml

from surface_following import bags
from surface_following.graph import topics
from surface_following.params.overrides import overrides_yaml
from surface_following.run import bringup, experiment, inprocess
from surface_following_core.units import NS_PER_S


def _steps(sim_s: float, servo_rate_hz: float) -> int:
    return round(sim_s * servo_rate_hz)


def inprocess_rate(cycles: int) -> dict:
    """Steps/s of ``inprocess.run`` (plant + F/T DSP + supervisor + servo, one process)."""
    values = inprocess.values_from_params_file(inprocess.default_params_file(), {"cycles": cycles})
    started = time.perf_counter()
    log = inprocess.run(values)
    wall_s = time.perf_counter() - started
    steps = len(log.stamp_ns)
    return {
        "steps": steps,
        "wall_s": wall_s,
        "steps_per_s": steps / wall_s,
        "real_time_factor": steps / values["servo_rate_hz"] / wall_s,
    }


def graph_run(
    cycles: int,
    recorder: bool,
    work_dir: Path,
    overrides: Sequence[str] = (),
    composed: bool = False,
    pacing: str = "lockstep",
) -> dict:
    """One run of the graph (ζ = 5 mm, transition control); ``composed``: the four nodes in
    one process; ``pacing``: lockstep or wall (then the row has the deadline counts)."""
    params = bringup.default_params_file()
    servo_rate_hz = inprocess.values_from_params_file(params)["servo_rate_hz"]
    all_overrides = [f"cycles:={cycles}", f"pacing:={pacing}", *overrides]
    layout = "composed" if composed else "separate"
    if recorder:
        run = experiment.Run(5.0, "transition")
        sweep_dir = work_dir / f"{layout}-{pacing}"
        log_dir = sweep_dir / "logs" / run.name
        summary = experiment.run_one(
            run,
            sweep_dir,
            params,
            all_overrides,
            f"bench {run.name}",
            composed,
        )
        wall_s, sim_s, processes = summary["graph_wall_s"], summary["sim_s"], summary["processes"]
        bag = Path(summary["bag"])
    else:
        log_dir = Path(tempfile.mkdtemp(prefix="graph-", dir=work_dir))
        override_file = log_dir / "overrides.yaml"
        document = overrides_yaml([*all_overrides, "zeta_mm:=5.0", "mode:=transition"])
        override_file.write_text(yaml.safe_dump(document))
        graph = bringup.run_graph([params, override_file], log_dir, composed=composed)
        wall_s, sim_s, processes, bag = graph.wall_s, graph.sim_s, graph.processes, None
    steps = _steps(sim_s, servo_rate_hz)
    return {
        "cycles": cycles,
        "recorder": recorder,
        "composed": composed,
        "steps": steps,
        "wall_s": wall_s,
        "cycles_per_s": steps / wall_s,
        "real_time_factor": sim_s / wall_s,
        "processes": list(processes),
        "bag": str(bag) if bag else None,
        "pacing": pacing,
        **({"free_running": free_running_counts(log_dir)} if pacing == "wall" else {}),
    }


_SUMMARY = re.compile(r"\[arm_sim\]: free-running: (?P<counts>[^;]*); (?P<rest>.*)")
_LATENCY = re.compile(r"p50 (\d+) us, p99 (\d+) us, max (\d+) us over (\d+) commands")


def free_running_counts(log_dir: Path) -> dict:
    """arm_sim's free-running summary line (``arm_sim.free_running_summary``) from a run's
    logs: the deadline counters, the miss rate and the command latency p50/p99/max [µs]."""
    for log in (log_dir / "arm_sim.log", log_dir / "container.log"):
        if not log.is_file():
            continue
        for line in reversed(log.read_text(errors="replace").splitlines()):
            if (match := _SUMMARY.search(line)) is None:
                continue
            counts = {
                key: int(value)
                for key, value in (pair.rsplit(" ", 1) for pair in match["counts"].split(", "))
            }
            counts["miss_rate"] = counts["deadline_misses"] / max(counts["ticks"], 1)
            if latency := _LATENCY.search(match["rest"]):
                p50, p99, top, n = (int(v) for v in latency.groups())
                counts.update(latency_p50_us=p50, latency_p99_us=p99, latency_max_us=top)
                counts["latency_count"] = n
            return counts
    raise FileNotFoundError(f"no free-running summary of arm_sim in {log_dir}")


def _header_stamp(data: bytes) -> int:
    """Header stamp [ns] of a CDR message whose first field is a std_msgs/Header."""
    sec, nanosec = struct.unpack_from("<iI", data, 4)  # after the 4-byte encapsulation
    return sec * NS_PER_S + nanosec


# (name, from topic, to topic, stamp offset in steps): the hop ends at the message of the
# next topic stamped (step + offset)
HOPS = (
    ("arm_sim -> surface_controller", topics.JOINT_STATES, topics.JOINT_COMMANDS, 0),
    ("surface_controller -> arm_sim", topics.JOINT_COMMANDS, topics.JOINT_STATES, 1),
    ("arm_sim -> ft_sensor", topics.JOINT_STATES, topics.FT_WRENCH_SERVO, 0),
    ("ft_sensor -> phase_supervisor", topics.FT_WRENCH_SERVO, topics.SUPERVISOR_STATUS, 0),
)


def hop_latencies(bag: Path, servo_period_ns: int, skip_steps: int = 200) -> list[dict]:
    """p50/p99 of each hop [µs], from the recorder's receive stamps in ``bag``.

    A hop is the time from the recorder receiving a node's input to receiving its output
    (so the recorder's own delivery delay appears at both ends and mostly cancels).
    """
    wanted = {topic for _, a, b, _ in HOPS for topic in (a, b)}
    received: dict[str, dict[int, int]] = {topic: {} for topic in wanted}
    for raw in bags.read_raw(bag, sorted(wanted)):
        received[raw.topic].setdefault(_header_stamp(raw.data), raw.stamp_ns)
    rows = []
    for name, source, target, offset in HOPS:
        first = received[source]
        second = received[target]
        stamps = sorted(first)[skip_steps:]
        delays = [
            second[s + offset * servo_period_ns] - first[s]
            for s in stamps
            if s + offset * servo_period_ns in second
        ]
        if not delays:
            continue
        micros = np.array(delays, dtype=float) / 1e3
        rows.append(
            {
                "hop": name,
                "p50_us": float(np.percentile(micros, 50)),
                "p99_us": float(np.percentile(micros, 99)),
                "count": len(delays),
            }
        )
    return rows
