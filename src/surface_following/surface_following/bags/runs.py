"""Load one run's rosbag2 bag into numpy arrays (ROS-free: rosbags, mcap, numpy, yaml).

:func:`load_run` reads a bag directory written by the recorder (rosbag2, MCAP storage)
and returns a frozen :class:`RunData`: one series per topic, stamped with the messages'
header stamps in integer nanoseconds of sim time, values in SI units, sorted by stamp.
From the run's parameters it also derives the ground truth the report needs: the true
normal force ``f_n = -nᵀ F`` of ``/arm_sim/contact_wrench`` (≥ 0, docs/conventions.md),
contact as ``f_n > 0`` and the tip's signed distance from the true wall
``φ_true = nᵀ(x − (d − ζ/cos α, 0))`` (> 0 = penetration).

The run's parameters (its merged parameter values: ``zeta_mm``, ``mode``, ``wall_d_m``,
``wall_alpha_deg``, ``desired_force_n``, ``cycles``, ...) come from the bag metadata's
``custom_data`` key ``surface_following/params`` (a JSON or YAML string) or, if the bag has
none, from a sidecar ``params.yaml`` in the bag directory (a flat mapping, or a ROS 2
parameter file whose ``ros__parameters`` sections are merged, ``/**`` first).

A bag is *truncated* when its metadata.yaml is missing (the recorder never closed it), its
MCAP file lacks the footer, or its topics hold fewer messages than the metadata counts; a
recording is *incomplete* when a servo-rate topic does not start at 0, has a gap, or stops
before the trajectory ends (``cycles`` CDABC cycles; the simulator's ``tail_s`` after that
is not required: a recorder may miss the last messages of a graph that is shutting down),
or when an F/T topic has a gap (see :func:`incompleteness`).
Both are refused (:class:`TruncatedBagError`) unless ``accept_truncated=True``; a cut MCAP
file is then read record by record up to the first incomplete one.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from surface_following.bags import bagio
from surface_following.bags.bagio import REPAIRED_KEY
from surface_following.graph.contract import (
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
    NORMAL,
    PHASE,
    SUPERVISOR_STATUS,
    TRACKING_ERROR,
    TRUE_CONTACT,
    TRUE_TIP,
    WALL_ESTIMATE,
)

NS_PER_S = 1_000_000_000
PARAMS_KEY = "surface_following/params"
SIDECAR = "params.yaml"
MCAP_MAGIC = b"\x89MCAP0\r\n"
CDR_LITTLE_ENDIAN = b"\x00\x01\x00\x00"
JOINT_NAMES = ("joint1", "joint2")
JOINT_FIELDS = ("position", "velocity", "effort")


# Every topic of the graph and its ROS 2 type (the same table as surface_following.graph.topics,
# written out here so that this module needs no rclpy; a unit test keeps them equal).
TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    FT_RAW: "geometry_msgs/msg/WrenchStamped",
    FT_TEMPERATURE: "sensor_msgs/msg/Temperature",
    FT_WRENCH: "geometry_msgs/msg/WrenchStamped",
    FT_WRENCH_SERVO: "geometry_msgs/msg/WrenchStamped",
    SUPERVISOR_STATUS: "diagnostic_msgs/msg/DiagnosticArray",
    PHASE: "std_msgs/msg/String",
    WALL_ESTIMATE: "geometry_msgs/msg/PoseStamped",
    JOINT_COMMANDS: "sensor_msgs/msg/JointState",
    DESIRED_TIP: "geometry_msgs/msg/PointStamped",
    TRACKING_ERROR: "sensor_msgs/msg/JointState",
    BETA_HAT: "geometry_msgs/msg/Vector3Stamped",
    NORMAL: "geometry_msgs/msg/Vector3Stamped",
    TRUE_CONTACT: "geometry_msgs/msg/WrenchStamped",
    TRUE_TIP: "geometry_msgs/msg/PointStamped",
    ARM_SAFETY: "diagnostic_msgs/msg/DiagnosticArray",
}
# Topics a run must have; the others are loaded when present.
OPTIONAL_TOPICS = frozenset({CLOCK, PHASE, FT_TEMPERATURE, FT_WRENCH_SERVO, ARM_SAFETY})
REQUIRED_TOPICS = tuple(topic for topic in TOPIC_TYPES if topic not in OPTIONAL_TOPICS)
REQUIRED_PARAMS = ("zeta_mm", "mode", "wall_d_m", "wall_alpha_deg", "desired_force_n")
_CYCLE_KEYS = (
    "rest_s",
    "cd_duration_s",
    "da_duration_s",
    "a_dwell_s",
    "ab_duration_s",
    "bc_duration_s",
)
STATUS_NAME = "phase_supervisor"


# Lockstep repeats are rare (a lost message at start-up); more than this is not a repeat.
MAX_REPEATED_FRACTION = 0.05


class RunDataError(ValueError):
    """A bag cannot be loaded as a run; the message names the bag and what is wrong."""


class NotABagError(RunDataError):
    """The path is not a rosbag2 directory (no metadata.yaml and no MCAP file)."""


class BagReadError(RunDataError):
    """A file of the bag cannot be read or decoded."""


class MissingTopicError(RunDataError):
    """A topic the run needs is absent from the bag or has no message."""


class TopicTypeError(RunDataError):
    """A topic is recorded with another message type than the graph publishes."""


class TruncatedBagError(RunDataError):
    """The bag or the recorded run is incomplete (refused unless ``accept_truncated``)."""


class ParamsError(RunDataError):
    """The run's parameters are missing or malformed."""


