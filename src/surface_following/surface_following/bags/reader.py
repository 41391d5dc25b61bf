"""Reading rosbag2 bags: the one reader of ``bag info``, ``replay``, the run loader and the
benchmarks.

:func:`open_bag` checks a bag directory — ``metadata.yaml`` (fields, version, storage
``mcap``), the MCAP files it lists (present, MCAP magic, footer), the same topics with the
same types and message counts in both — and opens its storage with ``rosbags``. The
:class:`Bag` it returns lists the topics (:class:`BagTopic`) and iterates the messages as
stored, ``(topic, type, receive stamp [ns], CDR bytes)`` in timestamp order. A bare
``.mcap`` file opens too (``bare_file=True``; what its MCAP summary holds).

A bag is *truncated* when its ``metadata.yaml`` is missing (the recorder never closed it),
an MCAP file lacks its footer (cut short) or ``metadata.yaml`` counts more messages than
the MCAP file holds. :func:`open_bag` refuses it (:class:`TruncatedBagError`) unless
``accept_truncated``: a cut or unclosed MCAP file is then read by the salvager
(:mod:`.salvage`) up to its first incomplete record, in file order, and its
``custom_data`` is recovered from the MCAP file when ``metadata.yaml`` is missing.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import Connection, Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.typesys import get_types_from_msg

from surface_following.bags.errors import (
    BagError,
    BagReadError,
    MissingTopicError,
    NotABagError,
    TopicTypeError,
    TruncatedBagError,
)
from surface_following.bags.format import (
    MCAP_MAGIC,
    METADATA_FILE,
    METADATA_VERSION,
    STORAGE_ID,
    BagInfo,
    BagMessage,
    RawMessage,
    TopicInfo,
    typestore,
)
from surface_following.bags.salvage import salvage_mcap


@dataclass
class BagTopic:
    """One topic of an opened bag: type, stored messages, what its publishers offered, the
    type hash and the message definition stored in the MCAP schema."""

    name: str
    msgtype: str
    message_count: int
    offered_qos: tuple[Qos, ...] = ()
    type_hash: str = ""
    definition: str = field(default="", repr=False)


class Bag:
    """An opened bag (use as a context manager, or :meth:`close` it).

    ``metadata`` is ``metadata.yaml``'s ``rosbag2_bagfile_information`` (None for a bare
    MCAP file or a recording that was never closed); ``truncated_reason`` is None unless
    the bag was opened with ``accept_truncated`` and is truncated.
    """

    def __init__(
        self,
        path: Path,
        metadata: dict | None,
        topics: dict[str, BagTopic],
        *,
        reader: Reader | None = None,
        connections: Mapping[str, tuple[Connection, ...]] | None = None,
        salvaged: list[RawMessage] | None = None,
        salvaged_custom_data: Mapping[str, str] | None = None,
        truncated_reason: str | None = None,
    ) -> None:
        self.path = path
        self.metadata = metadata
        self.topics = topics
        self.truncated_reason = truncated_reason
        self._reader = reader
        self._connections = dict(connections or {})
        self._salvaged = salvaged
        self._salvaged_custom_data = dict(salvaged_custom_data or {})

    def __enter__(self) -> Bag:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def custom_data(self) -> dict[str, str]:
        """``metadata.yaml``'s ``custom_data``, or what the MCAP file kept of it."""
        if self.metadata is None:
            return dict(self._salvaged_custom_data)
        custom = self.metadata.get("custom_data") or {}
        if not isinstance(custom, dict):
            raise BagReadError(
                f"{self.path}: corrupt metadata: custom_data is not a mapping: {custom!r}"
            )
        return {str(key): str(value) for key, value in custom.items()}

    @property
    def info(self) -> BagInfo:
        """What ``ros2 bag info`` shows (from ``metadata.yaml``)."""
        information = self.metadata
        if information is None:
            raise NotABagError(f"{self.path} is not a bag directory: it has no {METADATA_FILE}")
        files = tuple(str(name) for name in information["relative_file_paths"])
        return BagInfo(
            path=self.path,
            version=int(information["version"]),
            storage_identifier=information["storage_identifier"],
            ros_distro=str(information.get("ros_distro") or ""),
            files=files,
            size_bytes=sum((self.path / Path(name).name).stat().st_size for name in files),
            start_ns=int(information["starting_time"]["nanoseconds_since_epoch"]),
            duration_ns=int(information["duration"]["nanoseconds"]),
            message_count=int(information["message_count"]),
            topics=_listed_topics(information),
            custom_data=self.custom_data,
            compression_format=str(information.get("compression_format") or ""),
            compression_mode=str(information.get("compression_mode") or ""),
        )

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
        """The messages of every topic (or of ``topics``) as stored: in timestamp order, or
        for a salvaged file in file order. MissingTopicError for a topic not in the bag."""
        wanted = set(self.topics) if topics is None else set(topics)
        missing = sorted(wanted - set(self.topics))
        if missing:
            raise MissingTopicError(f"{self.path}: no topic {missing} in the bag")
        if not wanted:  # (rosbags reads every connection when given none)
            return
        if self._salvaged is not None:
            yield from (m for m in self._salvaged if m.topic in wanted)
            return
        if self._reader is None:
            raise BagError(f"bag {self.path} is closed")
        connections = [c for name in sorted(wanted) for c in self._connections[name]]
        try:
            for connection, stamp_ns, data in self._reader.messages(connections=connections):
                yield RawMessage(connection.topic, connection.msgtype, stamp_ns, data)
        except (ReaderError, OSError, ValueError) as error:
            raise BagReadError(f"{self.path}: unreadable data: {error}") from None


