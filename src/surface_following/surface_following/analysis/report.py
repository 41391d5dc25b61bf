"""report: figures, metrics and the paper's claims of one run or a sweep, from the bags alone.

``report BAG_OR_SWEEP_DIR [--out DIR] [--accept-truncated]`` loads every run's bag with
:func:`surface_following.bags.load_run` (a sweep's runs are its subdirectories holding a
``metadata.yaml``), computes the metrics with ``surface_following_core.metrics`` and writes
into ``<dir>/report/`` (default): Figs. 4–7 of the paper, a phase timeline, ``V(t)`` through
each transition, raw vs filtered F/T around the first impact, ``metrics.csv``,
``metrics.json`` and ``report.md`` with the paper's claims checked on the numbers.
Nothing is taken from memory of a run: the bags are the only input.

A truncated bag (no ``metadata.yaml``, an MCAP file without footer, a bag rebuilt by
``bag repair``) or an incomplete run is refused unless ``--accept-truncated``. Any bag or
run that cannot be loaded gives one ``report: error:`` line naming it and exit code 1.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from surface_following.bags import (
    BagError,
    RunData,
    TruncatedBagError,
    load_run,
)
from surface_following_core import metrics as core
from surface_following_core.control import lyapunov
from surface_following_core.errors import SurfaceFollowingError
from surface_following_core.units import NS_PER_S

# Metric settings (stated in report.md).
IMPACT_WINDOW_S = 0.1  # peak impact force: largest f_n this long after each impact onset
HOLD_S = 0.1  # stable contact: contact then held without a break this long
STEADY_FRACTION = 0.5  # steady force error: the final half of each window
MIN_LOSS_S = 0.0  # every contact loss counts as a bounce, however short

# The paper's claims (Section 4.2).
CLAIM_ZETAS_MM = (2.5, 5.0)
MAX_REBOUNDS_TRANSITION = 1
MIN_LOSSES_DIRECT = 3
DIRECT_LOSSES_ZETA_MM = 5.0
MIN_L2_REDUCTION = 0.30
ZERO_ZETA_TOLERANCE = 0.20

L2_WINDOW = (
    "every cycle from its first impact (the stamp at which the supervisor leaves FREE) "
    "until the trajectory leaves the wall at B (the stamp at which it returns to FREE); "
    "the L2 norm is taken over the union of these windows"
)

# The paper's three cases of Figs. 4–6: (title, zeta [mm], mode).
PAPER_CASES = (
    ("Smooth landing, ζ = 0 (transition control)", 0.0, "transition"),
    ("Direct switch, ζ = 5 mm", 5.0, "direct"),
    ("Transition control, ζ = 5 mm", 5.0, "transition"),
)
PHASE_COLOURS = {
    "FREE": "#dddddd",
    "TRANSITION": "#f5a623",
    "CONSTRAINED": "#4a90d9",
    "SAFE_STOP": "#d0021b",
}

# Columns of metrics.csv, in order (metrics.json has these and the per-cycle lists).
SCALAR_METRICS = (
    "l2_force_error_n_sqrt_s",
    "l2_force_error_true_n_sqrt_s",
    "bounces",
    "max_bounces_per_cycle",
    "peak_impact_force_n",
    "peak_impact_force_measured_n",
    "time_to_stable_contact_s",
    "steady_force_error_n",
    "steady_force_error_true_n",
    "max_penetration_m",
)
CYCLE_METRICS = (
    "windows_s",
    "impact_times_s",
    "l2_force_error_by_cycle_n_sqrt_s",
    "bounces_by_cycle",
    "peak_impact_force_by_cycle_n",
    "time_to_stable_contact_by_cycle_s",
)
RUN_FIELDS = (
    "run",
    "bag",
    "zeta_mm",
    "mode",
    "cycles",
    "desired_force_n",
    "duration_s",
    "truncated",
    "contact_windows",
)


class ReportError(RuntimeError):
    """The report cannot be made (no runs, unwritable output, ...)."""


# --------------------------------------------------------------------------- runs


def find_runs(root: Path) -> list[Path]:
    """The bag directories of a run or a sweep directory, sorted.

    ``root`` itself if it is a bag (holds ``metadata.yaml`` or an ``.mcap`` file), else
    every directory below it that is one (bags are not searched further; ``report/``
    directories are skipped).
    """
    if not root.exists():
        raise ReportError(f"{root}: no such file or directory")
    if not root.is_dir():
        raise ReportError(f"{root}: not a directory (give a bag directory or a sweep directory)")

    def is_bag(path: Path) -> bool:
        return (path / "metadata.yaml").is_file() or any(path.glob("*.mcap"))

    if is_bag(root):
        return [root]
    found: list[Path] = []
    pending = [root]
    while pending:
        directory = pending.pop()
        for child in sorted(p for p in directory.iterdir() if p.is_dir()):
            if child.name == "report":
                continue
            if is_bag(child):
                found.append(child)
            else:
                pending.append(child)
    if not found:
        raise ReportError(f"{root}: no rosbag2 bag (a directory with metadata.yaml) below it")
    return sorted(found)


def run_id(root: Path, bag_dir: Path) -> str:
    """The run's name in the report: its path below the sweep directory (or the bag name)."""
    if bag_dir == root:
        return bag_dir.name
    return bag_dir.relative_to(root).as_posix()


def run_label(run: RunData) -> str:
    return f"ζ = {run.zeta_mm:g} mm, {run.mode}"


# --------------------------------------------------------------------------- signals


@dataclass(frozen=True)
class ServoSignals:
    """A run's signals on the servo steps common to status, ground truth and F/T.

    Attributes:
        stamp_ns: (N,) int64; ``t_s`` the same in seconds.
        phase: (N,) str, the supervisor's phase after each step.
        true_force_n / measured_force_n: ground-truth and filtered-F/T ``f_n`` [N].
        in_contact: ground truth, ``true_force_n > 0``.
        penetration_m: the true tip's signed distance from the true wall [m].
        impact_stamp_ns: the supervisor's latest impact onset (-1 = none) [ns].
    """

    stamp_ns: np.ndarray
    t_s: np.ndarray
    phase: np.ndarray
    true_force_n: np.ndarray
    measured_force_n: np.ndarray
    in_contact: np.ndarray
    penetration_m: np.ndarray
    impact_stamp_ns: np.ndarray


