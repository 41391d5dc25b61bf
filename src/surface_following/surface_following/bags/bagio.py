"""rosbag2 bags as ROS 2 Jazzy writes them (MCAP storage, metadata version 9), ROS-free.

Writing goes through ``rosbags`` (pinned 0.11.9) with three additions Jazzy's recorder has
and the rosbags writer lacks:

- each MCAP channel carries ``topic_type_hash`` next to ``offered_qos_profiles`` (Jazzy's
  MCAP plugin reads the hash from there when it opens the file without ``metadata.yaml``);
- ``ros_distro`` is the ROS distribution (``$ROS_DISTRO``, else ``jazzy``), not ``rosbags``,
  both in ``metadata.yaml`` and in the MCAP ``rosbag2`` metadata record — ``metadata.yaml``
  is rewritten once after rosbags closed the bag (atomically, through a temporary file);
- :meth:`BagWriter.flush` ends the current MCAP chunk and flushes the file, so that a
  recorder killed with SIGKILL leaves every chunk written up to its last flush intact on
  disk. rosbags itself only ends a chunk at 1 MiB and never flushes; ``flush`` calls the
  rosbags MCAP writer's ``close_chunk`` (an undocumented method of rosbags 0.11.9).

A killed recording has no summary, no footer and no ``metadata.yaml``: the readers here
refuse it with :class:`BagError`. :func:`repair` (``bag repair BAG``) rebuilds it: it reads
the file record by record up to the first incomplete one, writes a complete MCAP file and
``metadata.yaml`` from what it recovered (topics with type, type hash and offered QoS from
the MCAP channels; counts, start and duration from the messages) and marks the bag in
``custom_data`` (:data:`REPAIRED_KEY`); the original files are kept, renamed ``*.orig``.
So that a killed recording keeps its ``custom_data`` too, :meth:`BagWriter.open` writes it
into the MCAP data section as a Metadata record (:data:`CUSTOM_DATA_RECORD`) and flushes.

Timestamps are integer nanoseconds. Reading yields messages in timestamp order.
"""

from __future__ import annotations

import datetime
import functools
import os
import shutil
import struct
import sys
import tempfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import yaml
import zstandard
from rosbags.interfaces import Connection, ConnectionExtRosbag2, Qos
from rosbags.rosbag2 import Reader, ReaderError, Writer, WriterError
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapWriter,
    write_channel,
    write_record,
    write_string,
    write_uint32,
)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

METADATA_VERSION = 9
STORAGE_ID = "mcap"
SERIALIZATION_FORMAT = "cdr"
METADATA_FILE = "metadata.yaml"
MCAP_MAGIC = b"\x89MCAP0\r\n"
DEFAULT_CHUNK_BYTES = 768 * 1024  # the MCAP C++ writer's default chunk size
DEFAULT_ROS_DISTRO = "jazzy"
# MCAP Metadata record holding the bag's custom_data, written when the bag is opened
CUSTOM_DATA_RECORD = "surface_following.custom_data"
# custom_data key of a bag rebuilt by :func:`repair` (its value says what was recovered)
REPAIRED_KEY = "surface_following.repaired"
ORIGINAL_SUFFIX = ".orig"  # the files of a repaired bag as they were before the repair


class BagError(Exception):
    """A path that is not a readable bag, or a bag that cannot be written."""


@dataclass(frozen=True)
class TopicSpec:
    """A topic to record: name, ROS type (``pkg/msg/Name``), what the publishers offered.

    ``type_hash`` is the ``RIHS01_…`` hash the publishers advertise; empty means "compute
    it from the message definition".
    """

    name: str
    msgtype: str
    offered_qos: tuple[Qos, ...] = ()
    type_hash: str = ""
    serialization_format: str = SERIALIZATION_FORMAT
    definition: str = ""  # the stored message definition; empty: from the installed type


class RawMessage(NamedTuple):
    """One serialised message as stored: receive stamp [ns] and CDR bytes."""

    topic: str
    msgtype: str
    stamp_ns: int
    data: bytes


class BagMessage(NamedTuple):
    """One deserialised message and its receive stamp [ns]."""

    topic: str
    msgtype: str
    stamp_ns: int
    message: Any


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag as its metadata describes it."""

    name: str
    msgtype: str
    serialization_format: str
    message_count: int
    type_hash: str
    offered_qos: tuple[dict, ...]


@dataclass(frozen=True)
class BagInfo:
    """What ``ros2 bag info`` shows, plus the QoS profiles and ``custom_data``."""

    path: Path
    version: int
    storage_identifier: str
    ros_distro: str
    files: tuple[str, ...]
    size_bytes: int
    start_ns: int
    duration_ns: int
    message_count: int
    topics: tuple[TopicInfo, ...]
    custom_data: dict[str, str] = field(default_factory=dict)
    compression_format: str = ""
    compression_mode: str = ""

    @property
    def end_ns(self) -> int:
        return self.start_ns + self.duration_ns

    def topic(self, name: str) -> TopicInfo:
        for info in self.topics:
            if info.name == name:
                return info
        raise KeyError(name)


# --------------------------------------------------------------------------- types


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The Jazzy message types known to rosbags (shared; custom types get registered here)."""
    return get_typestore(Stores.ROS2_JAZZY)