# --------------------------------------------------------------------------- checks


def _one_line(error: object) -> str:
    return " ".join(str(error).split())


def check_directory(bag: Path) -> None:
    """NotABagError unless ``bag`` is a directory."""
    if not bag.exists():
        raise NotABagError(f"{bag}: no such file or directory")
    if not bag.is_dir():
        raise NotABagError(
            f"{bag} is not a bag: not a directory (a rosbag2 bag is a directory with "
            f"{METADATA_FILE} and an .mcap file)"
        )


def read_metadata(bag: Path) -> dict | None:
    """``rosbag2_bagfile_information`` of ``bag/metadata.yaml``, checked; None if the file
    is missing. NotABagError if ``bag`` is not a bag directory, BagReadError if the file
    cannot be read or is corrupt."""
    check_directory(bag)
    path = bag / METADATA_FILE
    if not path.is_file():
        return None
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise BagReadError(f"{path}: cannot read: {error.strerror}") from None
    except (UnicodeDecodeError, yaml.YAMLError) as error:
        raise BagReadError(f"{path}: corrupt metadata: {_one_line(error)}") from None
    information = (
        document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    )
    if not isinstance(information, dict):
        raise NotABagError(
            f"{path}: not rosbag2 metadata: no 'rosbag2_bagfile_information' mapping"
        )
    try:
        version = int(information["version"])
        storage = str(information["storage_identifier"])
        [str(name) for name in information["relative_file_paths"]]
        int(information["duration"]["nanoseconds"])
        int(information["starting_time"]["nanoseconds_since_epoch"])
        int(information["message_count"])
        for entry in information["topics_with_message_count"]:
            int(entry["message_count"])
            str(entry["topic_metadata"]["name"])
            str(entry["topic_metadata"]["type"])
    except (KeyError, TypeError, ValueError) as error:
        raise BagReadError(f"{path}: corrupt metadata: bad or missing {error}") from None
    if not 1 <= version <= METADATA_VERSION:
        raise BagReadError(
            f"{path}: metadata version {version} is not supported (1..{METADATA_VERSION})"
        )
    if storage != STORAGE_ID:
        raise BagReadError(
            f"{bag}: unknown storage {storage!r}: this tool reads rosbag2 bags with "
            f"storage {STORAGE_ID!r}"
        )
    return information


