"""Fixtures shared by the report's tests: one synthetic run's bag (see ``synthetic_bag``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import synthetic_bag as sb


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    """A bag of the synthetic run, written once per test module."""
    return sb.write_bag(tmp_path_factory.mktemp("single") / "run")