def _share_directories() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(prefix) / "share" for prefix in prefixes]


def _register_from_share(store: Typestore, msgtype: str, seen: set[str]) -> None:
    """Register ``msgtype`` (and what it uses) from an installed ``.msg`` file."""
    if msgtype in store.fielddefs or msgtype in seen:
        return
    seen.add(msgtype)
    package, kind, name = _split_type(msgtype)
    for share in _share_directories():
        path = share / package / kind / f"{name}.msg"
        if path.is_file():
            types = get_types_from_msg(path.read_text(encoding="utf-8"), msgtype)
            break
    else:
        raise BagError(
            f"no definition of message type {msgtype!r}: not a Jazzy type known to rosbags "
            f"and no {package}/{kind}/{name}.msg under AMENT_PREFIX_PATH"
        )
    for _, fields in types.values():
        for _, (_, spec) in fields:
            for candidate in _referenced_types(spec):
                _register_from_share(store, candidate, seen)
    store.register(types)


def _referenced_types(spec: Any) -> list[str]:
    """Message type names inside a rosbags field description (nested, arrays, sequences)."""
    names: list[str] = []
    if isinstance(spec, str) and spec.count("/") == 2:
        names.append(spec)
    elif isinstance(spec, tuple):
        for part in spec:
            names.extend(_referenced_types(part))
    return names


def _split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise BagError(f"message type {msgtype!r} is not of the form pkg/msg/Name")
    return parts[0], parts[1], parts[2]


def message_definition(msgtype: str) -> tuple[str, str]:
    """``(definition text as Jazzy stores it in the MCAP schema, RIHS01 hash)``."""
    store = typestore()
    _register_from_share(store, msgtype, set())
    definition, _ = store.generate_msgdef(msgtype, ros_version=2)
    return definition, store.hash_rihs01(msgtype)


def qos_to_dict(qos: Qos) -> dict:
    """One QoS profile as Jazzy writes it in ``offered_qos_profiles`` (v9: policy names)."""
    return dump_qos_v9([qos])[0]


# --------------------------------------------------------------------------- writing


# MCAP Message record: opcode, record length, channel id, sequence, log time, publish time
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_OP_MESSAGE = 0x05
_ROSBAGS_CHUNK_LIMIT = 2**20


class _McapStorage(McapWriter):
    """rosbags' MCAP writer with Jazzy's channel metadata and ROS distro."""

    ros_distro = DEFAULT_ROS_DISTRO

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        metadata = BytesIO()
        write_string(metadata, "offered_qos_profiles")
        write_string(metadata, offered_qos_profiles)
        write_string(metadata, "topic_type_hash")
        write_string(metadata, connection.digest)
        extension = connection.ext
        serialization = (
            extension.serialization_format
            if isinstance(extension, ConnectionExtRosbag2)
            else SERIALIZATION_FORMAT
        )
        channel = Channel(
            connection.id, connection.msgtype, connection.topic, serialization, metadata.getvalue()
        )
        self.channels.append(channel)
        self.channel_stats[connection.id] = 0
        write_channel(self.chunk.bio, channel, self.schemas)

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """The same MCAP Message record as rosbags writes, packed in one call (~3× faster)."""
        chunk = self.chunk
        if timestamp < self.message_start_time:
            self.message_start_time = timestamp
        if timestamp > self.message_end_time:
            self.message_end_time = timestamp
        if timestamp < chunk.message_start_time:
            chunk.message_start_time = timestamp
        if timestamp > chunk.message_end_time:
            chunk.message_end_time = timestamp
        self.channel_stats[connection.id] += 1
        bio = chunk.bio
        chunk.msgs[connection.id].append((timestamp, bio.tell()))
        bio.write(
            _MESSAGE_HEAD.pack(
                _OP_MESSAGE, _MESSAGE_FIXED + len(data), connection.id, 0, timestamp, timestamp
            )
        )
        bio.write(data)
        if bio.tell() > _ROSBAGS_CHUNK_LIMIT:
            self.close_chunk()

    def close(self, version: int, metadata: str) -> None:
        document = yaml.safe_load(metadata)
        document["ros_distro"] = self.ros_distro
        document["custom_data"] = document.get("custom_data") or {}
        super().close(version, yaml.safe_dump(document, sort_keys=False).strip())

    def write_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """An MCAP Metadata record in the data section (between chunks), flushed."""
        entries = BytesIO()
        for key, value in values.items():
            write_string(entries, key)
            write_string(entries, value)
        record = BytesIO()
        write_string(record, name)
        write_uint32(record, entries.tell())
        record.write(entries.getbuffer())
        write_record(self.bio, 0x0C, record)
        self.bio.flush()

    def end_chunk(self) -> None:
        """Write the pending chunk (if it holds messages) and flush the file."""
        if self.chunk.msgs:
            self.close_chunk()
        self.bio.flush()


