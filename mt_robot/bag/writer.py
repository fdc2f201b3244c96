"""Write rosbag2-compatible MCAP bags: one ``.mcap`` file and ``metadata.yaml`` in a folder.

The file follows the MCAP ``ros2`` profile as rosbag2's MCAP storage plugin writes it:

* header profile ``ros2``;
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the full
  definition with its dependencies (:mod:`mt_robot.bag.msgdefs`);
* one channel per topic: message encoding ``cdr`` and the metadata entries
  ``offered_qos_profiles`` (YAML, :mod:`mt_robot.bag.qos`) and ``topic_type_hash`` (RIHS01);
* messages as recorded: CDR bytes untouched, log time = receive time, publish time = the
  publisher's source timestamp;
* zstd-compressed chunks with CRCs, message indexes, chunk indexes and statistics;
* at :meth:`BagWriter.close`, a Metadata record ``rosbag2`` carrying ``metadata.yaml``'s
  mapping, then the summary; ``metadata.yaml`` is written last.

:meth:`BagWriter.flush` ends the chunk in progress and hands it to the operating system, so
a process killed afterwards leaves a file whose complete chunks ``matter-transport bag
recover`` restores. The writer is not thread-safe; the recorder calls it from one thread.

The data section is laid out here (:class:`_McapFile`), not by mcap's ``Writer``: that
spends about 5 us of Python on each message (a record object, a seek back per record for
its length), a fifth of what an in-process experiment trial costs beyond its physics. The
file is the one mcap's ``Writer`` writes (zstd chunks of ``chunk_size``, every index,
statistics, summary offsets, summary CRC), byte for byte: ``test_bag_writer`` checks it.

Messages come one at a time (:meth:`BagWriter.write`: the recorder, as they arrive) or as a
batch of tables (:meth:`BagWriter.write_batch`: an experiment trial, whose frequent
messages are laid out thousands at a time as the rows of a table per topic,
:mod:`mt_robot.ros.wire`): the batch's records, indexes and counts are made a table at a
time, and no bytes object is made per message before its record (0.52 against 0.61 us a
message with warm caches, writing 4096 messages of 140 to 724 bytes in batches of 1024).
"""
from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import BinaryIO, Iterable, Sequence

import numpy as np
import zstandard
from mcap.opcode import Opcode
from mcap.records import (Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata,
                          MetadataIndex, Schema, Statistics, SummaryOffset)
from mcap.data_stream import RecordBuilder
from mcap.writer import MCAP0_MAGIC

from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag.lock import BagLock
from mt_robot.bag.qos import QosProfile, dump_profiles
from mt_robot.bag.topic import Topic
from mt_robot.common.checks import Rule

PROFILE = "ros2"
LIBRARY = "matter_transport mt_robot.bag"
CHUNK_SIZE = 1024 * 1024
#: Where the recorder may start a bag: a folder not there yet (one there may hold another
#: run's bag). recorder_node checks its ``output`` with it, bring-up its ``--record``
#: before any node starts.
NEW_BAG_FOLDER = Rule("a bag folder that does not exist yet",
                      lambda path: not Path(path).exists())
# a Message record's opcode, length, channel id, sequence, log and publish time
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")
_MESSAGE_HEADER_ROW = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel_id", "<u2"),
                                ("sequence", "<u4"), ("log_time", "<u8"),
                                ("publish_time", "<u8")])   # packed: the same 31 bytes
_MESSAGE_FIELDS = 2 + 4 + 8 + 8


@dataclass(frozen=True)
class MessageRows:
    """Messages of one channel whose serialized bytes are the rows of a table, all of one
    length (a pre-laid-out frame, :mod:`mt_robot.ros.wire`; a single message is a table
    of one row), each with its log and publish time (ns), sequence number and place in
    the order of the batch it is written with (:meth:`BagWriter.write_batch`)."""

    channel_id: int
    rows: np.ndarray            # k x message size, uint8
    log_times: np.ndarray       # k, int64
    publish_times: np.ndarray   # k, int64
    sequences: np.ndarray       # k, uint32
    places: np.ndarray          # k, int: the batch's messages are 0, 1, ... in all

    @classmethod
    def single(cls, channel_id: int, data: bytes, log_time: int, publish_time: int,
               sequence: int, place: int) -> "MessageRows":
        """One message ``data``."""
        return cls(channel_id, np.frombuffer(data, np.uint8).reshape(1, -1),
                   np.array([log_time]), np.array([publish_time]), np.array([sequence]),
                   np.array([place]))


# A bag's channels offer a handful of distinct profiles, and a process writes many bags (an
# experiment's worker one a trial): each YAML text is made once (0.35 ms each, 3 ms of an
# experiment trial's 9 channels).
@lru_cache(maxsize=64)
def _profiles_text(profiles: tuple[QosProfile, ...]) -> str:
    return dump_profiles(list(profiles))


