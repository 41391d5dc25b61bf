"""grid: the regime map — the in-process loop over a cartesian product of parameters.

``experiment --grid KEY=V1,V2,... [--grid ...]`` plans every combination of the axes (ζ and
the mode are always axes), each case being the params file plus the ``-p`` overrides with
the case's axis values on top. Each case runs through :func:`surface_following.run.inprocess.run`
(the graph's loop in one process, no ROS) and becomes one metrics row computed with the
report's own definitions (:func:`surface_following.analysis.metrics.signal_metrics` on the same
servo signals a bag gives). Cases run in a process pool (``--jobs``, default every local
core) or on a Dask distributed scheduler (``--dask ADDRESS``).

Every finished case is written at once to ``<sweep>/grid/case_<hash>.json`` (the hash is of
its full parameter values, which the file holds too); a rerun with the same ``--name``
skips the cases already there. A case that raises is a row with its exception text in
``error``: it never stops the grid, and the command exits 1 at the end. The grid's outputs
are ``grid.csv``, ``grid.json`` and ``regime_map.png`` in the same directory.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from matplotlib.figure import Figure

from surface_following import __version__, analysis
from surface_following.params import settings
from surface_following.params.parameters import ParameterError, ParameterSpec
from surface_following.run import inprocess
from surface_following.sim import description
from surface_following_core.trajectory import CdabcTrajectory
from surface_following_core.units import NS_PER_S

GRID_DIR = "grid"
CASE_PREFIX = "case_"
FIRST_AXES = ("zeta_mm", "mode")
MODES = ("direct", "transition")
STIFFNESS = "contact_stiffness_n_per_m"
MAP_COLUMNS = ("zeta_mm", "mode", STIFFNESS)  # in every row, axes or not (the map needs them)
HASH_CHARS = 16

# Metric columns of a row, after the axes; "contact losses" are the report's bounces.
METRIC_COLUMNS = (
    "impact_speed_mps",
    "contact_windows",
    "contact_losses",
    "contact_losses_by_cycle",
    "max_contact_losses_per_cycle",
    "l2_force_error_n_sqrt_s",
    "l2_force_error_true_n_sqrt_s",
    "peak_impact_force_n",
    "peak_impact_force_measured_n",
    "time_to_stable_contact_s",
    "steady_force_error_n",
    "max_penetration_m",
    "phases_reached",
    "note",
    "error",
)
# grid column <- analysis.signal_metrics key
FROM_REPORT = {
    "contact_windows": "contact_windows",
    "contact_losses": "bounces",
    "contact_losses_by_cycle": "bounces_by_cycle",
    "max_contact_losses_per_cycle": "max_bounces_per_cycle",
    "l2_force_error_n_sqrt_s": "l2_force_error_n_sqrt_s",
    "l2_force_error_true_n_sqrt_s": "l2_force_error_true_n_sqrt_s",
    "peak_impact_force_n": "peak_impact_force_n",
    "peak_impact_force_measured_n": "peak_impact_force_measured_n",
    "time_to_stable_contact_s": "time_to_stable_contact_s",
    "steady_force_error_n": "steady_force_error_n",
    "max_penetration_m": "max_penetration_m",
    "note": "note",
}


class GridError(ValueError):
    """A ``--grid`` axis or the grid's options are malformed; the message names them."""


# --------------------------------------------------------------------------- planning


def parameter_specs() -> dict[str, ParameterSpec]:
    """Every parameter of the tables in :mod:`surface_following.params.settings`, by name."""
    return {spec.name: spec for table in settings.ALL_TABLES for spec in table}


@dataclass(frozen=True)
class Axis:
    """One grid axis: a parameter and its values (checked with the parameter's spec)."""

    name: str
    values: tuple[Any, ...]


def split_values(text: str) -> list[str]:
    """``a,b,[c,d]`` -> ``["a", "b", "[c,d]"]``: commas outside brackets separate values."""
    parts, depth, current = [], 0, []
    for char in text:
        if char == "[":
            depth += 1
        elif char == "]":
            depth -= 1
        if char == "," and depth == 0:
            parts.append("".join(current).strip())
            current = []
        else:
            current.append(char)
    parts.append("".join(current).strip())
    return parts