@dataclass(frozen=True)
class JointSeries:
    """``sensor_msgs/JointState`` samples in ``joint1, joint2`` order.

    For ``/joint_states``: measured q [rad], q̇ [rad/s], applied τ [N·m]; for the commands:
    q_d, q̇_d, the saturated τ; for the tracking error: e [rad], e_v [rad/s], the
    unsaturated τ [N·m].
    """

    stamp_ns: np.ndarray  # (N,) int64
    position: np.ndarray  # (N, 2)
    velocity: np.ndarray  # (N, 2)
    effort: np.ndarray  # (N, 2)


@dataclass(frozen=True)
class WrenchSeries:
    """``geometry_msgs/WrenchStamped`` samples: force [N] and torque [N·m], (N, 3) each."""

    stamp_ns: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    frame_id: str


@dataclass(frozen=True)
class PointSeries:
    """``geometry_msgs/PointStamped`` samples in the base frame: (N, 3) [m]."""

    stamp_ns: np.ndarray
    position: np.ndarray

    @property
    def xy(self) -> np.ndarray:
        """The planar part, (N, 2) [m]."""
        return self.position[:, :2]


@dataclass(frozen=True)
class VectorSeries:
    """``geometry_msgs/Vector3Stamped`` samples, (N, 3)."""

    stamp_ns: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class NormalSeries:
    """``/surface_controller/normal``: the controller's normal-direction signals."""

    stamp_ns: np.ndarray
    position_error_m: np.ndarray  # normal position error of the tip [m]
    force_n: np.ndarray  # the measured f_n the controller used [N]
    saturated: np.ndarray  # bool: a motor saturated in this step


@dataclass(frozen=True)
class StatusSeries:
    """``/phase_supervisor/status``: the supervisor's answer of every servo step."""

    stamp_ns: np.ndarray
    phase: np.ndarray  # (N,) str: FREE / TRANSITION / CONSTRAINED / SAFE_STOP
    reason: np.ndarray  # (N,) str
    wall_shift_m: np.ndarray  # estimated wall shift along n [m]
    impact_stamp_ns: np.ndarray  # int64, -1 = no impact yet
    normal_force_n: np.ndarray  # f_n the supervisor saw [N]
    normal_velocity_mps: np.ndarray  # nᵀẋ [m/s]


@dataclass(frozen=True)
class WallSeries:
    """``/phase_supervisor/wall_estimate``: the estimated wall line, one per change."""

    stamp_ns: np.ndarray
    d_m: np.ndarray  # crossing of the base x axis [m]
    alpha_rad: np.ndarray  # angle from the y axis [rad]


@dataclass(frozen=True)
class PhaseMessages:
    """``/phase_supervisor/phase`` (unstamped): the bag timestamps and the phases."""

    bag_stamp_ns: np.ndarray
    phase: np.ndarray


@dataclass(frozen=True)
class ScalarSeries:
    """A stamped scalar, e.g. the F/T temperature [°C]."""

    stamp_ns: np.ndarray
    value: np.ndarray