def _listed_topics(information: Mapping[str, Any]) -> tuple[TopicInfo, ...]:
    """The topics ``metadata.yaml`` lists, with counts, type hashes and offered QoS."""
    topics = []
    for entry in information["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        qos = meta.get("offered_qos_profiles") or []
        if isinstance(qos, str):  # metadata version <= 8 stores the list as a YAML string
            qos = yaml.safe_load(qos) or []
        topics.append(
            TopicInfo(
                name=str(meta["name"]),
                msgtype=str(meta["type"]),
                serialization_format=str(meta.get("serialization_format", "")),
                message_count=int(entry["message_count"]),
                type_hash=str(meta.get("type_description_hash", "")),
                offered_qos=tuple(qos),
            )
        )
    return tuple(topics)


def _mcap_is_complete(path: Path) -> bool:
    """Whether the MCAP file ends with its footer; BagReadError if missing or not MCAP."""
    if not path.is_file():
        raise BagReadError(f"{path}: storage file listed in {METADATA_FILE} is missing")
    try:
        size = path.stat().st_size
        with path.open("rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(0, size - len(MCAP_MAGIC)))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as error:
        raise BagReadError(f"{path}: cannot read: {error.strerror}") from None
    if head != MCAP_MAGIC:
        raise BagReadError(f"{path} is not an MCAP file (bad magic {head!r})")
    return size >= 2 * len(MCAP_MAGIC) and tail == MCAP_MAGIC


def _truncation(bag: Path, metadata: dict | None, files: list[Path]) -> str | None:
    """Why the bag's files are incomplete (no metadata.yaml, an MCAP file cut), or None;
    BagReadError if a file is missing or not MCAP."""
    complete = [_mcap_is_complete(path) for path in files]
    if metadata is None:
        return (
            f"{METADATA_FILE} is missing (the recorder did not close the bag; its flushed "
            f"chunks are still in the .mcap file: `bag repair {bag}` rebuilds it)"
        )
    for path, whole in zip(files, complete, strict=True):
        if not whole:
            return (
                f"{path.name} is truncated: the MCAP file ends without its footer after "
                f"{path.stat().st_size} bytes (the recording was interrupted before the bag "
                f"was closed; `bag repair {bag}` rebuilds it)"
            )
    return None


def _check_topics(
    path: Path, listed: Iterable[TopicInfo], stored: Mapping[str, BagTopic]
) -> str | None:
    """``metadata.yaml`` and the MCAP channels must list the same topics with the same
    types (rosbags pairs them by name *and* type: a mismatch would silently hide a topic's
    data) and counts. Returns the truncation when the MCAP file holds fewer messages."""
    listed = {topic.name: topic for topic in listed}
    for name, topic in sorted(listed.items()):
        if name not in stored:
            raise BagReadError(
                f"{path}: corrupt bag: topic {name} ({topic.msgtype}) is listed in "
                f"{METADATA_FILE} but missing from the MCAP file"
            )
        if stored[name].msgtype != topic.msgtype:
            raise BagReadError(
                f"{path}: corrupt bag: topic {name} has type {topic.msgtype} in "
                f"{METADATA_FILE} but {stored[name].msgtype} in the MCAP file"
            )
    unlisted = sorted(set(stored) - set(listed))
    if unlisted:
        raise BagReadError(
            f"{path}: corrupt bag: the MCAP file holds topic(s) {unlisted} that "
            f"{METADATA_FILE} does not list"
        )
    more = [
        name for name, topic in listed.items() if stored[name].message_count > topic.message_count
    ]
    if more:
        name = more[0]
        raise BagReadError(
            f"{path}: corrupt metadata: {METADATA_FILE} counts {listed[name].message_count} "
            f"messages on {name}, the MCAP file {stored[name].message_count}"
        )
    short = sorted(
        (name, stored[name].message_count, topic.message_count)
        for name, topic in listed.items()
        if stored[name].message_count < topic.message_count
    )
    if not short:
        return None
    return (
        f"{METADATA_FILE} counts more messages than the MCAP file holds (corrupt metadata or "
        "lost data): " + ", ".join(f"{name} {have}/{want}" for name, have, want in short)
    )


# --------------------------------------------------------------------------- opening


def _storage_topics(path: Path, reader: Reader) -> dict[str, BagTopic]:
    """The topics of the opened storage: type, definition and the counts of the MCAP
    statistics from the storage; offered QoS and type hash as ``metadata.yaml`` lists them
    (for a bare MCAP file: as its channels store them)."""
    storages = getattr(reader.storage, "storages", None) or [reader.storage]
    found: dict[str, list[Connection]] = {}
    for storage in storages:
        for connection in storage.connections:
            found.setdefault(connection.topic, []).append(connection)
    listed = _connections(reader)
    topics = {}
    for name, connections in found.items():
        types = sorted({c.msgtype for c in connections})
        if len(types) > 1:
            raise TopicTypeError(f"{path}: topic {name} is recorded with several types {types}")
        first = connections[0]
        described = listed.get(name, tuple(connections))
        offered = [q for c in described for q in getattr(c.ext, "offered_qos_profiles", ())]
        topics[name] = BagTopic(
            name,
            first.msgtype,
            sum(c.msgcount for c in connections),
            tuple(offered),
            described[0].digest or first.digest,
            first.msgdef.data,
        )
    return topics


def _open_storage(path: Path) -> Reader:
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError, TypeError) as error:
        raise BagReadError(f"{path}: unreadable bag: {_one_line(error)}") from None
    return reader


def _salvaged_bag(path: Path, metadata: dict | None, files: list[Path], reason: str) -> Bag:
    """What the salvager recovers of the bag's MCAP files (a cut or unclosed recording)."""
    messages: list[RawMessage] = []
    topics: dict[str, BagTopic] = {}
    custom: dict[str, str] = {}
    for file in files:
        salvage = salvage_mcap(file)
        custom.update(salvage.custom_data)
        names = {}
        for channel in salvage.channels.values():
            names[channel.channel_id] = (channel.topic, channel.msgtype)
            if channel.topic not in topics:
                topics[channel.topic] = BagTopic(
                    channel.topic,
                    channel.msgtype,
                    0,
                    channel.offered_qos,
                    channel.type_hash,
                    channel.definition,
                )
        for channel_id, stamp_ns, data in salvage.messages:
            if channel_id in names:  # a message whose channel record is lost is dropped
                topic, msgtype = names[channel_id]
                messages.append(RawMessage(topic, msgtype, stamp_ns, data))
                topics[topic].message_count += 1
    return Bag(
        path,
        metadata,
        topics,
        salvaged=messages,
        salvaged_custom_data=custom,
        truncated_reason=reason,
    )


def open_bag(bag: Path | str, *, accept_truncated: bool = False, bare_file: bool = False) -> Bag:
    """Open a bag directory (with ``bare_file``: or a bare ``.mcap`` file), checked.

    Raises:
        NotABagError: the path is not a rosbag2 bag.
        BagReadError: corrupt metadata, a storage file missing, not MCAP or unreadable,
            metadata.yaml and the MCAP file disagreeing.
        TopicTypeError: a topic recorded with several types.
        TruncatedBagError: the bag is truncated and ``accept_truncated`` is False.
    """
    path = Path(bag)
    if bare_file and path.is_file() and path.suffix == ".mcap":
        if not _mcap_is_complete(path):
            raise TruncatedBagError(
                f"{path}: truncated MCAP file: it ends without its footer (`bag repair` "
                "rebuilds a bag directory)"
            )
        reader = _open_storage(path)
        topics = _storage_topics(path, reader)
        return Bag(path, None, topics, reader=reader, connections=_connections(reader))
    metadata = read_metadata(path)
    if metadata is None:
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise NotABagError(
                f"{path} is not a rosbag2 bag: {METADATA_FILE} is missing and it holds no "
                ".mcap file"
            )
    else:
        files = [path / Path(str(name)).name for name in metadata["relative_file_paths"]]
    reason = _truncation(path, metadata, files)
    if reason is not None:
        if not accept_truncated:
            raise TruncatedBagError(f"{path}: truncated bag: {reason}")
        return _salvaged_bag(path, metadata, files, reason)
    reader = _open_storage(path)
    try:
        topics = _storage_topics(path, reader)
        reason = _check_topics(path, _listed_topics(metadata), topics)
        if reason is not None and not accept_truncated:
            raise TruncatedBagError(f"{path}: truncated bag: {reason}")
    except BagError:
        reader.close()
        raise
    return Bag(
        path,
        metadata,
        topics,
        reader=reader,
        connections=_connections(reader),
        truncated_reason=reason,
    )


def _connections(reader: Reader) -> dict[str, tuple[Connection, ...]]:
    """The reader's connections of each topic (what ``Reader.messages`` selects by)."""
    found: dict[str, list[Connection]] = {}
    for connection in reader.connections:
        found.setdefault(connection.topic, []).append(connection)
    return {name: tuple(connections) for name, connections in found.items()}


# --------------------------------------------------------------------------- shortcuts


def inspect(bag: Path | str) -> BagInfo:
    """Summary of a complete bag from its ``metadata.yaml``, after checking that the
    storage opens and agrees with it."""
    with open_bag(bag) as opened:
        return opened.info


def read_raw(bag: Path | str, topics: Iterable[str] | None = None) -> Iterator[RawMessage]:
    """Every message of a complete bag (or of ``topics``) as stored, in timestamp order."""
    with open_bag(bag) as opened:
        yield from opened.messages(topics)


def read_messages(
    bag: Path | str,
    topics: Iterable[str] | None = None,
    decode: Any = None,
) -> Iterator[BagMessage]:
    """Deserialised messages of a complete bag in timestamp order.

    ``decode(data, msgtype)`` defaults to rosbags' CDR deserialiser (rosbags dataclasses
    with the ROS field names); pass e.g. a wrapper of ``rclpy.serialization.
    deserialize_message`` to get rclpy messages. Types the Jazzy store lacks are
    registered from the definitions stored in the bag.
    """
    with open_bag(bag) as opened:
        if decode is None:
            store = typestore()
            for topic in opened.topics.values():
                if topic.msgtype not in store.fielddefs and topic.definition:
                    store.register(get_types_from_msg(topic.definition, topic.msgtype))
            decode = store.deserialize_cdr
        for raw in opened.messages(topics):
            yield BagMessage(raw.topic, raw.msgtype, raw.stamp_ns, decode(raw.data, raw.msgtype))
