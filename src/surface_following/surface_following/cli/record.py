"""record: the rosbag2 recorder (≡ ``ros2 bag record``), a ROS node writing with rosbags.

Topics are chosen by name (positional), by ``--regex`` or with ``--all``; the graph is
re-scanned every ``--polling-interval`` ms, so topics that appear later are recorded too.
Each topic is subscribed without deserialising (``raw=True``) with the QoS its publishers
offer, as Jazzy's recorder does: reliable if every publisher is reliable, transient-local if
every publisher is; the publishers' offered profiles and type hash go into the bag.

Message timestamps are receive times: by default the DDS reception time of each message
(system clock, the same clock as ROS time without sim time); with ``--ros-args -p
use_sim_time:=true`` the node's ROS clock, i.e. the latest ``/clock`` when the message is
taken (as Jazzy's ``ros2 bag record --use-sim-time``). The header stamps inside the
messages are stored untouched. Callbacks only append ``(topic, stamp, bytes)``; every
``--flush-interval`` s (steady clock) the recorder writes them, ends the MCAP chunk and
flushes the file, so a SIGKILL loses at most about that last interval (the ``custom_data``
is written into the MCAP file when the bag is opened, so it survives too; ``bag repair``
rebuilds the killed bag). SIGINT/SIGTERM take what the subscriptions still hold, close the
bag and exit 0. Gaps in the publishers'
sequence numbers (messages that never reached the recorder) are logged and stored as
``surface_following.lost_messages`` in ``custom_data``.

The run's software version (``surface_following.__version__`` and ``git describe`` when
available), the command line, the stamp clock, ``--custom-data KEY=VALUE`` pairs, the
names of the ``--params-file`` files and the text of each are stored in ``custom_data``
(keys in ``bags/format.py``; the text of a ``params.yaml`` is what the run loader reads, so
``experiment``'s bags carry their run's parameters). Paths of the recording machine are
not stored: the command line keeps names only (the bag's, the parameter files'). Each
parameter file is also copied into the bag directory under its own name when the
recording starts (so ``experiment``'s ``params.yaml`` is there even if the recorder is
killed).
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    QoSDurabilityPolicy,
    QoSHistoryPolicy,
    QoSProfile,
    QoSReliabilityPolicy,
)
from rclpy.signals import SignalHandlerOptions
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden
from rclpy.utilities import remove_ros_args
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

import surface_following
from surface_following.bags import (
    CUSTOM_PREFIX,
    LOST_MESSAGES_KEY,
    METADATA_FILE,
    PARAMS_FILES_KEY,
    RECORD_COMMAND_KEY,
    STAMP_CLOCK_KEY,
    TOPIC_NAMES_KEY,
    VERSION_KEY,
    BagError,
    BagWriter,
    TopicSpec,
    params_key,
)
from surface_following.graph import dds_profile
from surface_following.graph.match_report import MatchReporter
from surface_following_core.units import NS_PER_S

EXIT_ERROR = 1
# Subscription depth: the DDS reader buffers this many messages per topic while Python is
# busy (the graph's lockstep publishers keep 1000; the recorder must never be the bottleneck).
RECORD_DEPTH = 10_000
# Pause after taking a batch, so the next wake-up finds the next batch [s]. System-time
# stamps are the DDS reception times and do not depend on it; sim-time stamps are the
# /clock value when a message is taken, so the pause is short then.
BATCH_S = 0.02
BATCH_SIM_TIME_S = 0.002
# rclpy gives every node a publisher on these (this recorder's own may be the only one seen
# when it subscribes): their sequence numbers are per publisher, so no gap is counted on them.
EVERY_NODE_TOPICS = frozenset({"/parameter_events", "/rosout"})


@dataclass
class RecordOptions:
    """What to record and where (the command line, checked)."""

    output: Path
    topics: list[str] = field(default_factory=list)
    regex: str | None = None
    exclude_regex: str | None = None
    all_topics: bool = False
    include_hidden: bool = False
    custom_data: dict[str, str] = field(default_factory=dict)
    params_files: list[Path] = field(default_factory=list)
    polling_interval_s: float = 0.1
    flush_interval_s: float = 0.2


class RecordError(RuntimeError):
    """A user error on the command line (output exists, bad file, bad regex)."""


# --------------------------------------------------------------------------- pure helpers


def default_output(now: datetime.datetime | None = None) -> Path:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS`` in the working directory, as Jazzy names bags."""
    stamp = (now or datetime.datetime.now()).strftime("%Y_%m_%d-%H_%M_%S")
    return Path(f"rosbag2_{stamp}")


