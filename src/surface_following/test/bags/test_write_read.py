"""The writer writes bags that the independent `mcap` library reads back, with the metadata that
Jazzy's ``ros2 bag info`` / ``ros2 bag play`` need; broken bags give BagError.

Messages are real ROS types serialised with rclpy; read-back decodes with rclpy.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import WrenchStamped
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from surface_following import bags
from surface_following.cli import bag as bag_cli

INFINITE = QosTime(9223372036, 854775807)
# What Jazzy's rclpy reports for the graph's publishers (history/depth are not advertised).
STREAM_QOS = Qos(
    QosHistory.UNKNOWN,
    0,
    QosReliability.RELIABLE,
    QosDurability.VOLATILE,
    INFINITE,
    INFINITE,
    QosLiveliness.AUTOMATIC,
    INFINITE,
    False,
)
LATCHED_QOS = STREAM_QOS._replace(durability=QosDurability.TRANSIENT_LOCAL)
# Type hashes Jazzy's rosidl generates (as publishers advertise them in the graph).
JOINT_STATE_HASH = "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
START_NS = 1_700_000_000_000_000_000
STEPS = 50


def joint_state(k: int) -> JointState:
    message = JointState(name=["joint1", "joint2"])
    message.header.stamp.sec, message.header.stamp.nanosec = divmod(k * 1_000_000, 10**9)
    message.position = [0.1 * k, -0.2 * k]
    message.velocity = [1.0, 2.0]
    message.effort = [float(k), 0.5]
    return message


def wrench(k: int) -> WrenchStamped:
    message = WrenchStamped()
    message.header.frame_id = "ft_sensor"
    message.wrench.force.x = 45.0 + k
    return message


# The CDR bytes the fixture wrote to /joint_states (CDR padding is not guaranteed to be
# zero, so a second serialisation of the same message may differ byte for byte).
JOINT_BYTES: list[bytes] = []


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A bag of 50 steps: joint states, 3 wrenches per step, a latched string."""
    path = tmp_path_factory.mktemp("bags") / "run"
    JOINT_BYTES.clear()
    with bags.BagWriter(path, custom_data={"experiment": "unit"}) as writer:
        joints = writer.add_topic(
            bags.TopicSpec(
                "/joint_states", "sensor_msgs/msg/JointState", (STREAM_QOS,), JOINT_STATE_HASH
            )
        )
        wrenches = writer.add_topic(
            bags.TopicSpec("/ft_sensor/raw", "geometry_msgs/msg/WrenchStamped", (STREAM_QOS,))
        )
        phase = writer.add_topic(
            bags.TopicSpec("/phase", "std_msgs/msg/String", (LATCHED_QOS,), STRING_HASH)
        )
        writer.write(phase, START_NS, serialize_message(String(data="FREE")))
        for k in range(STEPS):
            stamp = START_NS + 1000 + k * 1_000_000
            records = [
                (wrenches, stamp + j, serialize_message(wrench(3 * k + j))) for j in range(3)
            ]
            JOINT_BYTES.append(serialize_message(joint_state(k)))
            records.append((joints, stamp + 10, JOINT_BYTES[-1]))
            writer.write_many(records)
            if k % 10 == 9:
                writer.flush()
        writer.set_custom_data("late", "set before close")
    return path


