"""Every pytest session of the integration tests runs in a ROS domain of its own."""

from __future__ import annotations

import pytest

from surface_following.run.isolation import claim_domain_id


def pytest_configure(config: pytest.Config) -> None:
    claim_domain_id()
