"""bench: measure the core's per-sample and per-step rates against their targets.

Prints a table and writes a JSON file. It is a benchmark, not a test: numbers depend on
the machine, and the ratios to the targets are what to compare between runs.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from surface_following import description
from surface_following_core.constraint import Wall
from surface_following_core.control import ControlGains
from surface_following_core.ft_pipeline import FtPipeline, FtPipelineConfig
from surface_following_core.phase import Phase, PhaseConfig
from surface_following_core.task import ServoController, Supervisor
from surface_following_core.trajectory import TrajectoryConfig

FT_TARGET_PER_S = 30_000.0  # 10x the paper's 3 kHz F/T rate
STEP_TARGET_PER_S = 10_000.0  # 10x a 1 kHz servo rate


def rate(function: Callable[[int], None], count: int, repeats: int = 3) -> float:
    """Best-of-``repeats`` calls per second of ``function(i)`` for ``i < count``."""
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for i in range(count):
            function(i)
        best = min(best, time.perf_counter() - start)
    return count / best


def bench_ft_pipeline(count: int) -> float:
    pipeline = FtPipeline(
        FtPipelineConfig(
            sample_rate_hz=3000.0,
            cutoff_hz=200.0,
            tare_samples=10,
            tool_mass_kg=0.8,
            tool_com_in_sensor_m=(0.003, 0.0, -0.028),
            temperature_coefficients_per_k=(0.02, 0.02, 0.03, 5e-4, 5e-4, 3e-4),
        )
    )
    rng = np.random.default_rng(0)
    raw = rng.normal(0.0, 1.0, (count, 6)) + np.array([0.0, 0.0, 7.8, 0.0, -0.02, 0.0])
    angles = np.linspace(0.0, 1.0, count)
    rotations = [
        np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
        for a in angles
    ]
    return rate(lambda i: pipeline.step(raw[i], rotations[i], 25.0), count)


def bench_servo(phase: Phase, count: int) -> float:
    arm = description.arm()
    wall = Wall(d_m=0.55, alpha_rad=0.0)
    servo = ServoController(
        arm, wall, TrajectoryConfig(), ControlGains(), arm.beta_array() * 0.8, 1e-3
    )
    duration = servo.duration_s
    trajectory = servo.geometry.trajectory
    states = [trajectory.sample((i % 1000) * duration / 1000.0) for i in range(1000)]
    force = np.array([-45.0, 0.0, 0.0])
    period_ns = 1_000_000

    def step(i: int) -> None:
        s = states[i % 1000]
        servo.step(i * period_ns, s.q + 1e-3, s.qd, phase, force)

    return rate(step, count)


def bench_supervisor(count: int) -> float:
    arm = description.arm()
    supervisor = Supervisor(arm, Wall(d_m=0.55, alpha_rad=0.0), TrajectoryConfig(), PhaseConfig())
    trajectory = supervisor.geometry.trajectory
    states = [trajectory.sample(i * 1e-3) for i in range(count)]
    force = np.zeros(3)
    return rate(
        lambda i: supervisor.step(i * 1_000_000, states[i].q, states[i].qd, force),
        count,
        repeats=1,
    )


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench", description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=20_000, help="calls per measurement")
    parser.add_argument("--json", type=Path, default=Path("bench.json"), help="output file")
    options = parser.parse_args(args)
    if options.samples < 100:
        parser.error(f"--samples must be >= 100, got {options.samples}")
    n = options.samples
    rows = [
        ("core: F/T pipeline step", bench_ft_pipeline(n), FT_TARGET_PER_S),
        ("core: servo step FREE", bench_servo(Phase.FREE, n // 2), STEP_TARGET_PER_S),
        ("core: servo step TRANSITION", bench_servo(Phase.TRANSITION, n // 2), STEP_TARGET_PER_S),
        (
            "core: servo step CONSTRAINED",
            bench_servo(Phase.CONSTRAINED, n // 2),
            STEP_TARGET_PER_S,
        ),
        ("core: supervisor step", bench_supervisor(n // 2), STEP_TARGET_PER_S),
    ]
    print(f"{'measurement':<32} {'per second':>12} {'target':>10} {'ratio':>7}")
    results = []
    for name, measured, target in rows:
        print(f"{name:<32} {measured:>12,.0f} {target:>10,.0f} {measured / target:>7.2f}")
        results.append(
            {"name": name, "per_s": measured, "target_per_s": target, "ratio": measured / target}
        )
    machine = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
    }
    options.json.write_text(json.dumps({"machine": machine, "results": results}, indent=2))
    print(f"written {options.json}")
    return 0 if all(m >= t for _, m, t in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
