"""QoS overrides on the sensor and command topics: rclpy's ``qos_overrides.*`` parameters,
refused where the lockstep cannot run with them, accepted free-running.

The rule (``qos.override_refusal``) is checked on its own, then on real nodes built in this
process from config/paper.yaml plus a parameter file with a nested ``qos_overrides``
section (as a user writes it), through preflight (``merge``) and through the node's own
start (``node_main``: exit code 2 and one line).
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.qos import QoSReliabilityPolicy
from rclpy.qos_overriding_options import InvalidQosOverridesError

from surface_following.graph import qos, topics
from surface_following.nodes import managed
from surface_following.nodes.ft_sensor import FtSensorNode
from surface_following.params import preflight
from surface_following.params.parameters import ParameterError
from surface_following.run.bringup import executable
from surface_following.run.isolation import claim_domain_id

CONFIG = Path(__file__).resolve().parents[4] / "config" / "paper.yaml"
RAW_RELIABILITY = "qos_overrides./ft_sensor/raw.subscription.reliability"


def overrides_file(
    tmp_path: Path, pacing: str, policies: dict, topic: str = topics.FT_RAW
) -> Path:
    """A parameter file for ft_sensor: ``pacing`` and a nested ``qos_overrides`` section."""
    document = {
        "/**": {"ros__parameters": {"pacing": pacing}},
        "ft_sensor": {"ros__parameters": {"qos_overrides": {topic: {"subscription": policies}}}},
    }
    path = tmp_path / "qos.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


@contextmanager
def ros_context(params_file: Path) -> Iterator[None]:
    """rclpy initialised as a node process would be: config/paper.yaml, then ``params_file``."""
    domain_id = claim_domain_id(set_environment=False)
    args = ["--ros-args", "--params-file", str(CONFIG), "--params-file", str(params_file)]
    rclpy.init(args=args, domain_id=domain_id)
    try:
        yield
    finally:
        rclpy.try_shutdown()


def raw_subscription(node):
    (subscription,) = [s for s in node.subscriptions if s.topic_name == topics.FT_RAW]
    return subscription


# ------------------------------------------------------------------ the rule


@pytest.mark.parametrize(
    ("key", "value", "pacing", "refused_for"),
    [
        (RAW_RELIABILITY, "best_effort", "lockstep", "the lockstep needs every message"),
        (RAW_RELIABILITY, "best_effort", "wall", None),
        (RAW_RELIABILITY, "reliable", "lockstep", None),
        (RAW_RELIABILITY, "maybe", "wall", "must be one of ['reliable', 'best_effort']"),
        ("qos_overrides./ft_sensor/raw.subscription.depth", 5, "lockstep", "a depth >= 10"),
        ("qos_overrides./ft_sensor/raw.subscription.depth", 5, "wall", None),
        ("qos_overrides./ft_sensor/raw.subscription.depth", 0, "wall", "an integer >= 1"),
        ("qos_overrides./ft_sensor/raw.subscription.lifespan", 5, "wall", "the policy must be"),
        ("qos_overrides./ft_sensor/raw.reader.depth", 5, "wall", "<publisher|subscription>"),
    ],
)
def test_an_override_is_refused_only_where_the_pacing_cannot_run_with_it(
    key: str, value: object, pacing: str, refused_for: str | None
) -> None:
    refusal = qos.override_refusal(key, value, pacing)
    if refused_for is None:
        assert refusal is None
    else:
        assert refusal is not None
        assert refused_for in refusal
        assert key in refusal


# ------------------------------------------------------------------ a real node


def configured(node: FtSensorNode) -> FtSensorNode:
    """``node`` configured and activated as at its start (its endpoints exist from
    configure on; a refused override is raised as ``run_nodes`` raises it)."""
    managed.autostart(node)
    return node


def test_a_best_effort_raw_subscription_is_taken_free_running(tmp_path: Path) -> None:
    policies = {"reliability": "best_effort", "depth": 50}
    with ros_context(overrides_file(tmp_path, "wall", policies)):
        node = configured(FtSensorNode())
        try:
            profile = raw_subscription(node).qos_profile
            assert profile.reliability == QoSReliabilityPolicy.BEST_EFFORT
            assert profile.depth == 50
            assert node.get_parameter(RAW_RELIABILITY).value == "best_effort"
            assert topics.unused_qos_overrides(node) == []
        finally:
            node.destroy_node()


def test_an_override_leaves_the_contracts_profiles_as_they_are(tmp_path: Path) -> None:
    """rclpy writes overrides into the profile it is given: a shared one would carry a
    best-effort override to every endpoint created after it (a composed process)."""
    policies = {"reliability": "best_effort", "depth": 50}
    with ros_context(overrides_file(tmp_path, "wall", policies)):
        node = configured(FtSensorNode())
        node.destroy_node()
    for topic in (topics.FT_RAW, topics.JOINT_STATES, topics.FT_WRENCH):
        assert topics.profile(topic).reliability == QoSReliabilityPolicy.RELIABLE, topic
        assert topics.profile(topic).depth == 1000, topic


def test_a_best_effort_raw_subscription_is_refused_in_lockstep(tmp_path: Path) -> None:
    path = overrides_file(tmp_path, "lockstep", {"reliability": "best_effort"})
    refused = pytest.raises(InvalidQosOverridesError, match="the lockstep needs every message")
    with ros_context(path), refused:
        configured(FtSensorNode())


def test_an_override_for_a_topic_without_overrides_fails_the_configure(tmp_path: Path) -> None:
    path = overrides_file(tmp_path, "wall", {"depth": 20}, topic=topics.FT_TEMPERATURE)
    with ros_context(path):
        node = FtSensorNode()
        try:
            with pytest.raises(ParameterError) as refused:
                managed.autostart(node)
            message = str(refused.value)
            assert "qos_overrides./ft_sensor/temperature.subscription.depth" in message
            overridable = sorted(
                [("subscription", topics.JOINT_STATES), ("subscription", topics.FT_RAW)]
            )
            assert f"overridable: {overridable}" in message
            assert node.lifecycle_state == "unconfigured"
            subscribed = {s.topic_name for s in node.subscriptions}  # /clock: use_sim_time
            assert subscribed == {topics.CLOCK}  # the configure's endpoints are released
        finally:
            node.destroy_node()


# ------------------------------------------------------------------ before and at start


def test_preflight_reads_the_nested_section_and_refuses_best_effort_in_lockstep(
    tmp_path: Path,
) -> None:
    path = overrides_file(tmp_path, "lockstep", {"reliability": "best_effort"})
    with pytest.raises(ParameterError) as caught:
        preflight.check([CONFIG, path])
    message = str(caught.value)
    assert f"{path} [ft_sensor]" in message
    assert f"{RAW_RELIABILITY} = best_effort" in message
    preflight.check([CONFIG, overrides_file(tmp_path, "wall", {"reliability": "best_effort"})])


def test_the_node_started_with_a_refused_override_exits_2_with_one_line(tmp_path: Path) -> None:
    path = overrides_file(tmp_path, "lockstep", {"reliability": "best_effort"})
    environment = {**os.environ, "ROS_DOMAIN_ID": str(claim_domain_id(set_environment=False))}
    done = subprocess.run(
        [
            str(executable("ft_sensor")),
            "--ros-args",
            "--params-file",
            str(CONFIG),
            "--params-file",
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=environment,
    )
    assert done.returncode == 2, done.stderr
    assert "error: " in done.stderr
    assert "the lockstep needs every message" in done.stderr
    assert "Traceback" not in done.stderr
