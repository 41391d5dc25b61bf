"""Tests of the report's metric table, claims and outputs on synthetic bags (rosbags)."""

from __future__ import annotations

import csv
import json
import math
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
import synthetic_bag as sb

from surface_following.analysis import report
from surface_following.bags import load_run
from surface_following.graph.contract import TRUE_CONTACT


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()[:24]
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    return sb.write_bag(tmp_path_factory.mktemp("single") / "run")


@pytest.fixture(scope="module")
def row(bag) -> dict:
    return report.run_metrics(load_run(bag))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sweep")
    sb.write_bag(root / "zeta2_transition")
    sb.write_bag(root / "nested" / "zeta2_direct", params={**sb.PARAMS, "mode": "direct"})
    return root


@pytest.fixture(scope="module")
def sweep_report(sweep) -> report.ReportResult:
    return report.make_report(sweep)


def test_l2_force_error_is_the_measured_error_over_the_contact_window(row) -> None:
    assert row["windows_s"] == [[0.3, 0.8]]
    assert row["l2_force_error_n_sqrt_s"] == pytest.approx(sb.MEASURED_L2, rel=1e-12)
    assert row["l2_force_error_by_cycle_n_sqrt_s"] == pytest.approx([sb.MEASURED_L2])


def test_l2_of_the_true_force_matches_an_independent_trapezoid(row) -> None:
    k = np.arange(300, 801)
    error = np.array([sb.true_force(int(i)) for i in k]) - 45.0
    expected = math.sqrt(float(np.sum(0.5 * (error[1:] ** 2 + error[:-1] ** 2) * 1e-3)))
    assert row["l2_force_error_true_n_sqrt_s"] == pytest.approx(expected, rel=1e-12)


def test_bounces_are_the_ground_truth_contact_losses_after_the_impact(row) -> None:
    assert row["bounces"] == sb.BOUNCES
    assert row["bounces_by_cycle"] == [sb.BOUNCES]
    assert row["max_bounces_per_cycle"] == sb.BOUNCES


def test_impact_metrics_start_at_the_supervisors_impact_onset(row) -> None:
    assert row["impact_times_s"] == pytest.approx([sb.IMPACT_S])
    assert row["peak_impact_force_n"] == pytest.approx(sb.PEAK_TRUE_N)
    assert row["peak_impact_force_measured_n"] == pytest.approx(sb.PEAK_MEASURED_N)
    assert row["time_to_stable_contact_s"] == pytest.approx(sb.STABLE_AFTER_S)


def test_steady_error_and_penetration(row) -> None:
    assert row["steady_force_error_n"] == pytest.approx(sb.STEADY_ERROR_N)
    assert row["max_penetration_m"] == pytest.approx(sb.MAX_PENETRATION_M)


def test_row_describes_the_run(row, bag) -> None:
    assert row["run"] == "run"
    assert row["zeta_mm"] == 2.0
    assert row["mode"] == "transition"
    assert row["cycles"] == 1
    assert row["contact_windows"] == 1
    assert row["duration_s"] == pytest.approx(1.0)
    assert row["truncated"] is False
    assert row["bag"] == str(bag)


def test_impact_time_falls_back_to_the_window_start_without_an_impact_stamp() -> None:
    t = np.arange(10) * 0.1
    signals = report.ServoSignals(
        stamp_ns=np.arange(10, dtype=np.int64) * 100_000_000,
        t_s=t,
        phase=np.array(["FREE"] * 3 + ["CONSTRAINED"] * 4 + ["FREE"] * 3),
        true_force_n=np.zeros(10),
        measured_force_n=np.zeros(10),
        in_contact=np.zeros(10, dtype=bool),
        penetration_m=np.zeros(10),
        impact_stamp_ns=np.full(10, -1, dtype=np.int64),
    )
    np.testing.assert_allclose(report.impact_times_s(signals, np.array([[0.3, 0.7]])), [0.3])