def metadata(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def mcap_path(path: Path) -> Path:
    (file,) = path.glob("*.mcap")
    return file


def read_with_mcap(path: Path) -> dict[str, list]:
    """topic → [(log_time, data)] in log-time order, read with the `mcap` library only."""
    out: dict[str, list] = {}
    with mcap_path(path).open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


# --------------------------------------------------------------------------- the mcap file


def test_mcap_library_reads_back_every_message_decodable_by_rclpy(written: Path) -> None:
    messages = read_with_mcap(written)
    joints = [deserialize_message(data, JointState) for _, data in messages["/joint_states"]]
    assert [list(m.effort) for m in joints] == [[float(k), 0.5] for k in range(STEPS)]
    assert [m.header.stamp.nanosec for m in joints] == [k * 1_000_000 for k in range(STEPS)]
    forces = [
        deserialize_message(data, WrenchStamped).wrench.force.x
        for _, data in messages["/ft_sensor/raw"]
    ]
    assert forces == [45.0 + i for i in range(3 * STEPS)]
    assert deserialize_message(messages["/phase"][0][1], String).data == "FREE"


def test_log_times_are_the_written_receive_stamps(written: Path) -> None:
    messages = read_with_mcap(written)
    stamps = [t for t, _ in messages["/joint_states"]]
    assert stamps == [START_NS + 1010 + k * 1_000_000 for k in range(STEPS)]
    assert messages["/phase"][0][0] == START_NS


def test_mcap_channels_carry_qos_and_type_hash_like_jazzy(written: Path) -> None:
    with mcap_path(written).open("rb") as stream:
        summary = make_reader(stream).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    joints = channels["/joint_states"]
    assert joints.message_encoding == "cdr"
    assert joints.metadata["topic_type_hash"] == JOINT_STATE_HASH
    (offered,) = yaml.safe_load(joints.metadata["offered_qos_profiles"])
    assert offered["reliability"] == "reliable"
    assert summary.schemas[joints.schema_id].name == "sensor_msgs/msg/JointState"
    assert summary.schemas[joints.schema_id].encoding == "ros2msg"
    assert "float64[] effort" in summary.schemas[joints.schema_id].data.decode()
    assert summary.statistics.message_count == 1 + 4 * STEPS


def test_mcap_rosbag2_metadata_record_names_the_distro(written: Path) -> None:
    with mcap_path(written).open("rb") as stream:
        records = list(make_reader(stream).iter_metadata())
    (record,) = [r for r in records if r.name == "rosbag2"]
    embedded = yaml.safe_load(record.metadata["serialized_metadata"])
    assert embedded["ros_distro"] == "jazzy"
    assert embedded["version"] == 9


# --------------------------------------------------------------------------- metadata.yaml


def test_metadata_is_version_9_mcap_with_relative_file_paths(written: Path) -> None:
    info = metadata(written)
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == [mcap_path(written).name]
    assert info["compression_format"] == ""
    assert info["compression_mode"] == ""
    assert info["ros_distro"] == "jazzy"


def test_metadata_times_and_counts_match_the_messages(written: Path) -> None:
    info = metadata(written)
    last = START_NS + 1010 + (STEPS - 1) * 1_000_000
    assert info["starting_time"]["nanoseconds_since_epoch"] == START_NS
    assert info["duration"]["nanoseconds"] == last - START_NS
    assert info["message_count"] == 1 + 4 * STEPS
    counts = {
        t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]
    }
    assert counts == {"/joint_states": STEPS, "/ft_sensor/raw": 3 * STEPS, "/phase": 1}
    (file_entry,) = info["files"]
    assert file_entry["path"] == mcap_path(written).name
    assert file_entry["message_count"] == 1 + 4 * STEPS
    assert file_entry["starting_time"]["nanoseconds_since_epoch"] == START_NS
    assert file_entry["duration"]["nanoseconds"] == last - START_NS


