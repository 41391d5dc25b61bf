"""The benchmark's targets, computed from a measured section (made up here, not timed)."""

from __future__ import annotations

import pytest

from surface_following.bench.bench import targets


def _row(recorder: bool, rtf: float, composed: bool = False) -> dict:
    steps = 1000
    wall_s = steps / 1000 / rtf
    return {
        "cycles": 1,
        "recorder": recorder,
        "composed": composed,
        "steps": steps,
        "wall_s": wall_s,
        "cycles_per_s": steps / wall_s,
        "real_time_factor": rtf,
        "processes": [{"node": "arm_sim", "peak_rss_mb": 100.0}],
    }


def _section(composed: list[dict] | None) -> dict:
    section = {
        "ceilings": {
            "transport_events": {"cycles_per_s": 800.0},
            "inprocess": {"steps_per_s": 2000.0},
        },
        "graph": [_row(True, 0.4), _row(False, 0.5)],
    }
    if composed is not None:
        section["composed"] = composed
    return section


def test_composed_runs_add_the_real_time_target_and_the_ratios() -> None:
    rows = targets(_section([_row(True, 1.2, True), _row(False, 1.5, True)]))
    by_name = {row["target"]: row for row in rows}
    assert by_name["composed real-time factor with recorder"]["met"] is True
    ratio = "composed / separate real-time factor, {} recorder"
    assert by_name[ratio.format("with")]["value"] == pytest.approx(3.0)
    assert by_name[ratio.format("without")]["value"] == pytest.approx(3.0)


def test_a_slow_composed_run_misses_the_target() -> None:
    rows = targets(_section([_row(True, 0.9, True), _row(False, 1.5, True)]))
    by_name = {row["target"]: row for row in rows}
    assert by_name["composed real-time factor with recorder"]["met"] is False


def test_without_composed_runs_there_is_no_composed_target() -> None:
    names = [row["target"] for row in targets(_section(None))]
    assert not [name for name in names if name.startswith("composed")]


def _free_running(composed: bool, recorder: bool, miss_rate: float) -> dict:
    row = _row(recorder, 1.0, composed)
    row["pacing"] = "wall"
    row["free_running"] = {"miss_rate": miss_rate}
    return row


def test_the_composed_free_running_miss_rate_is_held_against_a_tenth_of_a_percent() -> None:
    section = _section(None)
    section["free_running"] = [
        _free_running(False, False, 0.5),
        _free_running(True, True, 0.5),
        _free_running(True, False, 0.002),
    ]
    (row,) = [r for r in targets(section) if r["target"].startswith("composed free-running")]
    assert row["value"] == 0.002
    assert row["met"] is False
