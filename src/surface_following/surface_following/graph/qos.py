"""QoS profiles of the graph's topics."""

from __future__ import annotations

from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSPolicyKind,
    QoSProfile,
    QoSReliabilityPolicy,
)

# Every message of the lockstep is needed: reliable, and deep enough for a servo step's burst.
LOCKSTEP = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)

# Published on change; a late subscriber (ros2 topic echo, the recorder) still gets the last.
LATCHED = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.TRANSIENT_LOCAL,
)

# /diagnostics as diagnostic_updater publishes it (rclcpp's QoS(1)): reliable, volatile,
# keep last 1; a summary about once a second needs no history.
DIAGNOSTICS = QoSProfile(
    history=QoSHistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=QoSReliabilityPolicy.RELIABLE,
    durability=QoSDurabilityPolicy.VOLATILE,
)

# QoS overrides, as rclpy's QoSOverridingOptions declares them: read-only parameters
# ``qos_overrides.<topic>.<publisher|subscription>.<policy>`` on the endpoints of the topics
# the contract marks ``qos_override`` (the sensor and command topics), e.g. a best-effort
# subscription to a real 3 kHz driver's F/T topic.
OVERRIDE_PREFIX = "qos_overrides."
OVERRIDE_POLICIES = (
    QoSPolicyKind.HISTORY,
    QoSPolicyKind.DEPTH,
    QoSPolicyKind.RELIABILITY,
    QoSPolicyKind.DURABILITY,
)
OVERRIDE_CHOICES = {
    "history": ("keep_last", "keep_all"),
    "reliability": ("reliable", "best_effort"),
    "durability": ("volatile", "transient_local"),
}
# In lockstep a writer runs at most one servo step ahead of its slowest reader in the loop
# (3 F/T samples at 3 kHz / 1 kHz): 10 holds a step with margin. Readers outside the loop
# (a recorder) need the default's 1000.
LOCKSTEP_MIN_DEPTH = 10


def override_name(topic: str, kind: str, policy: str) -> str:
    """The parameter rclpy declares for ``policy`` of a ``kind`` endpoint on ``topic``."""
    return f"{OVERRIDE_PREFIX}{topic}.{kind}.{policy}"


def override_refusal(key: str, value: object, pacing: str) -> str | None:
    """Why the QoS override ``key = value`` cannot run with ``pacing``; None if it can.

    The lockstep needs every message (reliable) and a step's burst (depth >= 10); with
    ``pacing: wall`` a best-effort sensor or command topic is allowed (a reader takes the
    newest message, a lost one is a missed deadline)."""
    head, _, policy = key.rpartition(".")
    topic, _, kind = head.rpartition(".")
    names = [p.name.lower() for p in OVERRIDE_POLICIES]
    if not topic.startswith(OVERRIDE_PREFIX) or kind not in ("publisher", "subscription"):
        return f"{key}: expected {OVERRIDE_PREFIX}<topic>.<publisher|subscription>.<policy>"
    if policy not in names:
        return f"{key}: the policy must be one of {names}"
    if policy == "depth":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            return f"{key} = {value!r}: the depth must be an integer >= 1"
        if pacing == "lockstep" and value < LOCKSTEP_MIN_DEPTH:
            return (
                f"{key} = {value}: the lockstep needs a depth >= {LOCKSTEP_MIN_DEPTH} "
                "(a servo step's burst)"
            )
    elif value not in OVERRIDE_CHOICES[policy]:
        return f"{key} = {value!r}: must be one of {list(OVERRIDE_CHOICES[policy])}"
    elif policy == "reliability" and value == "best_effort" and pacing == "lockstep":
        return (
            f"{key} = best_effort: the lockstep needs every message (reliable); best effort "
            "is allowed with pacing: wall"
        )
    return None