@dataclass(frozen=True)
class RunData:
    """One recorded run. Stamps are int64 ns of sim time; every series is sorted by stamp.

    Derived ground truth (from the parameters' nominal wall and ζ):

    - ``true_normal_force_n``: ``-nᵀ F_xy`` of ``true_contact`` [N], ≥ 0 pushing;
    - ``in_contact``: ``true_normal_force_n > 0``;
    - ``penetration_m``: signed distance of ``true_tip`` from the true wall [m], > 0 inside;
    - ``measured_normal_force_n``: ``-nᵀ F_xy`` of the filtered ``ft_wrench`` [N].
    """

    bag_dir: Path
    params: Mapping[str, Any]
    params_source: str
    truncated_reason: str | None
    joint_states: JointSeries
    joint_commands: JointSeries
    tracking_error: JointSeries
    ft_raw: WrenchSeries
    ft_wrench: WrenchSeries
    true_contact: WrenchSeries
    true_tip: PointSeries
    desired_tip: PointSeries
    beta_hat: VectorSeries
    normal: NormalSeries
    status: StatusSeries
    wall_estimate: WallSeries
    phase_messages: PhaseMessages | None
    clock_ns: np.ndarray | None
    temperature: ScalarSeries | None
    true_normal_force_n: np.ndarray
    in_contact: np.ndarray
    penetration_m: np.ndarray
    measured_normal_force_n: np.ndarray

    @property
    def name(self) -> str:
        return self.bag_dir.name

    @property
    def truncated(self) -> bool:
        """True if the bag or the run is incomplete (loaded with ``accept_truncated``)."""
        return self.truncated_reason is not None

    @property
    def zeta_mm(self) -> float:
        return float(self.params["zeta_mm"])

    @property
    def mode(self) -> str:
        return str(self.params["mode"])

    @property
    def desired_force_n(self) -> float:
        return float(self.params["desired_force_n"])

    @property
    def cycles(self) -> int | None:
        return int(self.params["cycles"]) if "cycles" in self.params else None

    @property
    def wall_alpha_rad(self) -> float:
        return math.radians(float(self.params["wall_alpha_deg"]))

    @property
    def wall_normal(self) -> np.ndarray:
        """Unit normal ``n = (cos α, sin α)`` into the wall (the true wall is parallel)."""
        return np.array([math.cos(self.wall_alpha_rad), math.sin(self.wall_alpha_rad)])

    @property
    def nominal_wall_d_m(self) -> float:
        return float(self.params["wall_d_m"])

    @property
    def true_wall_d_m(self) -> float:
        """``d − ζ / cos α``: the nominal wall moved by ζ towards the robot [m]."""
        return self.nominal_wall_d_m - self.zeta_mm * 1e-3 / math.cos(self.wall_alpha_rad)

    @property
    def servo_period_ns(self) -> int:
        """Servo period [ns], from ``servo_rate_hz`` or else the joint-state stamps."""
        if "servo_rate_hz" in self.params:
            return round(NS_PER_S / float(self.params["servo_rate_hz"]))
        return int(np.median(np.diff(self.joint_states.stamp_ns)))


# --------------------------------------------------------------------------- parameters


def parse_params_text(text: str, source: str) -> dict[str, Any]:
    """A params string (JSON, else YAML) as a flat mapping; ROS 2 parameter files are merged."""
    try:
        document = json.loads(text)
    except ValueError:
        try:
            document = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ParamsError(f"{source}: not JSON or YAML: {error}") from None
    return flatten_params(document, source)


def flatten_params(document: object, source: str) -> dict[str, Any]:
    """A flat ``{name: value}`` mapping, or the merged ``ros__parameters`` of a ROS 2 file."""
    if not isinstance(document, dict) or not document:
        raise ParamsError(f"{source}: expected a mapping of parameter values, got {document!r}")
    sections = {
        key: value["ros__parameters"]
        for key, value in document.items()
        if isinstance(value, dict) and "ros__parameters" in value
    }
    if not sections:
        return {str(key): value for key, value in document.items()}
    merged: dict[str, Any] = {}
    for key in sorted(sections, key=lambda name: name != "/**"):
        values = sections[key]
        if not isinstance(values, dict):
            raise ParamsError(f"{source}: section {key!r} ros__parameters is not a mapping")
        merged.update(values)
    return merged


