"""Turn the file of a recorder that was killed into a valid bag (``bag recover``).

A recorder stopped by SIGKILL (or a power cut) leaves an MCAP file without summary and
footer, ending in a partial chunk, and no ``metadata.yaml``. Everything up to the recorder's
last flush is in complete chunks. :func:`recover` reads those (:class:`BagReader` stops
before the first incomplete or corrupt record), writes them into a new file of the same
name with a ``rosbag2`` metadata record, summary and footer, and writes ``metadata.yaml``
(both in a ``.recovering`` folder first, moved into place when complete, so a recovery cut
short leaves the bag as it was). The original file is kept beside it as
``<name>.truncated``. A complete file is read through too (its summary's counts are not
trusted): when every chunk passes its CRC check it only gets its ``metadata.yaml`` if that is
missing; when one fails, it is rewritten as a cut file is, up to that chunk.

Recover never touches a bag that is still being written (its writer holds the folder's
lock, :mod:`mt_robot.bag.lock`) and never overwrites a file it did not make: an existing
``metadata.yaml`` stays as it is, so an ``.mcap`` that is not the bag's own (a stray file
in the folder) cannot rewrite the bag's description.
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag.lock import BagLock
from mt_robot.bag.reader import BagError, BagReader, Damage, MessageCounts, resolve_bag
from mt_robot.bag.topic import Topic
from mt_robot.bag.writer import BagWriter

BACKUP_SUFFIX = ".truncated"
STAGING = ".recovering"   # the folder, in the bag's, where the new file is written


@dataclass
class RecoveryReport:
    """What :func:`recover` found and did."""

    mcap_path: Path
    was_complete: bool
    messages: int               # messages in the (recovered) file
    topics: int
    chunks: int                 # complete chunks read
    damage: Damage | None       # where and why the original file was cut; None if intact
    backup_path: Path | None    # the original file, kept, when it was rewritten
    metadata_written: bool

    def describe(self) -> str:
        """A few lines for the user."""
        lines = [f"{self.mcap_path}: {self.messages} messages on {self.topics} topics "
                 f"from {self.chunks} complete chunks"]
        if self.was_complete:
            lines.append("the file was complete; " + (
                "wrote the missing metadata.yaml" if self.metadata_written
                else "nothing to recover"))
        else:
            if self.damage is not None:
                lines.append(f"dropped the last {self.damage.lost_bytes} bytes: "
                             f"{self.damage.reason}")
            lines.append(f"rewrote the file with summary and footer; original kept as "
                         f"{self.backup_path}; wrote metadata.yaml")
        return "\n".join(lines)


def recover(path: str | Path) -> RecoveryReport:
    """Recover the bag at ``path`` (folder or ``.mcap`` file); raises :class:`BagError`
    (:class:`~mt_robot.bag.lock.BagBusy` while a recorder still writes it)."""
    directory, mcap_path, _ = resolve_bag(path)
    lock = BagLock(directory)
    try:
        return _recover(directory, mcap_path, lock)
    finally:
        lock.release()


def _recover(directory: Path, mcap_path: Path, lock: BagLock) -> RecoveryReport:
    metadata_path = directory / bag_metadata.FILE_NAME
    with BagReader(mcap_path) as reader:
        if reader.complete:
            # every chunk is read, not the summary's counts: a closed file can still hold
            # a chunk that fails its CRC, and then it is rewritten like a cut one
            counts = reader.count_messages(verify=True)
            if reader.damage is None:
                return _complete(directory, mcap_path, counts, reader)
        state = f"damaged at offset {reader.damage.offset} ({reader.damage.reason})" \
            if reader.complete else "incomplete"
    backup = mcap_path.with_name(mcap_path.name + BACKUP_SUFFIX)
    if backup.exists():
        raise BagError(f"{backup} exists (left by an earlier recovery); move it away first")
    if metadata_path.exists():
        raise BagError(f"{mcap_path} is {state} but {metadata_path} exists (recover "
                       "writes metadata.yaml only for a bag without one); move the file or "
                       "metadata.yaml away first")
    # the new file and its metadata.yaml are written aside and moved in once complete: a
    # recovery cut short (Ctrl-C, a full disk) leaves the bag as it found it
    staging = directory / STAGING
    shutil.rmtree(staging, ignore_errors=True)   # an earlier recovery's, cut short
    with BagReader(mcap_path) as reader:
        writer = BagWriter(staging, file_name=mcap_path.name, lock=lock)
        channels: dict[Topic, int] = {}
        try:
            for message in reader.messages():
                channel = channels.get(message.topic)
                if channel is None:
                    channel = channels[message.topic] = writer.add_topic(message.topic)
                writer.write(channel, message.data, message.log_time, message.publish_time,
                             message.sequence)
            for topic in reader.topics.values():
                if topic not in channels:
                    channels[topic] = writer.add_topic(topic)
        finally:
            writer.close()
    mcap_path.rename(backup)
    (staging / mcap_path.name).rename(mcap_path)
    (staging / bag_metadata.FILE_NAME).rename(metadata_path)
    staging.rmdir()
    return RecoveryReport(mcap_path, False, writer.message_count, len(channels),
                          reader.chunks, reader.damage, backup, True)


def _complete(directory: Path, mcap_path: Path, counts: MessageCounts,
              reader: BagReader) -> RecoveryReport:
    """The report on an intact complete file, after writing its metadata.yaml if missing."""
    missing = not (directory / bag_metadata.FILE_NAME).exists()
    if missing:   # of the distro that recorded it, where the file's rosbag2 record says
        distro = reader.mcap_metadata.get(bag_metadata.MCAP_RECORD, {}).get("ROS_DISTRO")
        bag_metadata.write_metadata_yaml(directory, bag_metadata.bag_metadata(
            mcap_path.name, [bag_metadata.TopicCount(t, n) for t, n in counts.counts.items()],
            counts.start_ns, counts.end_ns, distro))
    return RecoveryReport(mcap_path, True, counts.total, len(reader.topics), reader.chunks,
                          None, None, missing)
