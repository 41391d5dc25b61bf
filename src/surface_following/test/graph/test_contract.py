"""The graph's contract: consistent in itself, and what the four real nodes create.

The nodes are constructed in this process from config/paper.yaml (``--params-file``, as
they are started) on a ROS domain of their own; their publishers and subscriptions are
then compared with the contract's rows (topic, message type, QoS).
"""

from __future__ import annotations

import os
import typing
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.node import Node

from surface_following.graph import contract, topics
from surface_following.nodes import managed
from surface_following.nodes.arm_sim import ArmSimNode
from surface_following.nodes.ft_sensor import FtSensorNode
from surface_following.nodes.phase_supervisor import PhaseSupervisorNode
from surface_following.nodes.surface_controller import SurfaceControllerNode
from surface_following.params import settings
from surface_following.run.isolation import claim_domain_id

CONFIG = Path(__file__).resolve().parents[4] / "config" / "paper.yaml"
NODE_CLASSES: dict[str, type[Node]] = {
    contract.ARM_SIM: ArmSimNode,
    contract.FT_SENSOR: FtSensorNode,
    contract.PHASE_SUPERVISOR: PhaseSupervisorNode,
    contract.SURFACE_CONTROLLER: SurfaceControllerNode,
}
# Endpoints that are not the graph's data: every rclpy node's own, and the match reports
# that arm_sim reads to start (graph/matching.py).
ROS_OWN_TOPICS = {"/parameter_events", "/rosout", contract.MATCHES}


def type_name(message_type: type) -> str:
    """``package/msg/Name`` of a generated message class."""
    return f"{message_type.__module__.split('.')[0]}/msg/{message_type.__name__}"


# ------------------------------------------------------------------ the table itself


def test_every_topic_has_one_row_and_a_known_publisher_subscribers_qos_and_rate() -> None:
    names = [topic.name for topic in contract.TOPICS]
    assert len(names) == len(set(names))
    assert set(contract.BY_NAME) == set(names)
    rates = set(typing.get_args(contract.Rate))
    for topic in contract.TOPICS:
        assert topic.publisher in contract.NODES, topic.name
        assert set(topic.subscribers) <= set(contract.NODES) - {topic.publisher}, topic.name
        assert topic.qos in topics.PROFILES, topic.name
        assert topic.rate in rates, topic.name


def test_every_type_name_resolves_to_the_message_class_of_that_name() -> None:
    for topic in contract.TOPICS:
        message_type = topics.MESSAGE_TYPES[topic.type_name]
        assert type_name(message_type) == topic.type_name
        assert topics.message_type(topic.name) is message_type
        assert topics.profile(topic.name) is topics.PROFILES[topic.qos]


def test_each_topic_is_published_by_exactly_one_node() -> None:
    published = [topic.name for node in contract.NODES for topic in contract.published_by(node)]
    assert sorted(published) == sorted(topic.name for topic in contract.TOPICS)


def test_subscribed_by_lists_the_topics_whose_subscribers_name_the_node() -> None:
    for node in contract.NODES:
        for topic in contract.TOPICS:
            assert (topic in contract.subscribed_by(node)) == (node in topic.subscribers)


def test_the_start_gate_waits_for_every_subscriber_of_every_subscribed_topic() -> None:
    gate = contract.start_gate()
    for name, (publishers, subscribers) in gate.items():
        assert publishers == 1
        assert subscribers == len(contract.BY_NAME[name].subscribers)
    # /clock only sets the nodes' log time (best effort): the lockstep goes by stamps
    subscribed = {topic.name for topic in contract.TOPICS if topic.subscribers}
    assert set(gate) == subscribed - {contract.CLOCK}
    assert gate == topics.LOCKSTEP_MATCHES


def test_the_clock_is_subscribed_by_exactly_the_sim_time_nodes() -> None:
    assert contract.BY_NAME[contract.CLOCK].subscribers == contract.SIM_TIME_NODES
    assert set(contract.SIM_TIME_NODES) <= set(contract.NODES)


def test_a_topic_sent_on_change_is_latched_and_only_those() -> None:
    for topic in contract.TOPICS:
        assert (topic.rate == "change") == (topic.qos == "latched"), topic.name