def _pick(stamps: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Indices of ``wanted`` (a sorted subset of the sorted unique ``stamps``)."""
    return np.searchsorted(stamps, wanted)


def servo_signals(run: RunData) -> ServoSignals:
    """Align the status, the ground truth and the filtered F/T on their common stamps."""
    stamps = run.status.stamp_ns
    for other in (run.true_contact.stamp_ns, run.true_tip.stamp_ns, run.ft_wrench.stamp_ns):
        stamps = np.intersect1d(stamps, other, assume_unique=True)
    if stamps.size < 2:
        raise ReportError(
            f"{run.bag_dir}: fewer than 2 servo steps common to the status, ground truth and "
            "F/T topics"
        )
    status = _pick(run.status.stamp_ns, stamps)
    contact = _pick(run.true_contact.stamp_ns, stamps)
    return ServoSignals(
        stamp_ns=stamps,
        t_s=stamps / NS_PER_S,
        phase=run.status.phase[status],
        true_force_n=run.true_normal_force_n[contact],
        measured_force_n=run.measured_normal_force_n[_pick(run.ft_wrench.stamp_ns, stamps)],
        in_contact=run.in_contact[contact],
        penetration_m=run.penetration_m[_pick(run.true_tip.stamp_ns, stamps)],
        impact_stamp_ns=run.status.impact_stamp_ns[status],
    )


def impact_times_s(signals: ServoSignals, windows: np.ndarray) -> np.ndarray:
    """Each window's impact onset [s]: the supervisor's impact stamp if it reported one for
    this cycle (after the previous window, not after this one), else the window start."""
    times = []
    previous_end_ns = -1
    for start, end in windows:
        end_ns = round(end * NS_PER_S)
        inside = (signals.t_s >= start) & (signals.t_s <= end)
        stamps = signals.impact_stamp_ns[inside]
        stamps = stamps[
            (stamps > previous_end_ns) & (stamps <= end_ns) & (stamps >= signals.stamp_ns[0])
        ]
        times.append(float(stamps.min()) / NS_PER_S if stamps.size else float(start))
        previous_end_ns = end_ns
    return np.array(times)


def run_metrics(run: RunData, name: str | None = None) -> dict[str, Any]:
    """One row of the metrics table (JSON-ready: floats, ints, lists, None)."""
    signals = servo_signals(run)
    t = signals.t_s
    row: dict[str, Any] = {
        "run": name or run.name,
        "bag": str(run.bag_dir),
        "zeta_mm": run.zeta_mm,
        "mode": run.mode,
        "cycles": run.cycles,
        "desired_force_n": run.desired_force_n,
        "duration_s": float(t[-1] - t[0]),
        "truncated": run.truncated,
    }
    row.update(signal_metrics(signals, run.desired_force_n))
    return row


def signal_metrics(signals: ServoSignals, desired_force_n: float) -> dict[str, Any]:
    """The metric columns of a row from a run's servo signals (a bag's or an in-process run's).

    Returns ``contact_windows`` and every key of :data:`SCALAR_METRICS` and
    :data:`CYCLE_METRICS` (all None, with a ``note``, if the supervisor never left FREE).
    ``desired_force_n`` is ``f_nd`` [N].
    """
    t = signals.t_s
    windows = core.windows_from_phases(t, signals.phase.tolist())
    row: dict[str, Any] = {"contact_windows": int(windows.shape[0])}
    if windows.shape[0] == 0:
        row.update({key: None for key in SCALAR_METRICS + CYCLE_METRICS})
        row["note"] = "no contact window: the supervisor never left FREE"
        return row
    impacts = impact_times_s(signals, windows)
    options = dict(
        impact_times_s=impacts,
        impact_window_s=IMPACT_WINDOW_S,
        hold_s=HOLD_S,
        steady_fraction=STEADY_FRACTION,
        min_loss_s=MIN_LOSS_S,
    )
    f_nd = desired_force_n
    measured = core.compute_run_metrics(
        t,
        signals.measured_force_n,
        f_nd,
        signals.in_contact,
        signals.penetration_m,
        windows,
        **options,
    )
    true = core.compute_run_metrics(
        t,
        signals.true_force_n,
        f_nd,
        signals.in_contact,
        signals.penetration_m,
        windows,
        **options,
    )
    stable = true.time_to_stable_contact_by_window_s
    row.update(
        {
            "l2_force_error_n_sqrt_s": measured.l2_force_error_n_sqrt_s,
            "l2_force_error_true_n_sqrt_s": true.l2_force_error_n_sqrt_s,
            "bounces": true.bounce_count,
            "max_bounces_per_cycle": max(true.bounces_by_window),
            "peak_impact_force_n": true.peak_impact_force_n,
            "peak_impact_force_measured_n": measured.peak_impact_force_n,
            "time_to_stable_contact_s": None if None in stable else max(stable),
            "steady_force_error_n": measured.steady_force_error_n,
            "steady_force_error_true_n": true.steady_force_error_n,
            "max_penetration_m": true.max_penetration_m,
            "windows_s": [list(w) for w in true.windows_s],
            "impact_times_s": impacts.tolist(),
            "l2_force_error_by_cycle_n_sqrt_s": list(measured.l2_force_error_by_window_n_sqrt_s),
            "bounces_by_cycle": list(true.bounces_by_window),
            "peak_impact_force_by_cycle_n": list(true.peak_impact_force_by_window_n),
            "time_to_stable_contact_by_cycle_s": list(stable),
        }
    )
    return row


# --------------------------------------------------------------------------- claims


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims checked on the runs: verdict yes / no / not applicable."""

    key: str
    statement: str
    verdict: str
    details: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            "claim": self.key,
            "statement": self.statement,
            "reproduced": self.verdict,
            "details": list(self.details),
        }


