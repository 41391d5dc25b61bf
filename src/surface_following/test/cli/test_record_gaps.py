"""Which topics `record` counts lost messages on (publication-sequence gaps)."""

from __future__ import annotations

from surface_following.cli.record import counts_sequence_gaps
from surface_following.graph import topics


def test_gaps_are_counted_on_a_graph_topic_with_one_publisher_only() -> None:
    assert counts_sequence_gaps(topics.JOINT_STATES, 1)
    assert not counts_sequence_gaps(topics.JOINT_STATES, 2)


def test_no_gap_is_counted_on_a_topic_that_every_node_publishes() -> None:
    # the recorder may see only its own /parameter_events publisher when it subscribes;
    # the nodes' events then interleave several publishers' sequence numbers
    assert not counts_sequence_gaps("/parameter_events", 1)
    assert not counts_sequence_gaps("/rosout", 1)
