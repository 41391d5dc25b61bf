"""Messages ↔ core types: the only place that knows both.

Times are integer nanoseconds of sim time; arrays are numpy float arrays in SI units.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, Temperature

from surface_following.graph.matching import KINDS, Endpoint, MatchReport
from surface_following_core.names import BASE_FRAME, JOINT_NAMES, SENSOR_FRAME
from surface_following_core.phase import Phase
from surface_following_core.task import SupervisorOutput
from surface_following_core.units import NS_PER_S

DIGITS = re.compile("[0-9]+")


class MessageError(ValueError):
    """A message cannot be converted: wrong joint names, lengths, or non-finite values."""


def to_time(stamp_ns: int) -> Time:
    """``builtin_interfaces/Time`` of an integer nanosecond stamp."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def from_time(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def clock(stamp_ns: int) -> Clock:
    return Clock(clock=to_time(stamp_ns))


@dataclass(frozen=True)
class JointSample:
    """One stamped joint-space sample: position [rad], velocity [rad/s], effort [N·m]."""

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


def joint_state(
    stamp_ns: int,
    position: np.ndarray,
    velocity: np.ndarray,
    effort: np.ndarray,
    frame_id: str = BASE_FRAME,
) -> JointState:
    message = JointState()
    message.header.stamp = to_time(stamp_ns)
    message.header.frame_id = frame_id
    message.name = list(JOINT_NAMES)
    message.position = [float(position[0]), float(position[1])]
    message.velocity = [float(velocity[0]), float(velocity[1])]
    message.effort = [float(effort[0]), float(effort[1])]
    return message


def _field(message: JointState, name: str, order: tuple[int, int]) -> np.ndarray:
    # Plain floats and math.isfinite: numpy's per-call overhead dominates for two values.
    values = getattr(message, name)
    if len(values) == 0:
        return np.zeros(2)
    if len(values) != len(message.name):
        raise MessageError(
            f"JointState.{name} has {len(values)} values for {len(message.name)} names"
        )
    first, second = float(values[order[0]]), float(values[order[1]])
    if not (math.isfinite(first) and math.isfinite(second)):
        raise MessageError(f"JointState.{name} is not finite: {[first, second]}")
    return np.array((first, second))


IN_ORDER = (0, 1)


def joint_sample(message: JointState) -> JointSample:
    """Read a JointState of ``joint1``/``joint2`` (any order) into a JointSample."""
    names = message.name
    if len(names) == 2 and names[0] == JOINT_NAMES[0] and names[1] == JOINT_NAMES[1]:
        order = IN_ORDER
    elif sorted(names) == sorted(JOINT_NAMES):
        order = (names.index(JOINT_NAMES[0]), names.index(JOINT_NAMES[1]))
    else:
        raise MessageError(f"JointState names must be {list(JOINT_NAMES)}, got {list(names)}")
    return JointSample(
        stamp_ns=from_time(message.header.stamp),
        position=_field(message, "position", order),
        velocity=_field(message, "velocity", order),
        effort=_field(message, "effort", order),
    )


def wrench(stamp_ns: int, values: np.ndarray, frame_id: str) -> WrenchStamped:
    """WrenchStamped of a (6,) array: force xyz [N], torque xyz [N·m]."""
    message = WrenchStamped()
    message.header.stamp = to_time(stamp_ns)
    message.header.frame_id = frame_id
    force, torque = message.wrench.force, message.wrench.torque
    force.x, force.y, force.z = float(values[0]), float(values[1]), float(values[2])
    torque.x, torque.y, torque.z = float(values[3]), float(values[4]), float(values[5])
    return message


def wrench_values(message: WrenchStamped) -> tuple[int, np.ndarray]:
    """``(stamp_ns, (6,) array)`` of a WrenchStamped."""
    f, m = message.wrench.force, message.wrench.torque
    components = (f.x, f.y, f.z, m.x, m.y, m.z)
    if not all(math.isfinite(v) for v in components):
        raise MessageError(f"WrenchStamped is not finite: {list(components)}")
    return from_time(message.header.stamp), np.array(components)


def temperature(stamp_ns: int, celsius: float, frame_id: str = SENSOR_FRAME) -> Temperature:
    message = Temperature()
    message.header.stamp = to_time(stamp_ns)
    message.header.frame_id = frame_id
    message.temperature = float(celsius)
    return message


def point(stamp_ns: int, xy: np.ndarray, frame_id: str = BASE_FRAME) -> PointStamped:
    message = PointStamped()
    message.header.stamp = to_time(stamp_ns)
    message.header.frame_id = frame_id
    message.point.x, message.point.y = float(xy[0]), float(xy[1])
    return message


