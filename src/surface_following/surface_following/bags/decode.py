"""Decoding a run's CDR messages into the series of :mod:`.run_data`.

The fixed-layout types (a header and float64s; ``JointState`` with one layout for the whole
topic) are decoded with numpy in one block and cross-checked against rosbags on three
messages; any other layout is decoded message by message with rosbags.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.serde import SerdeError

from surface_following.bags.errors import BagReadError, MissingTopicError, TopicTypeError
from surface_following.bags.format import typestore
from surface_following.bags.run_data import (
    TOPIC_TYPES,
    JointSeries,
    PointSeries,
    ScalarSeries,
    StatusSeries,
    VectorSeries,
    WallSeries,
    WrenchSeries,
)
from surface_following.graph.contract import FT_TEMPERATURE, SUPERVISOR_STATUS, WALL_ESTIMATE
from surface_following_core.names import JOINT_NAMES
from surface_following_core.units import NS_PER_S

CDR_LITTLE_ENDIAN = b"\x00\x01\x00\x00"
JOINT_FIELDS = ("position", "velocity", "effort")
STATUS_NAME = "phase_supervisor"
# Lockstep repeats are rare (a lost message at start-up); more than this is not a repeat.
MAX_REPEATED_FRACTION = 0.05


def header_stamp_ns(header: Any) -> int:
    """A decoded header's stamp [ns]."""
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)


def clock_stamp_ns(message: Any) -> int:
    """A decoded ``rosgraph_msgs/Clock``'s time [ns]."""
    return int(message.clock.sec) * NS_PER_S + int(message.clock.nanosec)


def _fast_header_doubles(
    payloads: list[bytes], count: int
) -> tuple[np.ndarray, np.ndarray] | None:
    """Stamps and float64 values of little-endian CDR payloads ``header + count float64``,
    decoded with numpy when every payload has the first one's length and frame id; None if
    they do not (the caller then decodes message by message)."""
    first = payloads[0]
    if len(first) < 16 or first[:4] != CDR_LITTLE_ENDIAN:
        return None
    frame_end = 16 + int.from_bytes(first[12:16], "little")
    offset = 4 + (frame_end - 4 + 7) // 8 * 8  # the doubles are 8-aligned after the 4-byte header
    if len(first) != offset + 8 * count or any(len(p) != len(first) for p in payloads):
        return None
    rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), len(first))
    if (
        not (rows[:, :4] == rows[0, :4]).all()
        or not (rows[:, 12:frame_end] == rows[0, 12:frame_end]).all()
    ):
        return None
    sec = np.ascontiguousarray(rows[:, 4:8]).view("<i4").ravel().astype(np.int64)
    nanosec = np.ascontiguousarray(rows[:, 8:12]).view("<u4").ravel().astype(np.int64)
    values = np.ascontiguousarray(rows[:, offset:]).view("<f8").reshape(len(payloads), count)
    return sec * NS_PER_S + nanosec, values.astype(float)


def _u32(data: bytes, offset: int) -> int:
    if offset + 4 > len(data):
        raise IndexError(offset)
    return int.from_bytes(data[offset : offset + 4], "little")


def _align(position: int, size: int) -> int:
    """``position`` moved up to a multiple of ``size`` after the 4-byte CDR header."""
    return 4 + (position - 4 + size - 1) // size * size