def _params(bag_dir: Path, metadata: dict | None) -> tuple[dict[str, Any], str]:
    custom = (metadata or {}).get("custom_data") or {}
    if not isinstance(custom, dict):
        raise ParamsError(f"{bag_dir}: metadata custom_data is not a mapping: {custom!r}")
    if PARAMS_KEY in custom:
        text = custom[PARAMS_KEY]
        if not isinstance(text, str):
            raise ParamsError(f"{bag_dir}: custom_data {PARAMS_KEY!r} is not a string")
        values, source = parse_params_text(text, f"{bag_dir} custom_data"), "custom_data"
    elif (bag_dir / SIDECAR).is_file():
        path = bag_dir / SIDECAR
        try:
            text = path.read_text()
        except OSError as error:
            raise ParamsError(f"{path}: cannot read: {error.strerror}") from None
        values, source = parse_params_text(text, str(path)), SIDECAR
    else:
        raise ParamsError(
            f"{bag_dir}: no run parameters: neither metadata custom_data {PARAMS_KEY!r} "
            f"nor a sidecar {SIDECAR}"
        )
    missing = [key for key in REQUIRED_PARAMS if key not in values]
    if missing:
        raise ParamsError(f"{bag_dir}: run parameters ({source}) lack {missing}")
    for key in ("zeta_mm", "wall_d_m", "wall_alpha_deg", "desired_force_n"):
        value = values[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ParamsError(f"{bag_dir}: parameter {key}={value!r} is not a finite number")
    if abs(float(values["wall_alpha_deg"])) >= 90.0:
        raise ParamsError(
            f"{bag_dir}: wall_alpha_deg={values['wall_alpha_deg']} must be in (-90, 90)"
        )
    return values, source


def trajectory_end_ns(params: Mapping[str, Any], servo_period_ns: int) -> int | None:
    """Stamp of the servo step at which the trajectory ends [ns] (None if params lack a key)."""
    keys = ("cycles", *_CYCLE_KEYS)
    if any(key not in params for key in keys):
        return None
    cycle_s = sum(float(params[key]) for key in _CYCLE_KEYS)
    total_ns = round(int(params["cycles"]) * cycle_s * NS_PER_S)
    return (total_ns // servo_period_ns) * servo_period_ns


# --------------------------------------------------------------------------- raw reading


@dataclass
class _RawBag:
    metadata: dict | None  # rosbag2_bagfile_information, None if the file is missing
    types: dict[str, str]  # topic -> msgtype
    messages: dict[str, list[tuple[int, bytes]]]  # topic -> (bag timestamp, CDR) in bag order
    truncated_reason: str | None


def _read_metadata(bag_dir: Path) -> dict | None:
    path = bag_dir / "metadata.yaml"
    if not path.exists():
        return None
    try:
        document = yaml.safe_load(path.read_text())
    except OSError as error:
        raise BagReadError(f"{path}: cannot read: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise NotABagError(f"{path}: not YAML: {error}") from None
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise NotABagError(f"{path}: no 'rosbag2_bagfile_information' mapping: not a rosbag2 bag")
    return info


def _storage_files(bag_dir: Path, metadata: dict | None) -> list[Path]:
    if metadata is not None and isinstance(metadata.get("relative_file_paths"), list):
        return [bag_dir / Path(str(name)).name for name in metadata["relative_file_paths"]]
    return sorted(bag_dir.glob("*.mcap"))


def _has_footer(path: Path) -> bool:
    try:
        with path.open("rb") as stream:
            size = stream.seek(0, 2)
            if size < 2 * len(MCAP_MAGIC):
                return False
            stream.seek(size - len(MCAP_MAGIC))
            return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError as error:
        raise BagReadError(f"{path}: cannot read: {error.strerror}") from None


def _read_complete(bag_dir: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, bytes]]]]:
    types: dict[str, str] = {}
    messages: dict[str, list[tuple[int, bytes]]] = {}
    try:
        with Reader(bag_dir) as reader:
            for connection in reader.connections:
                known = types.setdefault(connection.topic, connection.msgtype)
                if known != connection.msgtype:
                    raise TopicTypeError(
                        f"{bag_dir}: topic {connection.topic} is recorded with two types, "
                        f"{known} and {connection.msgtype}"
                    )
                messages.setdefault(connection.topic, [])
            for connection, timestamp, data in reader.messages():
                messages[connection.topic].append((timestamp, bytes(data)))
    except ReaderError as error:
        raise BagReadError(f"{bag_dir}: rosbags cannot read the bag: {error}") from None
    except OSError as error:
        raise BagReadError(f"{bag_dir}: cannot read: {error}") from None
    return types, messages


