"""Tests of the report's orchestration and CLI on synthetic bags (rosbags): the runs found,
the files written (metrics.csv, metrics.json, report.md, figures) and the error exits."""

from __future__ import annotations

import csv
import json
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
import synthetic_bag as sb

from surface_following.analysis import metrics, report
from surface_following.bags import load_run
from surface_following.graph.contract import TRUE_CONTACT


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()[:24]
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def sweep(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("sweep")
    sb.write_bag(root / "zeta2_transition")
    sb.write_bag(root / "nested" / "zeta2_direct", params={**sb.PARAMS, "mode": "direct"})
    return root


@pytest.fixture(scope="module")
def sweep_report(sweep) -> report.ReportResult:
    return report.make_report(sweep)


def test_find_runs_lists_the_bags_below_a_sweep_and_skips_report(sweep_report, sweep) -> None:
    found = report.find_runs(sweep)
    assert found == [sweep / "nested" / "zeta2_direct", sweep / "zeta2_transition"]
    assert report.find_runs(sweep / "zeta2_transition") == [sweep / "zeta2_transition"]


def test_find_runs_refuses_a_directory_without_bags(tmp_path) -> None:
    with pytest.raises(metrics.ReportError, match="no rosbag2 bag"):
        report.find_runs(tmp_path)
    with pytest.raises(metrics.ReportError, match="no such file"):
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
        for key in metrics.RUN_FIELDS + metrics.SCALAR_METRICS + metrics.CYCLE_METRICS:
            assert key in entry, key
        assert entry["l2_force_error_n_sqrt_s"] == pytest.approx(sb.MEASURED_L2)
    assert document["l2_window"] == metrics.L2_WINDOW
    assert [c["claim"] for c in document["claims"]] == ["a", "b", "c"]
    with (sweep / "report" / "metrics.csv").open() as stream:
        table = list(csv.DictReader(stream))
    assert [r["run"] for r in table] == ["nested/zeta2_direct", "zeta2_transition"]
    assert float(table[1]["l2_force_error_n_sqrt_s"]) == pytest.approx(sb.MEASURED_L2)
    assert table[1]["bounces_by_cycle"] == "2"
    assert table[1]["windows_s"] == "0.3:0.8"


def test_report_md_states_the_window_and_the_claims(sweep_report, sweep) -> None:
    text = (sweep / "report" / "report.md").read_text()
    assert metrics.L2_WINDOW in text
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
