"""ruff lint and format checks over the whole workspace, as part of colcon test."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

WORKSPACE = Path(__file__).resolve().parents[1]


def _ruff(*args: str) -> subprocess.CompletedProcess[str]:
    ruff = shutil.which("ruff")
    assert ruff is not None, "ruff is not installed (./sf setup installs it)"
    return subprocess.run([ruff, *args], cwd=WORKSPACE, capture_output=True, text=True)


def test_ruff_check_finds_no_problems() -> None:
    result = _ruff("check", "src", "test")
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_format_leaves_every_file_unchanged() -> None:
    result = _ruff("format", "--check", "src", "test")
    assert result.returncode == 0, result.stdout + result.stderr