def test_raw_normal_force_rotates_the_sensor_frame_into_the_base(bag) -> None:
    run = load_run(bag)
    raw = report.raw_normal_force(run)
    expected = [sb.measured_force(int(s)) for s in run.ft_raw.stamp_ns]
    np.testing.assert_allclose(raw, expected, atol=1e-9)


def test_lyapunov_series_is_eq_17_with_the_true_beta(bag) -> None:
    run = load_run(bag)
    beta = np.array([1.9, 0.18, 0.25])
    series = report.lyapunov_series(run, beta)
    k = 517
    q2 = sb.joint_position(k)[1]
    p1, p2, p3 = beta
    mass = np.array(
        [[p1 + 2 * p3 * math.cos(q2), p2 + p3 * math.cos(q2)], [p2 + p3 * math.cos(q2), p2]]
    )
    e_v = sb.tracking_velocity(k)
    tilde = sb.beta_hat(k) - beta
    kinetic = 0.5 * e_v @ mass @ e_v
    expected = kinetic + 0.5 * float(np.sum(np.array(sb.PARAMS["gamma"]) * tilde**2))
    assert series.t_s[k] == pytest.approx(k * 1e-3)
    assert series.total_j[k] == pytest.approx(expected, rel=1e-12)
    assert series.kinetic_j[k] == pytest.approx(kinetic, rel=1e-12)


def claim_row(zeta: float, mode: str, l2: float | None, bounces: list[int] | None) -> dict:
    return {
        "run": f"z{zeta}_{mode}",
        "zeta_mm": zeta,
        "mode": mode,
        "l2_force_error_n_sqrt_s": l2,
        "bounces_by_cycle": bounces,
        "max_bounces_per_cycle": None if bounces is None else max(bounces),
    }


def paper_rows(**changes) -> list[dict]:
    values = {
        (0.0, "direct"): (10.0, [0, 0, 0]),
        (0.0, "transition"): (11.9, [0, 0, 0]),
        (2.5, "direct"): (20.0, [2, 3, 2]),
        (2.5, "transition"): (14.0, [1, 1, 0]),
        (5.0, "direct"): (30.0, [3, 4, 3]),
        (5.0, "transition"): (20.0, [1, 0, 1]),
    }
    values.update(changes.get("values", {}))
    return [claim_row(z, m, l2, b) for (z, m), (l2, b) in values.items()]


def verdicts(claims) -> dict[str, str]:
    return {claim.key: claim.verdict for claim in claims}


def test_claims_hold_on_numbers_that_meet_every_threshold() -> None:
    claims = report.check_claims(paper_rows())
    assert verdicts(claims) == {"a": "yes", "b": "yes", "c": "yes"}
    b = claims[1]
    assert any("+30.0% reduction" in detail for detail in b.details)  # exactly 30%: holds


def test_too_few_direct_bounces_fail_claim_a() -> None:
    claims = report.check_claims(paper_rows(values={(5.0, "direct"): (30.0, [3, 2, 3])}))
    assert claims[0].verdict == "no"
    assert any("fewest 2 < 3" in detail for detail in claims[0].details)


def test_two_transition_rebounds_fail_claim_a() -> None:
    claims = report.check_claims(paper_rows(values={(2.5, "transition"): (14.0, [0, 2, 0])}))
    assert claims[0].verdict == "no"


def test_a_reduction_below_30_percent_fails_claim_b() -> None:
    claims = report.check_claims(paper_rows(values={(2.5, "transition"): (14.2, [1, 1, 0])}))
    assert verdicts(claims)["b"] == "no"
    assert any("+29.0% reduction (< 30%): no" in detail for detail in claims[1].details)


def test_a_difference_beyond_20_percent_at_zero_zeta_fails_claim_c() -> None:
    claims = report.check_claims(paper_rows(values={(0.0, "transition"): (12.1, [0, 0, 0])}))
    assert verdicts(claims)["c"] == "no"
    assert any("+21.0%" in detail for detail in claims[2].details)


