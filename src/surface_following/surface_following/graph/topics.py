"""The graph's topics for rclpy: message classes and QoS profiles, from ``contract.py``.

The nodes create their publishers and subscriptions with :func:`create_publisher` and
:func:`create_subscription`, so that a node's endpoint cannot differ from its row of the
contract in type or QoS.

Names: the contract holds each topic's default path (``/ft_sensor/raw``). A node creates
its endpoint with the :func:`relative` name (``ft_sensor/raw``), so that the node's
namespace (``-r __ns:=/robot1``) and remapping rules (``-r /ft_sensor/raw:=/driver/raw``)
apply as to any ROS node; in the root namespace without rules it is the default path.
Whoever counts endpoints (the start gates) resolves the names through a node that has the
same rules (:func:`resolved_gate`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from enum import Enum
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.qos_overriding_options import QosCallbackResult, QoSOverridingOptions
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import String

from surface_following.graph import contract
from surface_following.graph.contract import (
    ARM_SAFETY,
    BETA_HAT,
    CLOCK,
    DESIRED_TIP,
    DIAGNOSTICS,
    FT_RAW,
    FT_TEMPERATURE,
    FT_WRENCH,
    FT_WRENCH_SERVO,
    JOINT_COMMANDS,
    JOINT_STATES,
    MATCHES,
    NORMAL,
    PHASE,
    START_SERVICE,
    SUPERVISOR_STATUS,
    TRACKING_ERROR,
    TRUE_CONTACT,
    TRUE_TIP,
    WALL_ESTIMATE,
)
from surface_following.graph.qos import DIAGNOSTICS as DIAGNOSTICS_QOS
from surface_following.graph.qos import (
    LATCHED,
    LOCKSTEP,
    OVERRIDE_POLICIES,
    OVERRIDE_PREFIX,
    override_name,
    override_refusal,
)

__all__ = [
    "ARM_SAFETY",
    "BETA_HAT",
    "CLOCK",
    "DESIRED_TIP",
    "DIAGNOSTICS",
    "FT_RAW",
    "FT_TEMPERATURE",
    "FT_WRENCH",
    "FT_WRENCH_SERVO",
    "GRAPH",
    "JOINT_COMMANDS",
    "JOINT_STATES",
    "LOCKSTEP_MATCHES",
    "MATCHES",
    "NORMAL",
    "PHASE",
    "START_SERVICE",
    "SUPERVISOR_STATUS",
    "TRACKING_ERROR",
    "TRUE_CONTACT",
    "TRUE_TIP",
    "WALL_ESTIMATE",
    "create_publisher",
    "create_subscription",
    "message_type",
    "missing_matches",
    "profile",
    "relative",
    "resolved",
    "resolved_gate",
]

MESSAGE_TYPES: dict[str, type] = {
    "diagnostic_msgs/msg/DiagnosticArray": DiagnosticArray,
    "geometry_msgs/msg/PointStamped": PointStamped,
    "geometry_msgs/msg/PoseStamped": PoseStamped,
    "geometry_msgs/msg/Vector3Stamped": Vector3Stamped,
    "geometry_msgs/msg/WrenchStamped": WrenchStamped,
    "rosgraph_msgs/msg/Clock": Clock,
    "sensor_msgs/msg/JointState": JointState,
    "sensor_msgs/msg/Temperature": Temperature,
    "std_msgs/msg/String": String,
}
PROFILES: dict[str, QoSProfile] = {
    "lockstep": LOCKSTEP,
    "latched": LATCHED,
    "diagnostics": DIAGNOSTICS_QOS,
}

# Every topic the graph publishes: (message type, QoS it is published with).
GRAPH: dict[str, tuple[type, QoSProfile]] = {
    topic.name: (MESSAGE_TYPES[topic.type_name], PROFILES[topic.qos])
    for topic in (*contract.TOPICS, *contract.EVERY_NODE_TOPICS)
}


def message_type(name: str) -> type:
    """The message class of topic ``name`` (KeyError for a topic not in the contract)."""
    return GRAPH[name][0]


def profile(name: str) -> QoSProfile:
    """The QoS profile topic ``name`` is published and subscribed with."""
    return GRAPH[name][1]


def overriding_options(node: Node, name: str, kind: str) -> QoSOverridingOptions | None:
    """rclpy's QoS overrides for a ``kind`` (publisher/subscription) endpoint of a
    ``qos_override`` topic, refused unless the node's ``pacing`` can run with them
    (:func:`qos.override_refusal`); None for the other topics."""
    topic = contract.BY_NAME.get(name)
    if topic is None or not topic.qos_override:
        return None
    pacing = node.get_parameter("pacing").value if node.has_parameter("pacing") else "lockstep"
    resolved_name = resolved(node, name)

    def check(final: QoSProfile) -> QosCallbackResult:
        result = QosCallbackResult(successful=True)
        for policy in OVERRIDE_POLICIES:
            value = getattr(final, policy.name.lower())
            value = value.name.lower() if isinstance(value, Enum) else value  # IntEnums
            key = override_name(resolved_name, kind, policy.name.lower())
            if (refusal := override_refusal(key, value, pacing)) is not None:
                result = QosCallbackResult(successful=False, reason=refusal)
        return result

    return QoSOverridingOptions(OVERRIDE_POLICIES, callback=check)


def create_publisher(node: Node, name: str, lifecycle: bool = False) -> Publisher:
    """A publisher of topic ``name`` on ``node`` with the contract's type and QoS;
    ``lifecycle``: a lifecycle publisher of a managed node (silent until activated)."""
    create = node.create_lifecycle_publisher if lifecycle else node.create_publisher
    # a copy: rclpy writes the overrides into the profile it is given, which would change
    # the contract's profile for every endpoint created after (a composed process)
    return create(
        message_type(name),
        relative(name),
        copy.copy(profile(name)),
        qos_overriding_options=overriding_options(node, name, "publisher"),
    )


def create_subscription(
    node: Node, name: str, callback: Callable[[Any], None], latest_only: bool = False
) -> Subscription:
    """A subscription of ``node`` to topic ``name`` with the contract's type and QoS;
    ``latest_only`` keeps only the newest message (depth 1: free-running, where a reader
    that fell behind must skip to the present, not work through a backlog)."""
    qos = copy.copy(profile(name))  # a copy, as in create_publisher
    if latest_only:
        qos = QoSProfile(
            history=qos.history, depth=1, reliability=qos.reliability, durability=qos.durability
        )
    return node.create_subscription(
        message_type(name),
        relative(name),
        callback,
        qos,
        qos_overriding_options=overriding_options(node, name, "subscription"),
    )


def overridable_endpoints(node: Node) -> list[tuple[str, str]]:
    """``(kind, topic)`` of ``node``'s endpoints that take QoS overrides."""
    overridable = {resolved(node, t.name) for t in contract.TOPICS if t.qos_override}
    endpoints = [("publisher", e.topic_name) for e in node.publishers]
    endpoints += [("subscription", e.topic_name) for e in node.subscriptions]
    return [(kind, topic) for kind, topic in endpoints if topic in overridable]


