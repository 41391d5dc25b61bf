"""experiment: the paper's Section 4.2 sweep, recorded as rosbag2 bags and reported.

Default: ζ ∈ {0, 2.5, 5} mm × {direct switch, transition control}, three CDABC cycles,
45 N, the gains of config/paper.yaml in every run. Each run forms the real node graph
(bringup) with a recorder, and writes ``bags/<sweep>/<run>/`` with the run's parameters
next to the bag; at the end the report is generated from the bags. The bags' log times are
sim time (``--bag-stamps sim``, as ``ros2 bag record --use-sim-time``), so a bag replays at
the simulated arm's speed; ``--bag-stamps wall`` keeps the system receive time.

With ``--grid KEY=V1,V2,...`` (repeatable; ζ and the mode are axes too) the cartesian
product of the axes runs through the in-process loop instead of the graph, in a process
pool or on a Dask scheduler, into ``bags/<sweep>/grid/`` (see ``surface_following.run.grid``).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import yaml

from surface_following import __version__
from surface_following.bags import TOPIC_NAMES_KEY
from surface_following.graph import dds_profile, topics
from surface_following.params import preflight
from surface_following.params.overrides import add_override_options, overrides_yaml, parse_override
from surface_following.params.parameters import ParameterError
from surface_following.run import grid
from surface_following.run.bringup import (
    BringupError,
    Child,
    add_naming_options,
    add_pacing_option,
    add_wait_ready_option,
    default_params_file,
    executable,
    extra_subscribers,
    naming_args,
    pacing_overrides,
    resolved_names,
    run_graph,
)
from surface_following.run.inprocess import values_from_params_file
from surface_following.run.isolation import DomainClaimError, choose_domain_id
from surface_following.run.procstats import remove_unmapped

MODES = ("direct", "transition")
# The recorder takes the graph's topics (the start gate waits for its subscriptions) and
# rclpy's own /parameter_events (rcl_interfaces/msg/ParameterEvent), where a node announces
# every accepted `ros2 param set` of a live gain or threshold, so that the bag says what
# ran. That one is not graph data: not in the start gate, never namespaced (rclpy publishes
# it on the absolute name), and the bag loader ignores it.
RECORDED = tuple(topics.GRAPH)
PARAMETER_EVENTS = "/parameter_events"
SIDECAR = "params.yaml"
BAG_STAMPS = ("sim", "wall")  # the recorder's log times: /clock or system receive time


class ExperimentError(RuntimeError):
    """A run of the sweep failed; the message names the run."""


@dataclass(frozen=True)
class Run:
    """One (ζ, mode) case of the sweep."""

    zeta_mm: float
    mode: str

    @property
    def name(self) -> str:
        return f"zeta_{self.zeta_mm:g}mm_{self.mode}".replace(".", "p")

    def overrides(self) -> list[str]:
        return [f"zeta_mm:={self.zeta_mm!r}", f"mode:={self.mode}"]


def plan(zetas: list[float], modes: list[str]) -> list[Run]:
    return [Run(float(zeta), mode) for zeta in zetas for mode in modes]


def record_command(
    run_dir: Path, params_file: Path, bag_stamps: str = "sim", naming: Sequence[str] = ()
) -> list[str]:
    """The recorder of one run. ``bag_stamps``: ``sim`` stamps each message with the
    latest ``/clock`` when it is taken (≡ ``ros2 bag record --use-sim-time``), so the bag
    lasts the simulated time; ``wall``: its DDS receive time on the system clock.
    ``naming``: the graph's ``-r`` rules; the recorder takes the names they resolve to and
    stores the contract path of each (:data:`TOPIC_NAMES_KEY`) for the loader."""
    if bag_stamps not in BAG_STAMPS:
        raise ExperimentError(f"bag_stamps {bag_stamps!r} must be one of {BAG_STAMPS}")
    command = [str(executable("record")), "-o", str(run_dir), "--params-file", str(params_file)]
    names = resolved_names(naming, RECORDED)
    command += [*names.values(), PARAMETER_EVENTS]
    if any(path != name for path, name in names.items()):
        command += ["--custom-data", f"{TOPIC_NAMES_KEY}={json.dumps(names, sort_keys=True)}"]
    if bag_stamps == "sim":
        command += ["--ros-args", "-p", "use_sim_time:=true"]
    return command


def stop_recorder(recorder: subprocess.Popen, timeout_s: float = 30.0) -> int:
    """SIGINT the recorder and wait: it closes the bag cleanly."""
    recorder.send_signal(signal.SIGINT)
    try:
        return recorder.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        recorder.kill()
        recorder.wait()
        raise ExperimentError(f"the recorder did not stop within {timeout_s} s") from None


def run_one(
    run: Run,
    sweep_dir: Path,
    params_file: Path,
    overrides: list[str],
    announce: str,
    composed: bool = False,
    bag_stamps: str = "sim",
    naming: Sequence[str] = (),
    reporters: Sequence[str] = (),
) -> dict:
    """Run one case with a recorder; return its summary (wall time, sim time).

    ``composed``: the four nodes in one ``container`` process (``bringup --composed``);
    ``bag_stamps``: the bag's log times (:func:`record_command`); ``naming``: a namespace
    and remapping rules for every node (``bringup.naming_args``); ``reporters``: probes
    whose matched report the start waits for (``--wait-ready``)."""
    run_dir = sweep_dir / run.name
    if run_dir.exists():
        raise ExperimentError(f"{run_dir} already exists; choose another --name")
    log_dir = sweep_dir / "logs" / run.name
    log_dir.mkdir(parents=True, exist_ok=True)
    all_overrides = [*overrides, *run.overrides()]
    by_key = {key.rpartition(".")[2]: value for key, value in map(parse_override, all_overrides)}
    values = values_from_params_file(params_file, by_key)
    run_params = log_dir / SIDECAR
    run_params.write_text(yaml.safe_dump({"software_version": __version__, **values}))
    override_file = log_dir / "overrides.yaml"
    override_file.write_text(yaml.safe_dump(overrides_yaml(all_overrides)))
    recorder_log = open(log_dir / "record.log", "w", encoding="utf-8")  # noqa: SIM115
    recorder = subprocess.Popen(
        record_command(run_dir, run_params, bag_stamps, naming),
        stdout=recorder_log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    started = time.monotonic()
    end_s = [0.0]

    shown = [float("-inf")]  # the first call always prints
    interactive = sys.stdout.isatty()

    def progress(sim_time_ns: int) -> None:
        wall = time.monotonic() - started
        end_s[0] = sim_time_ns * 1e-9
        if wall - shown[0] < (0.5 if interactive else 10.0):
            return
        shown[0] = wall
        line = f"{announce}  sim {end_s[0]:6.2f} s  real-time factor {end_s[0] / wall:4.2f}"
        print(f"\r{line}" if interactive else line, end="" if interactive else "\n", flush=True)

    shm_seen: set[str] = set()
    try:
        graph = run_graph(
            [params_file, override_file],
            log_dir,
            expected=extra_subscribers(RECORDED),
            progress=progress,
            watched=[Child("record", recorder, log_dir / "record.log", recorder_log)],
            shm_seen=shm_seen,
            composed=composed,
            naming=naming,
            reporters=reporters,
        )
    except BringupError as error:
        raise ExperimentError(f"run {run.name}: {error}") from error
    finally:
        code = stop_recorder(recorder)
        recorder_log.close()
        remove_unmapped(shm_seen)  # the recorder's, now that it has stopped
    print()
    if code != 0:
        raise ExperimentError(f"run {run.name}: the recorder exited with code {code}")
    wall = time.monotonic() - started
    return {
        "run": run.name,
        "wall_s": wall,
        "sim_s": end_s[0],
        "bag": str(run_dir),
        "graph_wall_s": graph.wall_s,
        "processes": graph.processes,
    }


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiment", description=__doc__.splitlines()[0])
    parser.add_argument("--zeta-mm", type=float, nargs="+", default=None, help="default: 0 2.5 5")
    parser.add_argument(
        "--modes", nargs="+", choices=MODES, default=None, help="default: direct transition"
    )
    parser.add_argument("--cycles", type=int, default=3)
    parser.add_argument("--name", default=None, help="sweep name (default: date and time)")
    parser.add_argument("--bags", type=Path, default=Path("bags"), help="where sweeps go")
    add_override_options(parser, " in every run (e.g. da_duration_s:=0.4)")
    parser.add_argument("--no-report", action="store_true", help="skip the report")
    add_pacing_option(parser)
    add_naming_options(parser)
    add_wait_ready_option(parser)
    parser.add_argument(
        "--composed",
        action="store_true",
        help="run each case's four nodes in one process (bringup --composed)",
    )
    parser.add_argument(
        "--bag-stamps",
        choices=BAG_STAMPS,
        default="sim",
        help="the bags' log times: sim = the /clock when the recorder takes a message "
        "(as ros2 bag record --use-sim-time; the bag lasts the simulated time), wall = its "
        "receive time on the system clock (default: sim; custom_data says which)",
    )
    parser.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a grid axis (repeatable; any parameter, e.g. da_duration_s=0.4,0.8,1.6; "
        "zeta_mm and mode too): run the cartesian product in-process (no graph, no bags) "
        "into bags/<sweep>/grid/ with grid.csv, grid.json and regime_map.png; rerun with "
        "--name of an existing sweep to skip its finished cases",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=None,
        help="with --grid: worker processes (default: every local core)",
    )
    parser.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="with --grid: submit the runs to this Dask distributed scheduler (e.g. "
        "tcp://127.0.0.1:8786) instead of the local process pool",
    )
    parser.add_argument(
        "--retry-failed",
        action="store_true",
        help="with --grid: run the cases a previous run recorded as failed again",
    )
    options = parser.parse_args(args)
    options.param += pacing_overrides(options.pacing)
    if options.cycles < 1:
        parser.error(f"--cycles must be >= 1, got {options.cycles}")
    if not options.grid:
        for flag, value in (
            ("--jobs", options.jobs),
            ("--dask", options.dask),
            ("--retry-failed", options.retry_failed or None),
        ):
            if value is not None:
                parser.error(f"{flag} needs --grid")
    if options.jobs is not None and options.dask is not None:
        parser.error("give --jobs or --dask, not both")
    if options.jobs is not None and options.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {options.jobs}")
    name = options.name or datetime.now(UTC).strftime("sweep_%Y%m%d_%H%M%S")
    sweep_dir = options.bags / name
    if options.grid:
        if options.namespace is not None or options.remap:
            parser.error("--namespace and --remap name the graph's topics; --grid runs no graph")
        return grid_main(options, sweep_dir)
    options.zeta_mm = [0.0, 2.5, 5.0] if options.zeta_mm is None else options.zeta_mm
    options.modes = list(MODES) if options.modes is None else options.modes
    try:
        params_file = options.params_file or default_params_file()
        if not params_file.is_file():
            raise ParameterError(f"parameter file {params_file} does not exist")
        overrides = [*options.param, f"cycles:={options.cycles}"]
        naming = naming_args(options.namespace, options.remap)
        runs = plan(options.zeta_mm, options.modes)
        for run in runs:  # every run's configuration, before anything starts
            preflight.check([params_file], [*overrides, *run.overrides()])
        domain = choose_domain_id()
        dds_profile.apply_default()  # the recorder and the nodes inherit it
        sweep_dir.mkdir(parents=True, exist_ok=True)
        print(f"experiment: {len(runs)} runs into {sweep_dir} (ROS_DOMAIN_ID={domain})")
        started = time.monotonic()
        summaries = []
        for i, run in enumerate(runs, start=1):
            announce = f"run {i}/{len(runs)} {run.name:<24}"
            summaries.append(
                run_one(
                    run,
                    sweep_dir,
                    params_file,
                    overrides,
                    announce,
                    options.composed,
                    options.bag_stamps,
                    naming,
                    options.wait_ready,
                )
            )
        total = time.monotonic() - started
    except (ParameterError, ExperimentError, DomainClaimError, BringupError) as error:
        print(f"\nexperiment: error: {error}", file=sys.stderr)
        return 1
    print(f"{'run':<26} {'sim s':>7} {'wall s':>7} {'RTF':>5}")
    for summary in summaries:
        rtf = summary["sim_s"] / summary["wall_s"]
        print(
            f"{summary['run']:<26} {summary['sim_s']:>7.2f} {summary['wall_s']:>7.1f} {rtf:>5.2f}"
        )
    print(f"sweep wall time {total:.1f} s; bags in {sweep_dir}")
    if options.no_report:
        return 0
    command = [str(executable("report")), str(sweep_dir)]
    if options.pacing == "wall":  # the controller skips steps by design (docs/hardware.md)
        command.append("--accept-truncated")
    report = subprocess.run(command, check=False)
    return report.returncode


def grid_axes(grids: list[str], zeta_mm: list[float] | None, modes: list[str] | None) -> list:
    """The ``--grid`` axes plus ζ and the mode from ``--zeta-mm`` / ``--modes`` (or defaults)."""
    axes = [grid.parse_axis(text) for text in grids]
    names = {axis.name for axis in axes}
    for name, flag, given, default in (
        ("zeta_mm", "--zeta-mm", zeta_mm, [0.0, 2.5, 5.0]),
        ("mode", "--modes", modes, list(MODES)),
    ):
        if name in names and given is not None:
            raise grid.GridError(
                f"give {name} either with {flag} or with --grid {name}=..., not both"
            )
        if name not in names:
            text = ",".join(
                repr(v) if isinstance(v, float) else str(v) for v in (given or default)
            )
            axes.append(grid.parse_axis(f"{name}={text}"))
    return axes


def grid_main(options: argparse.Namespace, sweep_dir: Path) -> int:
    """``--grid``: every case in-process (see :mod:`surface_following.run.grid`)."""
    try:
        params_file = options.params_file or default_params_file()
        if not params_file.is_file():
            raise ParameterError(f"parameter file {params_file} does not exist")
        axes = grid_axes(options.grid, options.zeta_mm, options.modes)
        return grid.run_command(
            params_file,
            [*options.param, f"cycles:={options.cycles}"],
            axes,
            sweep_dir,
            jobs=options.jobs,
            dask_address=options.dask,
            retry_failed=options.retry_failed,
        )
    except (ParameterError, grid.GridError) as error:
        print(f"experiment: error: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