@dataclass
class _Check:
    details: list[str] = field(default_factory=list)
    results: list[bool] = field(default_factory=list)
    missing: bool = False

    def verdict(self) -> str:
        if not all(self.results):
            return "no"
        return "not applicable" if self.missing or not self.results else "yes"


def _same_zeta(a: float, b: float) -> bool:
    return abs(a - b) < 1e-6


def _find(
    rows: Sequence[dict], zeta_mm: float, mode: str, check: _Check, need: str
) -> dict | None:
    matches = [r for r in rows if _same_zeta(r["zeta_mm"], zeta_mm) and r["mode"] == mode]
    what = f"ζ = {zeta_mm:g} mm, {mode}"
    if not matches:
        check.details.append(f"{what}: no run")
    elif len(matches) > 1:
        names = ", ".join(r["run"] for r in matches)
        check.details.append(f"{what}: {len(matches)} runs ({names}), ambiguous")
    elif matches[0].get(need) is None:
        check.details.append(f"{what} ({matches[0]['run']}): no contact window, not evaluable")
    else:
        return matches[0]
    check.missing = True
    return None


def check_claims(rows: Sequence[dict], single_run: bool = False) -> list[Claim]:
    """The paper's three claims on the metric rows (never adjusted: the numbers decide)."""
    statements = {
        "a": (
            "With transition control the robot settles after the first bounce (at most "
            f"{MAX_REBOUNDS_TRANSITION} rebound per cycle) at ζ = 2.5 and 5 mm; the direct "
            f"switch bounces repeatedly (at least {MIN_LOSSES_DIRECT} contact losses in every "
            f"cycle) at ζ = {DIRECT_LOSSES_ZETA_MM:g} mm."
        ),
        "b": (
            "At ζ = 2.5 and 5 mm the transition L2 force error is at least "
            f"{MIN_L2_REDUCTION:.0%} below the direct one."
        ),
        "c": (
            "At ζ = 0 the two modes' L2 force errors are within "
            f"±{ZERO_ZETA_TOLERANCE:.0%} of each other (|L2_transition / L2_direct − 1|)."
        ),
    }
    if single_run:
        return [
            Claim(key, text, "not applicable", ("the report covers a single run",))
            for key, text in statements.items()
        ]
    a, b, c = _Check(), _Check(), _Check()
    for zeta in CLAIM_ZETAS_MM:
        row = _find(rows, zeta, "transition", a, "bounces_by_cycle")
        if row is not None:
            worst = row["max_bounces_per_cycle"]
            ok = worst <= MAX_REBOUNDS_TRANSITION
            a.results.append(ok)
            a.details.append(
                f"ζ = {zeta:g} mm, transition ({row['run']}): rebounds per cycle "
                f"{row['bounces_by_cycle']}, worst {worst} "
                f"{'≤' if ok else '>'} {MAX_REBOUNDS_TRANSITION}: {'yes' if ok else 'no'}"
            )
    row = _find(rows, DIRECT_LOSSES_ZETA_MM, "direct", a, "bounces_by_cycle")
    if row is not None:
        fewest = min(row["bounces_by_cycle"])
        ok = fewest >= MIN_LOSSES_DIRECT
        a.results.append(ok)
        a.details.append(
            f"ζ = {DIRECT_LOSSES_ZETA_MM:g} mm, direct ({row['run']}): contact losses per cycle "
            f"{row['bounces_by_cycle']}, fewest {fewest} {'≥' if ok else '<'} "
            f"{MIN_LOSSES_DIRECT}: {'yes' if ok else 'no'}"
        )
    key = "l2_force_error_n_sqrt_s"
    for zeta in CLAIM_ZETAS_MM:
        direct = _find(rows, zeta, "direct", b, key)
        transition = _find(rows, zeta, "transition", b, key)
        if direct is None or transition is None:
            continue
        if direct[key] <= 0.0:
            b.missing = True
            b.details.append(f"ζ = {zeta:g} mm: direct L2 is 0, no reduction to evaluate")
            continue
        reduction = 1.0 - transition[key] / direct[key]
        ok = reduction >= MIN_L2_REDUCTION
        b.results.append(ok)
        b.details.append(
            f"ζ = {zeta:g} mm: L2 direct {direct[key]:.3f}, transition {transition[key]:.3f} "
            f"N·s½ → {reduction:+.1%} reduction ({'≥' if ok else '<'} {MIN_L2_REDUCTION:.0%}): "
            f"{'yes' if ok else 'no'}"
        )
    direct = _find(rows, 0.0, "direct", c, key)
    transition = _find(rows, 0.0, "transition", c, key)
    if direct is not None and transition is not None:
        if direct[key] <= 0.0:
            c.missing = True
            c.details.append("ζ = 0: direct L2 is 0, no ratio to evaluate")
        else:
            deviation = transition[key] / direct[key] - 1.0
            ok = abs(deviation) <= ZERO_ZETA_TOLERANCE
            c.results.append(ok)
            c.details.append(
                f"ζ = 0: L2 direct {direct[key]:.3f}, transition {transition[key]:.3f} N·s½ → "
                f"transition/direct − 1 = {deviation:+.1%} "
                f"({'within' if ok else 'outside'} ±{ZERO_ZETA_TOLERANCE:.0%}): "
                f"{'yes' if ok else 'no'}"
            )
    return [
        Claim(k, statements[k], check.verdict(), tuple(check.details))
        for k, check in (("a", a), ("b", b), ("c", c))
    ]


def varied_parameters(runs: Sequence[RunData]) -> dict[str, list]:
    """Parameters other than ``zeta_mm`` and ``mode`` whose values differ between runs."""
    keys = sorted({key for run in runs for key in run.params} - {"zeta_mm", "mode"})
    varied = {}
    for key in keys:
        values = [run.params.get(key) for run in runs]
        if any(
            json.dumps(v, sort_keys=True) != json.dumps(values[0], sort_keys=True) for v in values
        ):
            varied[key] = values
    return varied


# --------------------------------------------------------------------------- figures


