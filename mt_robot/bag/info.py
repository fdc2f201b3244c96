"""``bag info``: what a bag holds, printed like ``ros2 bag info``.

A complete file is described from its MCAP summary (statistics, channels, schemas) without
decompressing anything; a file without a valid summary (recorder killed, copy cut short) is
read through to its last complete chunk, and the report says so. Both through
:meth:`~mt_robot.bag.reader.BagReader.count_messages`.
"""
from __future__ import annotations

import datetime
from dataclasses import dataclass
from pathlib import Path

from mt_robot.bag.lock import is_being_written
from mt_robot.bag.reader import BagReader, Damage, MessageCounts
from mt_robot.bag.topic import Topic


@dataclass
class BagInfo:
    """The facts ``bag info`` prints."""

    mcap_path: Path
    size: int
    complete: bool
    has_metadata_yaml: bool
    ros_distro: str
    library: str
    counts: MessageCounts
    damage: Damage | None
    being_written: bool = False    # a recorder holds the folder's lock

    @property
    def topics(self) -> list[tuple[Topic, int]]:
        """(topic, message count) sorted by topic name."""
        return sorted(self.counts.counts.items(), key=lambda item: item[0].name)


def bag_info(path: str | Path) -> BagInfo:
    """Describe the bag at ``path``; raises :class:`~mt_robot.bag.reader.BagError`."""
    with BagReader(path) as reader:
        counts = reader.count_messages()
        distro = (reader.metadata or {}).get("ros_distro") or \
            reader.mcap_metadata.get("rosbag2", {}).get("ROS_DISTRO", "")
        return BagInfo(reader.mcap_path, reader.size, reader.complete,
                       reader.metadata is not None, distro, reader.library, counts,
                       reader.damage, is_being_written(reader.mcap_path.parent))


def format_size(size: int) -> str:
    """Bytes with a binary unit, as ``ros2 bag info`` prints them."""
    if size < 1024:
        return f"{size} B"
    value = size / 1024
    for unit in ("KiB", "MiB"):
        if value < 1024:
            return f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} GiB"


def format_time(ns: int) -> str:
    """``Mon DD YYYY HH:MM:SS.nnnnnnnnn (seconds.nanoseconds)`` in UTC."""
    moment = datetime.datetime.fromtimestamp(ns // 1_000_000_000, datetime.timezone.utc)
    return (f"{moment:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} "
            f"({ns // 1_000_000_000}.{ns % 1_000_000_000:09d})")


def format_info(info: BagInfo) -> str:
    """The report of ``matter-transport bag info``."""
    counts = info.counts
    duration = counts.end_ns - counts.start_ns
    label = "Topic information: "
    lines = [
        f"Files:             {info.mcap_path.name}",
        f"Bag size:          {format_size(info.size)}",
        "Storage id:        mcap",
        f"ROS Distro:        {info.ros_distro or 'unknown'}",
        f"Duration:          {duration // 1_000_000_000}.{duration % 1_000_000_000:09d}s",
        f"Start:             {format_time(counts.start_ns)}",
        f"End:               {format_time(counts.end_ns)}",
        f"Messages:          {counts.total}",
    ]
    for k, (topic, count) in enumerate(info.topics):
        prefix = label if k == 0 else " " * len(label)
        lines.append(f"{prefix}Topic: {topic.name} | Type: {topic.type} | Count: {count} | "
                     f"Serialization Format: {topic.serialization_format}")
    if not info.topics:
        lines.append(label)
    lines.append(f"State:             {_state(info)}")
    return "\n".join(lines)


def _state(info: BagInfo) -> str:
    """What the State line may claim: a file counted from its summary had no chunk read,
    so "complete" says only that it was closed (as ``ros2 bag info``, which checks no CRC
    either); a full check reads every chunk, which ``bag recover`` does."""
    if info.being_written:
        return "being written (a recorder holds it): counted up to the last complete " \
               "chunk; wait for the recorder to stop"
    if info.complete and info.damage is None:
        checked = "counted from it, chunks not CRC-checked" \
            if info.counts.from_summary else "every chunk read and CRC-checked"
        return f"complete (closed with a summary; {checked})" + (
            "" if info.has_metadata_yaml else
            "; no metadata.yaml: run 'matter-transport bag recover'")
    if info.complete:   # counted by reading (a summary without statistics): damage seen
        return f"closed but damaged: counted up to offset {info.damage.offset}, where " \
               f"{info.damage.reason}; run 'matter-transport bag recover' to keep what " \
               "is readable"
    state = "not closed (no summary): counted up to the last complete chunk"
    if info.damage is not None:
        state += f"; {info.damage.lost_bytes} bytes after it are unreadable " \
                 f"({info.damage.reason})"
    return state + "; run 'matter-transport bag recover' to make it a valid bag"
