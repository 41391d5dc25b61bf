"""The bag format this project writes and reads: rosbag2 as ROS 2 Jazzy writes it (MCAP
storage, metadata version 9), its names, the ``custom_data`` keys, the message types.

``custom_data`` keys the recorder (``record``) writes, all under :data:`CUSTOM_PREFIX`:
the software version, the command line (paths reduced to names: no absolute path of the
recording machine goes into a bag), the stamp clock, the messages lost before the recorder,
the names of the ``--params-file`` files (:data:`PARAMS_FILES_KEY`) and the text of each
one (:func:`params_key`). The run's parameter file is :data:`RUN_PARAMS_FILE`; its text
under :data:`PARAMS_KEY` is what the run loader reads, so that a bag alone carries its run.

Timestamps are integer nanoseconds.
"""

from __future__ import annotations

import functools
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from rosbags.interfaces import Qos
from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from surface_following.bags.errors import BagError

METADATA_VERSION = 9
STORAGE_ID = "mcap"
SERIALIZATION_FORMAT = "cdr"
METADATA_FILE = "metadata.yaml"
MCAP_MAGIC = b"\x89MCAP0\r\n"
DEFAULT_ROS_DISTRO = "jazzy"
ORIGINAL_SUFFIX = ".orig"  # the files of a repaired bag as they were before the repair

# --- custom_data keys (written by record and repair, read by the loader and bag info)
CUSTOM_PREFIX = "surface_following."  # reserved: record refuses user keys with it
VERSION_KEY = CUSTOM_PREFIX + "version"
RECORD_COMMAND_KEY = CUSTOM_PREFIX + "record_command"
STAMP_CLOCK_KEY = CUSTOM_PREFIX + "stamp_clock"
LOST_MESSAGES_KEY = CUSTOM_PREFIX + "lost_messages"
PARAMS_FILES_KEY = CUSTOM_PREFIX + "params_files"  # the parameter files' names, comma-separated
# MCAP Metadata record holding the bag's custom_data, written when the bag is opened
CUSTOM_DATA_RECORD = CUSTOM_PREFIX + "custom_data"
# key of a bag rebuilt by ``bag repair`` (its value says what was recovered)
REPAIRED_KEY = CUSTOM_PREFIX + "repaired"
# JSON {contract path: recorded name} when the graph ran under a namespace or remapping
# rules (experiment --namespace/--remap); the loader reads each topic under its path.
TOPIC_NAMES_KEY = CUSTOM_PREFIX + "topic_names"
# The run's parameter file: ``experiment`` writes the run's merged values into it and
# records with ``--params-file params.yaml``; the recorder copies it into the bag directory
# (the loader's sidecar) and stores its text under PARAMS_KEY.
RUN_PARAMS_FILE = "params.yaml"


def params_key(file_name: str) -> str:
    """The ``custom_data`` key of the text of the parameter file named ``file_name``."""
    return f"{CUSTOM_PREFIX}params.{file_name}"


PARAMS_KEY = params_key(RUN_PARAMS_FILE)


# --------------------------------------------------------------------------- records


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
