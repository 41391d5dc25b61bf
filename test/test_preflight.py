"""A bad configuration stops `bringup` and `experiment` before any node starts.

Each case runs the installed executable (what `./sf bringup` / `./sf experiment` exec, without
`./sf`'s build check) and expects: a non-zero exit, one line on stderr naming the key, the
value and what is allowed, no traceback, and nothing started (no node log, no sweep).
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from pathlib import Path

import pytest
import yaml

from surface_following.run.bringup import default_params_file, executable

# pybullet's C code prints this when the experiment module is imported; it is not ours.
BANNER = "pybullet build time:"


def paper_with(tmp_path: Path, change) -> Path:
    """config/paper.yaml edited by ``change(document)``, written to ``tmp_path``."""
    document = yaml.safe_load(default_params_file().read_text())
    change(document)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def string_restitution(document: dict) -> None:
    document["arm_sim"]["ros__parameters"]["restitution"] = "bouncy"


def unknown_section(document: dict) -> None:
    document["arm_simulator"] = {"ros__parameters": {"zeta_mm": 5.0}}


# (case, -p overrides, paper.yaml edit or None, texts the error line must contain)
CASES = [
    ("f_nd_zero", ["desired_force_n:=0.0"], None, ["'desired_force_n'", "0.0", "[0.1, 200.0]"]),
    (
        "ft_rate_below_servo_rate",
        ["ft_rate_hz:=500.0"],
        None,
        ["ft_rate_hz=500.0", "integer multiple (>= 1) of servo_rate_hz=1000.0"],
    ),
    (
        "wall_out_of_reach",
        ["wall_d_m:=1.5"],
        None,
        ["wall_d_m=1.5", "out of reach", "0.05 m <= |x| <= 0.75 m"],
    ),
    ("unknown_key", ["cutof_hz:=150.0"], None, ["'cutof_hz'", "no node declares"]),
    (
        "string_for_float",
        [],
        string_restitution,
        ["'restitution'", "'bouncy'", "float in [0.0, 0.99]"],
    ),
    (
        "unknown_node_section",
        [],
        unknown_section,
        ["'arm_simulator'", "names no node", "'arm_sim'"],
    ),
]


def error_line(result: subprocess.CompletedProcess[str], program: str) -> str:
    """The single line ``program: error: ...`` of stderr; fails on anything else."""
    assert result.returncode != 0
    assert "Traceback" not in result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip() and BANNER not in line]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"{program}: error: ")
    return lines[0]


def run(command: list[str]) -> subprocess.CompletedProcess[str]:
    """The command's result; the timeout is a failure guard only (nothing is timed)."""
    return subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)


bad_configurations = pytest.mark.parametrize(
    ("overrides", "change", "texts"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)


def refuse(
    tool: str,
    command: list[str],
    tmp_path: Path,
    overrides: Sequence[str],
    change,
    texts: Sequence[str],
) -> subprocess.CompletedProcess[str]:
    """Run ``command`` with the case's params file and ``-p`` overrides; its one error line
    must name every text of ``texts``."""
    if change is not None:
        command = [*command, "--params-file", str(paper_with(tmp_path, change))]
    for override in overrides:
        command = [*command, "-p", override]
    result = run(command)
    line = error_line(result, tool)
    for text in texts:
        assert text in line
    return result


@bad_configurations
def test_bringup_refuses_a_bad_configuration_before_starting_a_node(
    tmp_path, overrides, change, texts
) -> None:
    log_dir = tmp_path / "logs"
    command = [str(executable("bringup")), "--log-dir", str(log_dir)]
    result = refuse("bringup", command, tmp_path, overrides, change, texts)
    assert not list(log_dir.glob("*.log")), "a node was started"
    assert "ROS_DOMAIN_ID" not in result.stdout  # printed just before the nodes start


@bad_configurations
def test_experiment_refuses_a_bad_configuration_before_the_first_run(
    tmp_path, overrides, change, texts
) -> None:
    bags = tmp_path / "bags"
    command = [str(executable("experiment")), "--bags", str(bags), "--name", "bad"]
    command += ["--zeta-mm", "0", "5", "--cycles", "1", "--no-report"]
    refuse("experiment", command, tmp_path, overrides, change, texts)
    assert not bags.exists(), "the sweep was started"


def test_experiment_checks_every_runs_zeta_before_the_first_run(tmp_path) -> None:
    bags = tmp_path / "bags"
    command = [str(executable("experiment")), "--bags", str(bags), "--name", "bad"]
    result = run([*command, "--zeta-mm", "0", "60", "--cycles", "1", "--no-report"])
    line = error_line(result, "experiment")
    assert "'zeta_mm'" in line
    assert "60.0 is out of range [-50.0, 50.0]" in line
    assert not bags.exists()
