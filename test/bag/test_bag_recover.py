"""``bag recover`` and ``bag info``: a writer killed by SIGKILL, cut files, foreign files."""
from __future__ import annotations

import multiprocessing
import os
import signal

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from mt_robot.tools import cli
from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag import msgdefs
from mt_robot.bag.info import bag_info, format_info
from mt_robot.bag.reader import BagError, BagReader
from mt_robot.bag.recover import recover
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import BagWriter
from test_bag_writer import write_sample_bag

STORE = get_typestore(Stores.ROS2_JAZZY)


def _string(k: int) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types["std_msgs/msg/String"](data=f"m{k}"),
                                     "std_msgs/msg/String"))


def write_chatter_file(path, count: int, **options) -> None:
    """A closed MCAP file written by mcap's Writer (``options`` for it): ``count``
    std_msgs/String messages on /chatter, at log times 10, 11, ..."""
    with open(path, "wb") as stream:
        writer = Writer(stream, **options)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg",
                                        msgdefs.message_definition("std_msgs/msg/String")
                                        .encode())
        channel = writer.register_channel("/chatter", "cdr", schema)
        for k in range(count):
            writer.add_message(channel, 10 + k, _string(k), 10 + k)
        writer.finish()


def _write_then_die(directory: str, flushed: int, unflushed: int) -> None:
    """Child process: write ``flushed`` messages and flush, then more, then SIGKILL."""
    writer = BagWriter(directory, chunk_size=64 * 1024 * 1024)
    chatter = writer.add_topic(installed_topic("/chatter", "std_msgs/msg/String"))
    writer.add_topic(installed_topic("/silent", "std_msgs/msg/String"))
    for k in range(flushed):
        writer.write(chatter, _string(k), k)
        if k % 100 == 99:
            writer.flush()
    writer.flush()
    for k in range(flushed, flushed + unflushed):
        writer.write(chatter, _string(k), k)
    os.kill(os.getpid(), signal.SIGKILL)


@pytest.mark.ros
def test_sigkilled_writer_recovers_everything_up_to_the_last_flush(tmp_path):
    bag = tmp_path / "killed"
    child = multiprocessing.get_context("fork").Process(
        target=_write_then_die, args=(str(bag), 250, 40))
    child.start()
    child.join(timeout=60)
    assert child.exitcode == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    info = bag_info(bag)
    assert not info.complete and info.counts.total == 250
    assert "bag recover" in format_info(info)

    report = recover(bag)
    assert not report.was_complete and report.messages == 250 and report.chunks == 3
    assert report.backup_path == bag / "killed_0.mcap.truncated"
    assert report.backup_path.exists()
    meta = bag_metadata.read_metadata_yaml(bag)
    assert meta["message_count"] == 250
    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {"/chatter": 250,
                                                                     "/silent": 0}
        texts = [reader.deserialize(raw, c.msgtype).data for c, _, raw in reader.messages()]
    assert texts == [f"m{k}" for k in range(250)]
    with BagReader(bag) as reader:
        assert reader.complete
    assert "nothing to recover" in recover(bag).describe()
    with pytest.raises(BagError, match="earlier recovery"):
        (bag / "killed_0.mcap").write_bytes((bag / "killed_0.mcap").read_bytes()[:-100])
        recover(bag)


