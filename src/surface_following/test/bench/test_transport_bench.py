"""The transport benchmark's flow table against the real graph (topics.py, nodes, config)."""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest
import yaml

from surface_following.bench import transport_bench as tb
from surface_following.graph import conversions, qos, topics
from surface_following.graph.lockstep import LockstepTiming

CONFIG = Path(__file__).resolve().parents[4] / "config" / "paper.yaml"
MS = 1_000_000


def node_endpoints(module: str) -> dict[str, list]:
    """Publishers (attribute, type, topic, QoS) and subscriptions (type, topic, QoS) of a node
    module, and its topics in the order of its first ``.publish`` call, read from its AST."""
    origin = importlib.util.find_spec(f"surface_following.nodes.{module}").origin
    tree = ast.parse(Path(origin).read_text(encoding="utf-8"))
    publishers, subscriptions, publish_calls = [], [], []
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Call):
            call = node.value
            if isinstance(call.func, ast.Attribute) and call.func.attr == "create_publisher":
                type_name, topic, profile = (call.args[0], call.args[1], call.args[-1])
                publishers.append(
                    (
                        node.targets[0].attr,
                        type_name.id,
                        getattr(topics, topic.attr),
                        getattr(qos, profile.id),
                    )
                )
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "create_subscription"
        ):
            type_name, topic, profile = node.args[0], node.args[1], node.args[-1]
            subscriptions.append((type_name.id, getattr(topics, topic.attr), profile.id))
        if (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "publish"
            and isinstance(node.func.value, ast.Attribute)
        ):
            publish_calls.append((node.lineno, node.col_offset, node.func.value.attr))
    by_attribute = {attribute: topic for attribute, _, topic, _ in publishers}
    order: list[str] = []
    for _, _, attribute in sorted(publish_calls):
        if by_attribute[attribute] not in order:
            order.append(by_attribute[attribute])
    return {"publishers": publishers, "subscriptions": subscriptions, "order": order}


def test_the_table_covers_every_graph_topic_once_with_its_type() -> None:
    names = [flow.topic for flow in tb.FLOWS]
    assert sorted(names) == sorted(topics.GRAPH)
    assert len(names) == len(set(names))
    for flow in tb.FLOWS:
        assert flow.publisher in tb.WORKER_NAMES
        assert set(flow.subscribers) <= set(tb.WORKER_NAMES) - {flow.publisher}


def test_the_subscribers_match_the_lockstep_matches() -> None:
    subscribed = {flow.topic: (1, len(flow.subscribers)) for flow in tb.FLOWS if flow.subscribers}
    assert {t: m for t, m in subscribed.items() if t != topics.CLOCK} == topics.LOCKSTEP_MATCHES
    expected = tb.expected_matches()
    for topic, matches in topics.LOCKSTEP_MATCHES.items():
        assert expected[topic] == matches
    with_recorder = tb.expected_matches(recorder=True)
    assert sorted(with_recorder) == sorted(topics.GRAPH)
    for topic, (publishers, subscribers) in with_recorder.items():
        assert (publishers, subscribers - 1) == subscribed.get(topic, (1, 0))


@pytest.mark.parametrize("node", tb.WORKER_NAMES)
def test_the_table_matches_the_node_module(node: str) -> None:
    found = node_endpoints(node)
    published = {topic: (kind, profile) for _, kind, topic, profile in found["publishers"]}
    flows = tb.flows_of(node)
    assert set(published) == {flow.topic for flow in flows}
    for topic, (type_name, profile) in published.items():
        assert type_name == topics.GRAPH[topic][0].__name__
        assert profile == topics.GRAPH[topic][1]
    per_step = [flow.topic for flow in flows if flow.every_steps != 0]
    assert [topic for topic in found["order"] if topic in per_step] == per_step  # in order
    subscribed = {topic for _, topic, _ in found["subscriptions"]}
    for type_name, topic, _ in found["subscriptions"]:
        assert type_name == topics.GRAPH[topic][0].__name__
    table = {flow.topic for flow in tb.FLOWS if node in flow.subscribers}
    assert subscribed == table - {topics.CLOCK}


def test_sim_time_nodes_and_rates_are_those_of_the_paper_config() -> None:
    document = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))
    sim_time = {
        name
        for name, section in document.items()
        if name != "/**" and section["ros__parameters"].get("use_sim_time")
    }
    clock = next(flow for flow in tb.FLOWS if flow.topic == topics.CLOCK)
    assert sim_time == set(clock.subscribers) == set(tb.SIM_TIME_NODES)
    shared = document["/**"]["ros__parameters"]
    assert shared["servo_rate_hz"] == tb.SERVO_RATE_HZ
    assert shared["ft_rate_hz"] == tb.FT_RATE_HZ
    assert shared["temperature_rate_hz"] == tb.TEMPERATURE_RATE_HZ
    assert document["arm_sim"]["ros__parameters"]["clock_rate_hz"] == tb.CLOCK_RATE_HZ