def _shade_phases(ax, t_s: np.ndarray, phase: np.ndarray) -> None:
    """Background spans of the TRANSITION and CONSTRAINED phases."""
    change = np.flatnonzero(phase[1:] != phase[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [len(phase) - 1]))
    for i0, i1 in zip(starts, ends, strict=True):
        name = str(phase[i0])
        if name != "FREE":
            ax.axvspan(t_s[i0], t_s[i1], color=PHASE_COLOURS[name], alpha=0.15, lw=0)


def _phase_legend_handles():
    from matplotlib.patches import Patch

    return [
        Patch(color=PHASE_COLOURS[name], alpha=0.3, label=name.lower())
        for name in ("TRANSITION", "CONSTRAINED")
    ]


def _save(figure: Figure, path: Path) -> Path:
    figure.savefig(path, dpi=110)
    return path


Panels = list[tuple[str, RunData | None]]


def case_panels(runs: Sequence[RunData], single_run: bool = False) -> Panels:
    """Panels of Figs. 4–6: the three paper cases (a missing one gives ``None``); a single
    run's report, or a sweep with none of the cases, shows its own runs instead."""
    if single_run:
        return [(run_label(run), run) for run in runs]
    panels: Panels = []
    for title, zeta, mode in PAPER_CASES:
        matches = [r for r in runs if _same_zeta(r.zeta_mm, zeta) and r.mode == mode]
        panels.append((title, matches[0] if matches else None))
    if all(run is None for _, run in panels):
        return [(run_label(run), run) for run in runs]
    return panels


def _missing_panel(ax, title: str) -> None:
    ax.set_title(title)
    ax.text(
        0.5,
        0.5,
        "no run of this case in the report",
        ha="center",
        va="center",
        transform=ax.transAxes,
    )
    ax.set_xticks([])
    ax.set_yticks([])


def _stacked(panels: int, height: float = 3.0) -> tuple[Figure, list]:
    figure = Figure(figsize=(10.0, 1.2 + height * panels), layout="constrained")
    axes = figure.subplots(panels, 1, squeeze=False)[:, 0]
    return figure, list(axes)


