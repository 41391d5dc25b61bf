"""Topic names, types and QoS of the graph (README, 'Interfaces')."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import String

from surface_following.graph.qos import LATCHED, LOCKSTEP
from surface_following.graph.topic_names import (
    ARM_SAFETY,
    BETA_HAT,
    CLOCK,
    DESIRED_TIP,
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

__all__ = [
    "ARM_SAFETY",
    "BETA_HAT",
    "CLOCK",
    "DESIRED_TIP",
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
    "missing_matches",
]


# Every topic the graph publishes: (message type, QoS it is published with).
GRAPH: dict[str, tuple[type, QoSProfile]] = {
    CLOCK: (Clock, LOCKSTEP),
    JOINT_STATES: (JointState, LOCKSTEP),
    FT_RAW: (WrenchStamped, LOCKSTEP),
    FT_TEMPERATURE: (Temperature, LOCKSTEP),
    FT_WRENCH: (WrenchStamped, LOCKSTEP),
    FT_WRENCH_SERVO: (WrenchStamped, LOCKSTEP),
    SUPERVISOR_STATUS: (DiagnosticArray, LOCKSTEP),
    PHASE: (String, LATCHED),
    WALL_ESTIMATE: (PoseStamped, LATCHED),
    JOINT_COMMANDS: (JointState, LOCKSTEP),
    DESIRED_TIP: (PointStamped, LOCKSTEP),
    TRACKING_ERROR: (JointState, LOCKSTEP),
    BETA_HAT: (Vector3Stamped, LOCKSTEP),
    NORMAL: (Vector3Stamped, LOCKSTEP),
    TRUE_CONTACT: (WrenchStamped, LOCKSTEP),
    TRUE_TIP: (PointStamped, LOCKSTEP),
    ARM_SAFETY: (DiagnosticArray, LATCHED),
}

# topic -> (publishers, subscribers) the four nodes need matched before a run may start
LOCKSTEP_MATCHES: dict[str, tuple[int, int]] = {
    JOINT_STATES: (1, 3),
    FT_RAW: (1, 1),
    FT_TEMPERATURE: (1, 1),
    FT_WRENCH_SERVO: (1, 2),
    SUPERVISOR_STATUS: (1, 1),
    JOINT_COMMANDS: (1, 1),
}


def missing_matches(node, expected: dict[str, tuple[int, int]]) -> list[str]:
    """Topics whose publisher/subscriber counts seen by ``node`` are below ``expected``."""
    missing = []
    for topic, (publishers, subscribers) in expected.items():
        have = (node.count_publishers(topic), node.count_subscribers(topic))
        if have[0] < publishers or have[1] < subscribers:
            missing.append(f"{topic} pubs {have[0]}/{publishers} subs {have[1]}/{subscribers}")
    return missing
