"""The salvager: what an MCAP file that was never finished still holds.

A recorder killed with SIGKILL (or a file cut short) leaves no summary, no footer and,
mostly, a last chunk written in part. :func:`salvage_mcap` reads the file with the `mcap`
library's stream reader, record by record, up to the first record that is incomplete or
damaged: a chunk is taken whole or not at all (its size and CRC are checked before any of
its messages is kept). It recovers the channels (topic, type, definition, the offered QoS
and type hash Jazzy stores in the channel metadata), the messages in file order and the
``custom_data`` the writer put into the data section (:data:`~.format.CUSTOM_DATA_RECORD`).

Used by the reader for a truncated bag it is asked to accept, and by ``bag repair``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos

from surface_following.bags.errors import BagReadError
from surface_following.bags.format import CUSTOM_DATA_RECORD, MCAP_MAGIC

# What the stream reader raises where the readable part of a file ends: a record cut
# (EndOfFile, a short read), a CRC that does not match (a ValueError), a chunk that does
# not decompress, bytes that are not UTF-8, a damaged length beyond any size.
_CUT = (McapError, struct.error, ValueError, OverflowError, EOFError, zstandard.ZstdError)


@dataclass(frozen=True)
class SalvagedChannel:
    """One MCAP channel of a salvaged file: topic, type and what the recorder stored with it."""

    channel_id: int
    topic: str
    msgtype: str  # empty if the channel's schema record is lost
    encoding: str
    definition: str
    metadata: dict[str, str]

    @property
    def type_hash(self) -> str:
        """The ``RIHS01_…`` hash the publishers advertised (Jazzy's channel metadata)."""
        return self.metadata.get("topic_type_hash", "")

    @property
    def offered_qos(self) -> tuple[Qos, ...]:
        """The QoS profiles the publishers offered (empty if not stored or unreadable)."""
        try:
            return tuple(parse_qos(self.metadata.get("offered_qos_profiles", "")))
        except ReaderError:
            return ()


@dataclass
class Salvage:
    """Everything readable in an MCAP file, in file order, up to its first incomplete record.

    ``messages`` are ``(channel id, log time [ns], data)``; ``readable_bytes`` is where the
    readable part ends; ``complete`` is True when the data section ended properly;
    ``stopped`` says why reading stopped early.
    """

    path: Path
    size_bytes: int
    channels: dict[int, SalvagedChannel] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    readable_bytes: int = 0
    complete: bool = False
    stopped: str = ""


class _DamagedChunkError(Exception):
    """A chunk that was written whole but cannot be used."""


def _chunk_records(chunk: Chunk) -> list[object]:
    """The records of a whole chunk, its size and CRC checked; _DamagedChunkError otherwise."""
    if not chunk.compression and len(chunk.data) != chunk.uncompressed_size:
        raise _DamagedChunkError(
            f"a chunk of {len(chunk.data)} bytes, its header says {chunk.uncompressed_size}"
        )
    try:
        return breakup_chunk(chunk, validate_crc=True)
    except _CUT as error:
        raise _DamagedChunkError(f"a damaged chunk ({type(error).__name__}: {error})") from None


def salvage_mcap(path: Path | str) -> Salvage:
    """Read an MCAP file up to its first incomplete or damaged record.

    BagReadError if the file cannot be read, is not MCAP or not a rosbag2 (``ros2``
    profile) file.
    """
    path = Path(path)
    try:
        stream = path.open("rb")
    except OSError as error:
        raise BagReadError(f"{path}: cannot read: {error.strerror}") from None
    with stream:
        size = path.stat().st_size
        head = stream.read(len(MCAP_MAGIC))
        if head != MCAP_MAGIC:
            raise BagReadError(f"{path} is not an MCAP file (bad magic {head!r})")
        stream.seek(0)
        salvage = Salvage(path, size, readable_bytes=len(MCAP_MAGIC))
        schemas: dict[int, Schema] = {}
        records = StreamReader(stream, emit_chunks=True, validate_crcs=True).records
        try:
            for record in records:
                if isinstance(record, DataEnd | Footer):
                    salvage.complete = True
                    salvage.readable_bytes = size
                    break
                if isinstance(record, Header) and record.profile != "ros2":
                    raise BagReadError(f"{path}: MCAP profile is not ros2: not a rosbag2 file")
                inner = _chunk_records(record) if isinstance(record, Chunk) else [record]
                for item in inner:
                    _take(item, schemas, salvage)
                salvage.readable_bytes = stream.tell()
        except (*_CUT, _DamagedChunkError) as error:
            reason = str(error) or f"{type(error).__name__} (the file ends inside a record)"
            salvage.stopped = f"{reason}, after {salvage.readable_bytes} readable bytes"
    return salvage


def _take(record: object, schemas: dict[int, Schema], salvage: Salvage) -> None:
    if isinstance(record, Schema):
        schemas[record.id] = record
    elif isinstance(record, Channel):
        schema = schemas.get(record.schema_id)
        salvage.channels[record.id] = SalvagedChannel(
            record.id,
            record.topic,
            schema.name if schema else "",
            record.message_encoding,
            schema.data.decode("utf-8", "replace") if schema else "",
            dict(record.metadata),
        )
    elif isinstance(record, Message):
        salvage.messages.append((record.channel_id, record.log_time, bytes(record.data)))
    elif isinstance(record, Metadata) and record.name == CUSTOM_DATA_RECORD:
        salvage.custom_data.update(record.metadata)