def test_missing_runs_make_a_claim_not_applicable_unless_a_present_one_fails() -> None:
    rows = [r for r in paper_rows() if r["zeta_mm"] != 2.5]
    assert verdicts(report.check_claims(rows)) == {
        "a": "not applicable",
        "b": "not applicable",
        "c": "yes",
    }
    rows = [
        r for r in paper_rows(values={(5.0, "direct"): (21.0, [0, 0, 0])}) if r["zeta_mm"] != 2.5
    ]
    assert verdicts(report.check_claims(rows))["a"] == "no"
    assert verdicts(report.check_claims(rows))["b"] == "no"


def test_two_runs_of_one_case_are_ambiguous() -> None:
    rows = [*paper_rows(), claim_row(0.0, "direct", 10.5, [0, 0, 0])]
    claims = report.check_claims(rows)
    assert claims[2].verdict == "not applicable"
    assert any("ambiguous" in detail for detail in claims[2].details)


def test_a_run_without_contact_window_is_not_evaluable() -> None:
    rows = paper_rows(values={(0.0, "direct"): (None, None)})
    claims = report.check_claims(rows)
    assert claims[2].verdict == "not applicable"
    assert any("not evaluable" in detail for detail in claims[2].details)


def test_a_single_run_has_no_applicable_claim() -> None:
    claims = report.check_claims(paper_rows(), single_run=True)
    assert set(verdicts(claims).values()) == {"not applicable"}


def test_find_runs_lists_the_bags_below_a_sweep_and_skips_report(sweep_report, sweep) -> None:
    found = report.find_runs(sweep)
    assert found == [sweep / "nested" / "zeta2_direct", sweep / "zeta2_transition"]
    assert report.find_runs(sweep / "zeta2_transition") == [sweep / "zeta2_transition"]


def test_find_runs_refuses_a_directory_without_bags(tmp_path) -> None:
    with pytest.raises(report.ReportError, match="no rosbag2 bag"):
        report.find_runs(tmp_path)
    with pytest.raises(report.ReportError, match="no such file"):
        report.find_runs(tmp_path / "absent")


def test_sweep_report_writes_every_file(sweep_report, sweep) -> None:
    out = sweep / "report"
    assert sweep_report.out_dir == out
    names = {path.name for path in sweep_report.files}
    assert {
        "fig4_normal_position_error.png",
        "fig5_normal_force.png",
        "fig6_cartesian_trajectory.png",
        "fig7_l2_force_error.png",
        "phase_timeline.png",
        "ft_raw_vs_filtered.png",
        "lyapunov_zeta2_transition.png",
        "lyapunov_nested_zeta2_direct.png",
        "metrics.csv",
        "metrics.json",
        "report.md",
    } == names
    for path in sweep_report.files:
        assert path.is_file()
        if path.suffix == ".png":
            width, height = png_size(path)
            assert width >= 600
            assert height >= 300
            assert path.stat().st_size > 10_000


def test_metrics_json_and_csv_hold_every_run_and_metric(sweep_report, sweep) -> None:
    document = json.loads((sweep / "report" / "metrics.json").read_text())
    assert [r["run"] for r in document["runs"]] == ["nested/zeta2_direct", "zeta2_transition"]
    for entry in document["runs"]:
        for key in report.RUN_FIELDS + report.SCALAR_METRICS + report.CYCLE_METRICS:
            assert key in entry, key
        assert entry["l2_force_error_n_sqrt_s"] == pytest.approx(sb.MEASURED_L2)
    assert document["l2_window"] == report.L2_WINDOW
    assert [c["claim"] for c in document["claims"]] == ["a", "b", "c"]
    with (sweep / "report" / "metrics.csv").open() as stream:
        table = list(csv.DictReader(stream))
    assert [r["run"] for r in table] == ["nested/zeta2_direct", "zeta2_transition"]
    assert float(table[1]["l2_force_error_n_sqrt_s"]) == pytest.approx(sb.MEASURED_L2)
    assert table[1]["bounces_by_cycle"] == "2"
    assert table[1]["windows_s"] == "0.3:0.8"


def test_report_md_states_the_window_and_the_claims(sweep_report, sweep) -> None:
    text = (sweep / "report" / "report.md").read_text()
    assert report.L2_WINDOW in text
    assert "## The paper's claims, checked on these numbers" in text
    assert "(a) reproduced: not applicable" in text
    assert "report generation time" in text
    assert "| zeta2_transition | 2 | transition | 1 | 3.536 |" in text


