"""bag: inspect and repair rosbag2 bags without ros2cli — ``bag info BAG``, ``bag repair BAG``.

``bag info`` (≡ ``ros2 bag info BAG``) prints what ``ros2 bag info`` prints on Jazzy
(files, size, storage, distro, duration, start/end, message count, one line per topic with
type, count and serialisation format), then the bag's ``custom_data``; ``--verbose`` adds
each topic's type hash and offered QoS.

``bag repair`` rebuilds a bag whose recorder was killed (no ``metadata.yaml``, an MCAP
file without footer): every message of the file's readable part goes into a new MCAP file
and ``metadata.yaml``, marked ``surface_following.repaired`` in ``custom_data``; the
original files are kept with the suffix ``.orig``. A complete bag is left untouched.

A path that is not a readable bag (or cannot be repaired) gives one ``bag VERB: error:``
line on stderr and exit code 1.
"""

from __future__ import annotations

import argparse
import datetime
import sys
from collections.abc import Sequence
from pathlib import Path

from surface_following.bags import REPAIRED_KEY, BagError, BagInfo, RepairResult, inspect, repair
from surface_following_core.units import NS_PER_S

EXIT_ERROR = 1
INDENT = 19  # width of the longest label ("Topic information: "), as ros2 bag info


def format_size(size_bytes: int) -> str:
    """``ros2 bag info``'s size: B without decimals, KiB/MiB/GiB/TiB with one."""
    size = float(size_bytes)
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    index = 0
    while size >= 1024.0 and index < len(units) - 1:
        size /= 1024.0
        index += 1
    return f"{size:.0f} {units[index]}" if index == 0 else f"{size:.1f} {units[index]}"


def format_seconds(nanoseconds: int) -> str:
    """``S.NNNNNNNNN`` (exact, from integer nanoseconds)."""
    sign = "-" if nanoseconds < 0 else ""
    seconds, rest = divmod(abs(nanoseconds), NS_PER_S)
    return f"{sign}{seconds}.{rest:09d}"


def format_time_point(nanoseconds: int) -> str:
    """``Mon DD YYYY HH:MM:SS.NNNNNNNNN (S.NNNNNNNNN)`` in local time, as ros2 bag info."""
    seconds, rest = divmod(nanoseconds, NS_PER_S)
    try:
        moment = datetime.datetime.fromtimestamp(seconds)
    except (OverflowError, OSError, ValueError):
        return f"(no messages) ({format_seconds(nanoseconds)})"
    date = f"{moment:%b} {moment.day:2d} {moment:%Y}"
    return f"{date} {moment:%H:%M:%S}.{rest:09d} ({format_seconds(nanoseconds)})"


def _column(label: str, lines: Sequence[str]) -> list[str]:
    if not lines:
        return [label.rstrip()]
    return [label + lines[0], *(" " * INDENT + line for line in lines[1:])]


def format_info(info: BagInfo, verbose: bool = False) -> str:
    """The ``bag info`` text of one bag."""
    empty = info.message_count == 0
    start = 0 if empty else info.start_ns
    out = [""]
    out += _column("Files:             ", list(info.files))
    out.append(f"Bag size:          {format_size(info.size_bytes)}")
    out.append(f"Storage id:        {info.storage_identifier}")
    out.append(f"ROS Distro:        {info.ros_distro or 'unknown'}")
    out.append(f"Duration:          {format_seconds(0 if empty else info.duration_ns)}s")
    out.append(f"Start:             {format_time_point(start)}")
    out.append(
        f"End:               {format_time_point(start + (0 if empty else info.duration_ns))}"
    )
    out.append(f"Messages:          {info.message_count}")
    topic_lines = [
        f"Topic: {t.name} | Type: {t.msgtype} | Count: {t.message_count} | "
        f"Serialization Format: {t.serialization_format}"
        for t in info.topics
    ]
    out += _column("Topic information: ", topic_lines)
    out.append("Services:          0")
    out.append("Service information: ")
    if info.custom_data:
        lines = []
        for key, value in sorted(info.custom_data.items()):
            first, *rest = value.splitlines() or [""]
            lines.append(f"{key}: {first}" + (f" (+{len(rest)} lines)" if rest else ""))
        out += _column("Custom data:       ", lines)
    if verbose:
        for topic in info.topics:
            out.append(f"{topic.name}:")
            out.append(f"  type_description_hash: {topic.type_hash}")
            for index, qos in enumerate(topic.offered_qos):
                out.append(f"  offered_qos_profiles[{index}]: {_qos_line(qos)}")
    return "\n".join(out) + "\n"


def _qos_line(qos: dict) -> str:
    keys = ("reliability", "durability", "history", "depth", "liveliness")
    return ", ".join(f"{key}={qos.get(key)}" for key in keys)


def main(args: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bag", description=__doc__.splitlines()[0])
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="VERB")
    info_parser = verbs.add_parser("info", help="summary of a bag (≡ ros2 bag info)")
    info_parser.add_argument("bag", type=Path, metavar="BAG", help="bag directory")
    info_parser.add_argument(
        "-v", "--verbose", action="store_true", help="also type hashes and offered QoS"
    )
    repair_parser = verbs.add_parser(
        "repair",
        help="rebuild a bag whose recording was killed (keeps the originals as *.orig)",
        description="Rebuild metadata.yaml and a complete MCAP file from what a killed "
        "recording left on disk; every readable message is kept, the original files are "
        f"renamed *.orig, custom_data gets {REPAIRED_KEY}. A complete bag is left as it is.",
    )
    repair_parser.add_argument("bag", type=Path, metavar="BAG", help="bag directory")
    options = parser.parse_args(args)
    try:
        if options.verb == "repair":
            sys.stdout.write(format_repair(repair(options.bag)))
            return 0
        info = inspect(options.bag)
    except BagError as error:
        print(f"bag {options.verb}: error: {error}", file=sys.stderr)
        return EXIT_ERROR
    sys.stdout.write(format_info(info, verbose=options.verbose))
    return 0


def format_repair(result: RepairResult) -> str:
    """What ``bag repair`` did, in one or two lines."""
    if not result.repaired:
        return f"bag repair: {result.bag}: {result.note}\n"
    kept = ", ".join(path.name for path in result.kept)
    lost = (
        f"; {result.lost_bytes} incomplete bytes at the end dropped" if result.lost_bytes else ""
    )
    return (
        f"bag repair: {result.bag}: recovered {result.message_count} messages on "
        f"{result.topic_count} topics{lost}\n"
        f"bag repair: originals kept as {kept}; the bag is marked repaired (truncated)\n"
    )


if __name__ == "__main__":
    sys.exit(main())
