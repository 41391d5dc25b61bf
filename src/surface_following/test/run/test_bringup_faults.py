"""bringup's end of a run: faulted nodes named, the supervisor's last decision found."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from surface_following.nodes.node_main import EXIT_RUNTIME_FAULT
from surface_following.run import bringup


def finished_child(tmp_path: Path, name: str, code: int, log_text: str) -> bringup.Child:
    """A real process that exits with ``code``, and its log."""
    log_path = tmp_path / f"{name}.log"
    log_path.write_text(log_text)
    process = subprocess.Popen([sys.executable, "-c", f"raise SystemExit({code})"])
    process.wait(timeout=30)
    log_file = open(log_path, "a", encoding="utf-8")  # noqa: SIM115 - closed below
    log_file.close()  # as stop() leaves it
    return bringup.Child(name, process, log_path, log_file)


def test_a_node_that_exited_with_the_fault_code_is_named_with_its_last_lines(tmp_path) -> None:
    children = [
        finished_child(tmp_path, "ft_sensor", 0, "fine\n"),
        finished_child(
            tmp_path, "surface_controller", EXIT_RUNTIME_FAULT, "[ERROR] fault: boom: braking\n"
        ),
    ]
    error = bringup.faults(children)
    assert error is not None
    assert "node 'surface_controller' reported a runtime fault and braked" in str(error)
    assert "fault: boom" in str(error)
    assert "ft_sensor" not in str(error)


def test_nodes_stopped_normally_are_no_fault(tmp_path) -> None:
    children = [finished_child(tmp_path, name, 0, "") for name in ("a", "b")]
    assert bringup.faults(children) is None


def test_the_last_phase_decision_is_read_from_the_supervisor_log(tmp_path) -> None:
    log = tmp_path / "phase_supervisor.log"
    log.write_text(
        "[INFO] [1.0] [phase_supervisor]: TRANSITION: impact: f_n=30.0 N > 5.0 N\n"
        "[INFO] [2.0] [phase_supervisor]: some other line\n"
        "[ERROR] [3.0] [phase_supervisor]: SAFE_STOP: hard force limit: measured |f| = 140 N\n"
        "[INFO] [4.0] [arm_sim]: FREE: not the supervisor\n"
    )
    assert bringup.last_phase(log) == "SAFE_STOP: hard force limit: measured |f| = 140 N"
    assert bringup.last_phase(tmp_path / "missing.log") is None
