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
"""
from __future__ import annotations

from pathlib import Path

from mcap.writer import CompressionType, Writer

from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag.lock import BagLock
from mt_robot.bag.qos import dump_profiles
from mt_robot.bag.topic import Topic

PROFILE = "ros2"
LIBRARY = "matter_transport mt_robot.bag"
CHUNK_SIZE = 1024 * 1024


def default_file_name(directory: Path) -> str:
    """rosbag2's name for the first file of a bag folder: ``<folder name>_0.mcap``."""
    return f"{Path(directory).name}_0.mcap"


class BagWriter:
    """Writes one bag folder; use as a context manager or call :meth:`close`.

    ``directory`` is created if needed; the MCAP file (``file_name``, default
    :func:`default_file_name`) must not exist yet. The folder's lock is taken (raises
    :class:`~mt_robot.bag.lock.BagBusy` if another process writes there), or ``lock`` is
    one the caller already holds; either is released at :meth:`close`.
    """

    def __init__(self, directory: str | Path, file_name: str | None = None,
                 chunk_size: int = CHUNK_SIZE, lock: BagLock | None = None):
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / (file_name or default_file_name(self.directory))
        self._lock = lock or BagLock(self.directory)
        try:
            self._stream = open(self.path, "xb")
        except OSError:
            self._lock.release()
            raise
        self._mcap = Writer(self._stream, chunk_size=chunk_size,
                            compression=CompressionType.ZSTD)
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._stream.flush()  # from now on the file is a (recoverable) MCAP file
        self._schema_ids: dict[str, int] = {}
        self.topics: dict[int, Topic] = {}
        self.counts: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.closed = False

    def add_topic(self, topic: Topic) -> int:
        """Register ``topic`` (its schema once per type) and return its channel id."""
        schema_id = self._schema_ids.get(topic.type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                name=topic.type, encoding=topic.schema_encoding,
                data=topic.definition.encode("utf-8"))
            self._schema_ids[topic.type] = schema_id
        channel_id = self._mcap.register_channel(
            topic=topic.name, message_encoding=topic.serialization_format,
            schema_id=schema_id,
            metadata={"offered_qos_profiles": dump_profiles(list(topic.qos_profiles)),
                      "topic_type_hash": topic.type_hash})
        self.topics[channel_id] = topic
        self.counts[channel_id] = 0
        return channel_id

    def write(self, channel_id: int, data: bytes, log_time: int,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message; times in nanoseconds (publish defaults to log)."""
        self._mcap.add_message(channel_id=channel_id, log_time=log_time, data=data,
                               publish_time=log_time if publish_time is None else publish_time,
                               sequence=sequence)
        self.counts[channel_id] += 1
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def flush(self) -> None:
        """End the chunk in progress and pass everything written so far to the OS."""
        self._mcap.flush()

    def metadata(self) -> dict:
        """The rosbag2 version-9 metadata mapping of what was written so far."""
        topics = [bag_metadata.TopicCount(topic, self.counts[cid])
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