def _fast_joint_states(
    payloads: list[bytes],
) -> tuple[np.ndarray, list[np.ndarray]] | None:
    """Stamps and the (N, n) position, velocity and effort of little-endian CDR JointState
    payloads, decoded with numpy when every payload has the first one's layout (length,
    frame id, names, sequence lengths); None if not (the caller decodes one by one)."""
    first = payloads[0]
    if len(first) < 16 or first[:4] != CDR_LITTLE_ENDIAN:
        return None
    try:
        fixed = [(0, 4), (12, 16 + _u32(first, 12))]
        position = _align(fixed[-1][1], 4)
        names = _u32(first, position)
        fixed.append((position, position + 4))
        position += 4
        for _ in range(names):
            position = _align(position, 4)
            fixed.append((position, position + 4 + _u32(first, position)))
            position = fixed[-1][1]
        arrays = []
        for _ in JOINT_FIELDS:
            position = _align(position, 4)
            count = _u32(first, position)
            fixed.append((position, position + 4))
            position += 4
            if count:
                position = _align(position, 8)
            arrays.append((position, count))
            position += 8 * count
    except IndexError:
        return None
    if position != len(first) or any(len(p) != len(first) for p in payloads):
        return None
    rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), len(first))
    for start, end in fixed:
        if not (rows[:, start:end] == rows[0, start:end]).all():
            return None
    sec = np.ascontiguousarray(rows[:, 4:8]).view("<i4").ravel().astype(np.int64)
    nanosec = np.ascontiguousarray(rows[:, 8:12]).view("<u4").ravel().astype(np.int64)
    values = [
        np.ascontiguousarray(rows[:, start : start + 8 * count]).view("<f8").astype(float)
        if count
        else np.zeros((len(payloads), 0))
        for start, count in arrays
    ]
    return sec * NS_PER_S + nanosec, values


