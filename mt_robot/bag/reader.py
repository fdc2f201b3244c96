"""Read rosbag2 MCAP bags, complete or cut short, without rclpy.

:class:`BagReader` opens a bag folder (its ``metadata.yaml`` names the MCAP file; without
one, the folder's only ``.mcap`` file) or an ``.mcap`` file, checks that it is a ``ros2``
profile MCAP file, and reads its data section record by record: schemas, channels and
messages outside chunks and inside zstd/lz4/uncompressed chunks. A file whose writer was
killed has no summary and ends in a partial record; reading stops before the first record
that is incomplete or whose chunk fails its CRC or decompression, so every complete chunk
is read and :attr:`BagReader.damage` says what was left. :meth:`BagReader.count_messages`
takes a complete file's counts from its summary (channels, schemas, statistics) without
decompressing anything. A message rosbag2 compressed by itself (``compression_mode:
message``, zstd) is decompressed as it is read. A bag split into several files is read one
file at a time (:func:`bag_file_paths` lists them in order; the analysis reads them all).
This is the one reader behind ``bag info``, ``bag recover`` and the analysis.

Why not mcap's own reader: a thin layer over ``mcap.stream_reader.StreamReader`` (which
raises at the damage after yielding every good record) was measured against this reader in
one run on the same bags (``bench analyze``'s synthetic run, N = 6, 40 cycles, 25 208
messages, 0.63 MiB, and a copy cut at 60 % of its size; medians of 7): it reads the bag 2.4
times slower (103 against 42 ms; 2.7 times on the cut copy, 4 times for one topic) and
makes the analysis (``load_run`` + ``analyze``, as ``analyze`` and the experiment report run
it) 24 % slower on the complete bag (513 against 415 ms) and 17 % on the cut one (291
against 250 ms), over the 10 % the project allows for it. mcap's stream reader alone, with
no layer, already took 84 ms. Most of it is mcap parsing every record field by field in
Python, message indexes included. ``matter-transport bench analyze`` repeats the analysis
comparison in every run (median of per-run CPU-time ratios, after a warm-up): 1.16 and
1.17 with ``--runs 15`` on the idle VM. docs/bags.md, "Benchmarks".

Formats: MCAP specification (records, little-endian, strings and maps length-prefixed with
uint32, byte arrays with uint32 or uint64 as the record defines).
"""
from __future__ import annotations

import mmap
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Collection, Iterator, NamedTuple

import lz4.frame
import yaml
import zstandard

from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag.qos import load_profiles
from mt_robot.bag.topic import Topic
from mt_robot.contract.paramfile import NotText, yaml_error_text

MAGIC = b"\x89MCAP0\r\n"
FOOTER_LENGTH = 1 + 8 + 8 + 8 + 4  # opcode, length, summary start, summary offset start, crc
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, \
    0x05, 0x06
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0F

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
_CHANNEL = struct.Struct("<HH")
# message count, schema, channel, attachment, metadata and chunk counts, first and last time
_STATISTICS = struct.Struct("<QHIIIIQQ")
_CHANNEL_COUNT = struct.Struct("<HQ")


#: What parsing a record of corrupt bytes raises: a length past the buffer, a size no
#: buffer can have, a value the format does not allow.
CORRUPT = (struct.error, OverflowError, ValueError, IndexError, zstandard.ZstdError)


class BagError(Exception):
    """A path is not a readable rosbag2 MCAP bag; the message says what is wrong."""


class Message(NamedTuple):
    """One recorded message: its topic, log (receive) and publish times in ns, the
    publisher's sequence number and the CDR bytes."""

    topic: Topic
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class MessageCounts:
    """Messages per topic and the first and last log time (0, 0 when there are none);
    ``from_summary``: taken from the file's summary, no chunk read or CRC-checked."""

    counts: dict[Topic, int]
    start_ns: int
    end_ns: int
    from_summary: bool = False

    @property
    def total(self) -> int:
        return sum(self.counts.values())


@dataclass
class Damage:
    """Where reading stopped in a file without a valid end, and why."""

    offset: int        # file offset of the first byte not read
    lost_bytes: int    # bytes from there to the end of the file
    reason: str


