"""Tests of the inspection tools' view of the graph: the reader QoS and topic names."""

from __future__ import annotations

from types import SimpleNamespace

from rclpy.qos import QoSDurabilityPolicy, QoSReliabilityPolicy

from surface_following.cli.inspect_graph import absolute, is_hidden, reader_qos
from surface_following.graph.qos import LATCHED, LOCKSTEP


def offer(profile):
    return SimpleNamespace(qos_profile=profile)


def test_the_reader_qos_matches_every_publisher_and_gets_latched_history() -> None:
    latched = reader_qos([offer(LATCHED)], depth=10)
    assert latched.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
    assert latched.reliability == QoSReliabilityPolicy.RELIABLE
    mixed = reader_qos([offer(LATCHED), offer(LOCKSTEP)], depth=10)
    assert mixed.durability == QoSDurabilityPolicy.VOLATILE
    best_effort = LOCKSTEP.__class__(depth=1, reliability=QoSReliabilityPolicy.BEST_EFFORT)
    assert (
        reader_qos([offer(LOCKSTEP), offer(best_effort)], depth=10).reliability
        == QoSReliabilityPolicy.BEST_EFFORT
    )
    assert reader_qos([], depth=10).reliability == QoSReliabilityPolicy.BEST_EFFORT


def test_names_below_an_underscore_are_hidden_and_relative_names_become_absolute() -> None:
    assert is_hidden("/_sf_inspect_12/parameter_events")
    assert is_hidden("/arm_sim/_internal")
    assert not is_hidden("/joint_states")
    assert absolute("joint_states") == "/joint_states"
    assert absolute("/joint_states") == "/joint_states"
