"""The report's figures (matplotlib, no display): Figs. 4–7 of the paper, the phase
timeline, ``V(t)`` through each transition and the raw vs filtered F/T at the first impact.

Every ``figure_*`` function draws from loaded runs (or metric rows, Fig. 7) and writes one
PNG, returning its path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from surface_following.analysis.metrics import LyapunovSeries, raw_normal_force, same_zeta
from surface_following.bags import RunData
from surface_following_core.units import NS_PER_S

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


def run_label(run: RunData) -> str:
    return f"ζ = {run.zeta_mm:g} mm, {run.mode}"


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
        matches = [r for r in runs if same_zeta(r.zeta_mm, zeta) and r.mode == mode]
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
            match = [r for r in usable if same_zeta(r["zeta_mm"], zeta) and r["mode"] == mode]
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
