"""The yardstick of ``bench analyze``: mcap's reader behind the thinnest layer that yields
the messages :class:`mt_robot.bag.reader.BagReader` yields. Not a reader for the product.

Issue 14 asked to replace the hand-made reader with a thin layer over mcap's reader unless
a benchmark in the same run shows that it costs more than 10 % of the analysis time. This
is that layer, so ``bench analyze`` can time the analysis with both readers and check that
they give the same messages. ``bag info``, ``bag recover`` and ``analyze`` use
:mod:`mt_robot.bag.reader`. The layer has only what
:func:`~mt_robot.analysis.run.load_run` uses (``messages``, ``topics``, ``complete``,
``damage``) plus ``chunks`` for the comparison. It takes the bag's folder and file, the
message and damage records and the topic description from the hand-made module, so only
the parsing differs.

mcap's :class:`~mcap.stream_reader.StreamReader` parses the records. With ``emit_chunks``
it hands over each chunk whole, so a bad chunk can be placed at its offset, and
:func:`~mcap.stream_reader.breakup_chunk` decompresses the chunk and checks its CRC. A file
whose writer was killed ends in a partial record. mcap would return that record's first
bytes as if they were all of it, so the file is read through :class:`_WholeReads`, where a
short read raises. Reading then stops before the cut record, as the hand-made reader does.
"""
from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable, Iterator

import zstandard
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import FOOTER_SIZE
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC

from mt_robot.bag.reader import BagError, Damage, Message, channel_topic, resolve_bag
from mt_robot.bag.topic import Topic

#: What decompressing and splitting a chunk raises when it is damaged (lz4: RuntimeError).
CHUNK_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError, RuntimeError)


class _FileEnds(Exception):
    """The file ended before a read got all the bytes it asked for."""


class _WholeReads:
    """A binary file whose ``read(n)`` gives n bytes or raises :class:`_FileEnds`."""

    def __init__(self, stream):
        self._stream = stream

    def read(self, size: int) -> bytes:
        data = self._stream.read(size)
        if len(data) < size:
            raise _FileEnds()
        return data


class McapLayerReader:
    """One bag read with mcap's :class:`~mcap.stream_reader.StreamReader`. It is used as a
    context manager, like :class:`~mt_robot.bag.reader.BagReader`."""

    def __init__(self, path: str | Path):
        self.directory, self.mcap_path, self.metadata = resolve_bag(path)
        self.size = self.mcap_path.stat().st_size
        self._file = open(self.mcap_path, "rb")
        try:
            header = next(StreamReader(_WholeReads(self._file)).records)
        except (_FileEnds, McapError, ValueError):
            header = None
        if not isinstance(header, Header) or header.profile != "ros2":
            self._file.close()
            raise BagError(f"{self.mcap_path} does not start with the header of a ros2 "
                           "profile MCAP file")
        self._data_start = self._file.tell()
        self.complete = self._ends_with_footer()
        self.topics: dict[int, Topic] = {}
        self.chunks = 0
        self.damage: Damage | None = None

    def _ends_with_footer(self) -> bool:
        tail = FOOTER_SIZE + MAGIC_SIZE
        if self.size < self._data_start + tail:
            return False
        self._file.seek(self.size - tail)
        end = self._file.read(tail)
        return end[0] == Opcode.FOOTER and end[-MAGIC_SIZE:] == MCAP0_MAGIC

    def messages(self, progress: Callable[[int], None] | None = None) -> Iterator[Message]:
        """Every message in file order. ``progress`` gets the file bytes consumed after each
        top-level record, as the hand-made reader reports them."""
        schemas: dict[int, Schema] = {}
        self.topics, self.chunks, self.damage = {}, 0, None
        reported = self._data_start
        for offset, record in self._data_section():
            if isinstance(record, Chunk):
                try:
                    records = breakup_chunk(record, validate_crc=True)
                except CHUNK_ERRORS as err:
                    self.damage = Damage(offset, self.size - offset,
                                         f"a chunk does not read: {err}")
                    break
                self.chunks += 1
            else:
                records = (record,)
            for inner in records:
                if isinstance(inner, McapMessage):
                    yield Message(self.topics[inner.channel_id], inner.log_time,
                                  inner.publish_time, inner.sequence, inner.data)
                elif isinstance(inner, Schema):
                    schemas[inner.id] = inner
                elif isinstance(inner, Channel):
                    self.topics[inner.id] = _topic(inner, schemas.get(inner.schema_id))
            if progress is not None:
                position = self._file.tell()
                progress(position - reported)
                reported = position
        if progress is not None and self.size > reported:
            progress(self.size - reported)

    def _data_section(self) -> Iterator[tuple[int, object]]:
        """(file offset, record) of each top-level record up to the data end, with chunks
        left closed. At a cut or unreadable record :attr:`damage` is set and the iteration
        ends."""
        self._file.seek(self._data_start)
        records = StreamReader(_WholeReads(self._file), skip_magic=True,
                               emit_chunks=True).records
        offset = self._data_start
        while True:
            try:
                record = next(records)
            except (_FileEnds, McapError, ValueError) as err:
                reason = "the file ends inside it" if isinstance(err, _FileEnds) else err
                self.damage = Damage(offset, self.size - offset,
                                     f"a record does not read: {reason}")
                return
            if isinstance(record, (DataEnd, Footer)):
                return
            yield offset, record
            offset = self._file.tell()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> "McapLayerReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _topic(channel: Channel, schema: Schema | None) -> Topic:
    """The hand-made reader's :class:`~mt_robot.bag.topic.Topic` for a channel."""
    if schema is None:
        return channel_topic(channel.topic, channel.message_encoding, channel.metadata,
                             "", "", "")
    return channel_topic(channel.topic, channel.message_encoding, channel.metadata,
                         schema.name, schema.encoding,
                         schema.data.decode("utf-8", errors="replace"))
