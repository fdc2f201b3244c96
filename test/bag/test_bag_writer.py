"""The rosbag2-compatible MCAP writer and the tolerant reader (no rclpy).

Bags written by :class:`BagWriter` are read back with two independent readers (mcap with
mcap_ros2's decoder, and rosbags) and with our own reader; decoded values are compared.
"""
from __future__ import annotations

import array
import dataclasses
import os
import types

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag import msgdefs
from mt_robot.bag.qos import INFINITE, QosProfile, dump_profiles, load_profiles
from mt_robot.bag.reader import BagError, BagReader
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import BagWriter, MessageRows

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
LATCHED = (QosProfile(durability="transient_local"),)


def plain(value):
    """A decoded message as nested dicts and lists, whichever library decoded it (rclpy
    messages, rosbags dataclasses, mcap_ros2 namespaces), for comparing values.

    rclpy gives a ``byte`` (octet) field as a one-byte ``bytes``, the decoders as an int;
    rosbags dataclasses also carry the constants (UPPER_CASE names, unlike fields)."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: getattr(value, name)[0] if kind == "octet" else plain(getattr(value, name))
                for name, kind in value.get_fields_and_field_types().items()}
    if dataclasses.is_dataclass(value):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not f.name.startswith("__") and not f.name.isupper()}
    if isinstance(value, types.SimpleNamespace):  # mcap_ros2 keeps its fields in __slots__
        return {name: plain(getattr(value, name)) for name in type(value).__slots__}
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple, np.ndarray, array.array)):
        return [plain(item) for item in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def header(sec: int, nanosec: int = 0, frame: str = ""):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec,
                                                                            nanosec=nanosec),
                                    frame_id=frame)


def joint_state(k: int):
    """A JointState; every third one has a longer frame_id."""
    return T["sensor_msgs/msg/JointState"](
        header=header(k, 5 * k, "base_link" if k % 3 == 0 else "base"),
        name=["leg_0_left", "leg_0_right"],
        position=np.array([1.0, k / 7]), velocity=np.array([]), effort=np.array([0.5, -k]))


def odometry(k: int):
    cov = np.arange(36, dtype=float) * k
    return T["nav_msgs/msg/Odometry"](
        header=header(k, 0, "odom"), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.1 * k, y=-0.2, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=cov),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=1.0, y=2.0, z=3.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=k)),
            covariance=cov[::-1].copy()))


class Batches:
    """Writes messages one by one (:meth:`BagWriter.write`) or, ``batched``, keeps them
    until :meth:`flush` and writes them as tables of rows (:meth:`BagWriter.write_batch`:
    a table per channel and message size, so rows of different tables interleave)."""

    def __init__(self, writer: BagWriter, batched: bool):
        self.writer, self.batched, self.pending = writer, batched, []

    def write(self, channel: int, data: bytes, log_time: int, publish_time: int | None = None,
              sequence: int = 0) -> None:
        if not self.batched:
            self.writer.write(channel, data, log_time, publish_time, sequence)
            return
        self.pending.append((channel, data, log_time,
                             log_time if publish_time is None else publish_time, sequence))

    def flush(self) -> None:
        groups = {}
        for place, (channel, data, *numbers) in enumerate(self.pending):
            groups.setdefault((channel, len(data)), []).append((data, *numbers, place))
        self.writer.write_batch([
            MessageRows(channel, np.array([list(row[0]) for row in rows], np.uint8),
                        *(np.array([row[k] for row in rows]) for k in range(1, 5)))
            for (channel, _), rows in groups.items()])
        self.pending = []


def write_sample_bag(directory, count: int = 20, flush_every: int | None = None,
                     chunk_size: int = 1024 * 1024, batched: bool = False):
    """A bag with JointState, Odometry and a latched String, the JointStates of two sizes;
    returns the published messages by topic (rosbags objects)."""
    published = {"/contacts/intended": [], "/odom": [], "/gait_parameters": []}
    with BagWriter(directory, chunk_size=chunk_size) as writer:
        out = Batches(writer, batched)
        js = writer.add_topic(installed_topic("/contacts/intended",
                                              "sensor_msgs/msg/JointState"))
        od = writer.add_topic(installed_topic("/odom", "nav_msgs/msg/Odometry"))
        gp = writer.add_topic(installed_topic("/gait_parameters", "std_msgs/msg/String",
                                              LATCHED))
        text = T["std_msgs/msg/String"](data='{"period": 2.0}')
        out.write(gp, bytes(STORE.serialize_cdr(text, "std_msgs/msg/String")), 1)
        published["/gait_parameters"].append(text)
        for k in range(count):
            for channel, topic, msg, type_name in (
                    (js, "/contacts/intended", joint_state(k), "sensor_msgs/msg/JointState"),
                    (od, "/odom", odometry(k), "nav_msgs/msg/Odometry")):
                out.write(channel, bytes(STORE.serialize_cdr(msg, type_name)),
                          10**9 + k * 10**7, 10**9 + k * 10**7 - 5, sequence=k)
                published[topic].append(msg)
            if flush_every and (k + 1) % flush_every == 0:
                out.flush()
                writer.flush()
        out.flush()
    return published


def test_definition_is_rosbag2s_concatenated_text():
    def text(name):
        return msgdefs.interface_file(name, ".msg").read_text()
    rule = "=" * 80 + "\n"
    expected = (text("sensor_msgs/msg/JointState")
                + "\n" + rule + "MSG: std_msgs/Header\n" + text("std_msgs/Header")
                + "\n" + rule + "MSG: builtin_interfaces/Time\n" + text("builtin_interfaces/Time"))
    assert msgdefs.message_definition("sensor_msgs/msg/JointState") == expected
    odom = msgdefs.message_definition("nav_msgs/msg/Odometry")
    names = [line[5:] for line in odom.splitlines() if line.startswith("MSG: ")]
    assert names == ["geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose",
                     "geometry_msgs/Point", "geometry_msgs/Quaternion",
                     "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
                     "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]


def test_type_hash_from_the_type_description():
    # The value rclpy reports for std_msgs/msg/String publishers (TopicEndpointInfo).
    assert msgdefs.type_hash("std_msgs/msg/String") == \
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    with pytest.raises(msgdefs.DefinitionNotFound, match="NoSuchType"):
        msgdefs.type_hash("std_msgs/msg/NoSuchType")


def test_qos_profiles_in_rosbag2_version_9_form():
    profile = QosProfile(history="keep_last", depth=1, durability="transient_local")
    text = dump_profiles([profile, QosProfile()])
    item = yaml.safe_load(text)[0]
    assert item["history"] == "keep_last" and item["durability"] == "transient_local"
    assert item["deadline"] == {"sec": 9223372036, "nsec": 854775807} == INFINITE.to_dict()
    assert list(item) == ["history", "depth", "reliability", "durability", "deadline",
                          "lifespan", "liveliness", "liveliness_lease_duration",
                          "avoid_ros_namespace_conventions"]
    assert load_profiles(text) == [profile, QosProfile()]
    assert dump_profiles([]) == "" and load_profiles("") == []


def test_bag_reads_back_with_mcap_ros2_and_rosbags(tmp_path):
    bag = tmp_path / "run"
    published = write_sample_bag(bag)
    mcap_file = bag / "run_0.mcap"
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {i.compression for i in summary.chunk_indexes} == {"zstd"}
        for channel in summary.channels.values():
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            schema = summary.schemas[channel.schema_id]
            assert channel.metadata["topic_type_hash"] == msgdefs.type_hash(schema.name)
        latched = next(c for c in summary.channels.values() if c.topic == "/gait_parameters")
        assert load_profiles(latched.metadata["offered_qos_profiles"]) == list(LATCHED)
        decoded = {topic: [] for topic in published}
        for _, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            decoded[channel.topic].append(plain(msg))
        record = next(reader.iter_metadata())
    assert decoded == {topic: [plain(m) for m in msgs] for topic, msgs in published.items()}

    assert record.name == "rosbag2"
    meta = bag_metadata.read_metadata_yaml(bag)
    assert yaml.safe_load(record.metadata["serialized_metadata"]) == meta
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == ["run_0.mcap"] and meta["message_count"] == 41
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    assert counts == {"/contacts/intended": 20, "/odom": 20, "/gait_parameters": 1}
    assert meta["starting_time"]["nanoseconds_since_epoch"] == 1
    assert meta["duration"]["nanoseconds"] == 10**9 + 19 * 10**7 - 1

    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        by_topic = {topic: [] for topic in published}
        for connection, _, raw in reader.messages():
            by_topic[connection.topic].append(plain(reader.deserialize(raw, connection.msgtype)))
    assert by_topic == decoded


def test_own_reader_gives_the_same_messages_and_topics(tmp_path):
    published = write_sample_bag(tmp_path / "run", count=5)
    with BagReader(tmp_path / "run") as reader:
        messages = list(reader.messages(topics=["/odom"]))
        assert reader.complete and reader.damage is None and reader.chunks == 1
        assert {t.name: t.type for t in reader.topics.values()} == {
            "/contacts/intended": "sensor_msgs/msg/JointState",
            "/odom": "nav_msgs/msg/Odometry", "/gait_parameters": "std_msgs/msg/String"}
    assert [plain(STORE.deserialize_cdr(m.data, m.topic.type)) for m in messages] == \
        [plain(m) for m in published["/odom"]]
    assert [(m.log_time, m.publish_time, m.sequence) for m in messages] == \
        [(10**9 + k * 10**7, 10**9 + k * 10**7 - 5, k) for k in range(5)]


def test_flushed_messages_are_readable_while_the_bag_is_open(tmp_path):
    with BagWriter(tmp_path / "open") as writer:
        with BagReader(writer.path) as reader:  # a new bag is a valid, empty MCAP file
            assert list(reader.messages()) == [] and reader.profile == "ros2"
        channel = writer.add_topic(installed_topic("/chatter", "std_msgs/msg/String"))
        for k in range(3):
            writer.write(channel, bytes(STORE.serialize_cdr(
                T["std_msgs/msg/String"](data=str(k)), "std_msgs/msg/String")), k)
        writer.flush()
        with BagReader(writer.path) as reader:
            assert len(list(reader.messages())) == 3
            assert not reader.complete
            assert "did not close it" in reader.damage.reason
        writer.write(channel, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00", 9)
    with BagReader(tmp_path / "open") as reader:
        assert len(list(reader.messages())) == 4 and reader.complete


def test_a_folder_that_holds_a_bag_is_refused_and_left_as_it_was(tmp_path):
    write_sample_bag(tmp_path / "bag", count=3)
    before = {p.name: p.read_bytes() for p in (tmp_path / "bag").iterdir()}
    with pytest.raises(FileExistsError, match="the folder holds a bag already"):
        BagWriter(tmp_path / "bag", file_name="second.mcap")
    assert {p.name: p.read_bytes() for p in (tmp_path / "bag").iterdir()} == before


def test_a_writer_that_cannot_start_leaves_no_folder(tmp_path):
    with pytest.raises(OSError):
        BagWriter(tmp_path / "bag", file_name="x" * 300 + ".mcap")   # too long a name
    assert not (tmp_path / "bag").exists()


def test_sync_puts_the_file_and_its_folder_entry_on_the_disk(tmp_path, monkeypatch):
    """What the recorder calls every flush_period: after it, a power cut loses nothing."""
    synced = []
    fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(
        f"/proc/self/fd/{fd}")), fsync(fd)))
    with BagWriter(tmp_path / "bag") as writer:
        channel = writer.add_topic(installed_topic("/a", "std_msgs/msg/String"))
        for k in range(2):
            writer.write(channel, b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00", k)
            writer.sync()
    assert synced == [str(writer.path), str(tmp_path / "bag"), str(writer.path)]
    with BagReader(tmp_path / "bag") as reader:
        assert len(list(reader.messages())) == 2


@pytest.mark.parametrize("cut", [0.2, 0.5, 0.8, 0.97])
def test_reader_keeps_every_complete_chunk_of_a_cut_file(tmp_path, cut):
    write_sample_bag(tmp_path / "run", count=60, flush_every=10)
    path = tmp_path / "run" / "run_0.mcap"
    data = path.read_bytes()
    with open(path, "rb") as stream:
        chunk_ends = [i.chunk_start_offset + i.chunk_length
                      for i in make_reader(stream).get_summary().chunk_indexes]
    assert len(chunk_ends) == 6
    size = int(len(data) * cut)
    (tmp_path / "cut.mcap").write_bytes(data[:size])
    with BagReader(tmp_path / "cut.mcap") as reader:
        messages = list(reader.messages())
        assert not reader.complete
    complete = sum(1 for end in chunk_ends if end <= size)
    assert reader.chunks == complete
    # The first chunk also holds the latched message; each holds 10 of both other topics.
    assert len(messages) == 20 * complete + (1 if complete else 0)
    assert [m.sequence for m in messages if m.topic.name == "/odom"] == \
        list(range(10 * complete))
    if reader.damage is None:  # cut after the data section: only the summary is lost
        assert complete == 6
    else:  # reading stops after the last complete record (message indexes follow chunks)
        assert (chunk_ends[complete - 1] if complete else 0) <= reader.damage.offset < size
        assert reader.damage.lost_bytes == size - reader.damage.offset


def test_reader_names_what_is_wrong(tmp_path):
    with pytest.raises(BagError, match="no such file"):
        BagReader(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="neither metadata.yaml nor an .mcap file"):
        BagReader(tmp_path / "empty")
    (tmp_path / "empty.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="empty.mcap is empty"):
        BagReader(tmp_path / "empty.mcap")
    text = tmp_path / "text.mcap"
    text.write_text("hello")
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(text)
    other = tmp_path / "other.mcap"
    with open(other, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="test")
        writer.finish()
    with pytest.raises(BagError, match="profile '', not 'ros2'"):
        BagReader(other)
    sqlite = tmp_path / "sqlite"
    sqlite.mkdir()
    (sqlite / "metadata.yaml").write_text(yaml.safe_dump(
        {"rosbag2_bagfile_information": {"storage_identifier": "sqlite3",
                                         "relative_file_paths": ["sqlite_0.db3"]}}))
    with pytest.raises(BagError, match="storage 'sqlite3'"):
        BagReader(sqlite)


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4,
                                         CompressionType.ZSTD])
def test_reader_reads_rosbag2_style_files_of_any_chunk_compression(tmp_path, compression):
    # rosbag2's MCAP plugin writes uncompressed chunks by default, zstd or lz4 on request.
    path = tmp_path / "other_0.mcap"
    qos = dump_profiles([QosProfile(history="keep_last", depth=10)])
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=compression)
        writer.start(profile="ros2", library="rosbag2")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg",
                                        msgdefs.message_definition("std_msgs/msg/String")
                                        .encode())
        channel = writer.register_channel("/chatter", "cdr", schema, {
            "offered_qos_profiles": qos, "topic_type_hash": "RIHS01_x"})
        for k in range(5):
            writer.add_message(channel, k, bytes(STORE.serialize_cdr(
                T["std_msgs/msg/String"](data=f"m{k}"), "std_msgs/msg/String")), k)
        writer.finish()
    with BagReader(path) as reader:
        texts = [STORE.deserialize_cdr(m.data, m.topic.type).data for m in reader.messages()]
        (topic,) = reader.topics.values()
    assert texts == [f"m{k}" for k in range(5)]
    assert topic.qos_profiles == (QosProfile(history="keep_last", depth=10),)
    assert (topic.type_hash, reader.library) == ("RIHS01_x", "rosbag2")


def test_reader_stops_before_a_corrupt_chunk(tmp_path):
    write_sample_bag(tmp_path / "run", count=30, flush_every=10)
    path = tmp_path / "run" / "run_0.mcap"
    with open(path, "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    middle = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2
    data[middle] ^= 0xFF
    (tmp_path / "bad.mcap").write_bytes(bytes(data))
    with BagReader(tmp_path / "bad.mcap") as reader:
        messages = list(reader.messages())
        assert reader.chunks == 1 and len(messages) == 21
        assert reader.damage.offset == chunks[1].chunk_start_offset
        assert "CRC" in reader.damage.reason or "decompress" in reader.damage.reason


def test_topic_selection():
    from mt_robot.bag.selection import TopicSelection
    every = TopicSelection.from_parameters("", "", False)
    assert every.selects("/odom") and not every.selects("/gait_node/_private")
    assert TopicSelection.from_parameters("", "", True).selects("/gait_node/_private")
    some = TopicSelection.from_parameters("/(odom|contacts/.*)", "/contacts/measured", False)
    assert [some.selects(t) for t in ("/odom", "/contacts/intended", "/contacts/measured",
                                      "/odometry")] == [True, True, False, False]
    with pytest.raises(ValueError, match="parameter exclude = '\\[' is not allowed"):
        TopicSelection.from_parameters("", "[", False)


@pytest.mark.parametrize("batched", [False, True], ids=["one by one", "batched"])
@pytest.mark.parametrize("chunk_size, flush_every", [(1024 * 1024, None), (600, None),
                                                     (1, None), (4096, 7)])
def test_the_file_is_the_one_mcaps_writer_writes(tmp_path, chunk_size, flush_every, batched):
    """BagWriter lays out the data section itself: the same calls into mcap's Writer (with
    rosbag2's metadata record, as BagWriter.close adds it) give the same bytes, whatever
    the chunk boundaries (inside the schemas and channels too, with chunk_size 1, and
    inside a batch of tables) and whether the messages came one by one or in tables."""
    write_sample_bag(tmp_path / "ours", count=30, flush_every=flush_every,
                     chunk_size=chunk_size, batched=batched)
    with BagReader(tmp_path / "ours") as reader:
        messages = list(reader.messages())
        topics = [reader.topics[channel_id] for channel_id in sorted(reader.topics)]
    meta = bag_metadata.read_metadata_yaml(tmp_path / "ours")
    theirs = tmp_path / "theirs.mcap"
    with open(theirs, "wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="matter_transport mt_robot.bag")
        schemas, channels = {}, {}
        for topic in topics:
            if topic.type not in schemas:
                schemas[topic.type] = writer.register_schema(topic.type, "ros2msg",
                                                             topic.definition.encode())
            channels[topic.name] = writer.register_channel(
                topic.name, "cdr", schemas[topic.type],
                {"offered_qos_profiles": dump_profiles(list(topic.qos_profiles)),
                 "topic_type_hash": topic.type_hash})
        odom = 0
        for message in messages:   # in the order written
            writer.add_message(channels[message.topic.name], message.log_time, message.data,
                               message.publish_time, message.sequence)
            odom += message.topic.name == "/odom"
            if flush_every and message.topic.name == "/odom" and odom % flush_every == 0:
                writer.flush()
        writer.add_metadata(bag_metadata.MCAP_RECORD, {
            bag_metadata.MCAP_KEY: bag_metadata.dump(meta), "ROS_DISTRO": meta["ros_distro"]})
        writer.finish()
    assert (tmp_path / "ours" / "ours_0.mcap").read_bytes() == theirs.read_bytes()


@pytest.mark.parametrize("places", [[0, 2], [0, 0], [-1, 0], [1, 1]])
def test_a_batch_whose_places_are_not_an_order_is_refused(tmp_path, places):
    """The places of a batch's messages number them 0, 1, ...: a gap, a repeat or a
    negative place is refused before anything is written."""
    with BagWriter(tmp_path / "bag") as writer:
        channel = writer.add_topic(installed_topic("/odom", "nav_msgs/msg/Odometry"))
        rows = np.zeros((2, 8), np.uint8)
        times = np.array([1, 2])
        with pytest.raises(ValueError, match="places of a batch of 2 messages must be 0 to 1"):
            writer.write_batch([MessageRows(channel, rows, times, times, times,
                                            np.array(places))])
        assert writer.message_count == 0