def vector3(stamp_ns: int, values: np.ndarray, frame_id: str = "") -> Vector3Stamped:
    message = Vector3Stamped()
    message.header.stamp = to_time(stamp_ns)
    message.header.frame_id = frame_id
    message.vector.x, message.vector.y, message.vector.z = (float(v) for v in values[:3])
    return message


def wall_pose(
    stamp_ns: int, d_m: float, alpha_rad: float, frame_id: str = BASE_FRAME
) -> PoseStamped:
    """The wall line as a pose: position = its point on the x axis, x axis = its normal."""
    message = PoseStamped()
    message.header.stamp = to_time(stamp_ns)
    message.header.frame_id = frame_id
    message.pose.position.x = float(d_m)
    message.pose.orientation.z = math.sin(alpha_rad / 2.0)
    message.pose.orientation.w = math.cos(alpha_rad / 2.0)
    return message


def wall_from_pose(message: PoseStamped) -> tuple[float, float]:
    """``(d_m, alpha_rad)`` of a wall pose written by :func:`wall_pose`."""
    q = message.pose.orientation
    return message.pose.position.x, 2.0 * math.atan2(q.z, q.w)


@dataclass(frozen=True)
class SupervisorStatus:
    """The supervisor's per-step answer as the controller reads it back."""

    stamp_ns: int
    phase: Phase
    reason: str
    wall_shift_m: float
    impact_stamp_ns: int | None


STATUS_NAME = "phase_supervisor"


def supervisor_status(output: SupervisorOutput) -> DiagnosticArray:
    """DiagnosticArray stamped with the step it answers; the phase is the status message."""
    message = DiagnosticArray()
    message.header.stamp = to_time(output.stamp_ns)
    level = DiagnosticStatus.ERROR if output.phase is Phase.SAFE_STOP else DiagnosticStatus.OK
    entry = DiagnosticStatus(level=level, name=STATUS_NAME)
    entry.message = output.phase.value
    entry.hardware_id = "host"
    impact = "" if output.impact_stamp_ns is None else str(output.impact_stamp_ns)
    entry.values = [
        KeyValue(key="reason", value=output.reason),
        KeyValue(key="wall_shift_m", value=repr(float(output.wall_shift_m))),
        KeyValue(key="impact_stamp_ns", value=impact),
        KeyValue(key="normal_force_n", value=repr(float(output.normal_force_n))),
        KeyValue(key="normal_velocity_mps", value=repr(float(output.normal_velocity_mps))),
        KeyValue(key="force_limit_events", value=str(output.force_limit_events)),
        KeyValue(key="unplanned_contacts", value=str(output.unplanned_contacts)),
        KeyValue(key="segment", value=output.segment),
    ]
    message.status = [entry]
    return message


def status_from_message(message: DiagnosticArray) -> SupervisorStatus:
    entries = [entry for entry in message.status if entry.name == STATUS_NAME]
    if len(entries) != 1:
        raise MessageError(f"DiagnosticArray holds {len(entries)} '{STATUS_NAME}' entries")
    values = {kv.key: kv.value for kv in entries[0].values}
    try:
        impact = values["impact_stamp_ns"]
        return SupervisorStatus(
            stamp_ns=from_time(message.header.stamp),
            phase=Phase(entries[0].message),
            reason=values["reason"],
            wall_shift_m=float(values["wall_shift_m"]),
            impact_stamp_ns=int(impact) if impact else None,
        )
    except (KeyError, ValueError) as error:
        raise MessageError(f"malformed supervisor status {values}: {error}") from error


def match_report(report: MatchReport) -> DiagnosticStatus:
    """A node's matched endpoints: one ``"pub TOPIC"``/``"sub TOPIC"`` key per endpoint."""
    return DiagnosticStatus(
        level=DiagnosticStatus.OK,
        name=report.node,
        message=f"{len(report.endpoints)} endpoints",
        values=[
            KeyValue(key=f"{e.kind} {e.topic}", value=str(e.matched)) for e in report.endpoints
        ],
    )


def match_report_from_message(message: DiagnosticStatus) -> MatchReport:
    endpoints = []
    for entry in message.values:
        kind, _, topic = entry.key.partition(" ")
        if kind not in KINDS or not topic.startswith("/") or not DIGITS.fullmatch(entry.value):
            raise MessageError(
                f"match report of {message.name!r}: bad entry {entry.key!r}: {entry.value!r}"
            )
        endpoints.append(Endpoint(topic, kind, int(entry.value)))
    return MatchReport(message.name, tuple(sorted(endpoints)))