def parse_custom_data(items: Sequence[str]) -> dict[str, str]:
    """``KEY=VALUE`` strings; keys starting with ``surface_following.`` are reserved, but
    for the map of topic names a caller that resolved them gives (``experiment``)."""
    data: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise RecordError(f"--custom-data {item!r} must be written KEY=VALUE")
        if key.startswith(CUSTOM_PREFIX) and key != TOPIC_NAMES_KEY:
            raise RecordError(f"--custom-data key {key!r}: the prefix {CUSTOM_PREFIX} is reserved")
        data[key] = value
    return data


def parse_args(argv: Sequence[str]) -> RecordOptions:
    """Command line (without ROS arguments) → options; RecordError on user errors."""
    parser = argparse.ArgumentParser(
        prog="record", description=__doc__.splitlines()[0], allow_abbrev=False
    )
    parser.add_argument("topics", nargs="*", metavar="TOPIC", help="topic names to record")
    parser.add_argument("-a", "--all", action="store_true", help="record every topic")
    parser.add_argument("-e", "--regex", help="record topics whose name matches REGEX (search)")
    parser.add_argument("--exclude-regex", help="do not record topics whose name matches")
    parser.add_argument(
        "--include-hidden-topics", action="store_true", help="also record hidden topics (/_x)"
    )
    parser.add_argument("-o", "--output", type=Path, help="bag directory (must not exist)")
    parser.add_argument(
        "--custom-data",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="store KEY=VALUE in the bag's custom_data (repeatable)",
    )
    parser.add_argument(
        "--params-file",
        action="append",
        default=[],
        type=Path,
        metavar="FILE",
        help="parameter file of the run: stored in custom_data and copied into the bag",
    )
    parser.add_argument(
        "-p",
        "--polling-interval",
        type=int,
        default=100,
        metavar="MS",
        help="graph re-scan period for new topics [ms] (default 100)",
    )
    parser.add_argument(
        "--flush-interval",
        type=float,
        default=0.2,
        metavar="S",
        help="write, end the MCAP chunk and flush this often [s] (default 0.2)",
    )
    namespace = parser.parse_args(list(argv))
    if not (namespace.topics or namespace.regex or namespace.all):
        parser.error("choose topics: give TOPIC names, --regex REGEX or --all")
    if namespace.polling_interval <= 0:
        parser.error(f"--polling-interval {namespace.polling_interval} must be > 0")
    if namespace.flush_interval <= 0:
        parser.error(f"--flush-interval {namespace.flush_interval} must be > 0")
    for name, pattern in (
        ("--regex", namespace.regex),
        ("--exclude-regex", namespace.exclude_regex),
    ):
        if pattern is not None:
            try:
                re.compile(pattern)
            except re.error as error:
                raise RecordError(
                    f"{name} {pattern!r} is not a regular expression: {error}"
                ) from None
    output = namespace.output or default_output()
    if output.exists():
        raise RecordError(f"output {output} exists already; choose a new bag directory")
    for path in namespace.params_file:
        if not path.is_file():
            raise RecordError(f"--params-file {path} does not exist")
    names = [p.name for p in namespace.params_file]
    if len(set(names)) != len(names):
        raise RecordError(f"--params-file names must differ, got {names}")
    for name in names:
        if name == METADATA_FILE or name.endswith(".mcap"):
            raise RecordError(
                f"--params-file {name}: the bag's own files have that name; rename the file"
            )
    return RecordOptions(
        output=output,
        topics=[t if t.startswith("/") else f"/{t}" for t in namespace.topics],
        regex=namespace.regex,
        exclude_regex=namespace.exclude_regex,
        all_topics=namespace.all,
        include_hidden=namespace.include_hidden_topics,
        custom_data=parse_custom_data(namespace.custom_data),
        params_files=list(namespace.params_file),
        polling_interval_s=namespace.polling_interval / 1000.0,
        flush_interval_s=namespace.flush_interval,
    )