class Decoder:
    """Decodes the topics of one bag into series, naming the bag in every error.

    ``types``: topic → recorded type; ``messages``: topic → ``(bag timestamp [ns], CDR)``
    in bag order.
    """

    def __init__(
        self,
        bag_dir: Path,
        types: Mapping[str, str],
        messages: Mapping[str, list[tuple[int, bytes]]],
    ) -> None:
        self.bag_dir = bag_dir
        self.types = types
        self.messages_of = messages
        self.typestore = typestore()

    def items(self, topic: str) -> list[tuple[int, bytes]]:
        """The topic's (bag timestamp, CDR payload) pairs, once its presence and type check."""
        expected = TOPIC_TYPES[topic]
        if topic not in self.types:
            raise MissingTopicError(
                f"{self.bag_dir}: topic {topic} ({expected}) is not in the bag"
            )
        recorded = self.types[topic]
        if recorded != expected:
            raise TopicTypeError(
                f"{self.bag_dir}: topic {topic} has type {recorded}, expected {expected}"
            )
        items = self.messages_of.get(topic, [])
        if not items:
            raise MissingTopicError(f"{self.bag_dir}: topic {topic} has no message")
        return items

    def decode(self, topic: str, index: int, data: bytes) -> Any:
        expected = TOPIC_TYPES[topic]
        try:
            return self.typestore.deserialize_cdr(data, expected)
        except (ValueError, IndexError, struct.error, UnicodeDecodeError, SerdeError) as error:
            raise BagReadError(
                f"{self.bag_dir}: message {index} of {topic} is not a valid {expected}: {error}"
            ) from None

    def messages(self, topic: str) -> list[tuple[int, Any]]:
        return [
            (timestamp, self.decode(topic, index, data))
            for index, (timestamp, data) in enumerate(self.items(topic))
        ]

    def optional(self, topic: str) -> list[tuple[int, Any]] | None:
        if topic not in self.types or not self.messages_of.get(topic):
            return None
        return self.messages(topic)

    def order(self, topic: str, stamps: np.ndarray) -> np.ndarray:
        """Indices of the messages sorted by stamp, each stamp once.

        ``arm_sim`` republishes an overdue lockstep step and every node answers the repeat
        with its cached message, so a few stamps may appear twice with the same content:
        the first copy is kept. Many repeated stamps mean two runs in one bag: refused.
        """
        order = np.argsort(stamps, kind="stable")
        repeated = np.flatnonzero(np.diff(stamps[order]) == 0) + 1
        if repeated.size > MAX_REPEATED_FRACTION * max(len(stamps), 1):
            raise BagReadError(
                f"{self.bag_dir}: topic {topic} has {repeated.size} repeated stamps of "
                f"{len(stamps)}, e.g. {int(stamps[order][repeated[0]])} ns (two runs in one bag?)"
            )
        return np.delete(order, repeated)

    def stamped(self, topic: str) -> tuple[np.ndarray, list[Any]]:
        """Messages sorted by header stamp (stable), checked for duplicate stamps."""
        items = self.messages(topic)
        stamps = np.array([header_stamp_ns(m.header) for _, m in items], dtype=np.int64)
        order = self.order(topic, stamps)
        return stamps[order], [items[i][1] for i in order]

    def header_doubles(
        self, topic: str, count: int, fields: Callable[[Any], list[float]]
    ) -> tuple[np.ndarray, np.ndarray, str]:
        """Sorted stamps (N,), values (N, count) and frame id of a type made of a header and
        ``count`` float64 (``fields`` reads them from a decoded message)."""
        items = self.items(topic)
        fast = _fast_header_doubles([data for _, data in items], count)
        if fast is not None:
            stamps, values = fast
            for index in {0, len(items) // 2, len(items) - 1}:  # cross-check with rosbags
                message = self.decode(topic, index, items[index][1])
                if header_stamp_ns(message.header) != stamps[index] or not np.array_equal(
                    np.array(fields(message), dtype=float), values[index], equal_nan=True
                ):
                    fast = None
                    break
        if fast is None:
            decoded = [self.decode(topic, i, data) for i, (_, data) in enumerate(items)]
            stamps = np.array([header_stamp_ns(m.header) for m in decoded], dtype=np.int64)
            values = np.array([fields(m) for m in decoded], dtype=float).reshape(-1, count)
        frame_id = self.decode(topic, 0, items[0][1]).header.frame_id
        order = self.order(topic, stamps)
        return stamps[order], self.finite(topic, "values", values[order]), frame_id

    def finite(self, topic: str, name: str, values: np.ndarray) -> np.ndarray:
        if not np.isfinite(values).all():
            index = int(np.argmax(~np.isfinite(values).reshape(len(values), -1).all(axis=1)))
            raise BagReadError(f"{self.bag_dir}: {topic} {name}[{index}] is not finite")
        return values

    def joints(self, topic: str) -> JointSeries:
        items = self.items(topic)
        fast = _fast_joint_states([data for _, data in items])
        if fast is not None:
            for index in {0, len(items) // 2, len(items) - 1}:  # cross-check with rosbags
                message = self.decode(topic, index, items[index][1])
                if header_stamp_ns(message.header) != fast[0][index] or not all(
                    np.array_equal(np.asarray(getattr(message, name), dtype=float), array[index])
                    for name, array in zip(JOINT_FIELDS, fast[1], strict=True)
                ):
                    fast = None
                    break
        if fast is not None:  # one layout: the names are those of the first message
            stamps, arrays = fast
            names = list(self.decode(topic, 0, items[0][1]).name)
            reorder = self.joint_order(topic, 0, names)
            fields = {
                name: self.joint_values(topic, 0, name, array, len(names))[:, reorder]
                for name, array in zip(JOINT_FIELDS, arrays, strict=True)
            }
        else:
            decoded = [self.decode(topic, i, data) for i, (_, data) in enumerate(items)]
            stamps = np.array([header_stamp_ns(m.header) for m in decoded], dtype=np.int64)
            rows: dict[str, list[np.ndarray]] = {name: [] for name in JOINT_FIELDS}
            for index, message in enumerate(decoded):
                names = list(message.name)
                reorder = self.joint_order(topic, index, names)
                for name in JOINT_FIELDS:
                    values = np.asarray(getattr(message, name), dtype=float)[None, :]
                    rows[name].append(
                        self.joint_values(topic, index, name, values, len(names))[0, reorder]
                    )
            fields = {name: np.array(values).reshape(-1, 2) for name, values in rows.items()}
        order = self.order(topic, stamps)
        arrays = {name: self.finite(topic, name, fields[name][order]) for name in JOINT_FIELDS}
        return JointSeries(stamps[order], arrays["position"], arrays["velocity"], arrays["effort"])

    def joint_order(self, topic: str, index: int, names: list[str]) -> list[int]:
        if sorted(names) != sorted(JOINT_NAMES):
            raise BagReadError(
                f"{self.bag_dir}: {topic}[{index}] joint names {names}, expected "
                f"{list(JOINT_NAMES)}"
            )
        return [names.index(name) for name in JOINT_NAMES]

    def joint_values(
        self, topic: str, index: int, name: str, values: np.ndarray, joints: int
    ) -> np.ndarray:
        """(N, joints) values of one field; an empty field (allowed by JointState) is 0."""
        if values.shape[1] == 0:
            return np.zeros((values.shape[0], joints))
        if values.shape[1] != joints:
            raise BagReadError(
                f"{self.bag_dir}: {topic}[{index}] has {values.shape[1]} {name} values for "
                f"{joints} joints"
            )
        return values

    def wrenches(self, topic: str) -> WrenchSeries:
        def fields(m: Any) -> list[float]:
            f, t = m.wrench.force, m.wrench.torque
            return [f.x, f.y, f.z, t.x, t.y, t.z]

        stamps, values, frame_id = self.header_doubles(topic, 6, fields)
        return WrenchSeries(stamps, values[:, :3], values[:, 3:], frame_id)

    def points(self, topic: str) -> PointSeries:
        stamps, values, _ = self.header_doubles(
            topic, 3, lambda m: [m.point.x, m.point.y, m.point.z]
        )
        return PointSeries(stamps, values)

    def vectors(self, topic: str) -> VectorSeries:
        stamps, values, _ = self.header_doubles(
            topic, 3, lambda m: [m.vector.x, m.vector.y, m.vector.z]
        )
        return VectorSeries(stamps, values)

    def status(self) -> StatusSeries:
        stamps, messages = self.stamped(SUPERVISOR_STATUS)
        rows = []
        for index, message in enumerate(messages):
            entries = [entry for entry in message.status if entry.name == STATUS_NAME]
            if len(entries) != 1:
                raise BagReadError(
                    f"{self.bag_dir}: {SUPERVISOR_STATUS}[{index}] holds {len(entries)} "
                    f"'{STATUS_NAME}' entries, expected 1"
                )
            values = {kv.key: kv.value for kv in entries[0].values}
            try:
                impact = values["impact_stamp_ns"]
                rows.append(
                    (
                        entries[0].message,
                        values["reason"],
                        float(values["wall_shift_m"]),
                        int(impact) if impact else -1,
                        float(values.get("normal_force_n", "nan")),
                        float(values.get("normal_velocity_mps", "nan")),
                    )
                )
            except (KeyError, ValueError) as error:
                raise BagReadError(
                    f"{self.bag_dir}: {SUPERVISOR_STATUS}[{index}] is malformed ({values}): "
                    f"{error}"
                ) from None
        phases = np.array([row[0] for row in rows], dtype=str)
        unknown = sorted(set(phases.tolist()) - {"FREE", "TRANSITION", "CONSTRAINED", "SAFE_STOP"})
        if unknown:
            raise BagReadError(f"{self.bag_dir}: {SUPERVISOR_STATUS} has unknown phases {unknown}")
        return StatusSeries(
            stamp_ns=stamps,
            phase=phases,
            reason=np.array([row[1] for row in rows], dtype=str),
            wall_shift_m=np.array([row[2] for row in rows], dtype=float),
            impact_stamp_ns=np.array([row[3] for row in rows], dtype=np.int64),
            normal_force_n=np.array([row[4] for row in rows], dtype=float),
            normal_velocity_mps=np.array([row[5] for row in rows], dtype=float),
        )

    def temperature(self) -> ScalarSeries | None:
        if self.optional(FT_TEMPERATURE) is None:
            return None
        stamps, messages = self.stamped(FT_TEMPERATURE)
        return ScalarSeries(stamps, np.array([m.temperature for m in messages], dtype=float))

    def walls(self) -> WallSeries:
        stamps, messages = self.stamped(WALL_ESTIMATE)
        d = np.array([m.pose.position.x for m in messages], dtype=float)
        alpha = np.array(
            [2.0 * math.atan2(m.pose.orientation.z, m.pose.orientation.w) for m in messages]
        )
        return WallSeries(stamps, d, alpha)
