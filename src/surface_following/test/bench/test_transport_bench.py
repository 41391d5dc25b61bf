"""The transport benchmark's flow table against the real graph (the contract, config)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from surface_following.bench import transport_bench as tb
from surface_following.bench import transport_flows as tf
from surface_following.bench import transport_worker
from surface_following.graph import contract, conversions, topics
from surface_following.graph.lockstep import LockstepTiming

CONFIG = Path(__file__).resolve().parents[4] / "config" / "paper.yaml"
MS = 1_000_000


def test_the_table_covers_every_graph_topic_once_with_its_type() -> None:
    names = [flow.topic for flow in tf.FLOWS]
    per_step = set(topics.GRAPH) - {t.name for t in contract.EVERY_NODE_TOPICS}
    assert sorted(names) == sorted(per_step)  # /diagnostics: ~1 Hz per node, not modelled
    assert len(names) == len(set(names))
    for flow in tf.FLOWS:
        assert flow.publisher in tf.WORKER_NAMES
        assert set(flow.subscribers) <= set(tf.WORKER_NAMES) - {flow.publisher}


def test_the_subscribers_match_the_lockstep_matches() -> None:
    subscribed = {flow.topic: (1, len(flow.subscribers)) for flow in tf.FLOWS if flow.subscribers}
    assert {t: m for t, m in subscribed.items() if t != topics.CLOCK} == topics.LOCKSTEP_MATCHES
    expected = tf.expected_matches()
    for topic, matches in topics.LOCKSTEP_MATCHES.items():
        assert expected[topic] == matches
    with_recorder = tf.expected_matches(recorder=True)
    assert sorted(with_recorder) == sorted(t.name for t in contract.TOPICS)
    for topic, (publishers, subscribers) in with_recorder.items():
        assert (publishers, subscribers - 1) == subscribed.get(topic, (1, 0))


def test_each_flow_is_its_contract_row_in_the_contract_order() -> None:
    assert [flow.topic for flow in tf.FLOWS] == [topic.name for topic in contract.TOPICS]
    for flow, topic in zip(tf.FLOWS, contract.TOPICS, strict=True):
        assert flow.publisher == topic.publisher
        assert flow.subscribers == topic.subscribers
        assert flow.step_0 == topic.first_step
        assert flow.sample_stamps == topic.sample_stamps
        assert flow.also_last == topic.also_last
    assert tf.WORKER_NAMES == contract.NODES


def test_the_named_rates_follow_the_timing_they_are_resolved_with() -> None:
    timing = LockstepTiming.from_rates(500.0, 2000.0, 5.0)
    flows = {flow.topic: flow for flow in tf.contract_flows(timing, clock_every_steps=25)}
    assert (flows[topics.JOINT_STATES].per_step, flows[topics.JOINT_STATES].every_steps) == (1, 1)
    assert (flows[topics.FT_RAW].per_step, flows[topics.FT_RAW].every_steps) == (4, 1)
    assert flows[topics.FT_TEMPERATURE].every_steps == 100
    assert flows[topics.CLOCK].every_steps == 25
    assert flows[topics.PHASE].every_steps == 0
    assert flows[topics.FT_RAW].stamps(1, 99, timing.servo_period_ns) == [
        500_000,
        1_000_000,
        1_500_000,
        2_000_000,
    ]


def test_sim_time_nodes_and_rates_are_those_of_the_paper_config() -> None:
    document = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))
    sim_time = {
        name
        for name, section in document.items()
        if name != "/**" and section["ros__parameters"].get("use_sim_time")
    }
    clock = next(flow for flow in tf.FLOWS if flow.topic == topics.CLOCK)
    assert sim_time == set(clock.subscribers) == set(tf.SIM_TIME_NODES)
    shared = document["/**"]["ros__parameters"]
    assert shared["servo_rate_hz"] == tf.SERVO_RATE_HZ
    assert shared["ft_rate_hz"] == tf.FT_RATE_HZ
    assert shared["temperature_rate_hz"] == tf.TEMPERATURE_RATE_HZ
    assert document["arm_sim"]["ros__parameters"]["clock_rate_hz"] == tf.CLOCK_RATE_HZ


def test_per_step_counts_and_stamps_follow_the_lockstep_contract() -> None:
    counts = tf.expected_counts(300)
    assert counts[topics.JOINT_STATES] == 300
    assert counts[topics.FT_RAW] == 3 * 299  # step 0 has no sample
    assert counts[topics.FT_WRENCH] == 1 + 3 * 299  # step 0 answered with a zero wrench
    assert counts[topics.FT_WRENCH_SERVO] == 300
    assert counts[topics.FT_TEMPERATURE] == 3
    assert counts[topics.CLOCK] == 30 + 1  # every 10th step and the last one
    assert counts[topics.PHASE] == counts[topics.WALL_ESTIMATE] == 1
    timing = LockstepTiming.from_rates(1000.0, 3000.0, 10.0)
    raw = next(flow for flow in tf.FLOWS if flow.topic == topics.FT_RAW)
    assert raw.stamps(0, 299) == []
    assert raw.stamps(1, 299) == [333_333, 666_666, MS]
    assert {timing.sampled_during(s) for s in raw.stamps(5, 299)} == {4 * MS}
    temperature = next(flow for flow in tf.FLOWS if flow.topic == topics.FT_TEMPERATURE)
    for k in (0, 1, 99, 100, 250):
        due = timing.temperature_due(timing.step_stamp(k))
        assert temperature.count_at(k, 299) == int(due)


def test_prebuilt_messages_have_the_graph_types_and_realistic_shapes() -> None:
    messages = transport_worker._prebuilt_messages()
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
    assert tf.messages_per_step(1000) == pytest.approx(16 + extra)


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
    flows = tf.lever_flows(levers)
    saved = tf.messages_per_step(1000) - tf.messages_per_step(1000, flows)
    assert saved == pytest.approx(fewer_per_step, abs=0.01)
    # what the lockstep waits for is unchanged: the same subscribed topics and subscribers
    assert tf.expected_matches(flows=flows) == tf.expected_matches()
    counts = tf.expected_counts(300, flows)
    assert counts[topics.JOINT_STATES] == counts[topics.JOINT_COMMANDS] == 300


def test_a_batched_sample_carries_the_stamp_the_lockstep_gates_on() -> None:
    raw = next(f for f in tf.lever_flows(["batch_ft"]) if f.topic == topics.FT_RAW)
    filtered = next(f for f in tf.lever_flows(["batch_ft"]) if f.topic == topics.FT_WRENCH)
    assert raw.stamps(0, 299) == []
    assert raw.stamps(1, 299) == [MS]  # the last of the step's three samples
    assert raw.stamps(7, 299) == [7 * MS]
    assert filtered.stamps(0, 299) == [0]