def _read_partial(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, bytes]]]]:
    """Every complete record of an MCAP file, up to the first incomplete one."""
    channels: dict[int, Channel] = {}
    schemas: dict[int, str] = {}
    types: dict[str, str] = {}
    messages: dict[str, list[tuple[int, bytes]]] = {}

    def records() -> Iterator[object]:
        with path.open("rb") as stream:
            reader = StreamReader(stream, validate_crcs=True)
            try:
                yield from reader.records
            except (McapError, struct.error, ValueError, EOFError):
                return  # the truncated tail

    try:
        for record in records():
            if isinstance(record, Channel):
                channels[record.id] = record
                types.setdefault(record.topic, schemas.get(record.schema_id, ""))
                messages.setdefault(record.topic, [])
            elif isinstance(record, Message) and record.channel_id in channels:
                topic = channels[record.channel_id].topic
                messages[topic].append((record.log_time, bytes(record.data)))
            elif isinstance(record, Schema):
                schemas[record.id] = record.name
    except OSError as error:
        raise BagReadError(f"{path}: cannot read: {error.strerror}") from None
    return types, messages


def _read_raw(bag_dir: Path, accept_truncated: bool) -> _RawBag:
    if not bag_dir.exists():
        raise NotABagError(f"{bag_dir}: no such file or directory")
    if not bag_dir.is_dir():
        raise NotABagError(f"{bag_dir}: not a directory; a rosbag2 bag is a directory")
    metadata = _read_metadata(bag_dir)
    files = _storage_files(bag_dir, metadata)
    if metadata is None and not files:
        raise NotABagError(f"{bag_dir}: not a rosbag2 bag (no metadata.yaml, no .mcap file)")
    if metadata is not None and metadata.get("storage_identifier") != "mcap":
        raise BagReadError(
            f"{bag_dir}: storage {metadata.get('storage_identifier')!r} is not supported "
            "(the recorder writes mcap)"
        )
    missing = [str(path) for path in files if not path.is_file()]
    if missing:
        raise BagReadError(f"{bag_dir}: storage file(s) missing: {missing}")
    reason = None
    if metadata is None:
        reason = (
            "metadata.yaml is missing (the recorder did not close the bag; "
            f"`bag repair {bag_dir}` rebuilds it)"
        )
    elif not all(_has_footer(path) for path in files):
        reason = "the MCAP file ends without its footer (cut short)"
    if reason is not None:
        if not accept_truncated:
            raise TruncatedBagError(f"{bag_dir}: truncated bag: {reason}")
        types: dict[str, str] = {}
        messages: dict[str, list[tuple[int, bytes]]] = {}
        for path in files:
            file_types, file_messages = _read_partial(path)
            types.update(file_types)
            for topic, items in file_messages.items():
                messages.setdefault(topic, []).extend(items)
        return _RawBag(metadata, types, messages, reason)
    custom = metadata.get("custom_data")
    if isinstance(custom, dict) and REPAIRED_KEY in custom:
        reason = f"repaired by `bag repair` ({custom[REPAIRED_KEY]})"
        if not accept_truncated:
            raise TruncatedBagError(f"{bag_dir}: truncated bag: {reason}")
    types, messages = _read_complete(bag_dir)
    try:
        bagio.check_topics(bag_dir)  # metadata.yaml and the MCAP file list the same types
    except bagio.BagError as error:
        raise BagReadError(str(error)) from None
    counts = {
        entry["topic_metadata"]["name"]: int(entry["message_count"])
        for entry in metadata.get("topics_with_message_count") or []
        if isinstance(entry, dict) and "topic_metadata" in entry
    }
    short = {
        topic: (len(messages.get(topic, [])), count)
        for topic, count in counts.items()
        if len(messages.get(topic, [])) < count
    }
    if short:
        reason = "topics hold fewer messages than metadata.yaml counts: " + ", ".join(
            f"{topic} {have}/{want}" for topic, (have, want) in sorted(short.items())
        )
        if not accept_truncated:
            raise TruncatedBagError(f"{bag_dir}: truncated bag: {reason}")
    return _RawBag(metadata, types, messages, reason)


# --------------------------------------------------------------------------- decoding


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * NS_PER_S + int(header.stamp.nanosec)


def _clock_stamp(message: Any) -> int:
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


