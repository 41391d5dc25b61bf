"""Which ROS domain a run uses: --domain-id, else $ROS_DOMAIN_ID, else a claimed free one."""

from __future__ import annotations

import os

import pytest

from surface_following.run.isolation import DomainClaimError, choose_domain_id, domain_is_claimed


def test_the_users_ros_domain_id_is_used_when_no_option_is_given(monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert choose_domain_id() == 42


def test_an_explicit_domain_wins_over_the_environment_and_is_exported(monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert choose_domain_id(7) == 7
    assert os.environ["ROS_DOMAIN_ID"] == "7"


def test_without_either_a_free_domain_is_claimed_for_this_process(monkeypatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    domain = choose_domain_id()
    assert domain_is_claimed(domain)


@pytest.mark.parametrize("text", ["forty-two", "1.5"])
def test_a_ros_domain_id_that_is_not_an_integer_is_named_in_the_error(monkeypatch, text) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", text)
    with pytest.raises(DomainClaimError, match=f"ROS_DOMAIN_ID='{text}'"):
        choose_domain_id()


def test_a_domain_outside_the_ports_range_is_refused(monkeypatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    with pytest.raises(DomainClaimError, match="233"):
        choose_domain_id(233)