def figure_normal_position(panels: Panels, path: Path) -> Path:
    """Fig. 4: the true tip's signed distance from the true wall, and the desired tip's."""
    figure, axes = _stacked(len(panels))
    for ax, (title, run) in zip(axes, panels, strict=True):
        if run is None:
            _missing_panel(ax, title)
            continue
        n = run.wall_normal
        wall = np.array([run.true_wall_d_m, 0.0])
        t_tip = run.true_tip.stamp_ns / NS_PER_S
        desired = (run.desired_tip.xy - wall) @ n
        _shade_phases(ax, run.status.stamp_ns / NS_PER_S, run.status.phase)
        ax.plot(
            t_tip,
            1e3 * run.penetration_m,
            color="C0",
            lw=1.2,
            label="tip (simulator ground truth)",
        )
        ax.plot(
            run.desired_tip.stamp_ns / NS_PER_S,
            1e3 * desired,
            color="C1",
            lw=1.0,
            ls="--",
            label="desired tip",
        )
        ax.axhline(0.0, color="k", lw=0.8, label="true wall (φ = 0)")
        ax.axhline(
            run.zeta_mm, color="k", lw=0.8, ls=":", label=f"nominal wall (ζ = {run.zeta_mm:g} mm)"
        )
        top = max(float(np.max(1e3 * run.penetration_m)), run.zeta_mm) + 1.0
        ax.set_ylim(-10.0, top)
        ax.set_title(f"{title} — {run.name}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("normal position [mm]\n(> 0: into the true wall)")
        ax.legend(
            handles=ax.get_legend_handles_labels()[0] + _phase_legend_handles(),
            loc="lower right",
            fontsize=8,
            ncols=3,
        )
    figure.suptitle(
        "Fig. 4 — normal position error: the tip's signed distance from the TRUE wall "
        "(y axis clipped at −10 mm; free motion goes 60 mm off the wall)",
        fontsize=10,
    )
    return _save(figure, path)


def figure_normal_force(panels: Panels, path: Path) -> Path:
    """Fig. 5: true and measured normal force with the desired force."""
    figure, axes = _stacked(len(panels))
    for ax, (title, run) in zip(axes, panels, strict=True):
        if run is None:
            _missing_panel(ax, title)
            continue
        _shade_phases(ax, run.status.stamp_ns / NS_PER_S, run.status.phase)
        ax.plot(
            run.true_contact.stamp_ns / NS_PER_S,
            run.true_normal_force_n,
            color="k",
            lw=0.8,
            label="true f_n (simulator contact)",
        )
        ax.plot(
            run.ft_wrench.stamp_ns / NS_PER_S,
            run.measured_normal_force_n,
            color="C0",
            lw=1.0,
            alpha=0.8,
            label="measured f_n (F/T, filtered)",
        )
        ax.axhline(
            run.desired_force_n,
            color="C3",
            ls="--",
            lw=1.0,
            label=f"desired f_nd = {run.desired_force_n:g} N",
        )
        ax.set_title(f"{title} — {run.name}")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("normal force [N]")
        ax.legend(
            handles=ax.get_legend_handles_labels()[0] + _phase_legend_handles(),
            loc="upper right",
            fontsize=8,
            ncols=3,
        )
    figure.suptitle("Fig. 5 — normal force", fontsize=11)
    return _save(figure, path)


def cycle_end_s(run: RunData) -> float:
    """End of the first CDABC cycle [s] (the whole run if the parameters lack a segment)."""
    keys = (
        "rest_s",
        "cd_duration_s",
        "da_duration_s",
        "a_dwell_s",
        "ab_duration_s",
        "bc_duration_s",
    )
    if all(key in run.params for key in keys):
        return sum(float(run.params[key]) for key in keys)
    return float(run.true_tip.stamp_ns[-1]) / NS_PER_S


def _wall_line(d_m: float, alpha_rad: float, y_range: tuple[float, float]) -> np.ndarray:
    """Two points of the wall line through (d, 0) along t = (−sin α, cos α), spanning y."""
    s = np.array(y_range) / math.cos(alpha_rad)
    tangent = np.array([-math.sin(alpha_rad), math.cos(alpha_rad)])
    return np.array([d_m, 0.0]) + s[:, None] * tangent


def figure_cartesian(panels: Panels, path: Path) -> Path:
    """Fig. 6: one cycle's tip path and desired path with the nominal and the true wall."""
    figure, axes = _stacked(len(panels), height=3.4)
    for ax, (title, run) in zip(axes, panels, strict=True):
        if run is None:
            _missing_panel(ax, title)
            continue
        end_ns = cycle_end_s(run) * NS_PER_S
        tip = run.true_tip.xy[run.true_tip.stamp_ns <= end_ns]
        desired = run.desired_tip.xy[run.desired_tip.stamp_ns <= end_ns]
        ys = np.concatenate((tip[:, 1], desired[:, 1]))
        y_range = (float(ys.min()) - 0.01, float(ys.max()) + 0.01)
        nominal = _wall_line(run.nominal_wall_d_m, run.wall_alpha_rad, y_range)
        true = _wall_line(run.true_wall_d_m, run.wall_alpha_rad, y_range)
        ax.plot(desired[:, 0], desired[:, 1], color="C1", ls="--", lw=1.0, label="desired tip")
        ax.plot(tip[:, 0], tip[:, 1], color="C0", lw=1.2, label="tip (simulator ground truth)")
        ax.plot(nominal[:, 0], nominal[:, 1], color="k", ls=":", lw=1.0, label="nominal wall")
        ax.plot(
            true[:, 0],
            true[:, 1],
            color="k",
            lw=1.0,
            label=f"actual wall (ζ = {run.zeta_mm:g} mm)",
        )
        ax.set_title(f"{title} — {run.name}, cycle 1")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.legend(loc="center left", fontsize=8)
    figure.suptitle(
        "Fig. 6 — Cartesian trajectory of one cycle (base frame, tip-sphere centre)", fontsize=10
    )
    return _save(figure, path)


def figure_l2(rows: Sequence[dict], path: Path) -> Path:
    """Fig. 7: L2 norm of the normal-force error, direct vs transition, per ζ."""
    usable = [r for r in rows if r.get("l2_force_error_n_sqrt_s") is not None]
    zetas = sorted({round(r["zeta_mm"], 6) for r in usable})
    figure = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = figure.subplots()
    width = 0.38
    x = np.arange(len(zetas))
    for offset, mode, colour in ((-0.5, "direct", "C3"), (0.5, "transition", "C0")):
        values = []
        for zeta in zetas:
            match = [r for r in usable if _same_zeta(r["zeta_mm"], zeta) and r["mode"] == mode]
            values.append(match[0]["l2_force_error_n_sqrt_s"] if match else np.nan)
        label = "direct switch" if mode == "direct" else "transition control"
        bars = ax.bar(x + offset * width, values, width, label=label, color=colour)
        ax.bar_label(bars, labels=["" if np.isnan(v) else f"{v:.2f}" for v in values], fontsize=8)
    ax.set_xticks(x, [f"{z:g}" for z in zetas])
    ax.set_xlabel("constraint uncertainty ζ [mm]")
    ax.set_ylabel("L2 norm of f_n − f_nd [N·s½]")
    ax.set_title(
        "Fig. 7 — L2 norm of the normal-force error (measured f_n)\n"
        "window: each cycle's first impact until leaving the wall at B",
        fontsize=10,
    )
    ax.legend()
    return _save(figure, path)


def figure_phase_timeline(runs: Sequence[RunData], names: Sequence[str], path: Path) -> Path:
    """Phase of every run over time, with the impact onsets."""
    figure = Figure(figsize=(10.0, max(3.5, 1.6 + 0.6 * len(runs))), layout="constrained")
    ax = figure.subplots()
    for row, run in enumerate(runs):
        t = run.status.stamp_ns / NS_PER_S
        phase = run.status.phase
        change = np.flatnonzero(phase[1:] != phase[:-1]) + 1
        starts = np.concatenate(([0], change))
        ends = np.concatenate((change, [len(phase) - 1]))
        for i0, i1 in zip(starts, ends, strict=True):
            ax.broken_barh(
                [(t[i0], t[i1] - t[i0])], (row - 0.35, 0.7), color=PHASE_COLOURS[str(phase[i0])]
            )
        impacts = np.unique(run.status.impact_stamp_ns[run.status.impact_stamp_ns >= 0])
        ax.plot(
            impacts / NS_PER_S,
            np.full(impacts.size, row),
            "kv",
            ms=6,
            label="impact onset" if row == 0 else None,
        )
    from matplotlib.patches import Patch

    handles = [Patch(color=c, label=p.lower()) for p, c in PHASE_COLOURS.items()]
    handles += ax.get_legend_handles_labels()[0]
    ax.set_yticks(
        range(len(runs)),
        [f"{name}\n({run_label(run)})" for name, run in zip(names, runs, strict=True)],
        fontsize=8,
    )
    ax.invert_yaxis()
    ax.set_xlabel("time [s]")
    ax.set_title("Phase timeline (supervisor status of every servo step)")
    figure.legend(handles=handles, loc="outside lower center", fontsize=8, ncols=4)
    return _save(figure, path)


@dataclass(frozen=True)
class LyapunovSeries:
    """``V`` of Eq. (17) on the servo steps: total, kinetic and parameter parts [J]."""

    t_s: np.ndarray
    total_j: np.ndarray
    kinetic_j: np.ndarray


def lyapunov_series(run: RunData, beta_true: Sequence[float]) -> LyapunovSeries:
    """``V = ½ e_vᵀ M(q) e_v + ½ β̃ᵀ Γ β̃`` with the true β, Γ of the run's parameters.

    ``q`` from ``/joint_states``, ``e_v`` from the tracking error's velocity field, ``β̂``
    from ``/surface_controller/beta_hat``, on their common stamps.
    """
    gamma = tuple(float(g) for g in run.params["gamma"])
    stamps = np.intersect1d(run.joint_states.stamp_ns, run.tracking_error.stamp_ns)
    stamps = np.intersect1d(stamps, run.beta_hat.stamp_ns)
    q = run.joint_states.position[_pick(run.joint_states.stamp_ns, stamps)]
    e_v = run.tracking_error.velocity[_pick(run.tracking_error.stamp_ns, stamps)]
    beta_hat = run.beta_hat.values[_pick(run.beta_hat.stamp_ns, stamps)]
    beta = np.asarray(beta_true, dtype=float)
    total = np.array(
        [lyapunov(beta, q[i], e_v[i], beta_hat[i], gamma) for i in range(stamps.size)]
    )
    kinetic = np.array([lyapunov(beta, q[i], e_v[i], beta, gamma) for i in range(stamps.size)])
    return LyapunovSeries(stamps / NS_PER_S, total, kinetic)


def figure_lyapunov(
    run: RunData, name: str, series: LyapunovSeries, windows: np.ndarray, path: Path
) -> Path:
    """``V(t)`` through each cycle's transition, from 0.1 s before the impact until 0.1 s
    after CONSTRAINED begins (at least 0.3 s, at most 1 s): V on a linear axis above, its
    two terms on a log axis below."""
    count = max(1, windows.shape[0])
    figure = Figure(figsize=(max(7.0, 4.2 * count), 6.4), layout="constrained")
    axes = figure.subplots(2, count, squeeze=False, sharex="col")
    t_status = run.status.stamp_ns / NS_PER_S
    for k in range(count):
        top, bottom = axes[0, k], axes[1, k]
        if windows.shape[0] == 0:
            start, stop = float(series.t_s[0]), float(series.t_s[-1])
        else:
            start, end = windows[k]
            constrained = t_status[
                (t_status >= start) & (t_status <= end) & (run.status.phase == "CONSTRAINED")
            ]
            settle = float(constrained[0]) if constrained.size else float(end)
            stop = min(max(settle, start + 0.2) + 0.1, start + 1.0, float(end))
            start = start - 0.1
        inside = (series.t_s >= start) & (series.t_s <= stop)
        t = series.t_s[inside]
        parameter = series.total_j[inside] - series.kinetic_j[inside]
        top.plot(t, series.total_j[inside], color="k", lw=1.2, label="V")
        floor = 1e-9
        bottom.semilogy(
            t,
            np.maximum(series.kinetic_j[inside], floor),
            color="C0",
            lw=1.0,
            label="½ e_vᵀ M(q) e_v",
        )
        bottom.semilogy(
            t, np.maximum(parameter, floor), color="C2", lw=1.0, ls="--", label="½ β̃ᵀ Γ β̃"
        )
        mask = (t_status >= start) & (t_status <= stop)
        for ax in (top, bottom):
            _shade_phases(ax, t_status[mask], run.status.phase[mask])
            ax.legend(
                handles=ax.get_legend_handles_labels()[0] + _phase_legend_handles(),
                fontsize=7,
                loc="best",
            )
        top.set_title(f"cycle {k + 1}")
        top.set_ylabel("V [J]")
        bottom.set_ylabel("terms of V [J]")
        bottom.set_xlabel("time [s]")
    figure.suptitle(
        f"V(t) of Eq. (17) through each transition — {name} ({run_label(run)})\n"
        "true β from the URDF, e_v and β̂ from the bag",
        fontsize=10,
    )
    return _save(figure, path)


def raw_normal_force(run: RunData) -> np.ndarray:
    """``-nᵀ R(q1 + q2) F_raw,xy`` of every raw F/T sample [N] (bias and drift included),
    rotated with the joint state of the servo step it was taken in."""
    period = run.servo_period_ns
    stamps = run.ft_raw.stamp_ns
    steps = np.where(stamps > 0, ((stamps - 1) // period) * period, 0)
    index = np.clip(
        np.searchsorted(run.joint_states.stamp_ns, steps), 0, run.joint_states.stamp_ns.size - 1
    )
    angle = run.joint_states.position[index].sum(axis=1)
    fx, fy = run.ft_raw.force[:, 0], run.ft_raw.force[:, 1]
    base_x = np.cos(angle) * fx - np.sin(angle) * fy
    base_y = np.sin(angle) * fx + np.cos(angle) * fy
    n = run.wall_normal
    return -(n[0] * base_x + n[1] * base_y)


def first_impact_s(run: RunData) -> float | None:
    impacts = run.status.impact_stamp_ns[run.status.impact_stamp_ns >= 0]
    if impacts.size:
        return float(impacts.min()) / NS_PER_S
    engaged = run.status.stamp_ns[run.status.phase != "FREE"]
    return float(engaged[0]) / NS_PER_S if engaged.size else None


def figure_ft(runs: Sequence[RunData], names: Sequence[str], path: Path) -> Path:
    """Raw vs filtered F/T normal force from 20 ms before to 150 ms after the first impact."""
    figure, axes = _stacked(len(runs), height=2.6)
    for ax, run, name in zip(axes, runs, names, strict=True):
        impact = first_impact_s(run)
        if impact is None:
            _missing_panel(ax, f"{name}: no impact")
            continue
        start, stop = impact - 0.02, impact + 0.15

        def clip(stamps: np.ndarray, start: float = start, stop: float = stop) -> np.ndarray:
            t = stamps / NS_PER_S
            return (t >= start) & (t <= stop)

        raw = clip(run.ft_raw.stamp_ns)
        filt = clip(run.ft_wrench.stamp_ns)
        true = clip(run.true_contact.stamp_ns)
        ax.plot(
            run.ft_raw.stamp_ns[raw] / NS_PER_S,
            raw_normal_force(run)[raw],
            color="0.6",
            lw=0.8,
            label="raw F/T (3 kHz, bias and drift not removed)",
        )
        ax.plot(
            run.ft_wrench.stamp_ns[filt] / NS_PER_S,
            run.measured_normal_force_n[filt],
            color="C0",
            lw=1.2,
            label="filtered F/T (compensated, low-pass)",
        )
        ax.plot(
            run.true_contact.stamp_ns[true] / NS_PER_S,
            run.true_normal_force_n[true],
            color="k",
            lw=0.8,
            ls="--",
            label="true f_n (simulator)",
        )
        ax.axvline(impact, color="C3", lw=0.8, ls=":", label="impact onset")
        ax.set_title(f"{name} ({run_label(run)})")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("normal force [N]")
        ax.legend(fontsize=7, loc="best")
    figure.suptitle("F/T raw vs filtered normal force around the first impact", fontsize=11)
    return _save(figure, path)


# --------------------------------------------------------------------------- outputs


def _csv_value(value: Any) -> str:
    """A CSV cell: lists as ``a;b;c``, windows as ``start:end;start:end``, None empty."""
    if value is None:
        return ""
    if isinstance(value, list):
        return ";".join(
            ":".join(_csv_value(v) for v in item) if isinstance(item, list) else _csv_value(item)
            for item in value
        )
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_tables(rows: Sequence[dict], claims: Sequence[Claim], extra: dict, out: Path) -> None:
    with (out / "metrics.csv").open("w", newline="") as stream:
        writer = csv.writer(stream)
        columns = RUN_FIELDS + SCALAR_METRICS + CYCLE_METRICS
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_csv_value(row.get(key)) for key in columns])
    document = {
        **extra,
        "l2_window": L2_WINDOW,
        "settings": {
            "impact_window_s": IMPACT_WINDOW_S,
            "hold_s": HOLD_S,
            "steady_fraction": STEADY_FRACTION,
            "min_loss_s": MIN_LOSS_S,
        },
        "runs": list(rows),
        "claims": [claim.as_dict() for claim in claims],
    }
    (out / "metrics.json").write_text(json.dumps(document, indent=2, allow_nan=False) + "\n")


def _fmt(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, list):
        return ", ".join(_fmt(v, scale, digits) for v in value)
    if isinstance(value, int | np.integer) and not isinstance(value, bool):
        return str(value)
    return f"{float(value) * scale:.{digits}f}"


def safe_stop_note(run: RunData) -> str | None:
    """When and why a run ended in SAFE_STOP (None if it did not): its L2 window stays
    open until the end of the run, with the force the stopped arm then holds."""
    phases = run.status.phase
    stopped = np.nonzero(phases == "SAFE_STOP")[0]
    if stopped.size == 0:
        return None
    first = int(stopped[0])
    return (
        f"ended in SAFE_STOP at t = {run.status.stamp_ns[first] / NS_PER_S:.3f} s: "
        f"{run.status.reason[first]} (its L2 window stays open to the end of the run)"
    )


def write_markdown(
    root: Path,
    rows: Sequence[dict],
    claims: Sequence[Claim],
    figures: Sequence[Path],
    varied: dict[str, list],
    notes: Sequence[str],
    elapsed_s: float,
    out: Path,
) -> Path:
    lines = [
        f"# Report: `{root}`",
        "",
        f"Generated {datetime.now(UTC).strftime('%Y-%m-%d %H:%M:%S UTC')} from {len(rows)} "
        f"bag(s), computed from the bags alone; report generation time {elapsed_s:.1f} s.",
        "",
        "## How the numbers are computed",
        "",
        f"- **L2 force error** `sqrt(∫ (f_n − f_nd)² dt)` [N·s½], window: {L2_WINDOW}. "
        "`f_n` is the *measured* normal force (the filtered F/T `/ft_sensor/wrench` along "
        "`−n`, sampled at the servo steps), as the paper's sensor measured it; the same norm "
        "of the simulator's true contact force is given too.",
        "- **Bounces**: contact losses (the true contact force `/arm_sim/contact_wrench` drops "
        "to 0) inside each cycle's window, i.e. after its first impact; the lift-off at B is "
        "not counted; every loss counts however short.",
        f"- **Peak impact force**: largest true `f_n` within {IMPACT_WINDOW_S:g} s after each "
        "cycle's impact onset (the supervisor's impact stamp; the window start for a landing "
        "without impact); the largest over the cycles.",
        "- **Time to stable contact**: from the impact onset until true contact is then held "
        f"without a break for {HOLD_S:g} s; the slowest cycle (— if a cycle never holds).",
        "- **Steady force error**: mean `|f_n − f_nd|` (measured `f_n`) over the final "
        f"{STEADY_FRACTION:.0%} of each window.",
        "- **Max penetration**: deepest signed distance of the true tip past the true wall "
        "over the whole run (includes the static compression of the compliant tool at "
        "`f_nd`).",
        "- **Fig. 4** plots the true tip's signed distance from the *true* wall "
        "`nᵀ(x − (d − ζ/cos α, 0))` (> 0 into the wall), the desired tip's the same way, "
        "and the nominal wall at `+ζ`.",
        "",
        "## Runs",
        "",
        "| run | ζ [mm] | mode | cycles | L2 measured [N·s½] | L2 true [N·s½] | bounces "
        "(per cycle) | peak impact [N] | t to stable [s] | steady error [N] | max "
        "penetration [mm] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        flag = " (truncated)" if row["truncated"] else ""
        lines.append(
            f"| {row['run']}{flag} | {row['zeta_mm']:g} | {row['mode']} | {row['cycles']} | "
            f"{_fmt(row.get('l2_force_error_n_sqrt_s'))} | "
            f"{_fmt(row.get('l2_force_error_true_n_sqrt_s'))} | "
            f"{_fmt(row.get('bounces'))} ({_fmt(row.get('bounces_by_cycle'))}) | "
            f"{_fmt(row.get('peak_impact_force_n'), digits=1)} | "
            f"{_fmt(row.get('time_to_stable_contact_s'))} | "
            f"{_fmt(row.get('steady_force_error_n'))} | "
            f"{_fmt(row.get('max_penetration_m'), scale=1e3, digits=2)} |"
        )
    lines += ["", "## The paper's claims, checked on these numbers", ""]
    for claim in claims:
        lines.append(f"- **({claim.key}) reproduced: {claim.verdict}.** {claim.statement}")
        lines += [f"  - {detail}" for detail in claim.details]
    lines += [
        "",
        "The thresholds are the paper's statements; nothing is tuned per case. A claim the "
        "simulation does not show is reported as not reproduced.",
        "",
        "## Parameters that differ between runs (besides ζ and mode)",
        "",
    ]
    if varied:
        lines += [f"- `{key}`: {values}" for key, values in varied.items()]
    else:
        lines.append("- none: every run has the same parameters apart from ζ and mode.")
    if notes:
        lines += ["", "## Notes", ""] + [f"- {note}" for note in notes]
    lines += ["", "## Figures", ""]
    lines += [f"![{path.stem}]({path.name})" for path in figures]
    lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


@dataclass(frozen=True)
class ReportResult:
    out_dir: Path
    files: tuple[Path, ...]
    rows: tuple[dict, ...]
    claims: tuple[Claim, ...]
    elapsed_s: float


def _file_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


def make_report(
    root: Path | str, out_dir: Path | str | None = None, *, accept_truncated: bool = False
) -> ReportResult:
    """Load the runs below ``root``, write figures, tables and report.md to ``out_dir``."""
    started = time.perf_counter()
    root = Path(root)
    bag_dirs = find_runs(root)
    out = Path(out_dir) if out_dir is not None else root / "report"
    runs = [load_run(path, accept_truncated=accept_truncated) for path in bag_dirs]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ReportError(f"{out}: cannot create the report directory: {error.strerror}") from None
    names = [run_id(root, path) for path in bag_dirs]
    rows = [run_metrics(run, name) for run, name in zip(runs, names, strict=True)]
    single = len(runs) == 1 and bag_dirs[0] == root
    claims = check_claims(rows, single_run=single)
    notes: list[str] = []
    for title, zeta, mode in PAPER_CASES:
        matches = [
            n
            for n, r in zip(names, runs, strict=True)
            if _same_zeta(r.zeta_mm, zeta) and r.mode == mode
        ]
        if len(matches) > 1:
            notes.append(f"Figs. 4–6 '{title}' show {matches[0]}; also matching: {matches[1:]}")
    for run, row in zip(runs, rows, strict=True):
        if run.truncated:
            notes.append(
                f"{row['run']} is truncated or incomplete (loaded with --accept-truncated; "
                f"integrals bridge any gap linearly): {run.truncated_reason}"
            )
        if row.get("note"):
            notes.append(f"{row['run']}: {row['note']}")
        if (stop := safe_stop_note(run)) is not None:
            notes.append(f"{row['run']}: {stop}")
    panels = case_panels(runs, single)
    figures = [
        figure_normal_position(panels, out / "fig4_normal_position_error.png"),
        figure_normal_force(panels, out / "fig5_normal_force.png"),
        figure_cartesian(panels, out / "fig6_cartesian_trajectory.png"),
        figure_l2(rows, out / "fig7_l2_force_error.png"),
        figure_phase_timeline(runs, names, out / "phase_timeline.png"),
        figure_ft(runs, names, out / "ft_raw_vs_filtered.png"),
    ]
    beta_true = _true_beta(notes)
    for run, name, row in zip(runs, names, rows, strict=True):
        if beta_true is None:
            break
        if "gamma" not in run.params:
            notes.append(f"{name}: no 'gamma' parameter, V(t) not plotted")
            continue
        windows = np.array(row["windows_s"] or [], dtype=float).reshape(-1, 2)
        series = lyapunov_series(run, beta_true)
        figures.append(
            figure_lyapunov(run, name, series, windows, out / f"lyapunov_{_file_name(name)}.png")
        )
    varied = varied_parameters(runs)
    elapsed = time.perf_counter() - started
    extra = {
        "source": str(root),
        "generated_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "parameters_varied": varied,
        "notes": notes,
        "report_generation_s": round(elapsed, 3),
    }
    write_tables(rows, claims, extra, out)
    elapsed = time.perf_counter() - started
    markdown = write_markdown(root, rows, claims, figures, varied, notes, elapsed, out)
    files = (*figures, out / "metrics.csv", out / "metrics.json", markdown)
    return ReportResult(out, files, tuple(rows), tuple(claims), time.perf_counter() - started)


def _true_beta(notes: list[str]) -> tuple[float, float, float] | None:
    """The arm's true β from the installed URDF (None, with a note, if it is not found)."""
    from ament_index_python.packages import PackageNotFoundError

    from surface_following.sim import description

    try:
        return description.arm().beta
    except PackageNotFoundError as error:
        notes.append(f"V(t) not plotted: the arm description is not installed ({error})")
        return None


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="report",
        description="Figures, metrics and the paper's claims of a run's bag or a sweep "
        "directory of bags; written to <dir>/report/ unless --out is given.",
    )
    parser.add_argument("path", type=Path, help="a run's bag directory or a sweep directory")
    parser.add_argument("--out", type=Path, default=None, help="output directory")
    parser.add_argument(
        "--accept-truncated",
        action="store_true",
        help="also report on truncated bags (killed recordings, cut MCAP files, bags rebuilt "
        "by `bag repair`) and incomplete runs; by default they are refused. Their gaps "
        "are bridged and report.md names them",
    )
    options = parser.parse_args(sys.argv[1:] if args is None else args)
    try:
        result = make_report(options.path, options.out, accept_truncated=options.accept_truncated)
    except TruncatedBagError as error:
        print(f"report: error: {error} (--accept-truncated reports on it anyway)", file=sys.stderr)
        return 1
    except (BagError, ReportError, SurfaceFollowingError) as error:
        print(f"report: error: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"report: error: cannot write the report: {error}", file=sys.stderr)
        return 1
    for claim in result.claims:
        print(f"claim ({claim.key}): reproduced {claim.verdict}")
    print(
        f"report: {len(result.rows)} run(s) -> {result.out_dir} "
        f"(report generation time {result.elapsed_s:.1f} s)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