def test_per_step_counts_and_stamps_follow_the_lockstep_contract() -> None:
    counts = tb.expected_counts(300)
    assert counts[topics.JOINT_STATES] == 300
    assert counts[topics.FT_RAW] == 3 * 299  # step 0 has no sample
    assert counts[topics.FT_WRENCH] == 1 + 3 * 299  # step 0 answered with a zero wrench
    assert counts[topics.FT_WRENCH_SERVO] == 300
    assert counts[topics.FT_TEMPERATURE] == 3
    assert counts[topics.CLOCK] == 30 + 1  # every 10th step and the last one
    assert counts[topics.PHASE] == counts[topics.WALL_ESTIMATE] == 1
    timing = LockstepTiming.from_rates(1000.0, 3000.0, 10.0)
    raw = next(flow for flow in tb.FLOWS if flow.topic == topics.FT_RAW)
    assert raw.stamps(0, 299) == []
    assert raw.stamps(1, 299) == [333_333, 666_666, MS]
    assert {timing.sampled_during(s) for s in raw.stamps(5, 299)} == {4 * MS}
    temperature = next(flow for flow in tb.FLOWS if flow.topic == topics.FT_TEMPERATURE)
    for k in (0, 1, 99, 100, 250):
        due = timing.temperature_due(timing.step_stamp(k))
        assert temperature.count_at(k, 299) == int(due)


def test_prebuilt_messages_have_the_graph_types_and_realistic_shapes() -> None:
    messages = tb._prebuilt_messages()
    assert sorted(messages) == sorted(topics.GRAPH)
    for topic, message in messages.items():
        assert isinstance(message, topics.GRAPH[topic][0])
    joints = conversions.joint_sample(messages[topics.JOINT_STATES])
    assert len(joints.position) == len(joints.velocity) == len(joints.effort) == 2
    status = conversions.status_from_message(messages[topics.SUPERVISOR_STATUS])
    assert status.phase.value == "CONSTRAINED"
    keys = {kv.key for kv in messages[topics.SUPERVISOR_STATUS].status[0].values}
    assert {"reason", "wall_shift_m", "impact_stamp_ns", "normal_force_n"} <= keys


def test_bad_arguments_fail_before_anything_starts() -> None:
    with pytest.raises(ValueError, match="executor"):
        tb.run_ceiling(100, executor="multi")
    with pytest.raises(ValueError, match="cycles"):
        tb.run_ceiling(1)
    with pytest.raises(ValueError, match="lever 'fewer' is not one of"):
        tb.run_ceiling(100, levers=["fewer"])


def test_the_graph_traffic_is_sixteen_messages_per_step() -> None:
    # 1 joint state + 3 raw + 2 ground truth + 3 filtered + 1 servo wrench + 1 status
    # + 1 command + 4 plots; in 1000 steps also 10 temperatures, 101 /clock, 3 latched
    # messages, and step 0 has no raw sample (−3) and one zero wrench (−2)
    extra = (10 + 101 + 3 - 3 - 2) / 1000
    assert tb.messages_per_step(1000) == pytest.approx(16 + extra)


@pytest.mark.parametrize(
    ("levers", "fewer_per_step"),
    [
        (["merge_controller_plots"], 3),
        (["merge_ground_truth"], 1),
        (["batch_ft"], 4),
        (["merge_controller_plots", "merge_ground_truth", "batch_ft"], 8),
    ],
)
def test_each_lever_removes_its_messages_and_keeps_the_lockstep_topics(
    levers: list[str], fewer_per_step: int
) -> None:
    flows = tb.lever_flows(levers)
    saved = tb.messages_per_step(1000) - tb.messages_per_step(1000, flows)
    assert saved == pytest.approx(fewer_per_step, abs=0.01)
    # what the lockstep waits for is unchanged: the same subscribed topics and subscribers
    assert tb.expected_matches(flows=flows) == tb.expected_matches()
    counts = tb.expected_counts(300, flows)
    assert counts[topics.JOINT_STATES] == counts[topics.JOINT_COMMANDS] == 300


def test_a_batched_sample_carries_the_stamp_the_lockstep_gates_on() -> None:
    raw = next(f for f in tb.lever_flows(["batch_ft"]) if f.topic == topics.FT_RAW)
    filtered = next(f for f in tb.lever_flows(["batch_ft"]) if f.topic == topics.FT_WRENCH)
    assert raw.stamps(0, 299) == []
    assert raw.stamps(1, 299) == [MS]  # the last of the step's three samples
    assert raw.stamps(7, 299) == [7 * MS]
    assert filtered.stamps(0, 299) == [0]
