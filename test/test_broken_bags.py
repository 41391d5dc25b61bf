"""Broken bags given to `report`, `replay` and `bag info`, and `bag repair` of a killed recording.

Every fault is injected for real: files that are not bags, MCAP files cut short, a
metadata.yaml that lists a topic the MCAP file lacks or gives it another type, a run without
a required topic or with a mistyped one, a recording left as the recorder leaves it when it
is killed (no metadata.yaml, a chunk cut in the middle). Each tool must answer with one
``<tool>: error:`` line naming the bag and what is wrong, its own non-zero exit code
(bag: 1, report: 1, replay: 2) and no traceback. The fixture bags are written with the
project's own writer (`bags.BagWriter`, as the recorder writes) in milliseconds; the
command-line tests run the installed executables.
"""

from __future__ import annotations

import functools
import hashlib
import json
import subprocess
from collections.abc import Callable, Mapping
from pathlib import Path

import pytest
import yaml
from rclpy.serialization import serialize_message

from surface_following import bags
from surface_following.analysis import report
from surface_following.bags import PARAMS_KEY, REQUIRED_PARAMS, TOPIC_TYPES
from surface_following.cli import bag as bag_cli
from surface_following.cli import replay
from surface_following.graph import topics
from surface_following.run.bringup import executable

EXIT = {"bag": 1, "report": 1, "replay": 2}
PARAMS = {
    "zeta_mm": 2.5,
    "mode": "transition",
    "wall_d_m": 0.55,
    "wall_alpha_deg": 0.0,
    "desired_force_n": 45.0,
}
MESSAGES_PER_TOPIC = 40
START_NS = 1_000_000_000
STEP_NS = 1_000_000
FLUSH_EVERY = 10  # messages per topic between two flushes (= chunks on disk)


@functools.cache
def payload(topic: str) -> bytes:
    """A default message of the graph's type for ``topic``, serialised (CDR) once: padding
    bytes are not guaranteed to be equal between two serialisations."""
    message_type, _ = topics.GRAPH[topic]
    return serialize_message(message_type())


def write_bag(
    path: Path,
    types: Mapping[str, str] | None = None,
    *,
    close: bool = True,
    custom_data: Mapping[str, str] | None = None,
    messages: int = MESSAGES_PER_TOPIC,
) -> Path:
    """A small bag: every topic of ``types`` (default: the graph's) with a few messages.

    ``close=False`` leaves the bag as a SIGKILLed recorder leaves it: every flushed chunk on
    disk, no summary, no footer, no metadata.yaml.
    """
    types = dict(TOPIC_TYPES if types is None else types)
    custom = {PARAMS_KEY: json.dumps(PARAMS), **(custom_data or {})}
    writer = bags.BagWriter(path, custom_data=custom)
    writer.open()
    ids = {
        topic: writer.add_topic(bags.TopicSpec(topic, msgtype)) for topic, msgtype in types.items()
    }
    data = {topic: payload(topic) for topic in types}  # the graph's type, whatever is declared
    for k in range(messages):
        stamp = START_NS + k * STEP_NS
        writer.write_many([(ids[t], stamp, data[t]) for t in types])
        if (k + 1) % FLUSH_EVERY == 0:
            writer.flush()
    if close:
        writer.close()
    else:
        writer.abort()
    return path


def edit_metadata(bag: Path, change: Callable[[list[dict]], None]) -> None:
    """Apply ``change`` to the ``topics_with_message_count`` list of ``bag``'s metadata.yaml."""
    path = bag / bags.METADATA_FILE
    document = yaml.safe_load(path.read_text())
    change(document["rosbag2_bagfile_information"]["topics_with_message_count"])
    path.write_text(yaml.safe_dump(document, sort_keys=False))


def edited_bag(path: Path, change: Callable[[list[dict]], None]) -> Path:
    """`write_bag` at ``path``, then its metadata.yaml's topic entries edited by ``change``."""
    bag = write_bag(path)
    edit_metadata(bag, change)
    return bag


def one_topic_bag(path: Path, spec: bags.TopicSpec, *messages: tuple[int, bytes]) -> Path:
    """A bag without run parameters: the topic ``spec`` and its ``messages`` (stamp [ns], CDR)."""
    writer = bags.BagWriter(path)
    with writer:
        topic_id = writer.add_topic(spec)
        for stamp, data in messages:
            writer.write(topic_id, stamp, data)
    return path