def default_file_name(directory: Path) -> str:
    """rosbag2's name for the first file of a bag folder: ``<folder name>_0.mcap``."""
    return f"{Path(directory).name}_0.mcap"


def _remove_if_made(directory: Path, made: bool) -> None:
    """Remove ``directory`` if this writer made it and it is empty (a failed start leaves
    no folder that the next start would find in its way)."""
    if made:
        try:
            directory.rmdir()
        except OSError:
            pass   # not empty: something else is in it now


class BagWriter:
    """Writes one bag folder; use as a context manager or call :meth:`close`.

    ``directory`` is created if needed (and removed again if the file cannot be made in
    it); it must not hold a bag (``metadata.yaml``: FileExistsError), and the MCAP file
    (``file_name``, default :func:`default_file_name`) must not exist yet. The folder's
    lock is taken (raises :class:`~mt_robot.bag.lock.BagBusy` if another process writes
    there), or ``lock`` is one the caller already holds; either is released at
    :meth:`close`.
    """

    def __init__(self, directory: str | Path, file_name: str | None = None,
                 chunk_size: int = CHUNK_SIZE, lock: BagLock | None = None):
        self.directory = Path(directory)
        if (self.directory / bag_metadata.FILE_NAME).exists():   # its close would replace it
            raise FileExistsError(17, "the folder holds a bag already",
                                  str(self.directory / bag_metadata.FILE_NAME))
        made = not self.directory.exists()
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / (file_name or default_file_name(self.directory))
        try:
            self._lock = lock or BagLock(self.directory)
        except OSError:
            _remove_if_made(self.directory, made)
            raise
        try:
            self._stream = open(self.path, "xb")
        except OSError:
            self._lock.release()
            _remove_if_made(self.directory, made)
            raise
        self._mcap = _McapFile(self._stream, chunk_size)
        self._mcap.start(PROFILE, LIBRARY)
        self._stream.flush()  # from now on the file is a (recoverable) MCAP file
        self._schema_ids: dict[str, int] = {}
        self.topics: dict[int, Topic] = {}
        self.closed = False
        self._synced_once = False

    def add_topic(self, topic: Topic) -> int:
        """Register ``topic`` (its schema once per type) and return its channel id."""
        schema_id = self._schema_ids.get(topic.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(topic.type, topic.schema_encoding,
                                                   topic.definition.encode("utf-8"))
            self._schema_ids[topic.type] = schema_id
        channel_id = self._mcap.register_channel(
            topic.name, topic.serialization_format, schema_id,
            {"offered_qos_profiles": _profiles_text(tuple(topic.qos_profiles)),
             "topic_type_hash": topic.type_hash})
        self.topics[channel_id] = topic
        return channel_id

    def write(self, channel_id: int, data: bytes, log_time: int,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message; times in nanoseconds (publish defaults to log)."""
        self._mcap.add_messages(((channel_id, data, log_time,
                                  log_time if publish_time is None else publish_time,
                                  sequence),))

    def write_batch(self, tables: Sequence[MessageRows]) -> None:
        """Append the messages of ``tables`` in the order of their ``places``, as
        :meth:`write` would one by one."""
        self._mcap.add_batch(tables)

    @property
    def counts(self) -> dict[int, int]:
        """Messages written per channel id."""
        return {cid: self._mcap.channel_counts.get(cid, 0) for cid in self.topics}

    @property
    def start_ns(self) -> int | None:
        """The earliest log time written (None before the first message)."""
        return self._mcap.start_time if self._mcap.message_count else None

    @property
    def end_ns(self) -> int | None:
        """The latest log time written (None before the first message)."""
        return self._mcap.end_time if self._mcap.message_count else None

    @property
    def message_count(self) -> int:
        return self._mcap.message_count

    def flush(self) -> None:
        """End the chunk in progress and pass everything written so far to the OS (it then
        survives the process: a SIGKILL)."""
        self._mcap.flush()

    def sync(self) -> None:
        """:meth:`flush`, then have the OS write it to the disk (it then survives a power
        cut too); the first time, the folder's entry for the file as well."""
        self.flush()
        os.fsync(self._stream.fileno())
        if not self._synced_once:
            directory = os.open(self.directory, os.O_RDONLY)
            try:
                os.fsync(directory)
            finally:
                os.close(directory)
            self._synced_once = True

    def metadata(self) -> dict:
        """The rosbag2 version-9 metadata mapping of what was written so far."""
        counts = self.counts
        topics = [bag_metadata.TopicCount(topic, counts[cid])
                  for cid, topic in self.topics.items()]
        return bag_metadata.bag_metadata(self.path.name, topics, self.start_ns or 0,
                                         self.end_ns or 0)

    def close(self) -> dict:
        """Write the ``rosbag2`` metadata record, the summary and ``metadata.yaml``; return
        the metadata mapping. Closing twice is a no-op returning the same mapping."""
        meta = self.metadata()
        if self.closed:
            return meta
        self._mcap.add_metadata(bag_metadata.MCAP_RECORD, {
            bag_metadata.MCAP_KEY: bag_metadata.dump(meta), "ROS_DISTRO": meta["ros_distro"]})
        self._mcap.finish()
        self._stream.close()
        bag_metadata.write_metadata_yaml(self.directory, meta)
        self._lock.release()
        self.closed = True
        return meta

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _McapFile:
    """An MCAP file as mcap's ``Writer(stream, chunk_size, CompressionType.ZSTD)`` writes it
    with its defaults (every index, repeated schemas and channels, statistics, summary
    offsets and CRC, no data section CRC), messages laid out straight into the chunk."""

    def __init__(self, stream: BinaryIO, chunk_size: int):
        self._stream, self._chunk_size = stream, chunk_size
        self._records = RecordBuilder()      # records outside the chunks
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk = bytearray()            # records of the chunk in progress
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._index: dict[int, list[int]] = {}   # channel -> log time, offset, ... in chunk
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self.channel_counts: dict[int, int] = {}   # in the order of their first message
        self._finished_messages = 0
        self._finished_span: list[tuple[int, int]] = []   # (first, last) log time, if any
        self._chunk_count = 0

    @property
    def message_count(self) -> int:
        return self._finished_messages + self._chunk_messages

    @property
    def start_time(self) -> int:
        """The earliest log time (0 before the first message)."""
        return min((first for first, _ in self._spans()), default=0)

    @property
    def end_time(self) -> int:
        """The latest log time (0 before the first message)."""
        return max((last for _, last in self._spans()), default=0)

    def _spans(self) -> list[tuple[int, int]]:
        """(first, last) log times of the finished chunks together and of the chunk in
        progress, for those that hold messages."""
        current = [(self._chunk_start, self._chunk_end)] if self._chunk_messages else []
        return self._finished_span + current

    def start(self, profile: str, library: str) -> None:
        self._stream.write(MCAP0_MAGIC)
        Header(profile, library).write(self._records)
        self._flush_records()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int:
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=metadata)
        self._channels.append(channel)
        self._add_to_chunk(channel)
        return channel.id

    def _add_to_chunk(self, record) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._chunk += builder.end()
        if len(self._chunk) > self._chunk_size:
            self._finish_chunk()

    def add_messages(self, messages: Iterable[tuple[int, bytes, int, int, int]]) -> None:
        """Append ``(channel id, data, log time, publish time, sequence)`` messages."""
        chunk, index, counts = self._chunk, self._index, self.channel_counts
        pack, opcode, size = _MESSAGE_HEADER.pack, Opcode.MESSAGE, self._chunk_size
        for channel_id, data, log_time, publish_time, sequence in messages:
            if self._chunk_messages == 0:
                self._chunk_start = self._chunk_end = log_time
            elif log_time < self._chunk_start:
                self._chunk_start = log_time
            elif log_time > self._chunk_end:
                self._chunk_end = log_time
            self._chunk_messages += 1
            counts[channel_id] = counts.get(channel_id, 0) + 1
            index.setdefault(channel_id, []).extend((log_time, len(chunk)))
            chunk += pack(opcode, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time,
                          publish_time)
            chunk += data
            if len(chunk) > size:
                self._finish_chunk()

    def add_batch(self, tables: Sequence[MessageRows]) -> None:
        """Append the messages of ``tables`` in the order of their places, which must
        number them 0, 1, ... without gap or repeat; the chunks end where
        :meth:`add_messages` ends them."""
        places = np.concatenate([table.places for table in tables] or [np.zeros(0, int)])
        count = len(places)
        if count and (places.min() < 0 or (np.bincount(places, minlength=count) != 1).any()):
            raise ValueError(f"the places of a batch of {count} messages must be 0 to "
                             f"{count - 1}, each once")
        records = np.empty(count, dtype=object)
        sizes, channels, log_times = (np.empty(count, np.int64) for _ in range(3))
        for table in tables:
            records[table.places] = _records(table)
            sizes[table.places] = _MESSAGE_HEADER.size + table.rows.shape[1]
            channels[table.places] = table.channel_id
            log_times[table.places] = table.log_times
        start = 0
        while start < count:
            # up to the message after which the chunk exceeds its size, as add_messages
            ends = len(self._chunk) + np.cumsum(sizes[start:])
            stop = start + min(int(np.searchsorted(ends, self._chunk_size, "right")) + 1,
                               count - start)
            self._add_records(records[start:stop], channels[start:stop],
                              log_times[start:stop], ends[:stop - start] - sizes[start:stop])
            if len(self._chunk) > self._chunk_size:
                self._finish_chunk()
            start = stop

    def _add_records(self, records: np.ndarray, channels: np.ndarray,
                     log_times: np.ndarray, offsets: np.ndarray) -> None:
        """Message records at their ``offsets`` in the chunk in progress, which they end."""
        first, last = int(log_times.min()), int(log_times.max())
        if self._chunk_messages == 0:
            self._chunk_start, self._chunk_end = first, last
        else:
            self._chunk_start = min(self._chunk_start, first)
            self._chunk_end = max(self._chunk_end, last)
        self._chunk_messages += len(records)
        ids, first_of = np.unique(channels, return_index=True)
        for channel_id in ids[np.argsort(first_of)].tolist():   # in order of appearance
            mine = channels == channel_id
            self.channel_counts[channel_id] = self.channel_counts.get(channel_id, 0) \
                + int(np.count_nonzero(mine))
            self._index.setdefault(channel_id, []).extend(
                np.column_stack((log_times[mine], offsets[mine])).ravel().tolist())
        self._chunk += b"".join(records)

    def _finish_chunk(self) -> None:
        """Write the chunk in progress (if it holds a message) and its message indexes."""
        if self._chunk_messages == 0:
            return
        self._finished_span = [(self.start_time, self.end_time)]
        self._finished_messages = self.message_count
        self._chunk_count += 1
        data = bytes(self._chunk)
        compressed = zstandard.compress(data)
        chunk = Chunk(compression="zstd", data=compressed,
                      message_start_time=self._chunk_start, message_end_time=self._chunk_end,
                      uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data))
        self._flush_records()
        chunk_start = self._stream.tell()
        chunk.write(self._records)
        chunk_length = self._records.count
        self._flush_records()
        index_start = self._stream.tell()
        offsets = {}
        for channel_id, entries in self._index.items():
            offsets[channel_id] = index_start + self._records.count
            self._records.write(struct.pack(f"<BQHI{len(entries)}Q", Opcode.MESSAGE_INDEX,
                                            6 + 8 * len(entries), channel_id, 8 * len(entries),
                                            *entries))
        index_length = self._records.count
        self._flush_records()
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=chunk_start, chunk_length=chunk_length,
            message_index_offsets=offsets, message_index_length=index_length,
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(data)))
        self._chunk.clear()
        self._index.clear()
        self._chunk_messages = 0

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._flush_records()
        offset = self._stream.tell()
        Metadata(name=name, metadata=data).write(self._records)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._records.count,
                                                    name=name))
        self._flush_records()

    def flush(self) -> None:
        """End the chunk in progress and flush the stream."""
        self._finish_chunk()
        self._flush_records()
        self._stream.flush()

    def finish(self) -> None:
        """The chunk in progress, the data end, the summary and the footer."""
        self._finish_chunk()
        DataEnd(0).write(self._records)
        self._flush_records()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets = []
        statistics = Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=self.channel_counts, chunk_count=self._chunk_count,
            message_count=self.message_count, metadata_count=len(self._metadata_indexes),
            message_start_time=self.start_time, message_end_time=self.end_time,
            schema_count=len(self._schemas))
        for opcode, records in ((Opcode.SCHEMA, self._schemas),
                                (Opcode.CHANNEL, self._channels),
                                (Opcode.STATISTICS, [statistics]),
                                (Opcode.CHUNK_INDEX, self._chunk_indexes),
                                (Opcode.ATTACHMENT_INDEX, []),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offset_start), zlib.crc32(data))
        self._stream.write(data)
        Footer(summary_start=summary_start, summary_offset_start=offset_start,
               summary_crc=crc).write(self._records)
        self._flush_records()
        self._stream.write(MCAP0_MAGIC)

    def _flush_records(self) -> None:
        self._stream.write(self._records.end())


def _records(table: MessageRows) -> list[bytes]:
    """The Message records of ``table``, one bytes object each."""
    header = np.empty(len(table.rows), _MESSAGE_HEADER_ROW)
    header["opcode"] = Opcode.MESSAGE
    header["length"] = _MESSAGE_FIELDS + table.rows.shape[1]
    header["channel_id"] = table.channel_id
    header["sequence"] = table.sequences
    header["log_time"] = table.log_times
    header["publish_time"] = table.publish_times
    records = np.concatenate((header.view(np.uint8).reshape(len(header), -1), table.rows),
                             axis=1)
    data, size = records.tobytes(), records.shape[1]
    return [data[k:k + size] for k in range(0, len(data), size)]
