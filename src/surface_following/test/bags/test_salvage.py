"""The salvager keeps every whole record of an unfinished MCAP file and stops at the first
incomplete or damaged one: files written by the project's writer (CRC-less chunks, as
rosbags writes them) and by the `mcap` library (zstd chunks with CRCs, as Jazzy writes
them), cut or damaged on purpose.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapLibraryWriter
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from surface_following import bags

STRING = "std_msgs/msg/String"
MESSAGES = 60
PER_CHUNK = 10  # messages between two flushes (one chunk each)


def payload(k: int) -> bytes:
    return serialize_message(String(data=f"message {k}"))


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The MCAP file of a bag written by BagWriter: 6 chunks of 10 messages, custom data."""
    bag = tmp_path_factory.mktemp("salvage") / "run"
    with bags.BagWriter(bag, custom_data={"experiment": "salvage"}) as writer:
        topic = writer.add_topic(bags.TopicSpec("/text", STRING))
        for k in range(MESSAGES):
            writer.write(topic, 1_000 + k, payload(k))
            if (k + 1) % PER_CHUNK == 0:
                writer.flush()
    (path,) = bag.glob("*.mcap")
    return path


def library_file(tmp_path: Path) -> Path:
    """An MCAP file of the `mcap` library: zstd chunks of about 10 messages, with CRCs."""
    stream = io.BytesIO()
    writer = McapLibraryWriter(stream, chunk_size=200, compression=CompressionType.ZSTD)
    writer.start(profile="ros2")
    schema = writer.register_schema(STRING, "ros2msg", b"string data\n")
    channel = writer.register_channel("/text", "cdr", schema, {"topic_type_hash": "RIHS01_x"})
    for k in range(MESSAGES):
        writer.add_message(channel, 1_000 + k, payload(k), 1_000 + k)
    writer.finish()
    path = tmp_path / "library.mcap"
    path.write_bytes(stream.getvalue())
    return path


def cut_copy(source: Path, tmp_path: Path, size: int) -> Path:
    path = tmp_path / "cut.mcap"
    path.write_bytes(source.read_bytes()[:size])
    return path


def texts(salvage: bags.Salvage) -> list[bytes]:
    return [data for _, _, data in salvage.messages]


def test_a_complete_file_is_salvaged_whole(written: Path) -> None:
    salvage = bags.salvage_mcap(written)
    assert salvage.complete
    assert salvage.readable_bytes == salvage.size_bytes
    assert texts(salvage) == [payload(k) for k in range(MESSAGES)]
    assert [stamp for _, stamp, _ in salvage.messages] == [1_000 + k for k in range(MESSAGES)]
    (channel,) = salvage.channels.values()
    assert channel.topic == "/text"
    assert channel.msgtype == STRING
    assert channel.type_hash == bags.message_definition(STRING)[1]
    assert salvage.custom_data == {"experiment": "salvage"}


def test_a_file_cut_inside_a_chunk_keeps_the_chunks_before_it(
    written: Path, tmp_path: Path
) -> None:
    whole = bags.salvage_mcap(written)
    for fraction in (0.25, 0.45, 0.6):
        cut = cut_copy(written, tmp_path, int(whole.size_bytes * fraction))
        salvage = bags.salvage_mcap(cut)
        assert not salvage.complete
        kept = len(salvage.messages)
        assert kept % PER_CHUNK == 0  # whole chunks only
        assert 0 < kept < MESSAGES
        assert texts(salvage) == [payload(k) for k in range(kept)]
        assert salvage.readable_bytes <= salvage.size_bytes
        assert salvage.stopped
        assert salvage.custom_data == {"experiment": "salvage"}  # written before any chunk


def test_the_readable_part_ends_where_the_cut_record_starts(written: Path, tmp_path: Path) -> None:
    """A file cut 500 bytes after a record boundary has exactly 500 bytes it cannot use."""
    boundary = bags.salvage_mcap(cut_copy(written, tmp_path, 4000)).readable_bytes
    salvage = bags.salvage_mcap(cut_copy(written, tmp_path, boundary + 50))
    assert salvage.readable_bytes == boundary
    assert salvage.size_bytes - salvage.readable_bytes == 50


def test_a_file_cut_inside_its_header_holds_nothing(written: Path, tmp_path: Path) -> None:
    salvage = bags.salvage_mcap(cut_copy(written, tmp_path, 12))
    assert salvage.messages == []
    assert salvage.channels == {}
    assert not salvage.complete


def test_zstd_chunks_of_another_writer_are_salvaged(tmp_path: Path) -> None:
    path = library_file(tmp_path)
    whole = bags.salvage_mcap(path)
    assert whole.complete
    assert texts(whole) == [payload(k) for k in range(MESSAGES)]
    salvage = bags.salvage_mcap(cut_copy(path, tmp_path, whole.size_bytes // 2))
    kept = len(salvage.messages)
    assert 0 < kept < MESSAGES
    assert texts(salvage) == [payload(k) for k in range(kept)]


def test_a_damaged_chunk_ends_the_readable_part_where_it_starts(tmp_path: Path) -> None:
    path = library_file(tmp_path)
    with path.open("rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    assert len(chunks) >= 4
    third = chunks[2]
    data = bytearray(path.read_bytes())
    data[third.chunk_start_offset + third.chunk_length - 4] ^= 0xFF  # in its zstd data
    path.write_bytes(bytes(data))
    salvage = bags.salvage_mcap(path)
    assert not salvage.complete
    assert salvage.readable_bytes == third.chunk_start_offset
    assert "chunk" in salvage.stopped
    kept = len(salvage.messages)
    assert kept > 0
    assert texts(salvage) == [payload(k) for k in range(kept)]


def test_a_file_that_is_not_mcap_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(b"SQLite format 3\x00" + bytes(100))
    with pytest.raises(bags.BagReadError, match="is not an MCAP file"):
        bags.salvage_mcap(path)