def mcap_of(bag: Path) -> Path:
    (path,) = bag.glob("*.mcap")
    return path


def cut(path: Path, keep_fraction: float) -> None:
    """Cut ``path`` to ``keep_fraction`` of its bytes (a file that was never finished)."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep_fraction)])


def run_tool(tool: str, bag: Path, capsys: pytest.CaptureFixture, *extra: str) -> str:
    """Run ``tool`` in-process on ``bag``; checks the exit code and returns the error line."""
    mains = {
        "bag": lambda: bag_cli.main(["info", str(bag), *extra]),
        "report": lambda: report.main([str(bag), "--out", str(bag.parent / "out"), *extra]),
        "replay": lambda: replay.main([str(bag), *extra]),
    }
    code = mains[tool]()
    err = capsys.readouterr().err
    assert code == EXIT[tool], err
    return single_error_line(tool, err)


def single_error_line(tool: str, stderr: str) -> str:
    """The one error line of ``stderr`` (fails on a traceback or several lines)."""
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    prefix = "bag info" if tool == "bag" else tool
    assert lines[0].startswith(f"{prefix}: error: "), lines[0]
    return lines[0]


TOOLS = ("bag", "report", "replay")


# --------------------------------------------------------------------------- not a bag


@pytest.mark.parametrize("tool", TOOLS)
def test_a_plain_file_is_refused_as_not_a_bag(tool: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("not a bag\n")
    line = run_tool(tool, path, capsys)
    assert str(path) in line


@pytest.mark.parametrize("tool", TOOLS)
def test_a_directory_without_bag_files_is_refused(tool: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "empty"
    path.mkdir()
    (path / "readme.txt").write_text("nothing here\n")
    line = run_tool(tool, path, capsys)
    assert str(path) in line
    assert "bag" in line.split("error:", 1)[1]


@pytest.mark.parametrize("tool", TOOLS)
def test_a_metadata_file_that_is_not_rosbag2_metadata_is_refused(
    tool: str, tmp_path: Path, capsys
) -> None:
    path = tmp_path / "other"
    path.mkdir()
    (path / "metadata.yaml").write_text("name: something else\n")
    (path / "other.mcap").write_bytes(b"plain bytes, no MCAP magic")
    line = run_tool(tool, path, capsys)
    assert str(path) in line
    assert "rosbag2_bagfile_information" in line


@pytest.mark.parametrize("tool", TOOLS)
def test_a_storage_file_that_is_not_mcap_is_refused(tool: str, tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "run")
    mcap_of(bag).write_bytes(b"this is not an mcap file" + bags.MCAP_MAGIC)
    line = run_tool(tool, bag, capsys)
    assert str(bag) in line


# --------------------------------------------------------------------------- truncated


@pytest.mark.parametrize("tool", TOOLS)
def test_an_mcap_file_cut_short_is_refused_as_truncated(tool: str, tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "cut")
    cut(mcap_of(bag), 0.7)
    line = run_tool(tool, bag, capsys)
    assert str(bag) in line
    assert "truncated" in line or "without its footer" in line


def test_report_names_the_flag_that_accepts_a_truncated_bag(tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "cut")
    cut(mcap_of(bag), 0.7)
    line = run_tool("report", bag, capsys)
    assert "truncated bag" in line
    assert "--accept-truncated" in line
    # accepted, the loader goes on and meets the next problem: these few messages are not
    # a run (a default JointState has no joints), but it is no longer the truncation
    accepted = run_tool("report", bag, capsys, "--accept-truncated")
    assert "truncated bag" not in accepted


@pytest.mark.parametrize("tool", TOOLS)
def test_a_killed_recording_is_refused_with_a_hint_to_repair_it(
    tool: str, tmp_path: Path, capsys
) -> None:
    bag = write_bag(tmp_path / "killed", close=False)
    assert not (bag / "metadata.yaml").exists()
    line = run_tool(tool, bag, capsys)
    assert "metadata.yaml" in line
    assert f"bag repair {bag}" in line


# --------------------------------------------------------------------------- topics and types


def test_report_names_a_missing_required_topic(tmp_path: Path, capsys) -> None:
    types = {t: m for t, m in TOPIC_TYPES.items() if t != topics.JOINT_STATES}
    bag = write_bag(tmp_path / "no_joint_states", types)
    line = run_tool("report", bag, capsys)
    assert f"topic {topics.JOINT_STATES} (sensor_msgs/msg/JointState) is not in the bag" in line
    assert str(bag) in line


def test_report_names_a_topic_recorded_with_the_wrong_type(tmp_path: Path, capsys) -> None:
    types = {**TOPIC_TYPES, topics.TRUE_TIP: "std_msgs/msg/String"}
    bag = write_bag(tmp_path / "mistyped", types)
    line = run_tool("report", bag, capsys)
    assert (
        f"topic {topics.TRUE_TIP} has type std_msgs/msg/String, "
        "expected geometry_msgs/msg/PointStamped"
    ) in line


def test_report_names_a_missing_run_parameter(tmp_path: Path, capsys) -> None:
    spec = bags.TopicSpec(topics.JOINT_STATES, TOPIC_TYPES[topics.JOINT_STATES])
    line = run_tool("report", one_topic_bag(tmp_path / "no_params", spec), capsys)
    assert "no run parameters" in line
    assert all(key not in line for key in REQUIRED_PARAMS[1:])  # one clear reason, no dump


@pytest.mark.parametrize("tool", TOOLS)
def test_metadata_listing_a_topic_the_mcap_file_lacks_is_refused(
    tool: str, tmp_path: Path, capsys
) -> None:
    def add_ghost(entries: list[dict]) -> None:
        ghost = json.loads(json.dumps(entries[0]))
        ghost["topic_metadata"]["name"] = "/ghost"
        entries.append(ghost)

    line = run_tool(tool, edited_bag(tmp_path / "ghost", add_ghost), capsys)
    assert "/ghost" in line
    assert "missing from the MCAP file" in line


@pytest.mark.parametrize("tool", TOOLS)
def test_metadata_giving_a_topic_another_type_than_the_mcap_file_is_refused(
    tool: str, tmp_path: Path, capsys
) -> None:
    def retype(entries: list[dict]) -> None:
        for entry in entries:
            if entry["topic_metadata"]["name"] == topics.TRUE_TIP:
                entry["topic_metadata"]["type"] = "geometry_msgs/msg/PoseStamped"

    line = run_tool(tool, edited_bag(tmp_path / "retyped", retype), capsys)
    assert (
        f"topic {topics.TRUE_TIP} has type geometry_msgs/msg/PoseStamped in metadata.yaml "
        "but geometry_msgs/msg/PointStamped in the MCAP file"
    ) in line


def test_replay_names_a_topic_whose_type_is_not_installed(tmp_path: Path, capsys) -> None:
    spec = bags.TopicSpec("/foreign", "foreign_msgs/msg/Thing", type_hash="RIHS01_" + "0" * 64)
    bag = one_topic_bag(tmp_path / "foreign", spec, (1, b"\x00\x01\x00\x00"))
    line = run_tool("replay", bag, capsys)
    assert "topic /foreign" in line
    assert "foreign_msgs/msg/Thing" in line


def test_replay_names_a_requested_topic_the_bag_lacks(tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "run", {topics.PHASE: TOPIC_TYPES[topics.PHASE]})
    line = run_tool("replay", bag, capsys, "--topics", "/joint_states")
    assert "/joint_states not in the bag" in line


# --------------------------------------------------------------------------- repair


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def stored(bag: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.stamp_ns, m.data) for m in bags.read_raw(bag)]


def killed_recording(tmp_path: Path) -> tuple[Path, list[tuple[str, int, bytes]]]:
    """A recording as SIGKILL leaves it (3 flushed chunks, the 4th cut after 500 bytes, no
    metadata.yaml) and the messages of its flushed chunks."""
    custom = {"experiment": "broken"}
    complete = mcap_of(write_bag(tmp_path / "complete", custom_data=custom)).read_bytes()
    flushed_messages = 3 * FLUSH_EVERY
    bag = write_bag(tmp_path / "killed", close=False, custom_data=custom, messages=30)
    on_disk = mcap_of(bag).read_bytes()
    assert complete[: len(on_disk)] == on_disk  # the same writes, flushed the same way
    mcap_of(bag).write_bytes(complete[: len(on_disk) + 500])
    flushed = [m for m in stored(tmp_path / "complete") if m[1] < START_NS + 30 * STEP_NS]
    assert len(flushed) == flushed_messages * len(TOPIC_TYPES)
    return bag, flushed


def test_repair_recovers_every_flushed_message_and_keeps_the_original(tmp_path: Path) -> None:
    bag, flushed = killed_recording(tmp_path)
    original = mcap_of(bag)
    before = digest(original)
    result = bags.repair(bag)
    assert result.repaired
    assert result.lost_bytes == 500
    kept = bag / f"{original.name}.orig"
    assert digest(kept) == before  # the original bytes are untouched
    info = bags.inspect(bag)  # metadata.yaml and a complete MCAP file again
    assert info.message_count == len(flushed)
    assert sorted(stored(bag)) == sorted(flushed)
    for topic, msgtype in TOPIC_TYPES.items():
        entry = info.topic(topic)
        assert entry.msgtype == msgtype
        assert entry.message_count == 3 * FLUSH_EVERY
        assert entry.type_hash == bags.message_definition(msgtype)[1]
    assert info.start_ns == START_NS
    assert info.duration_ns == (3 * FLUSH_EVERY - 1) * STEP_NS
    assert info.custom_data["experiment"] == "broken"  # recovered from the MCAP file
    assert json.loads(info.custom_data[PARAMS_KEY]) == PARAMS
    assert "truncated recording" in info.custom_data[bags.REPAIRED_KEY]
    assert "the last 500 bytes were incomplete" in info.custom_data[bags.REPAIRED_KEY]


def test_repair_of_a_cut_closed_bag_keeps_its_metadata_file(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "cut")
    metadata = (bag / "metadata.yaml").read_text()
    cut(mcap_of(bag), 0.6)
    result = bags.repair(bag)
    assert result.repaired
    assert (bag / "metadata.yaml.orig").read_text() == metadata
    info = bags.inspect(bag)
    assert 0 < info.message_count < MESSAGES_PER_TOPIC * len(TOPIC_TYPES)
    assert info.message_count % len(TOPIC_TYPES) == 0  # whole chunks only


def test_repair_leaves_a_complete_bag_untouched(tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "fine")
    before = {p.name: digest(p) for p in bag.iterdir()}
    assert bag_cli.main(["repair", str(bag)]) == 0
    assert "nothing to repair" in capsys.readouterr().out
    assert {p.name: digest(p) for p in bag.iterdir()} == before


@pytest.mark.parametrize("make", ["file", "empty", "not_mcap"])
def test_repair_refuses_what_is_not_a_bag(make: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / make
    if make == "file":
        path.write_text("x")
    else:
        path.mkdir()
    if make == "not_mcap":
        (path / "not_mcap.mcap").write_bytes(b"no magic here")
    assert bag_cli.main(["repair", str(path)]) == 1
    line = capsys.readouterr().err.strip()
    assert line.startswith("bag repair: error: ")
    assert "\n" not in line
    assert str(path) in line


def test_report_refuses_a_repaired_bag_unless_accepted(tmp_path: Path, capsys) -> None:
    bag, _ = killed_recording(tmp_path)
    bags.repair(bag)
    line = run_tool("report", bag, capsys)
    assert "truncated bag: repaired by `bag repair`" in line
    assert "--accept-truncated" in line
    accepted = run_tool("report", bag, capsys, "--accept-truncated")
    assert "truncated" not in accepted  # past the refusal (the loader's next check)


# --------------------------------------------------------------------------- executables


def run_executable(name: str, *args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(executable(name)), *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120.0,
        check=False,
    )


def test_the_installed_tools_refuse_a_killed_recording_then_repair_it(tmp_path: Path) -> None:
    # report's executable is run on a killed recording by test_record.py
    bag, flushed = killed_recording(tmp_path)
    results = [
        ("bag", run_executable("bag", "info", bag)),
        ("replay", run_executable("replay", bag)),
    ]
    assert {tool: result.returncode for tool, result in results} == {
        tool: EXIT[tool] for tool, _ in results
    }
    for tool, result in results:
        line = single_error_line(tool, result.stderr)
        assert f"bag repair {bag}" in line, line
    repaired = run_executable("bag", "repair", bag)
    assert repaired.returncode == 0, repaired.stderr
    assert f"recovered {len(flushed)} messages on {len(TOPIC_TYPES)} topics" in repaired.stdout
    info = run_executable("bag", "info", bag)
    assert info.returncode == 0, info.stderr
    assert f"Messages:          {len(flushed)}" in info.stdout
    assert "surface_following.repaired: truncated recording" in info.stdout