def axis_value(spec: ParameterSpec, raw: str) -> Any:
    """One axis value from its text: YAML, ``2e4`` read as a number, checked by ``spec``."""
    value = yaml.safe_load(raw) if raw else None
    if spec.kind in (int, float) and isinstance(value, str):
        try:
            number = float(value)  # YAML 1.1 reads "2e4" as a string
        except ValueError:
            number = None
        if number is not None:
            value = int(number) if spec.kind is int and number.is_integer() else number
    return spec.check("--grid", value)


def parse_axis(text: str) -> Axis:
    """``KEY=V1,V2,...`` -> :class:`Axis`; unknown keys and bad values raise ParameterError."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key or not raw.strip():
        raise GridError(
            f"--grid {text!r} must be written KEY=V1,V2,... (e.g. da_duration_s=0.4,0.8)"
        )
    specs = parameter_specs()
    if key not in specs:
        raise ParameterError(f"--grid {text!r}: unknown parameter {key!r}")
    pieces = split_values(raw)
    if any(not piece for piece in pieces):
        raise GridError(f"--grid {text!r}: an empty value")
    values = tuple(axis_value(specs[key], piece) for piece in pieces)
    encoded = [json.dumps(v) for v in values]
    if len(set(encoded)) != len(encoded):
        raise GridError(f"--grid {text!r}: a value is listed twice")
    return Axis(key, values)


def ordered_axes(axes: Sequence[Axis]) -> list[Axis]:
    """ζ first, then the mode, then the other axes as given; each name once."""
    names = [axis.name for axis in axes]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise GridError(f"--grid names {repeated} more than once")
    first = [axis for name in FIRST_AXES for axis in axes if axis.name == name]
    return first + [axis for axis in axes if axis.name not in FIRST_AXES]


def canonical_json(value: Any) -> str:
    """The JSON text the hash is taken of: sorted keys, no spaces, no NaN."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def case_key(values: Mapping[str, Any]) -> str:
    """A stable hash of a case's full parameter values (hex, :data:`HASH_CHARS` long)."""
    return hashlib.sha256(canonical_json(dict(values)).encode()).hexdigest()[:HASH_CHARS]


@dataclass(frozen=True)
class Case:
    """One grid case: its hash, its axis values and every parameter value of the run."""

    key: str
    axes: dict[str, Any]
    values: dict[str, Any]

    def label(self) -> str:
        return " ".join(f"{name}={_short(value)}" for name, value in self.axes.items())

    def payload(self) -> dict[str, Any]:
        """What a worker gets (plain data: it pickles for any executor)."""
        return {"key": self.key, "axes": dict(self.axes), "values": dict(self.values)}


