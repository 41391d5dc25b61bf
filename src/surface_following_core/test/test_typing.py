"""The core's annotations hold: ``mypy --strict`` finds nothing in the package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "surface_following_core"


def test_the_package_declares_its_annotations_with_py_typed() -> None:
    assert (PACKAGE / "py.typed").is_file()


def test_mypy_strict_reports_no_error_in_the_core(tmp_path: Path) -> None:
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--strict",
            "--no-color-output",
            "--cache-dir",
            str(tmp_path / "mypy_cache"),
            str(PACKAGE),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