def test_a_single_bag_report_goes_inside_the_bag_and_claims_are_not_applicable(tmp_path) -> None:
    bag = sb.write_bag(tmp_path / "run")
    result = report.make_report(bag)
    assert result.out_dir == bag / "report"
    assert {c.verdict for c in result.claims} == {"not applicable"}
    assert load_run(bag).joint_states.stamp_ns.size == sb.STEPS  # still a readable bag


def test_figures_4_to_6_show_the_paper_cases_or_a_single_run(bag) -> None:
    run = load_run(bag)  # zeta = 2 mm: none of the paper's cases
    assert report.case_panels([run]) == [("ζ = 2 mm, transition", run)]
    five = load_run(sb.write_bag(bag.parent / "five", params={**sb.PARAMS, "zeta_mm": 5.0}))
    panels = report.case_panels([run, five])
    assert [title for title, _ in panels] == [title for title, _, _ in report.PAPER_CASES]
    assert [p is five for _, p in panels] == [False, False, True]
    assert panels[0][1] is None
    assert report.case_panels([five], single_run=True) == [("ζ = 5 mm, transition", five)]


def test_parameters_varied_between_runs_are_listed(tmp_path) -> None:
    first = load_run(sb.write_bag(tmp_path / "a"))
    second = load_run(sb.write_bag(tmp_path / "b", params={**sb.PARAMS, "rest_s": 0.1001}))
    assert report.varied_parameters([first, second]) == {"rest_s": [0.1, 0.1001]}


def test_main_prints_the_generation_time(sweep, tmp_path, capsys) -> None:
    assert report.main([str(sweep), "--out", str(tmp_path / "out")]) == 0
    output = capsys.readouterr().out
    assert "report generation time" in output
    assert (tmp_path / "out" / "report.md").is_file()


def test_main_refuses_a_path_that_is_not_a_bag(tmp_path, capsys) -> None:
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "metadata.yaml").write_text("hello: world\n")
    assert report.main([str(tmp_path / "notes")]) == 1
    error = capsys.readouterr().err
    assert error.startswith("report: error:")
    assert "Traceback" not in error
    assert not (tmp_path / "notes" / "report").exists()


def test_main_names_a_missing_topic(tmp_path, capsys) -> None:
    sb.write_bag(tmp_path / "run", omit=[TRUE_CONTACT])
    assert report.main([str(tmp_path)]) == 1
    assert "/arm_sim/contact_wrench" in capsys.readouterr().err


def test_main_refuses_a_truncated_bag_unless_accepted(tmp_path, bag, capsys) -> None:
    copy = tmp_path / "sweep" / "run"
    shutil.copytree(bag, copy)
    sb.cut(copy, 0.8)
    assert report.main([str(tmp_path / "sweep")]) == 1
    assert "truncated" in capsys.readouterr().err
    assert report.main([str(tmp_path / "sweep"), "--accept-truncated"]) == 0
    document = json.loads((tmp_path / "sweep" / "report" / "metrics.json").read_text())
    assert document["runs"][0]["truncated"] is True


def test_a_run_that_ended_in_safe_stop_is_noted_with_its_time_and_reason() -> None:
    from types import SimpleNamespace

    status = SimpleNamespace(
        stamp_ns=np.array([0, 1_000_000, 2_000_000, 3_000_000]),
        phase=np.array(["FREE", "TRANSITION", "SAFE_STOP", "SAFE_STOP"]),
        reason=np.array(["a", "b", "hard force limit: measured |f| = 140 N", ""]),
    )
    note = report.safe_stop_note(SimpleNamespace(status=status))
    assert note is not None
    assert note.startswith("ended in SAFE_STOP at t = 0.002 s: hard force limit")
    status.phase = np.array(["FREE", "TRANSITION", "CONSTRAINED", "FREE"])
    assert report.safe_stop_note(SimpleNamespace(status=status)) is None