def test_the_bag_topics_split_into_required_and_optional() -> None:
    rows = (*contract.TOPICS, *contract.EVERY_NODE_TOPICS)
    required = set(contract.required_in_bag())
    optional = {topic.name for topic in rows if topic.in_bag == "optional"}
    assert required
    assert optional
    assert not required & optional
    assert required | optional == set(contract.bag_types())
    assert contract.bag_types() == {topic.name: topic.type_name for topic in rows}


def test_diagnostics_is_a_row_of_every_node_optional_in_a_bag_and_global() -> None:
    (row,) = contract.EVERY_NODE_TOPICS
    assert row.name == contract.DIAGNOSTICS == "/diagnostics"
    assert row.type_name == "diagnostic_msgs/msg/DiagnosticArray"
    assert row.name not in contract.BY_NAME  # no one publisher: not a per-step topic
    assert row.name not in contract.start_gate()
    assert row.in_bag == "optional"
    assert contract.bag_types()[row.name] == row.type_name
    assert topics.GRAPH[row.name] == (
        topics.MESSAGE_TYPES[row.type_name],
        topics.PROFILES[row.qos],
    )
    assert topics.relative(row.name) == row.name  # like diagnostic_updater: never namespaced
    declared = {spec.name for spec in settings.SHARED}
    assert row.period in declared  # every node declares the period


def test_only_the_ft_streams_have_a_first_step_or_sample_stamps() -> None:
    for topic in contract.TOPICS:
        if topic.first_step is not None or topic.sample_stamps:
            assert topic.rate == "ft", topic.name


# ------------------------------------------------------------------ the real nodes


@pytest.fixture(scope="module")
def nodes() -> Iterator[dict[str, Node]]:
    """The four real nodes in this process, parameters from config/paper.yaml."""
    domain_id = claim_domain_id(set_environment=False)
    with pytest.MonkeyPatch.context() as patch:
        if "ROS_AUTOMATIC_DISCOVERY_RANGE" not in os.environ:
            patch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        rclpy.init(args=["--ros-args", "--params-file", str(CONFIG)], domain_id=domain_id)
    made: dict[str, Node] = {}
    try:
        for name, node_class in NODE_CLASSES.items():
            made[name] = node_class()
            if isinstance(made[name], managed.ManagedNode):
                managed.autostart(made[name])  # configured as at its start: the endpoints
        yield made
    finally:
        for node in made.values():
            node.destroy_node()
        rclpy.try_shutdown()


@pytest.mark.parametrize("name", contract.NODES)
def test_the_node_publishes_its_contract_topics_with_their_type_and_qos(
    nodes: dict[str, Node], name: str
) -> None:
    node = nodes[name]
    assert node.get_name() == name
    actual = {
        publisher.topic_name: (publisher.msg_type, publisher.qos_profile)
        for publisher in node.publishers
        if publisher.topic_name not in ROS_OWN_TOPICS
    }
    expected = {
        topic.name: (topics.MESSAGE_TYPES[topic.type_name], topics.PROFILES[topic.qos])
        for topic in (*contract.published_by(name), *contract.EVERY_NODE_TOPICS)
    }
    assert actual == expected


@pytest.mark.parametrize("name", contract.NODES)
def test_the_node_subscribes_its_contract_topics_with_their_type_and_qos(
    nodes: dict[str, Node], name: str
) -> None:
    node = nodes[name]
    actual = {
        subscription.topic_name: subscription
        for subscription in node.subscriptions
        if subscription.topic_name not in ROS_OWN_TOPICS
    }
    expected = {topic.name: topic for topic in contract.subscribed_by(name)}
    assert sorted(actual) == sorted(expected)
    for topic_name, subscription in actual.items():
        assert subscription.msg_type is topics.MESSAGE_TYPES[expected[topic_name].type_name]
        if topic_name != contract.CLOCK:  # rclpy's time source picks its own QoS
            assert subscription.qos_profile == topics.PROFILES[expected[topic_name].qos]


@pytest.mark.parametrize("name", contract.NODES)
def test_the_sim_time_nodes_are_those_that_run_on_the_clock(
    nodes: dict[str, Node], name: str
) -> None:
    use_sim_time = nodes[name].get_parameter("use_sim_time").value
    assert use_sim_time == (name in contract.SIM_TIME_NODES)
