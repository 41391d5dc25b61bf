"""Fixtures of the node tests: the real nodes are constructed in the test process."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy

from surface_following.run.isolation import claim_domain_id

CONFIG = Path(__file__).resolve().parents[4] / "config" / "paper.yaml"


@pytest.fixture(scope="module")
def ros() -> Iterator[None]:
    """rclpy initialised with config/paper.yaml (:data:`CONFIG`) on a domain of this test's
    own, as the nodes are started (``--params-file``)."""
    domain_id = claim_domain_id(set_environment=False)
    with pytest.MonkeyPatch.context() as patch:
        if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ:
            patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        rclpy.init(args=["--ros-args", "--params-file", str(CONFIG)], domain_id=domain_id)
    yield
    rclpy.try_shutdown()