def test_metadata_topics_carry_type_format_qos_and_hash(written: Path) -> None:
    topics = {
        t["topic_metadata"]["name"]: t["topic_metadata"]
        for t in metadata(written)["topics_with_message_count"]
    }
    joints = topics["/joint_states"]
    assert joints["type"] == "sensor_msgs/msg/JointState"
    assert joints["serialization_format"] == "cdr"
    assert joints["type_description_hash"] == JOINT_STATE_HASH
    (offered,) = joints["offered_qos_profiles"]
    assert offered == {
        "history": "unknown",
        "depth": 0,
        "reliability": "reliable",
        "durability": "volatile",
        "deadline": {"sec": 9223372036, "nsec": 854775807},
        "lifespan": {"sec": 9223372036, "nsec": 854775807},
        "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
        "avoid_ros_namespace_conventions": False,
    }
    assert topics["/phase"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    # no hash given: computed from the definition, equal to what Jazzy's rosidl generates
    wrench_hash = "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77"
    assert topics["/ft_sensor/raw"]["type_description_hash"] == wrench_hash


def test_metadata_custom_data_holds_every_pair(written: Path) -> None:
    assert metadata(written)["custom_data"] == {"experiment": "unit", "late": "set before close"}


# --------------------------------------------------------------------------- the reader


def test_read_raw_returns_the_written_bytes_in_stamp_order(written: Path) -> None:
    raw = list(bags.read_raw(written, ["/joint_states"]))
    assert [r.data for r in raw] == JOINT_BYTES
    assert all(r.msgtype == "sensor_msgs/msg/JointState" for r in raw)
    everything = [r.stamp_ns for r in bags.read_raw(written)]
    assert everything == sorted(everything)
    assert len(everything) == 1 + 4 * STEPS


def test_read_messages_deserialises_fields(written: Path) -> None:
    (phase,) = bags.read_messages(written, ["/phase"])
    assert phase.message.data == "FREE"
    joints = list(bags.read_messages(written, ["/joint_states"]))
    assert [float(m.message.effort[0]) for m in joints] == [float(k) for k in range(STEPS)]


def test_read_messages_with_rclpy_decoder(written: Path) -> None:
    def decode(data: bytes, msgtype: str) -> JointState:
        assert msgtype == "sensor_msgs/msg/JointState"
        return deserialize_message(data, JointState)

    joints = [m.message for m in bags.read_messages(written, ["/joint_states"], decode)]
    assert joints == [joint_state(k) for k in range(STEPS)]


def test_inspect_summarises_the_bag(written: Path) -> None:
    info = bags.inspect(written)
    assert info.version == 9
    assert info.message_count == 1 + 4 * STEPS
    assert info.start_ns == START_NS
    assert info.end_ns == START_NS + 1010 + (STEPS - 1) * 1_000_000
    assert info.size_bytes == mcap_path(written).stat().st_size
    assert info.topic("/ft_sensor/raw").message_count == 3 * STEPS
    assert info.topic("/phase").offered_qos[0]["durability"] == "transient_local"
    assert info.custom_data["experiment"] == "unit"


def test_reading_an_unknown_topic_names_it(written: Path) -> None:
    with pytest.raises(bags.BagError, match="/nope"):
        list(bags.read_raw(written, ["/nope"]))


def test_bag_info_prints_the_ros2_bag_info_summary(written: Path, capsys) -> None:
    assert bag_cli.main(["info", str(written)]) == 0
    out = capsys.readouterr().out
    assert f"Files:             {mcap_path(written).name}\n" in out
    assert "Storage id:        mcap\n" in out
    assert "ROS Distro:        jazzy\n" in out
    assert "Duration:          0.049001010s\n" in out
    assert f"Messages:          {1 + 4 * STEPS}\n" in out
    assert (
        "Topic: /joint_states | Type: sensor_msgs/msg/JointState | Count: 50 | "
        "Serialization Format: cdr\n"
    ) in out
    assert "experiment: unit" in out


def test_bag_size_is_formatted_like_ros2_bag_info() -> None:
    assert bag_cli.format_size(512) == "512 B"
    assert bag_cli.format_size(5 * 1024 * 1024 + 100 * 1024) == "5.1 MiB"


# --------------------------------------------------------------------------- crash safety


def complete_chunk_messages(data: bytes) -> list[tuple[str, int]]:
    """(topic, log time) of the messages in the complete chunks of an unfinished MCAP file."""
    found: list[tuple[str, int]] = []
    channels: dict[int, str] = {}
    try:
        for record in StreamReader(io.BytesIO(data), emit_chunks=True).records:
            if isinstance(record, Chunk) and len(record.data) == record.uncompressed_size:
                for inner in breakup_chunk(record):
                    if isinstance(inner, Channel):
                        channels[inner.id] = inner.topic
                    elif isinstance(inner, Message):
                        found.append((channels[inner.channel_id], inner.log_time))
    except McapError:
        pass  # the unfinished file ends here
    return found


def test_flushed_messages_survive_a_writer_that_never_closes(tmp_path: Path) -> None:
    path = tmp_path / "killed"
    writer = bags.BagWriter(path).open()
    topic = writer.add_topic(bags.TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    for k in range(20):
        writer.write(topic, START_NS + k, serialize_message(joint_state(k)))
    writer.flush()
    for k in range(20, 25):
        writer.write(topic, START_NS + k, serialize_message(joint_state(k)))
    # what a SIGKILL leaves: the file as it is now, no summary, no footer, no metadata.yaml
    snapshot = writer.storage_path.read_bytes()
    assert not (path / "metadata.yaml").exists()
    assert complete_chunk_messages(snapshot) == [
        ("/joint_states", START_NS + k) for k in range(20)
    ]
    with pytest.raises(bags.BagError, match=r"metadata\.yaml is missing"):
        bags.inspect(path)
    writer.close()
    assert bags.inspect(path).message_count == 25


# --------------------------------------------------------------------------- broken bags


def broken_copy(written: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "copy"
    copy.mkdir()
    for file in written.iterdir():
        (copy / file.name).write_bytes(file.read_bytes())
    return copy


def test_a_missing_path_is_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(bags.BagError, match="no such file or directory"):
        bags.inspect(tmp_path / "absent")


def test_a_plain_file_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "file.txt").write_text("hello")
    with pytest.raises(bags.BagError, match="is not a bag"):
        bags.inspect(tmp_path / "file.txt")


def test_a_directory_without_metadata_is_not_a_bag(written: Path, tmp_path: Path) -> None:
    copy = broken_copy(written, tmp_path)
    (copy / "metadata.yaml").unlink()
    with pytest.raises(bags.BagError, match=r"metadata\.yaml is missing"):
        bags.inspect(copy)
    with pytest.raises(bags.BagError, match=r"metadata\.yaml is missing"):
        list(bags.read_raw(copy))


def test_a_truncated_mcap_file_is_reported_as_truncated(written: Path, tmp_path: Path) -> None:
    copy = broken_copy(written, tmp_path)
    file = mcap_path(copy)
    file.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    with pytest.raises(bags.BagError, match="is truncated"):
        bags.inspect(copy)
    with pytest.raises(bags.BagError, match="is truncated"):
        list(bags.read_messages(copy))


def test_corrupt_metadata_is_reported(written: Path, tmp_path: Path) -> None:
    copy = broken_copy(written, tmp_path)
    (copy / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(bags.BagError, match="corrupt metadata"):
        bags.inspect(copy)


def test_metadata_missing_a_field_is_reported(written: Path, tmp_path: Path) -> None:
    copy = broken_copy(written, tmp_path)
    document = yaml.safe_load((copy / "metadata.yaml").read_text())
    del document["rosbag2_bagfile_information"]["relative_file_paths"]
    (copy / "metadata.yaml").write_text(yaml.safe_dump(document))
    with pytest.raises(bags.BagError, match="relative_file_paths"):
        bags.inspect(copy)


def test_metadata_counts_that_disagree_with_the_mcap_file_are_reported(
    written: Path, tmp_path: Path
) -> None:
    copy = broken_copy(written, tmp_path)
    document = yaml.safe_load((copy / "metadata.yaml").read_text())
    document["rosbag2_bagfile_information"]["topics_with_message_count"][0]["message_count"] += 1
    (copy / "metadata.yaml").write_text(yaml.safe_dump(document))
    with pytest.raises(bags.BagError, match="corrupt metadata"):
        bags.inspect(copy)


def test_an_unknown_storage_is_reported(written: Path, tmp_path: Path) -> None:
    copy = broken_copy(written, tmp_path)
    document = yaml.safe_load((copy / "metadata.yaml").read_text())
    document["rosbag2_bagfile_information"]["storage_identifier"] = "sqlite3"
    (copy / "metadata.yaml").write_text(yaml.safe_dump(document))
    with pytest.raises(bags.BagError, match="unknown storage 'sqlite3'"):
        bags.inspect(copy)


def test_a_file_that_is_not_mcap_is_reported(written: Path, tmp_path: Path) -> None:
    copy = broken_copy(written, tmp_path)
    mcap_path(copy).write_bytes(b"SQLite format 3\x00" + bytes(100))
    with pytest.raises(bags.BagError, match="is not an MCAP file"):
        bags.inspect(copy)


def test_bag_info_on_a_broken_bag_exits_1_with_one_line(tmp_path: Path, capsys) -> None:
    assert bag_cli.main(["info", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("bag info: error: ")
    assert "metadata.yaml is missing" in err
    assert len(err.strip().splitlines()) == 1


def test_writer_refuses_an_existing_directory(tmp_path: Path) -> None:
    with pytest.raises(bags.BagError, match="exists already"):
        bags.BagWriter(tmp_path)


def test_custom_data_values_must_be_strings(tmp_path: Path) -> None:
    with bags.BagWriter(tmp_path / "b") as writer, pytest.raises(bags.BagError, match="string"):
        writer.set_custom_data("n", 3)


# --------------------------------------------------------------------------- custom types


def test_a_type_unknown_to_rosbags_is_defined_from_its_msg_file(
    tmp_path: Path, monkeypatch
) -> None:
    share = tmp_path / "prefix" / "share" / "sf_test_msgs" / "msg"
    share.mkdir(parents=True)
    (share / "Sample.msg").write_text("std_msgs/Header header\nfloat64[] values\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "prefix"))
    definition, type_hash = bags.message_definition("sf_test_msgs/msg/Sample")
    assert "float64[] values" in definition
    assert type_hash.startswith("RIHS01_")
    store = bags.typestore()
    sample = store.types["sf_test_msgs/msg/Sample"]
    header = store.types["std_msgs/msg/Header"]
    time = store.types["builtin_interfaces/msg/Time"]
    data = store.serialize_cdr(
        sample(
            header=header(stamp=time(sec=1, nanosec=2), frame_id="f"), values=np.array([1.5, 2.5])
        ),
        "sf_test_msgs/msg/Sample",
    )
    path = tmp_path / "custom"
    with bags.BagWriter(path) as writer:
        topic = writer.add_topic(bags.TopicSpec("/samples", "sf_test_msgs/msg/Sample"))
        writer.write(topic, START_NS, bytes(data))
    (message,) = bags.read_messages(path)
    assert list(message.message.values) == [1.5, 2.5]
    assert message.message.header.frame_id == "f"


def test_a_type_without_definition_is_refused_when_no_hash_is_offered(tmp_path: Path) -> None:
    with (
        bags.BagWriter(tmp_path / "b") as writer,
        pytest.raises(bags.BagError, match="no definition"),
    ):
        writer.add_topic(bags.TopicSpec("/x", "nobody_msgs/msg/Nothing"))