class _Decoder:
    def __init__(self, bag_dir: Path, raw: _RawBag) -> None:
        self.bag_dir = bag_dir
        self.raw = raw
        self.typestore = get_typestore(Stores.ROS2_JAZZY)

    def items(self, topic: str) -> list[tuple[int, bytes]]:
        """The topic's (bag timestamp, CDR payload) pairs, once its presence and type check."""
        expected = TOPIC_TYPES[topic]
        if topic not in self.raw.types:
            raise MissingTopicError(
                f"{self.bag_dir}: topic {topic} ({expected}) is not in the bag"
            )
        recorded = self.raw.types[topic]
        if recorded != expected:
            raise TopicTypeError(
                f"{self.bag_dir}: topic {topic} has type {recorded}, expected {expected}"
            )
        items = self.raw.messages.get(topic, [])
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
        if topic not in self.raw.types or not self.raw.messages.get(topic):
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
        stamps = np.array([_stamp(m.header) for _, m in items], dtype=np.int64)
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
                if _stamp(message.header) != stamps[index] or not np.array_equal(
                    np.array(fields(message), dtype=float), values[index], equal_nan=True
                ):
                    fast = None
                    break
        if fast is None:
            decoded = [self.decode(topic, i, data) for i, (_, data) in enumerate(items)]
            stamps = np.array([_stamp(m.header) for m in decoded], dtype=np.int64)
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
                if _stamp(message.header) != fast[0][index] or not all(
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
            stamps = np.array([_stamp(m.header) for m in decoded], dtype=np.int64)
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


def incompleteness(run: RunData) -> str | None:
    """Why a recorded run is incomplete, or None.

    Every servo-rate topic must start at stamp 0, hold one message per servo period without
    a gap and reach the end of the trajectory; the F/T topics must have no gap longer than
    1.5 F/T periods.
    """
    period = run.servo_period_ns
    end_ns = trajectory_end_ns(run.params, period)
    servo = {
        JOINT_STATES: run.joint_states.stamp_ns,
        JOINT_COMMANDS: run.joint_commands.stamp_ns,
        TRACKING_ERROR: run.tracking_error.stamp_ns,
        DESIRED_TIP: run.desired_tip.stamp_ns,
        BETA_HAT: run.beta_hat.stamp_ns,
        NORMAL: run.normal.stamp_ns,
        SUPERVISOR_STATUS: run.status.stamp_ns,
        TRUE_CONTACT: run.true_contact.stamp_ns,
        TRUE_TIP: run.true_tip.stamp_ns,
    }
    problems = []
    for topic, stamps in servo.items():
        if stamps[0] != 0:
            problems.append(f"{topic} starts at {stamps[0] / NS_PER_S:.3f} s, not 0")
        steps = np.diff(stamps)
        gaps = np.flatnonzero(steps != period)
        if gaps.size:
            lost = int(np.sum(steps[gaps] // period - 1))
            first = stamps[gaps[0]] / NS_PER_S
            problems.append(f"{topic} lost {lost} message(s), the first after {first:.3f} s")
        if end_ns is not None and stamps[-1] < end_ns:
            problems.append(
                f"{topic} stops at {stamps[-1] / NS_PER_S:.3f} s, the trajectory ends at "
                f"{end_ns / NS_PER_S:.3f} s"
            )
    if "ft_rate_hz" in run.params:
        ft_period = NS_PER_S / float(run.params["ft_rate_hz"])
        for topic, stamps in ((FT_RAW, run.ft_raw.stamp_ns), (FT_WRENCH, run.ft_wrench.stamp_ns)):
            steps = np.diff(stamps)
            gaps = np.flatnonzero(steps > 1.5 * ft_period)
            if stamps[0] > period:
                problems.append(f"{topic} starts at {stamps[0] / NS_PER_S:.3f} s")
            if gaps.size:
                lost = int(np.sum(np.round(steps[gaps] / ft_period) - 1))
                problems.append(
                    f"{topic} lost {lost} sample(s), the first after "
                    f"{stamps[gaps[0]] / NS_PER_S:.3f} s"
                )
    if not problems:
        return None
    shown = problems[:3]
    if len(problems) > 3:
        shown.append(f"and {len(problems) - 3} more topic problem(s)")
    return "; ".join(shown)


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _freeze(value: Any) -> Any:
    """Make every numpy array of a (nested) series read-only."""
    if isinstance(value, np.ndarray):
        return _readonly(value)
    if hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            _freeze(getattr(value, name))
    return value


def load_run(bag_dir: Path | str, *, accept_truncated: bool = False) -> RunData:
    """Load one run's bag directory into a :class:`RunData`.

    Raises:
        NotABagError: the path is not a rosbag2 directory.
        BagReadError: a file cannot be read or a message cannot be decoded.
        MissingTopicError / TopicTypeError: a needed topic is absent, empty or mistyped.
        TruncatedBagError: the bag or the run is incomplete and ``accept_truncated`` is False.
        ParamsError: the run's parameters are missing or malformed.
    """
    path = Path(bag_dir)
    raw = _read_raw(path, accept_truncated)
    params, params_source = _params(path, raw.metadata)
    decoder = _Decoder(path, raw)
    for topic in REQUIRED_TOPICS:  # name every missing or mistyped topic before decoding
        if topic not in raw.types:
            raise MissingTopicError(
                f"{path}: topic {topic} ({TOPIC_TYPES[topic]}) is not in the bag"
            )
        if raw.types[topic] != TOPIC_TYPES[topic]:
            raise TopicTypeError(
                f"{path}: topic {topic} has type {raw.types[topic]}, expected {TOPIC_TYPES[topic]}"
            )
    joint_states = decoder.joints(JOINT_STATES)
    true_contact = decoder.wrenches(TRUE_CONTACT)
    true_tip = decoder.points(TRUE_TIP)
    ft_wrench = decoder.wrenches(FT_WRENCH)
    normal_vector = decoder.vectors(NORMAL)
    phase_items = decoder.optional(PHASE)
    clock_items = decoder.optional(CLOCK)
    temperature = decoder.temperature()
    run = RunData(
        bag_dir=path,
        params=MappingProxyType(dict(params)),
        params_source=params_source,
        truncated_reason=raw.truncated_reason,
        joint_states=joint_states,
        joint_commands=decoder.joints(JOINT_COMMANDS),
        tracking_error=decoder.joints(TRACKING_ERROR),
        ft_raw=decoder.wrenches(FT_RAW),
        ft_wrench=ft_wrench,
        true_contact=true_contact,
        true_tip=true_tip,
        desired_tip=decoder.points(DESIRED_TIP),
        beta_hat=decoder.vectors(BETA_HAT),
        normal=NormalSeries(
            normal_vector.stamp_ns,
            normal_vector.values[:, 0].copy(),
            normal_vector.values[:, 1].copy(),
            normal_vector.values[:, 2] > 0.5,
        ),
        status=decoder.status(),
        wall_estimate=decoder.walls(),
        phase_messages=None
        if phase_items is None
        else PhaseMessages(
            np.array([t for t, _ in phase_items], dtype=np.int64),
            np.array([m.data for _, m in phase_items], dtype=str),
        ),
        clock_ns=None
        if clock_items is None
        else np.sort(np.array([_clock_stamp(m) for _, m in clock_items], dtype=np.int64)),
        temperature=temperature,
        true_normal_force_n=np.empty(0),
        in_contact=np.empty(0, dtype=bool),
        penetration_m=np.empty(0),
        measured_normal_force_n=np.empty(0),
    )
    n = run.wall_normal
    true_force = -(true_contact.force[:, :2] @ n)
    wall_point = np.array([run.true_wall_d_m, 0.0])
    derived = {
        "true_normal_force_n": true_force,
        "in_contact": true_force > 0.0,
        "penetration_m": (true_tip.xy - wall_point) @ n,
        "measured_normal_force_n": -(ft_wrench.force[:, :2] @ n),
    }
    run = replace(run, **derived)
    if raw.truncated_reason is None:
        reason = incompleteness(run)
        if reason is not None:
            if not accept_truncated:
                raise TruncatedBagError(f"{path}: incomplete recording: {reason}")
            run = replace(run, truncated_reason=reason)
    return _freeze(run)


__all__ = [
    "BagReadError",
    "JointSeries",
    "MissingTopicError",
    "NormalSeries",
    "NotABagError",
    "ParamsError",
    "PhaseMessages",
    "PointSeries",
    "RunData",
    "RunDataError",
    "ScalarSeries",
    "StatusSeries",
    "TopicTypeError",
    "TruncatedBagError",
    "VectorSeries",
    "WallSeries",
    "WrenchSeries",
    "load_run",
]