class _Rosbag2Writer(Writer):
    STORAGE_PLUGINS: ClassVar = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _McapStorage}


class BagWriter:
    """Writes one rosbag2 bag directory (MCAP, metadata v9). Use as a context manager.

    ``path`` must not exist. Topics are added with :meth:`add_topic` (also while writing);
    messages are written with :meth:`write` / :meth:`write_many`; :meth:`flush` makes what
    was written so far survive a SIGKILL; :meth:`close` writes the summary and
    ``metadata.yaml``.
    """

    def __init__(
        self,
        path: Path | str,
        *,
        custom_data: Mapping[str, str] | None = None,
        ros_distro: str | None = None,
        chunk_bytes: int = DEFAULT_CHUNK_BYTES,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"output {self.path} exists already; choose a new bag directory")
        if chunk_bytes <= 0:
            raise BagError(f"chunk_bytes={chunk_bytes} must be positive")
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or DEFAULT_ROS_DISTRO
        self.chunk_bytes = chunk_bytes
        self._custom_data = dict(custom_data or {})
        self._writer = _Rosbag2Writer(
            self.path, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP
        )
        self._connections: list[Connection] = []
        self._topics: list[TopicSpec] = []
        self._open = False

    # lifecycle
    def open(self) -> BagWriter:
        try:
            self._writer.open()
        except WriterError as error:
            raise BagError(f"cannot create bag {self.path}: {error}") from None
        storage = self._storage()
        storage.ros_distro = self.ros_distro
        self._open = True
        for key, value in self._custom_data.items():
            self.set_custom_data(key, value)
        if self._custom_data:  # survives a SIGKILL (metadata.yaml is only written at close)
            storage.write_metadata(CUSTOM_DATA_RECORD, self._custom_data)
        return self

    def close(self) -> None:
        """Write the MCAP summary and ``metadata.yaml``."""
        if not self._open:
            return
        self._open = False
        try:
            self._writer.close()
        except (WriterError, OSError) as error:
            raise BagError(f"cannot close bag {self.path}: {error}") from None
        _rewrite_metadata(self.path / METADATA_FILE, self.ros_distro)

    def abort(self) -> None:
        """Stop writing without summary or metadata (the file keeps its flushed chunks)."""
        self._open = False
        self._writer.abort()

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, traceback) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # content
    @property
    def topics(self) -> tuple[TopicSpec, ...]:
        return tuple(self._topics)

    @property
    def message_count(self) -> int:
        return sum(self._writer.counts.values())

    @property
    def storage_path(self) -> Path:
        """The ``.mcap`` file inside the bag directory."""
        return self._storage().path

    def set_custom_data(self, key: str, value: str) -> None:
        if not isinstance(key, str) or not key:
            raise BagError(f"custom_data key {key!r} must be a non-empty string")
        if not isinstance(value, str):
            raise BagError(f"custom_data value of {key!r} must be a string, got {value!r}")
        self._custom_data[key] = value
        if self._open:
            self._writer.set_custom_data(key, value)

    def add_topic(self, spec: TopicSpec) -> int:
        """Register a topic; returns the id to pass to :meth:`write`."""
        self._require_open()
        if any(existing.name == spec.name for existing in self._topics):
            raise BagError(f"topic {spec.name} is already in bag {self.path}")
        if spec.definition and spec.type_hash:  # copied from another bag
            definition, computed_hash = spec.definition, spec.type_hash
        else:
            try:
                definition, computed_hash = message_definition(spec.msgtype)
            except BagError:
                if not spec.type_hash:
                    raise
                definition, computed_hash = spec.definition, spec.type_hash
        connection = self._writer.add_connection(
            spec.name,
            spec.msgtype,
            msgdef=definition,
            rihs01=spec.type_hash or computed_hash,
            serialization_format=spec.serialization_format,
            offered_qos_profiles=list(spec.offered_qos),
        )
        self._connections.append(connection)
        self._topics.append(spec)
        return len(self._connections) - 1

    def write(self, topic_id: int, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write one serialised message with its receive stamp [ns]."""
        self._writer.write(self._connections[topic_id], stamp_ns, data)

    def write_many(self, records: Iterable[tuple[int, int, bytes]]) -> int:
        """Write ``(topic_id, stamp_ns, data)`` records; returns how many were written."""
        self._require_open()
        connections = self._connections
        write = self._writer.write
        count = 0
        for topic_id, stamp_ns, data in records:
            write(connections[topic_id], stamp_ns, data)
            count += 1
        storage = self._storage()
        if storage.chunk.msgs and storage.chunk.bio.tell() >= self.chunk_bytes:
            storage.close_chunk()
        return count

    def flush(self) -> None:
        """End the current chunk and flush the file: a later SIGKILL keeps all of it."""
        self._require_open()
        self._storage().end_chunk()

    def _storage(self) -> _McapStorage:
        storage = self._writer.storage
        if not isinstance(storage, _McapStorage):
            raise BagError(f"bag {self.path} is not open for writing")
        return storage

    def _require_open(self) -> None:
        if not self._open:
            raise BagError(f"bag {self.path} is not open for writing")


# Key orders of Jazzy's metadata.yaml (rosbag2_storage's YAML encoders); rosbags sorts keys.
_BAG_KEYS = (
    "version",
    "storage_identifier",
    "duration",
    "starting_time",
    "message_count",
    "topics_with_message_count",
    "compression_format",
    "compression_mode",
    "relative_file_paths",
    "files",
    "custom_data",
    "ros_distro",
)
_TOPIC_KEYS = ("topic_metadata", "message_count")
_METADATA_KEYS = (
    "name",
    "type",
    "serialization_format",
    "offered_qos_profiles",
    "type_description_hash",
)
_FILE_KEYS = ("path", "starting_time", "duration", "message_count")
_QOS_KEYS = (
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
    "avoid_ros_namespace_conventions",
)
_TIME_KEYS = ("sec", "nsec")


def _key_order(node: dict) -> tuple[str, ...]:
    for marker, order in (
        ("version", _BAG_KEYS),
        ("topic_metadata", _TOPIC_KEYS),
        ("serialization_format", _METADATA_KEYS),
        ("path", _FILE_KEYS),
        ("reliability", _QOS_KEYS),
        ("nsec", _TIME_KEYS),
    ):
        if marker in node:
            return order
    return ()


def _jazzy_order(node: Any, parent_key: str = "") -> Any:
    """Mappings reordered as Jazzy writes them (other keys keep their place, last)."""
    if isinstance(node, dict):
        if parent_key == "custom_data":
            return dict(node)
        order = _key_order(node)
        keys = [k for k in order if k in node] + [k for k in node if k not in order]
        return {key: _jazzy_order(node[key], key) for key in keys}
    if isinstance(node, list):
        return [_jazzy_order(item, parent_key) for item in node]
    return node


class _MetadataDumper(yaml.SafeDumper):
    """Multi-line strings (a parameter file in custom_data) as YAML literal blocks."""


def _represent_string(dumper: yaml.SafeDumper, value: str) -> yaml.ScalarNode:
    style = "|" if "\n" in value else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", value, style=style)


_MetadataDumper.add_representer(str, _represent_string)


def _rewrite_metadata(path: Path, ros_distro: str) -> None:
    """metadata.yaml with the ROS distro, ``custom_data: {}`` when empty, Jazzy's key order."""
    document = yaml.safe_load(path.read_text(encoding="utf-8"))
    information = document["rosbag2_bagfile_information"]
    information["ros_distro"] = ros_distro
    information["custom_data"] = information.get("custom_data") or {}
    text = yaml.dump(
        _jazzy_order(document),
        Dumper=_MetadataDumper,
        sort_keys=False,
        width=1_000_000,
        allow_unicode=True,
    )
    temporary = path.with_suffix(".yaml.tmp")
    temporary.write_text(text, encoding="utf-8")
    temporary.replace(path)


# --------------------------------------------------------------------------- reading


def _load_metadata(bag: Path) -> dict:
    """The ``rosbag2_bagfile_information`` of a bag directory, checked; BagError otherwise."""
    if not bag.exists():
        raise BagError(f"{bag}: no such bag directory")
    if not bag.is_dir():
        raise BagError(f"{bag} is not a bag: a rosbag2 bag is a directory with {METADATA_FILE}")
    metadata_path = bag / METADATA_FILE
    if not metadata_path.is_file():
        hint = ""
        if any(bag.glob("*.mcap")):
            hint = (
                " (it holds .mcap data: a recording that was killed leaves no metadata; "
                f"its flushed chunks are still in the .mcap file: `bag repair {bag}` "
                "rebuilds the bag)"
            )
        raise BagError(f"{bag} is not a bag: {METADATA_FILE} is missing{hint}")
    try:
        document = yaml.safe_load(metadata_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise BagError(f"{metadata_path}: corrupt metadata: {error}") from None
    if not isinstance(document, dict) or not isinstance(
        document.get("rosbag2_bagfile_information"), dict
    ):
        raise BagError(f"{metadata_path}: corrupt metadata: no rosbag2_bagfile_information")
    information = document["rosbag2_bagfile_information"]
    try:
        version = int(information["version"])
        storage = str(information["storage_identifier"])
        files = [str(name) for name in information["relative_file_paths"]]
        int(information["duration"]["nanoseconds"])
        int(information["starting_time"]["nanoseconds_since_epoch"])
        int(information["message_count"])
        for entry in information["topics_with_message_count"]:
            int(entry["message_count"])
            str(entry["topic_metadata"]["name"])
            str(entry["topic_metadata"]["type"])
    except (KeyError, TypeError, ValueError) as error:
        raise BagError(f"{metadata_path}: corrupt metadata: bad or missing {error}") from None
    if not 1 <= version <= METADATA_VERSION:
        raise BagError(
            f"{metadata_path}: metadata version {version} is not supported (1..{METADATA_VERSION})"
        )
    if storage != STORAGE_ID:
        raise BagError(
            f"{bag}: unknown storage {storage!r}: this tool reads rosbag2 bags with "
            f"storage {STORAGE_ID!r}"
        )
    for name in files:
        _check_mcap(bag / Path(name).name)
    return information


def _check_mcap(path: Path) -> None:
    """The file exists and is a complete MCAP file (magic at both ends)."""
    if not path.is_file():
        raise BagError(f"{path}: storage file listed in {METADATA_FILE} is missing")
    size = path.stat().st_size
    with path.open("rb") as stream:
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise BagError(f"{path} is not an MCAP file (bad magic {head!r})")
        stream.seek(max(0, size - len(MCAP_MAGIC)))
        tail = stream.read(len(MCAP_MAGIC))
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise BagError(
            f"{path} is truncated: {size} bytes and no MCAP footer (the recording was "
            f"interrupted before the bag was closed; `bag repair {path.parent}` rebuilds it)"
        )


def _open_reader(bag: Path) -> Reader:
    _load_metadata(bag)
    reader = Reader(bag)
    try:
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError, TypeError) as error:
        raise BagError(f"{bag}: unreadable bag: {error}") from None
    return reader


def _selected(reader: Reader, topics: Iterable[str] | None) -> list[Connection]:
    connections = list(reader.connections)
    if topics is None:
        return connections
    wanted = set(topics)
    missing = wanted - {c.topic for c in connections}
    if missing:
        raise BagError(f"{reader.path}: no topic {sorted(missing)} in the bag")
    return [c for c in connections if c.topic in wanted]


def read_raw(bag: Path | str, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """Every message of the bag (or of ``topics``) as stored, in timestamp order."""
    reader = _open_reader(Path(bag))
    try:
        connections = _selected(reader, topics)
        try:
            for connection, stamp_ns, data in reader.messages(connections=connections):
                yield RawMessage(connection.topic, connection.msgtype, stamp_ns, data)
        except (ReaderError, OSError, ValueError) as error:
            raise BagError(f"{bag}: unreadable data: {error}") from None
    finally:
        reader.close()


def read_messages(
    bag: Path | str,
    topics: Iterable[str] | None = None,
    decode: Callable[[bytes, str], Any] | None = None,
) -> Iterator[BagMessage]:
    """Deserialised messages in timestamp order.

    ``decode(data, msgtype)`` defaults to rosbags' CDR deserialiser (rosbags dataclasses
    with the ROS field names); pass e.g. a wrapper of ``rclpy.serialization.
    deserialize_message`` to get rclpy messages.
    """
    if decode is None:
        store = typestore()
        _register_bag_types(Path(bag), store)
        decode = store.deserialize_cdr
    for raw in read_raw(bag, topics):
        yield BagMessage(raw.topic, raw.msgtype, raw.stamp_ns, decode(raw.data, raw.msgtype))


def _register_bag_types(bag: Path, store: Typestore) -> None:
    """Types the Jazzy store lacks are registered from the definitions stored in the bag."""
    reader = _open_reader(bag)
    try:
        for connection in reader.connections:
            if connection.msgtype in store.fielddefs or not connection.msgdef.data:
                continue
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
    finally:
        reader.close()


def inspect(bag: Path | str) -> BagInfo:
    """Summary of a bag from its ``metadata.yaml``, after checking the storage opens."""
    path = Path(bag)
    information = _load_metadata(path)
    reader = _open_reader(path)
    try:
        connections = _storage_connections(reader)
        stored = {c.topic: c.msgcount for c in connections}
        stored_types = {c.topic: c.msgtype for c in connections}
    finally:
        reader.close()
    topics = []
    for entry in information["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        qos = meta.get("offered_qos_profiles") or []
        if isinstance(qos, str):  # metadata version <= 8 stores the list as a YAML string
            qos = yaml.safe_load(qos) or []
        topics.append(
            TopicInfo(
                name=meta["name"],
                msgtype=meta["type"],
                serialization_format=meta.get("serialization_format", ""),
                message_count=int(entry["message_count"]),
                type_hash=meta.get("type_description_hash", ""),
                offered_qos=tuple(qos),
            )
        )
    _check_topics(path, topics, stored_types)
    for topic in topics:
        if topic.name in stored and stored[topic.name] != topic.message_count:
            raise BagError(
                f"{path}: corrupt metadata: {METADATA_FILE} counts {topic.message_count} "
                f"messages on {topic.name}, the MCAP file {stored[topic.name]}"
            )
    files = tuple(str(name) for name in information["relative_file_paths"])
    return BagInfo(
        path=path,
        version=int(information["version"]),
        storage_identifier=information["storage_identifier"],
        ros_distro=str(information.get("ros_distro") or ""),
        files=files,
        size_bytes=sum((path / Path(name).name).stat().st_size for name in files),
        start_ns=int(information["starting_time"]["nanoseconds_since_epoch"]),
        duration_ns=int(information["duration"]["nanoseconds"]),
        message_count=int(information["message_count"]),
        topics=tuple(topics),
        custom_data={str(k): str(v) for k, v in (information.get("custom_data") or {}).items()},
        compression_format=str(information.get("compression_format") or ""),
        compression_mode=str(information.get("compression_mode") or ""),
    )


def _storage_connections(reader: Reader) -> list[Connection]:
    """The connections of the storage files with the counts of their MCAP statistics."""
    directory = reader.storage
    connections: list[Connection] = []
    for storage in getattr(directory, "storages", []):
        connections.extend(storage.connections)
    return connections


def check_topics(bag: Path | str) -> None:
    """BagError unless metadata.yaml and the MCAP file list the same topics and types."""
    path = Path(bag)
    information = _load_metadata(path)
    reader = _open_reader(path)
    try:
        stored = {c.topic: c.msgtype for c in _storage_connections(reader)}
    finally:
        reader.close()
    listed = [
        TopicInfo(entry["topic_metadata"]["name"], entry["topic_metadata"]["type"], "", 0, "", ())
        for entry in information["topics_with_message_count"]
    ]
    _check_topics(path, listed, stored)


def _check_topics(path: Path, topics: Iterable[TopicInfo], stored: Mapping[str, str]) -> None:
    """metadata.yaml and the MCAP channels must list the same topics with the same types.

    rosbags pairs them by name *and* type: a mismatch would silently hide a topic's data.
    """
    listed = {topic.name: topic.msgtype for topic in topics}
    for name, msgtype in sorted(listed.items()):
        if name not in stored:
            raise BagError(
                f"{path}: corrupt bag: topic {name} ({msgtype}) is listed in {METADATA_FILE} "
                "but missing from the MCAP file"
            )
        if stored[name] != msgtype:
            raise BagError(
                f"{path}: corrupt bag: topic {name} has type {msgtype} in {METADATA_FILE} "
                f"but {stored[name]} in the MCAP file"
            )
    unlisted = sorted(set(stored) - set(listed))
    if unlisted:
        raise BagError(
            f"{path}: corrupt bag: the MCAP file holds topic(s) {unlisted} that "
            f"{METADATA_FILE} does not list"
        )


# --------------------------------------------------------------------------- repair

_OP_HEADER = 0x01
_OP_FOOTER = 0x02
_OP_SCHEMA = 0x03
_OP_CHANNEL = 0x04
_OP_CHUNK = 0x06
_OP_METADATA = 0x0C
_OP_DATA_END = 0x0F
_RECORD_HEAD = struct.Struct("<BQ")
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")


class _CutError(Exception):
    """A record that ends beyond the data or is malformed: the readable part ends here."""


@dataclass
class _Cursor:
    data: bytes | memoryview
    position: int = 0

    def take(self, size: int) -> bytes | memoryview:
        end = self.position + size
        if size < 0 or end > len(self.data):
            raise _CutError(f"a field of {size} bytes at offset {self.position} passes the end")
        chunk = self.data[self.position : end]
        self.position = end
        return chunk

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        try:
            return bytes(self.take(self.u32())).decode("utf-8")
        except UnicodeDecodeError as error:
            raise _CutError(f"a string that is not UTF-8 ({error})") from None

    def string_map(self) -> dict[str, str]:
        body = _Cursor(self.take(self.u32()))
        values: dict[str, str] = {}
        while body.position < len(body.data):
            key = body.string()
            values[key] = body.string()
        return values


@dataclass(frozen=True)
class SalvagedChannel:
    """One MCAP channel of a salvaged file: topic, type and what the recorder stored with it."""

    channel_id: int
    topic: str
    msgtype: str
    encoding: str
    definition: str
    metadata: dict[str, str]


@dataclass
class Salvage:
    """Everything readable in an MCAP file, in file order, up to its first incomplete record.

    ``messages`` are ``(channel id, log time [ns], data)``; ``readable_bytes`` is where the
    readable part ends; ``complete`` is True when the data section ended properly.
    """

    path: Path
    size_bytes: int
    channels: dict[int, SalvagedChannel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    readable_bytes: int = 0
    complete: bool = False
    stopped: str = ""


def salvage_mcap(path: Path | str) -> Salvage:
    """Read an MCAP file record by record (chunks checked whole), tolerating a cut tail."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as error:
        raise BagError(f"{path}: cannot read: {error.strerror}") from None
    if data[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise BagError(f"{path} is not an MCAP file (bad magic {data[: len(MCAP_MAGIC)]!r})")
    salvage = Salvage(path, len(data), readable_bytes=len(MCAP_MAGIC))
    schemas: dict[int, tuple[str, str]] = {}
    view = memoryview(data)
    position = len(MCAP_MAGIC)
    try:
        while position < len(data):
            if position + _RECORD_HEAD.size > len(data):
                raise _CutError(f"a record header at offset {position} is cut")
            opcode, length = _RECORD_HEAD.unpack_from(data, position)
            start = position + _RECORD_HEAD.size
            if start + length > len(data):
                raise _CutError(f"record 0x{opcode:02x} at offset {position} is cut")
            body = view[start : start + length]
            if opcode in (_OP_DATA_END, _OP_FOOTER):
                salvage.complete = True
                salvage.readable_bytes = len(data)
                break
            if opcode == _OP_HEADER and _Cursor(body).string() != "ros2":
                raise BagError(f"{path}: MCAP profile is not ros2: not a rosbag2 file")
            if opcode == _OP_CHUNK:
                records = _chunk_records(body)
                for inner_opcode, inner in records:  # the chunk is whole: take all of it
                    _take_record(inner_opcode, inner, schemas, salvage)
            else:
                _take_record(opcode, body, schemas, salvage)
            position = start + length
            salvage.readable_bytes = position
    except _CutError as cut:
        salvage.stopped = str(cut)
    return salvage


def _chunk_records(body: memoryview) -> list[tuple[int, memoryview]]:
    """The records of one Chunk record body, checked (size, CRC); _CutError if it is damaged."""
    cursor = _Cursor(body)
    cursor.u64()  # message start time
    cursor.u64()  # message end time
    uncompressed_size = cursor.u64()
    crc = cursor.u32()
    compression = cursor.string()
    records = cursor.take(cursor.u64())
    if compression == "zstd":
        try:
            records = zstandard.ZstdDecompressor().decompress(
                bytes(records), max_output_size=uncompressed_size
            )
        except zstandard.ZstdError as error:
            raise _CutError(f"a zstd chunk that cannot be decompressed ({error})") from None
    elif compression:
        raise _CutError(f"a chunk compressed with {compression!r} (not supported by repair)")
    if len(records) != uncompressed_size:
        raise _CutError(f"a chunk of {len(records)} bytes, its header says {uncompressed_size}")
    if crc and zlib.crc32(records) != crc:
        raise _CutError("a chunk whose CRC does not match")
    inner = _Cursor(memoryview(records))
    found: list[tuple[int, memoryview]] = []
    while inner.position < len(inner.data):
        opcode = inner.take(1)[0]
        found.append((opcode, memoryview(inner.take(inner.u64()))))
    return found


def _take_record(
    opcode: int, body: memoryview, schemas: dict[int, tuple[str, str]], salvage: Salvage
) -> None:
    cursor = _Cursor(body)
    if opcode == _OP_SCHEMA:
        schema_id = cursor.u16()
        name = cursor.string()
        cursor.string()  # encoding
        schemas[schema_id] = (name, bytes(cursor.take(cursor.u32())).decode("utf-8", "replace"))
    elif opcode == _OP_CHANNEL:
        channel_id = cursor.u16()
        schema_id = cursor.u16()
        topic = cursor.string()
        encoding = cursor.string()
        metadata = cursor.string_map()
        msgtype, definition = schemas.get(schema_id, ("", ""))
        salvage.channels[channel_id] = SalvagedChannel(
            channel_id, topic, msgtype, encoding, definition, metadata
        )
    elif opcode == _OP_MESSAGE:
        channel_id = cursor.u16()
        cursor.u32()  # sequence
        log_time = cursor.u64()
        cursor.u64()  # publish time
        salvage.messages.append((channel_id, log_time, bytes(cursor.take(len(body) - 22))))
    elif opcode == _OP_METADATA and cursor.string() == CUSTOM_DATA_RECORD:
        salvage.custom_data.update(cursor.string_map())


@dataclass(frozen=True)
class RepairResult:
    """What :func:`repair` did: nothing (``repaired`` False) or rebuilt the bag."""

    bag: Path
    repaired: bool
    message_count: int = 0
    topic_count: int = 0
    lost_bytes: int = 0
    kept: tuple[Path, ...] = ()
    note: str = ""


def repair(bag: Path | str) -> RepairResult:
    """Rebuild a bag whose recording was cut short (no metadata.yaml, or an MCAP file
    without footer): every message of the readable part is kept, in file order.

    The original MCAP file (and metadata.yaml, if any) are kept beside the new ones with
    the suffix ``.orig``; ``custom_data`` gets :data:`REPAIRED_KEY`. A complete bag is left
    as it is. BagError if ``bag`` is not a bag directory or holds no readable MCAP file.
    """
    bag = Path(bag)
    if not bag.exists():
        raise BagError(f"{bag}: no such bag directory")
    if not bag.is_dir():
        raise BagError(f"{bag} is not a bag: a rosbag2 bag is a directory with an .mcap file")
    metadata_path = bag / METADATA_FILE
    try:
        inspect(bag)
    except BagError as error:
        problem = str(error)
    else:
        return RepairResult(bag, repaired=False, note="the bag is complete; nothing to repair")
    source = _repair_source(bag)
    salvage = salvage_mcap(source)
    if not metadata_path.is_file():
        problem = f"{METADATA_FILE} was missing (the recorder did not close the bag)"
    elif not salvage.complete:
        problem = "the MCAP file was cut short"
    custom = dict(salvage.custom_data)
    custom.update(_old_custom_data(metadata_path))
    unknown = sorted({channel_id for channel_id, _, _ in salvage.messages} - set(salvage.channels))
    if unknown:
        raise BagError(f"{source}: messages on channel(s) {unknown} whose Channel record is lost")
    lost = salvage.size_bytes - salvage.readable_bytes
    kept_name = (
        source.name if source.name.endswith(ORIGINAL_SUFFIX) else (source.name + ORIGINAL_SUFFIX)
    )
    note = (
        f"truncated recording, rebuilt by bag repair on {datetime.date.today().isoformat()}: "
        f"{problem}. "
        f"Recovered {len(salvage.messages)} messages from {salvage.readable_bytes} of "
        f"{salvage.size_bytes} bytes of {kept_name.removesuffix(ORIGINAL_SUFFIX)} "
        f"(kept as {kept_name}); "
        + (f"the last {lost} bytes were incomplete and are lost" if lost else "nothing was cut")
    )
    custom[REPAIRED_KEY] = note
    staging = Path(tempfile.mkdtemp(prefix=f".{bag.name}.repair-", dir=bag.parent))
    try:
        rebuilt = staging / bag.name
        writer = BagWriter(
            rebuilt, custom_data=custom, ros_distro=_old_ros_distro(metadata_path) or None
        )
        with writer:
            ids = {}
            for channel in salvage.channels.values():
                ids[channel.channel_id] = writer.add_topic(_spec(channel, source))
            records = [(ids[c], stamp, data) for c, stamp, data in salvage.messages]
            writer.write_many(records)
        kept = [_keep(source)]
        if metadata_path.is_file():
            kept.append(_keep(metadata_path))
        for name in (f"{bag.name}.mcap", METADATA_FILE):
            (rebuilt / name).replace(bag / name)
    except OSError as error:
        raise BagError(f"{bag}: cannot write the repaired bag: {error}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return RepairResult(
        bag,
        repaired=True,
        message_count=len(salvage.messages),
        topic_count=len(salvage.channels),
        lost_bytes=lost,
        kept=tuple(kept),
        note=note,
    )


def _repair_source(bag: Path) -> Path:
    """The MCAP file to salvage: an earlier repair's ``.orig`` first, else the one .mcap."""
    for pattern in (f"*.mcap{ORIGINAL_SUFFIX}", "*.mcap"):
        found = sorted(bag.glob(pattern))
        if len(found) > 1:
            raise BagError(f"{bag}: several {pattern} files {found}; repair handles one")
        if found:
            return found[0]
    raise BagError(f"{bag} is not a bag: no .mcap file to repair")


def _keep(path: Path) -> Path:
    """Rename ``path`` to ``path.orig`` (unless it is that already); returns the kept path."""
    if path.name.endswith(ORIGINAL_SUFFIX):
        return path
    kept = path.with_name(path.name + ORIGINAL_SUFFIX)
    if kept.exists():
        raise BagError(f"{kept} exists already: it would be overwritten by the repair")
    path.rename(kept)
    return kept


def _old_metadata(path: Path) -> dict:
    """What is still readable of a (possibly stale) metadata.yaml; {} if nothing."""
    for candidate in (path, path.with_name(path.name + ORIGINAL_SUFFIX)):
        try:
            document = yaml.safe_load(candidate.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            continue
        if isinstance(document, dict) and isinstance(
            document.get("rosbag2_bagfile_information"), dict
        ):
            return document["rosbag2_bagfile_information"]
    return {}


def _old_custom_data(path: Path) -> dict[str, str]:
    custom = _old_metadata(path).get("custom_data")
    if not isinstance(custom, dict):
        return {}
    return {str(k): str(v) for k, v in custom.items() if str(k) != REPAIRED_KEY}


def _old_ros_distro(path: Path) -> str:
    return str(_old_metadata(path).get("ros_distro") or "")


def _spec(channel: SalvagedChannel, source: Path) -> TopicSpec:
    """The recorded topic of a salvaged channel (offered QoS and type hash as stored)."""
    if not channel.msgtype:
        raise BagError(
            f"{source}: channel {channel.channel_id} ({channel.topic}) has no schema: its "
            "message type is unknown"
        )
    try:
        offered = tuple(parse_qos(channel.metadata.get("offered_qos_profiles", "")))
    except ReaderError:
        offered = ()
    return TopicSpec(
        name=channel.topic,
        msgtype=channel.msgtype,
        offered_qos=offered,
        type_hash=channel.metadata.get("topic_type_hash", ""),
        serialization_format=channel.encoding or SERIALIZATION_FORMAT,
        definition=channel.definition,
    )