def resolve_bag(path: str | Path) -> tuple[Path, Path, dict | None]:
    """(bag folder, MCAP file, metadata mapping or None) for a folder or an ``.mcap`` path."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        meta = _read_metadata(path.parent)
        # metadata.yaml beside a file describes it only if it lists it (not a stray file)
        if meta is not None and path.name not in (meta.get("relative_file_paths") or []):
            meta = None
        return path.parent, path, meta
    meta = _read_metadata(path)
    if meta is not None:
        _check_storage(path, meta)
        files = meta.get("relative_file_paths") or []
        if not files:
            raise BagError(f"{path}: its metadata.yaml lists no bag file")
        if len(files) > 1:
            raise BagError(f"{path} is a bag split into {len(files)} files "
                           f"({', '.join(files)}); name one of them")
        return path, path / files[0], meta
    candidates = sorted(path.glob("*.mcap"))
    if not candidates:
        compressed = sorted(path.glob("*.mcap.zstd"))
        if compressed:
            raise BagError(f"{path} has no metadata.yaml and no .mcap file but "
                           f"{compressed[0].name}: {_DECOMPRESS_FIRST}")
        raise BagError(f"{path} is not a bag: it has neither metadata.yaml nor an .mcap file")
    if len(candidates) > 1:
        raise BagError(f"{path} has {len(candidates)} .mcap files and no metadata.yaml; "
                       "name the file to read")
    return path, candidates[0], None


#: What to do with a bag rosbag2 compressed file by file (``--compression-mode file``).
_DECOMPRESS_FIRST = ("a bag compressed as whole files (rosbag2 compression_mode file) is not "
                     "read; decompress it first (ros2 bag convert, or zstd -d on each file "
                     "and its name in metadata.yaml)")


def message_decompressor(directory: Path, meta: dict | None) -> Callable[[bytes], bytes] | None:
    """What turns a message's stored bytes into its CDR bytes in the bag that ``meta``
    (``directory``'s metadata.yaml) describes: None for a bag without rosbag2's own
    compression, zstd decompression for ``compression_mode: message`` with zstd (each
    message a zstd frame). :class:`BagError` for file compression or another format."""
    mode = str((meta or {}).get("compression_mode") or "").lower()
    if mode in ("", "none"):
        return None
    where = directory / bag_metadata.FILE_NAME
    if mode == "file":
        raise BagError(f"{where}: {_DECOMPRESS_FIRST}")
    form = str(meta.get("compression_format") or "")
    if mode != "message" or form.lower() != "zstd":
        raise BagError(f"{where}: compression_mode {meta.get('compression_mode')!r} with "
                       f"compression_format {form!r} is not allowed; expected message "
                       "compression with zstd, or none")
    return zstandard.ZstdDecompressor().decompress


def split_files(path: str | Path) -> list[Path] | None:
    """The files of the bag folder ``path`` in recording order when its metadata.yaml lists
    more than one (rosbag2 splits a bag with ``--max-bag-size`` or ``--max-bag-duration``,
    each file a complete MCAP file of its own); None for any other path."""
    path = Path(path)
    if not path.is_dir():
        return None
    meta = _read_metadata(path)
    files = (meta or {}).get("relative_file_paths") or []
    if len(files) < 2:
        return None
    _check_storage(path, meta)
    return [path / name for name in files]


def _check_storage(path: Path, meta: dict) -> None:
    """:class:`BagError` unless the bag folder ``path``'s metadata says MCAP storage."""
    storage = meta.get("storage_identifier")
    if storage != bag_metadata.STORAGE_ID:
        raise BagError(f"{path} is a rosbag2 bag with storage {storage!r}; only MCAP "
                       "bags are supported")


def bag_file_paths(path: str | Path) -> list[Path]:
    """Every MCAP file of the bag at ``path``, in recording order: a split bag's files
    (:func:`split_files`), else the one :func:`resolve_bag` finds."""
    return split_files(path) or [resolve_bag(path)[1]]


def split_part(path: str | Path) -> tuple[int, list[str]] | None:
    """(index, every file name) when ``path`` is one file of a bag its folder's
    metadata.yaml describes as split into several; None otherwise."""
    path = Path(path)
    if not path.is_file():
        return None
    files = (_read_metadata(path.parent) or {}).get("relative_file_paths") or []
    if len(files) < 2 or path.name not in files:
        return None
    return files.index(path.name), list(files)


def _read_metadata(directory: Path) -> dict | None:
    """The mapping in ``directory``'s metadata.yaml (None without one), checked."""
    path = directory / bag_metadata.FILE_NAME
    try:
        meta = bag_metadata.read_metadata_yaml(directory)
    except NotText as err:   # a ValueError whose text names no file
        raise BagError(f"{path} is {err}") from None
    except (ValueError, OSError) as err:
        raise BagError(str(err)) from None
    except yaml.YAMLError as err:   # its text spans lines: where, the line, a caret
        raise BagError(f"{path} is not valid YAML: {yaml_error_text(err)}") from None
    if meta is not None:
        _check_metadata(path, meta)
    return meta


def _check_metadata(path: Path, meta: dict) -> None:
    """Raise :class:`BagError` naming the field and its value when a field the bag
    commands read (``relative_file_paths``, ``ros_distro``) has a type rosbag2 never
    writes; absent or null fields are left to the code that reads them."""
    files = meta.get("relative_file_paths")
    if files is not None and not (isinstance(files, list)
                                  and all(isinstance(name, str) and name for name in files)):
        raise BagError(f"{path}: relative_file_paths = {files!r} is not allowed; expected a "
                       "list of file names")
    distro = meta.get("ros_distro")
    if distro is not None and not isinstance(distro, str):
        raise BagError(f"{path}: ros_distro = {distro!r} is not allowed; expected a name "
                       "such as 'jazzy'")


class BagReader:
    """One rosbag2 MCAP bag opened for reading; use as a context manager or :meth:`close`.

    Raises :class:`BagError` when the path is not an MCAP file of the ``ros2`` profile.
    After :meth:`messages` has run to the end, :attr:`topics` holds every channel seen,
    :attr:`chunks` the number of complete chunks and :attr:`damage` is None for an intact
    data section.
    """

    def __init__(self, path: str | Path):
        self.directory, self.mcap_path, self.metadata = resolve_bag(path)
        self._decompress = message_decompressor(self.directory, self.metadata)
        if not self.mcap_path.is_file():
            raise BagError(f"{self.mcap_path}: the bag file named by metadata.yaml is missing")
        self._file = open(self.mcap_path, "rb")
        self.size = self.mcap_path.stat().st_size
        self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ) \
            if self.size else b""
        try:
            self._data_start = self._read_header()
        except BagError:
            self.close()   # a rejected file is not held open by the error
            raise
        self.complete = self._has_footer()
        self.topics: dict[int, Topic] = {}
        self._schemas: dict[int, tuple[str, str, str]] = {}
        self.mcap_metadata: dict[str, dict[str, str]] = {}
        self.chunks = 0
        self.damage: Damage | None = None

    def _read_header(self) -> int:
        buf = self._map
        if self.size == 0:
            raise BagError(f"{self.mcap_path} is empty")
        if self.size < len(MAGIC) or buf[:len(MAGIC)] != MAGIC:
            raise BagError(f"{self.mcap_path} is not an MCAP file (no MCAP magic at its start)")
        start = len(MAGIC)
        if self.size < start + 9 or buf[start] != OP_HEADER:
            raise BagError(f"{self.mcap_path} is truncated before its MCAP header")
        length = _U64.unpack_from(buf, start + 1)[0]
        if start + 9 + length > self.size:
            raise BagError(f"{self.mcap_path} is truncated inside its MCAP header")
        try:
            self.profile, pos = _string(buf, start + 9)
            self.library, _ = _string(buf, pos)
        except CORRUPT:
            raise BagError(f"{self.mcap_path} has a corrupt MCAP header") from None
        if self.profile != "ros2":
            raise BagError(f"{self.mcap_path} is an MCAP file of profile {self.profile!r}, not "
                           "'ros2': not a rosbag2 bag")
        return start + 9 + length

    def _has_footer(self) -> bool:
        end = self.size - len(MAGIC)
        return (self.size >= self._data_start + FOOTER_LENGTH + len(MAGIC)
                and self._map[end:] == MAGIC and self._map[end - FOOTER_LENGTH] == OP_FOOTER)

    def messages(self, topics: Collection[str] | None = None,
                 progress: Callable[[int], None] | None = None) -> Iterator[Message]:
        """Messages in file order (optionally only those of the named topics).

        ``progress`` is called with the number of file bytes consumed since its last call,
        after every top-level record (a chunk holds many messages).
        """
        wanted = None if topics is None else set(topics)
        keep: set[int] = set()
        buf, size, pos = self._map, self.size, self._data_start
        self.topics, self._schemas, self.chunks, self.damage = {}, {}, 0, None
        last_reported = pos
        while True:
            if pos + 9 > size:
                self._damaged(pos, "the file ends inside a record header" if pos < size else
                              "the file ends without data end, summary and footer: its "
                              "writer did not close it")
                break
            opcode, length = _RECORD.unpack_from(buf, pos)
            body, end = pos + 9, pos + 9 + length
            if end > size:
                self._damaged(pos, f"the file ends inside a record (opcode 0x{opcode:02x}) "
                                   f"that needs {end - size} more bytes")
                break
            try:
                if opcode == OP_MESSAGE:
                    message = self._message(buf, body, end, keep)
                    if message is not None:
                        yield message
                elif opcode == OP_CHUNK:
                    records = self._chunk_records(buf, body, end)
                    self.chunks += 1
                    yield from self._records(records, 0, len(records), wanted, keep)
                elif opcode in (OP_SCHEMA, OP_CHANNEL):
                    self._definition(opcode, buf, body, wanted, keep)
                elif opcode == OP_METADATA:
                    name, p = _string(buf, body)
                    self.mcap_metadata[name] = _string_map(buf, p)
                elif opcode in (OP_DATA_END, OP_FOOTER):
                    break
            except _ChunkError as err:
                self._damaged(pos, str(err))
                break
            except CORRUPT as err:   # reading stops before it, as before a cut record
                self._damaged(pos, f"a corrupt record (opcode 0x{opcode:02x}): "
                                   f"{type(err).__name__}: {err}")
                break
            pos = end
            if progress is not None:
                progress(pos - last_reported)
                last_reported = pos
        if progress is not None and size > last_reported:
            progress(size - last_reported)

    def count_messages(self, verify: bool = False) -> MessageCounts:
        """Messages per topic, in channel order (topics without messages too): from the
        summary of a complete file that has statistics, else (or with ``verify``) by reading
        every message, which checks every chunk and sets :attr:`damage`."""
        summary = self._summary_counts() if self.complete and not verify else None
        if summary is not None:
            return summary
        counts: dict[Topic, int] = {}
        start = end = None
        for message in self.messages():
            counts[message.topic] = counts.get(message.topic, 0) + 1
            start = message.log_time if start is None else min(start, message.log_time)
            end = message.log_time if end is None else max(end, message.log_time)
        ordered = {topic: counts.get(topic, 0) for topic in self.topics.values()}
        return MessageCounts(ordered, start or 0, end or 0)

    def _summary_counts(self) -> MessageCounts | None:
        """Counts from the summary section's channels and statistics, which also set
        :attr:`topics`, :attr:`chunks` and :attr:`mcap_metadata` (through the metadata
        indexes); None without a summary or statistics."""
        buf, footer = self._map, self.size - len(MAGIC) - FOOTER_LENGTH
        pos = _U64.unpack_from(buf, footer + 9)[0]  # summary start; 0: no summary
        if not self._data_start <= pos < footer:
            return None
        self.topics, self._schemas, keep = {}, {}, set()
        statistics = None
        while pos + 9 <= footer:
            opcode, length = _RECORD.unpack_from(buf, pos)
            body, pos = pos + 9, pos + 9 + length
            if pos > footer:
                return None  # a record runs into the footer: not a summary to trust
            try:
                if opcode in (OP_SCHEMA, OP_CHANNEL):
                    self._definition(opcode, buf, body, None, keep)
                elif opcode == OP_STATISTICS:
                    statistics = _statistics(buf, body, pos)
                elif opcode == OP_METADATA_INDEX:   # the record it points to, in the data
                    offset = _U64.unpack_from(buf, body)[0]
                    if buf[offset] == OP_METADATA:
                        name, p = _string(buf, offset + 9)
                        self.mcap_metadata[name] = _string_map(buf, p)
            except CORRUPT:
                return None  # nor is a corrupt one: the messages are read instead
        if statistics is None or not statistics[0].keys() <= self.topics.keys():
            return None  # no statistics, or counts of channels the summary does not repeat
        per_channel, start, end, self.chunks = statistics
        counts = {topic: per_channel.get(channel_id, 0)
                  for channel_id, topic in self.topics.items()}
        return MessageCounts(counts, start, end, from_summary=True)

    def _damaged(self, offset: int, reason: str) -> None:
        self.damage = Damage(offset, self.size - offset, reason)

    def _records(self, buf, pos: int, end: int, wanted, keep) -> Iterator[Message]:
        while pos + 9 <= end:
            opcode, length = _RECORD.unpack_from(buf, pos)
            body, next_pos = pos + 9, pos + 9 + length
            if opcode == OP_MESSAGE:
                message = self._message(buf, body, next_pos, keep)
                if message is not None:
                    yield message
            elif opcode in (OP_SCHEMA, OP_CHANNEL):
                self._definition(opcode, buf, body, wanted, keep)
            pos = next_pos

    def _message(self, buf, body: int, end: int, keep: set[int]) -> Message | None:
        channel_id, sequence, log_time, publish_time = _MESSAGE.unpack_from(buf, body)
        if channel_id not in keep:
            return None
        data = bytes(buf[body + _MESSAGE.size:end])
        if self._decompress is not None:
            data = self._decompress(data)
        return Message(self.topics[channel_id], log_time, publish_time, sequence, data)

    def _definition(self, opcode: int, buf, body: int, wanted, keep: set[int]) -> None:
        if opcode == OP_SCHEMA:
            schema_id = _U16.unpack_from(buf, body)[0]
            name, p = _string(buf, body + 2)
            encoding, p = _string(buf, p)
            length = _U32.unpack_from(buf, p)[0]
            data = bytes(buf[p + 4:p + 4 + length]).decode("utf-8", errors="replace")
            self._schemas[schema_id] = (name, encoding, data)
            return
        channel_id, schema_id = _CHANNEL.unpack_from(buf, body)
        topic_name, p = _string(buf, body + 4)
        encoding, p = _string(buf, p)
        meta = _string_map(buf, p)
        self.topics[channel_id] = channel_topic(topic_name, encoding, meta,
                                                *self._schemas.get(schema_id, ("", "", "")))
        if wanted is None or topic_name in wanted:
            keep.add(channel_id)

    def _chunk_records(self, buf, body: int, end: int) -> bytes:
        _start, _end, size, crc = _CHUNK.unpack_from(buf, body)
        compression, p = _string(buf, body + _CHUNK.size)
        length = _U64.unpack_from(buf, p)[0]
        data = buf[p + 8:p + 8 + length]
        if p + 8 + length > end:
            raise _ChunkError("a chunk's records run past the chunk's end")
        try:
            if compression == "zstd":
                records = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
            elif compression == "lz4":
                records = lz4.frame.decompress(data)
            elif compression == "":
                records = data
            else:
                raise _ChunkError(f"a chunk uses unknown compression {compression!r}")
        except (zstandard.ZstdError, RuntimeError, OverflowError, MemoryError) as err:
            raise _ChunkError(f"a {compression} chunk does not decompress: {err}") from None
        if len(records) != size:
            raise _ChunkError(f"a chunk decompresses to {len(records)} bytes instead of {size}")
        if crc and zlib.crc32(records) != crc:
            raise _ChunkError("a chunk fails its CRC check")
        return records

    def close(self) -> None:
        if isinstance(self._map, mmap.mmap):
            self._map.close()
        self._file.close()

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _ChunkError(ValueError):
    """A chunk that cannot be read; the message says why."""


