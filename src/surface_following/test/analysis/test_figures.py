"""Tests of the report's figures: the paper's cases of Figs. 4–6 and the PNGs drawn."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import synthetic_bag as sb
from matplotlib import image

from surface_following.analysis import figures
from surface_following.bags import load_run


def test_figures_4_to_6_show_the_paper_cases_or_a_single_run(bag) -> None:
    run = load_run(bag)  # zeta = 2 mm: none of the paper's cases
    assert figures.case_panels([run]) == [("ζ = 2 mm, transition", run)]
    five = load_run(sb.write_bag(bag.parent / "five", params={**sb.PARAMS, "zeta_mm": 5.0}))
    panels = figures.case_panels([run, five])
    assert [title for title, _ in panels] == [title for title, _, _ in figures.PAPER_CASES]
    assert [p is five for _, p in panels] == [False, False, True]
    assert panels[0][1] is None
    assert figures.case_panels([five], single_run=True) == [("ζ = 5 mm, transition", five)]


def png_shape(path: Path) -> tuple[int, int]:
    """(height, width) of a PNG in pixels."""
    return image.imread(path).shape[:2]


def test_the_first_cycle_ends_after_the_cdabc_segments_or_with_the_run(bag) -> None:
    run = load_run(bag)
    assert figures.cycle_end_s(run) == pytest.approx(0.8)  # rest, C→D→A, dwell, A→B, B→C
    without = dataclasses.replace(run, params={"mode": "transition"})
    assert figures.cycle_end_s(without) == pytest.approx(run.true_tip.stamp_ns[-1] * 1e-9)


def test_a_missing_case_gets_its_own_panel_in_the_stacked_figures(bag, tmp_path) -> None:
    run = load_run(bag)
    panels = [("absent case", None), ("the run", run)]
    for draw in (figures.figure_normal_position, figures.figure_normal_force):
        path = draw(panels, tmp_path / f"{draw.__name__}.png")
        assert png_shape(path) == (round(110 * (1.2 + 3.0 * 2)), 1100)


def test_fig7_is_drawn_from_rows_with_and_without_an_l2(tmp_path) -> None:
    rows = [
        {"zeta_mm": 0.0, "mode": "direct", "l2_force_error_n_sqrt_s": 3.0},
        {"zeta_mm": 5.0, "mode": "transition", "l2_force_error_n_sqrt_s": 2.0},
        {"zeta_mm": 2.5, "mode": "direct", "l2_force_error_n_sqrt_s": None},
    ]
    path = figures.figure_l2(rows, tmp_path / "fig7.png")
    assert path == tmp_path / "fig7.png"
    assert png_shape(path) == (550, 880)
