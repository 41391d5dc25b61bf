"""Writing rosbag2 bags as ROS 2 Jazzy writes them (MCAP storage, metadata version 9).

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

So that a killed recording keeps its ``custom_data`` too, :meth:`BagWriter.open` writes it
into the MCAP data section as a Metadata record (:data:`~.format.CUSTOM_DATA_RECORD`) and
flushes; ``bag repair`` (:mod:`.repair`) recovers it from there.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Mapping
from io import BytesIO
from pathlib import Path
from typing import Any, ClassVar

import yaml
from rosbags.interfaces import Connection, ConnectionExtRosbag2
from rosbags.rosbag2 import Writer, WriterError
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.rosbag2.storage_mcap import (
    Channel,
    McapWriter,
    write_channel,
    write_record,
    write_string,
    write_uint32,
)

from surface_following.bags.errors import BagError
from surface_following.bags.format import (
    CUSTOM_DATA_RECORD,
    DEFAULT_ROS_DISTRO,
    METADATA_FILE,
    METADATA_VERSION,
    SERIALIZATION_FORMAT,
    TopicSpec,
    message_definition,
)

DEFAULT_CHUNK_BYTES = 768 * 1024  # the MCAP C++ writer's default chunk size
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