def _short(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def override_values(overrides: Iterable[str]) -> dict[str, Any]:
    """``key:=value`` texts (``node.key`` accepted, as ``-p``) -> ``{key: value}``."""
    from surface_following.params.overrides import parse_override

    return {key.rpartition(".")[2]: value for key, value in map(parse_override, overrides)}


def base_values(params_file: Path, overrides: Sequence[str]) -> dict[str, Any]:
    """Every parameter value shared by the grid's cases: the file plus the ``-p`` overrides."""
    return inprocess.values_from_params_file(params_file, override_values(overrides))


def plan(params_file: Path, overrides: Sequence[str], axes: Sequence[Axis]) -> list[Case]:
    """The cartesian product of ``axes`` (ζ outermost, the given order after the mode).

    Each case is the params file plus ``overrides`` plus its axis values, checked by
    :func:`surface_following.run.inprocess.values_from_params_file` like ``-p``.
    """
    ordered = ordered_axes(axes)
    base = override_values(overrides)
    cases = []
    for combination in itertools.product(*(axis.values for axis in ordered)):
        point = {axis.name: value for axis, value in zip(ordered, combination, strict=True)}
        values = inprocess.values_from_params_file(params_file, {**base, **point})
        cases.append(Case(case_key(values), point, values))
    return cases


# --------------------------------------------------------------------------- one case


def impact_speed_mps(values: Mapping[str, Any]) -> float:
    """The desired tip's normal speed where the approach DA crosses the true wall [m/s].

    ``CdabcTrajectory.wall_crossing(ζ, cycle 0)`` (every cycle crosses at the same speed);
    0 for ζ ≤ 0 (the wall is met at rest at A).
    """
    zeta_m = float(values["zeta_mm"]) * 1e-3
    if zeta_m <= 0.0:
        return 0.0
    trajectory = CdabcTrajectory(
        settings.trajectory_config(dict(values)), description.arm(), settings.nominal_wall(values)
    )
    return float(trajectory.wall_crossing(zeta_m, 0).normal_speed_mps)


def wall_normal(values: Mapping[str, Any]) -> np.ndarray:
    """``n = (cos α, sin α)`` of the nominal wall, as :attr:`bags.RunData.wall_normal`."""
    alpha = math.radians(float(values["wall_alpha_deg"]))
    return np.array([math.cos(alpha), math.sin(alpha)])


def servo_signals_from_log(
    log: inprocess.RunLog, values: Mapping[str, Any]
) -> analysis.ServoSignals:
    """The report's :class:`~surface_following.analysis.metrics.ServoSignals` of an in-process run.

    Built from the arrays the graph would have recorded on the same stamps, with the
    ground truth derived as :func:`surface_following.bags.load_run` derives it from a bag:
    ``f_n = -nᵀ F_xy`` of the contact force and of the filtered F/T force, contact as
    ``f_n > 0``, penetration as ``nᵀ(x_tip − (d − ζ/cos α, 0))``.
    """
    arrays = log.arrays()
    stamps = arrays["stamp_ns"].astype(np.int64)
    if stamps.size < 2:
        raise analysis.ReportError(f"an in-process run of {stamps.size} servo step(s), need 2")
    n = wall_normal(values)
    alpha = math.radians(float(values["wall_alpha_deg"]))
    true_d = float(values["wall_d_m"]) - float(values["zeta_mm"]) * 1e-3 / math.cos(alpha)
    true_force = -(arrays["contact_force_n"][:, :2] @ n)
    return analysis.ServoSignals(
        stamp_ns=stamps,
        t_s=stamps / NS_PER_S,
        phase=np.array(arrays["phase"], dtype=str),
        true_force_n=true_force,
        measured_force_n=-(arrays["ft_force_base_n"][:, :2] @ n),
        in_contact=true_force > 0.0,
        penetration_m=(arrays["tip_m"][:, :2] - np.array([true_d, 0.0])) @ n,
        impact_stamp_ns=arrays["impact_stamp_ns"].astype(np.int64),
    )


def phases_reached(phase: Iterable[str]) -> list[str]:
    """The phases of a run in the order they first appear."""
    return list(dict.fromkeys(str(p) for p in phase))


def log_metrics(log: inprocess.RunLog, values: Mapping[str, Any]) -> dict[str, Any]:
    """The metric columns of a finished in-process run (the report's definitions)."""
    signals = servo_signals_from_log(log, values)
    metrics = analysis.signal_metrics(signals, float(values["desired_force_n"]))
    row = {column: metrics.get(key) for column, key in FROM_REPORT.items()}
    row["phases_reached"] = phases_reached(signals.phase)
    return row


def empty_row(axes: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A row with the case's axes and map coordinates and every metric column None."""
    row: dict[str, Any] = {"case": case_key(values), **axes}
    for name in MAP_COLUMNS:
        row.setdefault(name, values.get(name))
    row.update({column: None for column in METRIC_COLUMNS})
    return row


def run_case(payload: Mapping[str, Any]) -> dict[str, Any]:
    """Run one case in this process: ``{key, axes, values, row, wall_s, traceback}``.

    Never raises for a failing run: the row's ``error`` holds ``Type: message`` and
    ``traceback`` the full text.
    """
    values = dict(payload["values"])
    row = empty_row(payload["axes"], values)
    started = time.perf_counter()
    trace = None
    try:
        row["impact_speed_mps"] = impact_speed_mps(values)
        row.update(log_metrics(inprocess.run(values), values))
    except Exception as error:  # noqa: BLE001 - any failure of a case is its row, by design
        row["error"] = f"{type(error).__name__}: {error}"
        trace = traceback.format_exc()
    return {
        "key": payload["key"],
        "axes": dict(payload["axes"]),
        "values": values,
        "row": row,
        "wall_s": time.perf_counter() - started,
        "traceback": trace,
        "software_version": __version__,
    }


def lost_case(case: Case, error: BaseException) -> dict[str, Any]:
    """The result of a case whose worker was lost (not saved: a rerun runs it again)."""
    row = empty_row(case.axes, case.values)
    row["error"] = f"{type(error).__name__}: the worker running this case was lost: {error}"
    return {
        "key": case.key,
        "axes": dict(case.axes),
        "values": dict(case.values),
        "row": row,
        "wall_s": None,
        "traceback": None,
        "software_version": __version__,
        "lost": True,
    }


# --------------------------------------------------------------------------- store


class CaseStore:
    """``<sweep>/grid/case_<hash>.json``: one file per finished case."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)

    def path(self, key: str) -> Path:
        return self.directory / f"{CASE_PREFIX}{key}.json"

    def load(self, case: Case) -> dict[str, Any] | None:
        """The stored result of ``case``, or None (absent, unreadable, other values)."""
        path = self.path(case.key)
        if not path.is_file():
            return None
        try:
            stored = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            return None
        if not isinstance(stored, dict) or "row" not in stored:
            return None
        if canonical_json(stored.get("values")) != canonical_json(case.values):
            return None
        return stored

    def save(self, result: Mapping[str, Any]) -> Path:
        """Write one result atomically (a temporary file renamed)."""
        self.directory.mkdir(parents=True, exist_ok=True)
        path = self.path(str(result["key"]))
        temporary = path.with_suffix(".json.tmp")
        temporary.write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
        temporary.replace(path)
        return path


# --------------------------------------------------------------------------- running


def local_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


Sink = Callable[[dict[str, Any]], None]


def run_pool(cases: Sequence[Case], jobs: int, sink: Sink) -> None:
    """Run ``cases`` in ``jobs`` forkserver worker processes; ``sink`` gets each result."""
    if not cases:
        return
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["surface_following.run.grid"])
    workers = max(1, min(jobs, len(cases)))
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(run_case, case.payload()): case for case in cases}
        try:
            for future in as_completed(futures):
                try:
                    result = future.result()
                except BrokenProcessPool as error:
                    result = lost_case(futures[future], error)
                sink(result)
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def run_dask(cases: Sequence[Case], address: str, sink: Sink) -> None:
    """Submit ``cases`` to the Dask distributed scheduler at ``address``.

    Its workers must import this package (same environment); give them one thread each
    (``--nthreads 1``): one pybullet client per run.
    """
    if not cases:
        return
    from distributed import Client
    from distributed import as_completed as dask_completed

    with Client(address, timeout="30s") as client:
        stamp = time.time_ns()
        futures = {
            client.submit(
                run_case, case.payload(), key=f"surface-following-grid-{case.key}-{stamp}"
            ): case
            for case in cases
        }
        for future in dask_completed(list(futures)):
            try:
                result = future.result()
            except Exception as error:  # noqa: BLE001 - a lost worker is recorded, never fatal
                result = lost_case(futures[future], error)
            sink(result)


@dataclass
class GridResult:
    """What :func:`run_grid` did: every case's result in plan order, and the counts."""

    results: list[dict[str, Any]]
    skipped: int
    skipped_failed: int
    ran: int
    wall_s: float
    files: list[Path] = field(default_factory=list)

    @property
    def rows(self) -> list[dict[str, Any]]:
        return [result["row"] for result in self.results]

    @property
    def failed(self) -> int:
        return sum(1 for row in self.rows if row.get("error"))


def run_grid(
    cases: Sequence[Case],
    store: CaseStore,
    *,
    jobs: int | None = None,
    dask_address: str | None = None,
    retry_failed: bool = False,
    say: Callable[[str], None] = print,
) -> GridResult:
    """Run every case not already in ``store``; save and announce each as it finishes."""
    started = time.perf_counter()
    done: dict[str, dict[str, Any]] = {}
    pending: list[Case] = []
    skipped_failed = 0
    for case in cases:
        stored = store.load(case)
        if stored is not None and not (retry_failed and stored["row"].get("error")):
            done[case.key] = stored
            skipped_failed += bool(stored["row"].get("error"))
        else:
            pending.append(case)
    skipped = len(done)
    if skipped:
        failed_note = f", {skipped_failed} of them failed" if skipped_failed else ""
        retry_note = " (--retry-failed runs those again)" if skipped_failed else ""
        say(f"grid: skipping {skipped} finished case(s){failed_note}{retry_note}")
    workers = jobs if jobs is not None else local_cores()
    where = f"Dask scheduler {dask_address}" if dask_address else f"{workers} process(es)"
    say(f"grid: {len(pending)} case(s) to run on {where}")
    count = [0]
    by_key = {case.key: case for case in pending}

    def sink(result: dict[str, Any]) -> None:
        if not result.get("lost"):
            store.save(result)
        done[result["key"]] = result
        count[0] += 1
        elapsed = time.perf_counter() - started
        eta = elapsed / count[0] * (len(pending) - count[0])
        row = result["row"]
        case = by_key[result["key"]]
        if row.get("error"):
            outcome = f"FAILED {row['error'].splitlines()[0][:120]}"
        else:
            outcome = (
                f"losses {row['contact_losses']}, L2 {_fmt(row['l2_force_error_n_sqrt_s'])} N·s½"
            )
        wall = result.get("wall_s")
        took = f"{wall:.1f} s" if isinstance(wall, float) else "lost"
        say(
            f"grid [{count[0]}/{len(pending)}] {case.label()}: {outcome} ({took})  ETA {eta:.0f} s"
        )

    if dask_address:
        run_dask(pending, dask_address, sink)
    else:
        run_pool(pending, workers, sink)
    return GridResult(
        results=[done[case.key] for case in cases],
        skipped=skipped,
        skipped_failed=skipped_failed,
        ran=len(pending),
        wall_s=time.perf_counter() - started,
    )


def _fmt(value: Any) -> str:
    return "—" if value is None else f"{float(value):.3f}"


# --------------------------------------------------------------------------- outputs


def columns(axis_names: Sequence[str]) -> list[str]:
    """grid.csv's columns: the case hash, the axes, ζ/mode/stiffness if not axes, the metrics."""
    names = ["case", *axis_names]
    names += [name for name in MAP_COLUMNS if name not in names]
    return names + list(METRIC_COLUMNS)


def write_csv(rows: Sequence[Mapping[str, Any]], axis_names: Sequence[str], path: Path) -> Path:
    """One row per case; lists as ``a;b;c``, None empty (as the report's metrics.csv)."""
    names = columns(axis_names)
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        for row in rows:
            writer.writerow([analysis.csv_value(row.get(name)) for name in names])
    return path


def write_json(
    rows: Sequence[Mapping[str, Any]], axes: Sequence[Axis], meta: Mapping[str, Any], path: Path
) -> Path:
    """The rows with the axes, the shared configuration and the metric settings."""
    document = {
        **meta,
        "axes": {axis.name: list(axis.values) for axis in axes},
        "columns": columns([axis.name for axis in axes]),
        "metric_settings": {
            "impact_window_s": analysis.IMPACT_WINDOW_S,
            "hold_s": analysis.HOLD_S,
            "steady_fraction": analysis.STEADY_FRACTION,
            "min_loss_s": analysis.MIN_LOSS_S,
            "l2_window": analysis.L2_WINDOW,
            "contact_losses": "the report's bounces: true contact losses after each cycle's "
            "first impact until the trajectory leaves the wall at B",
        },
        "cases": len(rows),
        "failed": sum(1 for row in rows if row.get("error")),
        "rows": list(rows),
    }
    path.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")
    return path


def _point(row: Mapping[str, Any], axis_names: Sequence[str]) -> str:
    """The case's axes except the mode: direct and transition of one point share it."""
    return canonical_json({name: row[name] for name in axis_names if name != "mode"})


def figure_regime_map(
    rows: Sequence[Mapping[str, Any]],
    axis_names: Sequence[str],
    operating_point: Mapping[str, Any],
    path: Path,
) -> Path:
    """Contact losses (direct, transition) and the L2 ratio over impact speed × stiffness.

    One column per ζ; x = impact speed [m/s], y = contact stiffness [N/m] (log); a cell's
    colour and number are its value (the largest, where other axes put several cases on
    one cell); x marks a failed case; a black frame is ``operating_point`` (params file +
    -p) at that ζ.
    """
    zetas = sorted({float(row["zeta_mm"]) for row in rows})
    figure = Figure(figsize=(4.2 * max(1, len(zetas)) + 1.5, 11.0), layout="constrained")
    axes = figure.subplots(3, max(1, len(zetas)), squeeze=False)
    ok = [row for row in rows if not row.get("error")]
    losses = [row["contact_losses"] for row in ok if row["contact_losses"] is not None]
    top = max([1, *losses])
    by_point: dict[str, dict[str, Mapping[str, Any]]] = {}
    for row in ok:
        by_point.setdefault(_point(row, axis_names), {})[row["mode"]] = row
    ratios = []
    for pair in by_point.values():
        direct, transition = pair.get("direct"), pair.get("transition")
        if direct is None or transition is None:
            continue
        l2_d, l2_t = direct["l2_force_error_n_sqrt_s"], transition["l2_force_error_n_sqrt_s"]
        if l2_d is None or l2_t is None or l2_t <= 0.0:
            continue
        ratios.append((direct, l2_d / l2_t))
    from matplotlib.colors import Normalize, TwoSlopeNorm

    span = max([abs(math.log(r)) for _, r in ratios] + [math.log(1.5)])
    ratio_norm = TwoSlopeNorm(vcenter=1.0, vmin=math.exp(-span), vmax=math.exp(span))
    loss_norm = Normalize(vmin=0.0, vmax=float(top))
    row_titles = (
        "direct: contact losses after the first impact",
        "transition: contact losses after the first impact",
        "L2 force error ratio direct / transition (< 1: direct lower)",
    )
    for column, zeta in enumerate(zetas):
        operating = (_operating_speed(operating_point, zeta), operating_point.get(STIFFNESS))
        at_zeta = [r for r in rows if math.isclose(float(r["zeta_mm"]), zeta)]
        panels: list[tuple[list[tuple[float, float, float]], Any, str, str]] = []
        for mode in MODES:
            cells = [
                (r["impact_speed_mps"], r[STIFFNESS], float(r["contact_losses"]))
                for r in at_zeta
                if r["mode"] == mode and not r.get("error") and r["contact_losses"] is not None
            ]
            panels.append((cells, loss_norm, "magma_r", "{:.0f}"))
        cells = [
            (r["impact_speed_mps"], r[STIFFNESS], ratio)
            for r, ratio in ratios
            if math.isclose(float(r["zeta_mm"]), zeta)
        ]
        panels.append((cells, ratio_norm, "coolwarm", "{:.2f}"))
        for panel, (cells, norm, cmap, text) in enumerate(panels):
            ax = axes[panel, column]
            failed = [
                r for r in at_zeta if r.get("error") and (panel == 2 or r["mode"] == MODES[panel])
            ]
            _cells(ax, cells, norm, cmap, text)
            xs = [float(x) for x, _, _ in cells]
            ys = [float(y) for _, y, _ in cells]
            if failed:
                failed_x = [float(r["impact_speed_mps"] or 0.0) for r in failed]
                failed_y = [float(r[STIFFNESS]) for r in failed]
                ax.scatter(failed_x, failed_y, marker="x", color="red", s=80, zorder=4)
                xs, ys = xs + failed_x, ys + failed_y
            if operating[0] is not None and operating[1] is not None:
                ax.scatter(
                    [operating[0]],
                    [operating[1]],
                    marker="s",
                    s=700,
                    facecolor="none",
                    edgecolor="black",
                    linewidth=2.0,
                    zorder=5,
                )
                xs, ys = [*xs, float(operating[0])], [*ys, float(operating[1])]
            if not cells and not failed:
                ax.text(0.5, 0.5, "no case", ha="center", va="center", transform=ax.transAxes)
            if xs:
                lo, hi = min(xs), max(xs)
                pad = 0.12 * (hi - lo) if hi > lo else 0.05
                ax.set_xlim(lo - pad, hi + pad)
                ax.set_ylim(min(ys) / 2.0, max(ys) * 2.0)
            ax.set_yscale("log")
            ax.set_xlabel("impact speed [m/s]")
            ax.set_ylabel("contact stiffness [N/m]")
            note = " (no impact speed: every da_duration_s at 0)" if zeta <= 0.0 else ""
            ax.set_title(f"ζ = {zeta:g} mm{note}\n{row_titles[panel]}", fontsize=9)
    from matplotlib.cm import ScalarMappable

    for panel, (norm, cmap) in enumerate(
        ((loss_norm, "magma_r"), (loss_norm, "magma_r"), (ratio_norm, "coolwarm"))
    ):
        figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=list(axes[panel, :]), shrink=0.8)
    cycles = operating_point.get("cycles")
    each = f", {cycles} cycle(s) per case" if cycles is not None else ""
    figure.suptitle(
        f"Regime map{each}: black frame = the operating point (params file, -p); "
        "red x = a failed case;\nwhere other axes put several cases on a cell, the largest "
        "value is shown",
        fontsize=10,
    )
    figure.savefig(path, dpi=100)
    return path


def _cells(ax, cells, norm, cmap: str, text: str) -> None:
    """Coloured squares with their value written on them; the largest value per cell."""
    worst: dict[tuple[float, float], float] = {}
    for x, y, value in cells:
        key = (float(x), float(y))
        worst[key] = max(value, worst.get(key, -math.inf))
    if not worst:
        return
    xs, ys = zip(*worst, strict=True)
    ax.scatter(xs, ys, c=list(worst.values()), cmap=cmap, norm=norm, marker="s", s=420, zorder=3)
    for (x, y), value in worst.items():
        shade = norm(value)
        dark = shade > 0.6 if cmap == "magma_r" else abs(shade - 0.5) > 0.35
        ax.annotate(
            text.format(value),
            (x, y),
            ha="center",
            va="center",
            fontsize=7,
            color="white" if dark else "black",
            zorder=4,
        )


def _operating_speed(values: Mapping[str, Any], zeta_mm: float) -> float | None:
    """The operating point's impact speed at ``zeta_mm`` (None if it has none)."""
    try:
        return impact_speed_mps({**values, "zeta_mm": zeta_mm})
    except (ValueError, ArithmeticError):
        return None


# --------------------------------------------------------------------------- command


def claims_by_cell(
    rows: Sequence[Mapping[str, Any]], axis_names: Sequence[str]
) -> list[dict[str, Any]]:
    """The paper's three claims (``analysis.check_claims``) in every cell of the map.

    A cell is one combination of the axes other than ζ and mode; its rows (every ζ and both
    modes) are checked exactly as the report checks a sweep. Failed cases are left out (a
    claim that needs them is then "not applicable").
    """
    others = [name for name in axis_names if name not in FIRST_AXES]
    cells: dict[str, list[Mapping[str, Any]]] = {}
    points: dict[str, dict[str, Any]] = {}
    for row in rows:
        key = canonical_json({name: row.get(name) for name in others})
        points.setdefault(key, {name: row.get(name) for name in others})
        if not row.get("error"):
            # the report's names for the grid's columns (FROM_REPORT), and a run label
            named = {key_: row.get(column) for column, key_ in FROM_REPORT.items()}
            named.update(
                run=f"{row.get('mode')} ζ={row.get('zeta_mm')}",
                zeta_mm=row.get("zeta_mm"),
                mode=row.get("mode"),
            )
            cells.setdefault(key, []).append(named)
    table = []
    for key, point in points.items():
        claims = analysis.check_claims(cells.get(key, []))
        entry: dict[str, Any] = dict(point)
        for claim in claims:
            entry[f"claim_{claim.key}"] = claim.verdict
            entry[f"claim_{claim.key}_details"] = " | ".join(claim.details)
        table.append(entry)
    return table


def write_claims(
    table: Sequence[Mapping[str, Any]], axis_names: Sequence[str], path: Path
) -> Path:
    """claims.csv: one row per cell, the verdict of claims a, b, c and their numbers."""
    others = [name for name in axis_names if name not in FIRST_AXES]
    names = [*others, "claim_a", "claim_b", "claim_c"]
    names += ["claim_a_details", "claim_b_details", "claim_c_details"]
    with path.open("w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(names)
        for entry in table:
            writer.writerow([analysis.csv_value(entry.get(name)) for name in names])
    return path


def claims_summary(table: Sequence[Mapping[str, Any]]) -> str:
    """``claim a: yes in 3 of 12 cells, no in 9`` for each claim."""
    lines = []
    for key in ("a", "b", "c"):
        verdicts = [entry[f"claim_{key}"] for entry in table]
        counts = ", ".join(
            f"{verdict} in {verdicts.count(verdict)}"
            for verdict in ("yes", "no", "not applicable")
            if verdict in verdicts
        )
        lines.append(f"claim {key}: {counts} of {len(verdicts)} cell(s)")
    return "; ".join(lines)


def write_outputs(
    result: GridResult,
    axes: Sequence[Axis],
    operating_point: Mapping[str, Any],
    meta: Mapping[str, Any],
    directory: Path,
) -> list[Path]:
    """grid.csv, grid.json and regime_map.png of the plan's rows."""
    names = [axis.name for axis in axes]
    rows = result.rows
    files = [
        write_csv(rows, names, directory / "grid.csv"),
        write_json(rows, axes, meta, directory / "grid.json"),
        figure_regime_map(rows, names, operating_point, directory / "regime_map.png"),
        write_claims(claims_by_cell(rows, names), names, directory / "claims.csv"),
    ]
    result.files = files
    return files


def run_command(
    params_file: Path,
    overrides: Sequence[str],
    axes: Sequence[Axis],
    sweep_dir: Path,
    *,
    jobs: int | None = None,
    dask_address: str | None = None,
    retry_failed: bool = False,
    say: Callable[[str], None] = print,
) -> int:
    """``experiment --grid``: plan, run, write the outputs; 1 if any case failed, else 0."""
    if jobs is not None and jobs < 1:
        raise GridError(f"--jobs must be >= 1, got {jobs}")
    ordered = ordered_axes(axes)
    cases = plan(params_file, overrides, ordered)
    operating_point = base_values(params_file, overrides)
    directory = sweep_dir / GRID_DIR
    directory.mkdir(parents=True, exist_ok=True)
    shape = " × ".join(f"{axis.name} ({len(axis.values)})" for axis in ordered)
    say(f"grid: {len(cases)} cases = {shape} into {directory}")
    result = run_grid(
        cases,
        CaseStore(directory),
        jobs=jobs,
        dask_address=dask_address,
        retry_failed=retry_failed,
        say=say,
    )
    meta = {
        "software_version": __version__,
        "params_file": str(params_file),
        "overrides": list(overrides),
        "operating_point": {
            key: operating_point[key] for key in ("zeta_mm", "mode", "da_duration_s", STIFFNESS)
        },
        "executor": f"dask {dask_address}" if dask_address else "process pool",
    }
    files = write_outputs(result, ordered, operating_point, meta, directory)
    say(
        f"grid: {len(cases)} cases ({result.skipped} skipped, {result.ran} run, "
        f"{result.failed} failed) in {result.wall_s:.1f} s; "
        + ", ".join(str(path) for path in files)
    )
    cells = claims_by_cell(result.rows, [axis.name for axis in ordered])
    say(f"grid: the paper's claims across the map: {claims_summary(cells)}")
    if result.failed:
        say(f"grid: {result.failed} case(s) failed: see the error column of {files[0]}")
        return 1
    return 0


__all__ = [
    "Axis",
    "Case",
    "CaseStore",
    "GridError",
    "GridResult",
    "case_key",
    "figure_regime_map",
    "impact_speed_mps",
    "log_metrics",
    "parse_axis",
    "plan",
    "run_case",
    "run_command",
    "run_grid",
    "servo_signals_from_log",
]