def test_cut_file_keeps_its_complete_chunks(tmp_path):
    bag = tmp_path / "cut"
    write_sample_bag(bag, count=50, flush_every=10)
    (bag / "metadata.yaml").unlink()
    path = bag / "cut_0.mcap"
    data = path.read_bytes()
    path.write_bytes(data[:len(data) // 2])
    report = recover(bag)
    assert report.damage is not None and report.damage.lost_bytes > 0
    assert report.messages == 20 * report.chunks + 1
    with AnyReader([bag]) as reader:
        assert reader.message_count == report.messages
        assert {c.topic for c in reader.connections} == {"/contacts/intended", "/odom",
                                                         "/gait_parameters"}


def test_a_recovery_cut_short_leaves_the_bag_as_it_found_it(tmp_path, monkeypatch):
    bag = tmp_path / "cut"
    write_sample_bag(bag, count=50, flush_every=10)
    (bag / "metadata.yaml").unlink()
    path = bag / "cut_0.mcap"
    path.write_bytes(path.read_bytes()[:len(path.read_bytes()) // 2])
    cut = path.read_bytes()
    write, written = BagWriter.write, []

    def interrupted(self, *args, **kwargs):   # Ctrl-C, or a full disk, half-way
        written.append(1)
        if len(written) == 10:
            raise KeyboardInterrupt
        return write(self, *args, **kwargs)

    monkeypatch.setattr(BagWriter, "write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        recover(bag)
    assert path.read_bytes() == cut
    assert {p.name for p in bag.iterdir() if not p.name.startswith(".")} == {"cut_0.mcap"}
    monkeypatch.undo()
    report = recover(bag)   # and it can be recovered still
    assert report.messages == 20 * report.chunks + 1
    assert {p.name for p in bag.iterdir()} >= {"cut_0.mcap", "cut_0.mcap.truncated",
                                                "metadata.yaml"}
    assert not (bag / ".recovering").exists()
    assert (bag / "cut_0.mcap.truncated").read_bytes() == cut


def test_every_corrupt_byte_is_a_bag_error_or_damage_never_a_crash(tmp_path):
    """Every 7th byte of a small bag set to 0xAA in turn (lengths, sizes, opcodes, strings,
    CRCs): info and reading end in a BagError or a reported damage, not in a struct.error
    or OverflowError from the parser (one byte in 400 random ones did)."""
    write_sample_bag(tmp_path / "good", count=4, chunk_size=512)
    data = (tmp_path / "good" / "good_0.mcap").read_bytes()
    path = tmp_path / "bad.mcap"
    outcomes = set()
    for offset in range(0, len(data), 7):
        corrupt = bytearray(data)
        corrupt[offset] = 0xAA if data[offset] != 0xAA else 0x55
        path.write_bytes(bytes(corrupt))
        try:
            bag_info(path)
            with BagReader(path) as reader:
                list(reader.messages())
                outcomes.add("damaged" if reader.damage else "read")
        except BagError:
            outcomes.add("refused")
    assert outcomes == {"damaged", "read", "refused"}


def test_a_file_refused_is_not_kept_open(tmp_path):
    path = tmp_path / "not_a_bag.mcap"
    path.write_bytes(b"not an mcap file at all")
    errors = []
    for _ in range(5):
        with pytest.raises(BagError, match="not an MCAP file") as raised:
            BagReader(path)
        errors.append(raised.value)   # held, with their tracebacks
    assert not [fd for fd in os.listdir("/proc/self/fd")
                if os.path.realpath(f"/proc/self/fd/{fd}") == str(path)]


def test_complete_bag_only_gets_its_missing_metadata(tmp_path):
    bag = tmp_path / "whole"
    write_sample_bag(bag, count=3)
    expected = bag_metadata.read_metadata_yaml(bag)
    (bag / "metadata.yaml").unlink()
    report = recover(bag)
    assert report.was_complete and report.metadata_written and report.messages == 7
    assert bag_metadata.read_metadata_yaml(bag) == expected
    assert not (bag / "whole_0.mcap.truncated").exists()


def test_cli_info_and_recover(tmp_path, capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=4)
    assert cli.main(["bag", "info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "Topic: /odom | Type: nav_msgs/msg/Odometry | Count: 4 | " \
           "Serialization Format: cdr" in out
    assert "Messages:          9" in out and "State:             complete" in out
    assert cli.main(["bag", "recover", str(bag)]) == 0
    assert "nothing to recover" in capsys.readouterr().out
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"PK\x03\x04 not a bag")
    for command in ("info", "recover"):
        assert cli.main(["bag", command, str(foreign)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"bag {command}: ") and "not an MCAP file" in err
        assert err.count("\n") == 1


def _write_and_hold(directory: str, ready) -> None:
    """Child process: write and flush 100 messages, say so, then keep the bag open."""
    writer = BagWriter(directory)
    chatter = writer.add_topic(installed_topic("/chatter", "std_msgs/msg/String"))
    for k in range(100):
        writer.write(chatter, _string(k), k)
    writer.flush()
    ready.set()
    signal.pause()


@pytest.mark.ros
def test_a_bag_still_being_written_is_refused_and_left_alone(tmp_path):
    bag = tmp_path / "live"
    context = multiprocessing.get_context("fork")
    ready = context.Event()
    child = context.Process(target=_write_and_hold, args=(str(bag), ready))
    child.start()
    try:
        assert ready.wait(timeout=60)
        before = (bag / "live_0.mcap").read_bytes()
        with pytest.raises(BagError, match=f"{bag} is still being written \\(by process "
                                           f"{child.pid}\\); stop the recorder first"):
            recover(bag)
        assert (bag / "live_0.mcap").read_bytes() == before
        assert sorted(p.name for p in bag.iterdir()) == ["live_0.mcap", "recording.lock"]
        info = bag_info(bag)
        assert info.being_written and "State:             being written" in format_info(info)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.join(timeout=60)
    # the OS released the killed writer's lock: now the bag can be recovered
    assert not bag_info(bag).being_written
    report = recover(bag)
    assert report.messages == 100 and not (bag / "recording.lock").exists()


def test_a_stray_file_never_rewrites_the_bags_metadata(tmp_path):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=4)
    own = (bag / "metadata.yaml").read_bytes()
    whole = tmp_path / "other"
    write_sample_bag(whole, count=2)
    (bag / "stray.mcap").write_bytes((whole / "other_0.mcap").read_bytes())
    report = recover(bag / "stray.mcap")
    assert report.was_complete and not report.metadata_written
    assert "nothing to recover" in report.describe()
    data = (whole / "other_0.mcap").read_bytes()
    (bag / "stray.mcap").write_bytes(data[:len(data) // 2])
    with pytest.raises(BagError, match="is incomplete but .*metadata.yaml exists"):
        recover(bag / "stray.mcap")
    assert (bag / "metadata.yaml").read_bytes() == own
    assert (bag / "stray.mcap").read_bytes() == data[:len(data) // 2]
    assert not (bag / "stray.mcap.truncated").exists()


def _counts_by_reading(path) -> tuple[dict[str, int], int, int]:
    """Messages per topic and the first and last log time, every message read."""
    with BagReader(path) as reader:
        times = {}
        for message in reader.messages():
            times.setdefault(message.topic.name, []).append(message.log_time)
        names = [topic.name for topic in reader.topics.values()]
    every = [t for stamps in times.values() for t in stamps]
    return {name: len(times.get(name, [])) for name in names}, min(every), max(every)


def test_info_of_a_complete_bag_reads_its_summary_only(tmp_path):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=30, flush_every=10)
    path = bag / "run_0.mcap"
    by_reading = _counts_by_reading(path)
    info = bag_info(bag)
    assert info.complete and info.damage is None
    assert ({t.name: n for t, n in info.counts.counts.items()}, info.counts.start_ns,
            info.counts.end_ns) == by_reading == ({"/contacts/intended": 30, "/odom": 30,
                                                   "/gait_parameters": 1}, 1, 10**9 + 29 * 10**7)
    with BagReader(bag) as reader:
        reader.count_messages()
        assert reader.chunks == 3 and len(reader.topics) == 3
    # a chunk made unreadable changes nothing: nothing but the summary is read
    with open(path, "rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    assert bag_info(bag).counts == info.counts
    with BagReader(bag) as reader:
        assert len(list(reader.messages())) == 21
        assert reader.damage.offset == chunk.chunk_start_offset


def test_info_without_metadata_yaml_reads_the_distro_from_the_files_own_record(tmp_path,
                                                                            monkeypatch):
    monkeypatch.setenv("ROS_DISTRO", "jazzy")
    write_sample_bag(tmp_path / "run", count=3)
    (tmp_path / "run" / "metadata.yaml").unlink()
    info = bag_info(tmp_path / "run")
    assert info.complete and info.ros_distro == "jazzy"
    assert "ROS Distro:        jazzy" in format_info(info)


@pytest.mark.parametrize("options", [{"use_statistics": False}, {"repeat_channels": False}])
def test_info_of_a_complete_file_with_a_partial_summary_reads_the_messages(tmp_path, options):
    # a summary without statistics, or without the channels they count: read through
    path = tmp_path / "other_0.mcap"
    write_chatter_file(path, 5, **options)
    info = bag_info(path)
    assert info.complete and info.damage is None
    assert ({t.name: n for t, n in info.counts.counts.items()}, info.counts.start_ns,
            info.counts.end_ns) == ({"/chatter": 5}, 10, 14)


HUMBLE_QOS = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n"
              "    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n"
              "    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n"
              "    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: "
              "false")


def test_a_humble_file_gets_metadata_of_its_distro_and_qos_by_name(tmp_path):
    """A Humble recording (QoS as rmw enum codes, its rosbag2 record naming humble) without
    metadata.yaml: recover wrote the codes as names '3', '1', '1' (so a latched topic lost
    its durability for rosbags and ros2 bag play) and ros_distro jazzy."""
    import yaml
    bag = tmp_path / "humble"
    bag.mkdir()
    with open(bag / "humble_0.mcap", "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="libmcap 0.8.0")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg",
                                        msgdefs.message_definition("std_msgs/msg/String")
                                        .encode())
        channel = writer.register_channel("/robot_description", "cdr", schema,
                                          {"offered_qos_profiles": HUMBLE_QOS})
        writer.add_message(channel, 10, _string(0), 10)
        writer.add_metadata("rosbag2", {"serialized_metadata": "", "ROS_DISTRO": "humble"})
        writer.finish()
    assert recover(bag).metadata_written
    meta = bag_metadata.read_metadata_yaml(bag)
    assert meta["ros_distro"] == "humble"
    [profile] = meta["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"]
    assert (profile["history"], profile["reliability"], profile["durability"],
            profile["liveliness"]) == ("unknown", "reliable", "transient_local", "automatic")
    with AnyReader([bag]) as reader:
        [connection] = reader.connections
        assert connection.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    assert yaml.safe_load((bag / "metadata.yaml").read_text())