def channel_topic(name: str, message_encoding: str, metadata: dict[str, str],
                  type_name: str, schema_encoding: str, definition: str) -> Topic:
    """The :class:`Topic` of an MCAP channel and its schema (empty strings: no schema)."""
    try:
        profiles = tuple(load_profiles(metadata.get("offered_qos_profiles", "")))
    except (yaml.YAMLError, ValueError, KeyError, TypeError):
        profiles = ()  # not rosbag2's version-9 format; the messages are still readable
    return Topic(name, type_name, definition, profiles, metadata.get("topic_type_hash", ""),
                 message_encoding, schema_encoding)


def _statistics(buf, body: int, end: int) -> tuple[dict[int, int], int, int, int] | None:
    """(messages per channel id, first and last log time, chunk count) of the Statistics
    record in ``buf[body:end]`` (the times 0, 0 for a file without messages); None if the
    record is too short for its fields."""
    counts_at = body + _STATISTICS.size + 4
    if counts_at > end:
        return None
    messages, _, _, _, _, chunks, start, end_ns = _STATISTICS.unpack_from(buf, body)
    stop = min(counts_at + _U32.unpack_from(buf, counts_at - 4)[0], end)
    per_channel = dict(_CHANNEL_COUNT.unpack_from(buf, pos)
                       for pos in range(counts_at, stop - _CHANNEL_COUNT.size + 1,
                                        _CHANNEL_COUNT.size))
    if not messages:
        start = end_ns = 0
    return per_channel, start, end_ns, chunks


def _string(buf, pos: int) -> tuple[str, int]:
    length = _U32.unpack_from(buf, pos)[0]
    start = pos + 4
    return bytes(buf[start:start + length]).decode("utf-8", errors="replace"), start + length


def _string_map(buf, pos: int) -> dict[str, str]:
    length = _U32.unpack_from(buf, pos)[0]
    p, end, result = pos + 4, pos + 4 + length, {}
    while p < end:
        key, p = _string(buf, p)
        value, p = _string(buf, p)
        result[key] = value
    return result