def unused_qos_overrides(node: Node) -> list[str]:
    """``qos_overrides.*`` parameters ``node`` was given that none of its endpoints takes
    (a topic without overrides, a name that does not resolve to one of its endpoints)."""
    taken = {
        override_name(topic, kind, policy.name.lower())
        for kind, topic in overridable_endpoints(node)
        for policy in OVERRIDE_POLICIES
    }
    given = node.list_parameters([OVERRIDE_PREFIX.rstrip(".")], 0).names
    return sorted(set(given) - taken)


# topic -> (publishers, subscribers) the four nodes need matched before a run may start
LOCKSTEP_MATCHES: dict[str, tuple[int, int]] = contract.start_gate()
# Not relative to a namespace: rclpy's time source listens on /clock, every process of a
# run reports its matches on one topic, and diagnostic_updater publishes on /diagnostics
# (where diagnostic_aggregator listens) whatever the node's namespace.
GLOBAL_NAMES = frozenset({CLOCK, MATCHES, DIAGNOSTICS})


def relative(name: str) -> str:
    """The name a node creates the endpoint (or service) of contract path ``name`` with."""
    return name if name in GLOBAL_NAMES else name.lstrip("/")


def resolved(node: Node, name: str) -> str:
    """Contract path ``name`` as ``node`` resolves it (its namespace and remapping rules)."""
    return node.resolve_topic_name(relative(name))


def resolved_gate(node: Node, expected: dict[str, tuple[int, int]]) -> dict[str, tuple[int, int]]:
    """A start gate keyed by contract paths, keyed by the names ``node`` resolves them to."""
    return {resolved(node, name): matches for name, matches in expected.items()}


def missing_matches(node, expected: dict[str, tuple[int, int]]) -> list[str]:
    """Topics whose publisher/subscriber counts seen by ``node`` are below ``expected``."""
    missing = []
    for topic, (publishers, subscribers) in expected.items():
        have = (node.count_publishers(topic), node.count_subscribers(topic))
        if have[0] < publishers or have[1] < subscribers:
            missing.append(f"{topic} pubs {have[0]}/{publishers} subs {have[1]}/{subscribers}")
    return missing