def topic_selected(name: str, options: RecordOptions) -> bool:
    """Whether ``name`` is to be recorded under ``options``."""
    if options.exclude_regex is not None and re.search(options.exclude_regex, name):
        return False
    if name in options.topics:
        return True
    if not options.include_hidden and topic_or_service_is_hidden(name):
        return False
    if options.all_topics:
        return True
    return options.regex is not None and re.search(options.regex, name) is not None


def _qos_time(nanoseconds: int) -> QosTime:
    return QosTime(nanoseconds // NS_PER_S, nanoseconds % NS_PER_S)


def qos_from_profile(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile (as a publisher offers it) in rosbags' form for the metadata."""
    return Qos(
        QosHistory(int(profile.history)),
        int(profile.depth),
        QosReliability(int(profile.reliability)),
        QosDurability(int(profile.durability)),
        _qos_time(profile.deadline.nanoseconds),
        _qos_time(profile.lifespan.nanoseconds),
        QosLiveliness(int(profile.liveliness)),
        _qos_time(profile.liveliness_lease_duration.nanoseconds),
        bool(profile.avoid_ros_namespace_conventions),
    )


def subscription_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """Jazzy's adaptation: reliable / transient-local only if every publisher offers it."""
    reliable = bool(offered) and all(
        p.reliability == QoSReliabilityPolicy.RELIABLE for p in offered
    )
    latched = bool(offered) and all(
        p.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL for p in offered
    )
    return QoSProfile(
        history=QoSHistoryPolicy.KEEP_LAST,
        depth=RECORD_DEPTH,
        reliability=QoSReliabilityPolicy.RELIABLE
        if reliable
        else QoSReliabilityPolicy.BEST_EFFORT,
        durability=(
            QoSDurabilityPolicy.TRANSIENT_LOCAL if latched else QoSDurabilityPolicy.VOLATILE
        ),
    )


def counts_sequence_gaps(name: str, publishers: int) -> bool:
    """Whether gaps in the publication sequence numbers of topic ``name`` mean lost
    messages: only with one publisher, and never on a topic that every node publishes."""
    return publishers == 1 and name not in EVERY_NODE_TOPICS


def offered_type_hash(endpoints: Sequence[TopicEndpointInfo]) -> str:
    """The ``RIHS01_…`` hash the publishers advertise, or "" if absent or inconsistent."""
    hashes = {str(e.topic_type_hash) for e in endpoints}
    if len(hashes) != 1:
        return ""
    (value,) = hashes
    return value if value.startswith("RIHS01_") else ""


def software_version() -> str:
    """``surface_following.__version__``, plus ``git describe`` of the source when available."""
    version = surface_following.__version__
    source = Path(surface_following.__file__).resolve().parent
    try:
        result = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=source,
            capture_output=True,
            text=True,
            timeout=5.0,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return version
    described = result.stdout.strip()
    return f"{version} (git {described})" if result.returncode == 0 and described else version


def message_class(msgtype: str) -> type | None:
    """The Python class of ``pkg/msg/Name``, or None if the package is not importable."""
    parts = msgtype.split("/")
    if len(parts) != 3:
        return None
    try:
        module = importlib.import_module(f"{parts[0]}.{parts[1]}")
    except ImportError:
        return None
    return getattr(module, parts[2], None)


def portable_command(argv: Sequence[str], options: RecordOptions) -> list[str]:
    """``argv`` without the recording machine's paths: the output becomes the bag's name,
    each ``--params-file`` its file name (its copy in the bag), any other absolute path of
    an existing file its name. Topic names and regular expressions are kept."""
    names = {os.path.normpath(options.output): options.output.name}
    names.update({os.path.normpath(p): p.name for p in options.params_files})

    def portable(value: str) -> str:
        if not value:
            return value
        normal = os.path.normpath(value)
        if normal in names:
            return names[normal]
        if os.path.isabs(value) and os.path.exists(value) and value != os.sep:
            return os.path.basename(normal)
        return value

    kept = []
    for token in argv:
        option, sep, value = token.partition("=")
        if sep and option.startswith("--"):
            kept.append(f"{option}={portable(value)}")
        elif token.startswith("-o") and len(token) > 2 and not token.startswith("--"):
            kept.append("-o" + portable(token[2:]))
        else:
            kept.append(portable(token))
    return kept


def run_custom_data(options: RecordOptions, argv: Sequence[str], sim_time: bool) -> dict:
    """Everything the bag's ``custom_data`` holds besides the user's pairs (names, never
    the recording machine's paths: the bag may be read elsewhere)."""
    data = {
        VERSION_KEY: software_version(),
        RECORD_COMMAND_KEY: shlex.join(["record", *portable_command(argv, options)]),
        STAMP_CLOCK_KEY: (
            "receive time, sim time (/clock)" if sim_time else "receive time, system time"
        ),
    }
    if options.params_files:
        data[PARAMS_FILES_KEY] = ",".join(p.name for p in options.params_files)
    for path in options.params_files:
        data[params_key(path.name)] = path.read_text(encoding="utf-8")
    return {**data, **options.custom_data}


# --------------------------------------------------------------------------- the node


@dataclass
class _Recorded:
    """One recorded topic: its bag id, subscription, and publication-sequence bookkeeping."""

    topic_id: int
    name: str
    message_type: type
    subscription: object = None
    single_publisher: bool = True
    last_sequence: int | None = None
    gaps: int = 0


class RecorderNode(Node):
    """Discovers topics, subscribes raw, buffers ``(topic id, stamp, bytes)``, writes.

    Any subscription callback takes everything waiting on *every* subscription straight
    from the handles; the main loop then pauses ``batch_s`` so that the next wake-up finds
    a batch (one executor wake-up per message cost ~0.3 ms of CPU each, a third of a core
    at the graph's rate; the DDS readers hold ``RECORD_DEPTH`` messages meanwhile).
    """

    def __init__(self, options: RecordOptions, argv: Sequence[str]) -> None:
        super().__init__("record", start_parameter_services=False)
        self._options = options
        sim_time = bool(self.get_parameter("use_sim_time").value)
        self._bag = BagWriter(options.output, custom_data=run_custom_data(options, argv, sim_time))
        self._bag.open()
        for path in options.params_files:
            (options.output / path.name).write_bytes(path.read_bytes())
        self._buffer: list[tuple[int, int, bytes]] = []
        self._recorded: list[_Recorded] = []
        self._names: set[str] = set()
        self._skipped: set[str] = set()
        self.took_messages = False
        self.batch_s = BATCH_SIM_TIME_S if sim_time else BATCH_S
        if sim_time:
            now = self.get_clock().now
            self._stamp: Callable[[dict], int] = lambda _info: now().nanoseconds
        else:  # the DDS reception time (system clock), exact however late Python takes it
            self._stamp = lambda info: info["received_timestamp"] or time.time_ns()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(options.polling_interval_s, self._scan, clock=steady)
        self.create_timer(options.flush_interval_s, self._flush, clock=steady)
        self.get_logger().info(
            f"recording to {options.output} (stamps: {'sim time' if sim_time else 'system time'})"
        )
        self._scan()
        # a run waits until the recorder has subscribed to and matched every named topic
        MatchReporter(self, pending=self.pending_topics)

    def pending_topics(self) -> list[str]:
        """Topics named on the command line and not yet subscribed (no publisher seen)."""
        done = self._names | self._skipped
        return [
            t for t in self._options.topics if t not in done and topic_selected(t, self._options)
        ]

    # discovery
    def _scan(self) -> None:
        for entry in self._recorded:  # sequence gaps are only meaningful with one publisher
            if entry.single_publisher and self.count_publishers(entry.name) > 1:
                entry.single_publisher = False
        for name, types in self.get_topic_names_and_types():
            if name in self._names or name in self._skipped:
                continue
            if not topic_selected(name, self._options):
                continue
            endpoints = self.get_publishers_info_by_topic(name)
            if not endpoints:
                continue  # no publisher yet: its QoS is unknown; try again at the next scan
            if len(types) > 1:
                self.get_logger().warning(
                    f"{name} has several types {types}; recording {types[0]}"
                )
            self._subscribe(name, types[0], endpoints)

    def _subscribe(self, name: str, msgtype: str, endpoints: list[TopicEndpointInfo]) -> None:
        message_type = message_class(msgtype)
        if message_type is None:
            self.get_logger().error(f"{name}: type {msgtype} is not importable; not recorded")
            self._skipped.add(name)
            return
        offered = [e.qos_profile for e in endpoints]
        spec = TopicSpec(
            name=name,
            msgtype=msgtype,
            offered_qos=tuple(qos_from_profile(p) for p in offered),
            type_hash=offered_type_hash(endpoints),
        )
        try:
            topic_id = self._bag.add_topic(spec)
        except BagError as error:
            self.get_logger().error(f"{name}: {error}; not recorded")
            self._skipped.add(name)
            return
        single = counts_sequence_gaps(name, len(endpoints))
        entry = _Recorded(topic_id, name, message_type, single_publisher=single)
        qos = subscription_qos(offered)

        def on_message(data: bytes, info: dict) -> None:
            self._keep(entry, data, info)
            self.take_all()

        entry.subscription = self.create_subscription(
            message_type, name, on_message, qos, raw=True
        )
        self._recorded.append(entry)
        self._names.add(name)
        self.get_logger().info(
            f"recording {name} [{msgtype}] "
            f"{qos.reliability.name.lower()}/{qos.durability.name.lower()}"
        )

    # taking
    def _keep(self, entry: _Recorded, data: bytes, info: dict) -> None:
        self._buffer.append((entry.topic_id, self._stamp(info), data))
        sequence = info.get("publication_sequence_number")
        if entry.single_publisher and sequence is not None:
            if entry.last_sequence is not None and sequence > entry.last_sequence + 1:
                entry.gaps += sequence - entry.last_sequence - 1
            entry.last_sequence = sequence

    def take_all(self) -> int:
        """Take every message waiting on every subscription; returns how many."""
        taken = 0
        keep = self._keep
        for entry in self._recorded:
            handle = entry.subscription.handle
            message_type = entry.message_type
            while (result := handle.take_message(message_type, True)) is not None:
                keep(entry, result[0], result[1])
                taken += 1
        if taken:
            self.took_messages = True
        return taken

    # writing
    def _flush(self) -> None:
        if self._buffer:
            self._bag.write_many(self._buffer)
            self._buffer.clear()
        self._bag.flush()

    def lost_messages(self) -> dict[str, int]:
        """Publication-sequence gaps per topic (topics that never had a second publisher)."""
        return {entry.name: entry.gaps for entry in self._recorded if entry.gaps}

    def finish(self) -> None:
        """Take what the subscriptions still hold, write it, close the bag."""
        while self.take_all():
            pass
        if self._buffer:
            self._bag.write_many(self._buffer)
            self._buffer.clear()
        lost = self.lost_messages()
        self._bag.set_custom_data(LOST_MESSAGES_KEY, str(sum(lost.values())))
        if lost:
            self.get_logger().warning(f"messages lost before they reached the recorder: {lost}")
        self._bag.close()
        self.get_logger().info(
            f"bag {self._options.output} closed: {self._bag.message_count} messages on "
            f"{len(self._bag.topics)} topics"
        )


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if args is None else args)
    try:
        options = parse_args(remove_ros_args(["record", *argv])[1:])
    except RecordError as error:
        print(f"record: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    stop = {"requested": False}

    def request_stop(signum: int, _frame: object) -> None:
        stop["requested"] = True

    dds_profile.apply_default()
    rclpy.init(args=["record", *argv], signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node: RecorderNode | None = None
    executor = SingleThreadedExecutor()
    try:
        node = RecorderNode(options, argv)
        executor.add_node(node)
        while not stop["requested"] and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            if node.took_messages:  # let the next batch gather (see RecorderNode)
                node.took_messages = False
                time.sleep(node.batch_s)
        node.finish()
    except BagError as error:
        print(f"record: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    except ExternalShutdownException:
        if node is not None:
            node.finish()
    finally:
        if node is not None:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
