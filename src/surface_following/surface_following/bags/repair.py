"""``bag repair``: rebuild a bag whose recording was cut short.

A killed recording has no summary, no footer and no ``metadata.yaml``: the reader refuses
it. :func:`repair` salvages its MCAP file (:mod:`.salvage`: every record up to the first
incomplete one), writes a complete MCAP file and ``metadata.yaml`` from what it recovered
(topics with type, type hash and offered QoS from the MCAP channels; counts, start and
duration from the messages) and marks the bag in ``custom_data``
(:data:`~.format.REPAIRED_KEY`); the original files are kept, renamed ``*.orig``.
"""

from __future__ import annotations

import datetime
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import yaml

from surface_following.bags.errors import BagError
from surface_following.bags.format import (
    METADATA_FILE,
    ORIGINAL_SUFFIX,
    REPAIRED_KEY,
    SERIALIZATION_FORMAT,
    TopicSpec,
)
from surface_following.bags.reader import check_directory, inspect
from surface_following.bags.salvage import SalvagedChannel, salvage_mcap
from surface_following.bags.writer import BagWriter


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
    check_directory(bag)
    metadata_path = bag / METADATA_FILE
    try:
        inspect(bag)
    except BagError as error:  # the note names the bag, not where it is on this machine
        problem = str(error).replace(str(bag), bag.name)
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
    return TopicSpec(
        name=channel.topic,
        msgtype=channel.msgtype,
        offered_qos=channel.offered_qos,
        type_hash=channel.type_hash,
        serialization_format=channel.encoding or SERIALIZATION_FORMAT,
        definition=channel.definition,
    )
