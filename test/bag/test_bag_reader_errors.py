"""A bad metadata.yaml or a damaged chunk of a closed file: one-line errors, honest reports."""
from __future__ import annotations

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from mt_robot.tools import cli
from mt_robot.bag import metadata as bag_metadata
from mt_robot.bag.info import bag_info, format_info
from mt_robot.bag.recover import recover
from test_bag_recover import write_chatter_file
from test_bag_writer import write_sample_bag

# the chunk record: opcode, length, first and last message time, uncompressed size, crc
_CHUNK_CRC_AT = 1 + 8 + 8 + 8 + 8


def _set_metadata(bag, field: str, value) -> None:
    """Rewrite ``bag/metadata.yaml`` with ``field`` set to ``value``."""
    meta = bag_metadata.read_metadata_yaml(bag)
    meta[field] = value
    (bag / "metadata.yaml").write_text(yaml.safe_dump({bag_metadata.ROOT_KEY: meta}))


def _error_of(capsys, argv: list[str]) -> str:
    """stderr of the command, which must exit 2 with one line and no traceback."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    return err.rstrip("\n")


def _commands(bag, tmp_path) -> list[list[str]]:
    return [["bag", "info", str(bag)], ["bag", "info", str(bag / "run_0.mcap")],
            ["bag", "recover", str(bag)],
            ["analyze", str(bag), "--out", str(tmp_path / "out"), "--no-progress"]]


def _prefix(argv: list[str]) -> str:
    return "analyze" if argv[0] == "analyze" else f"bag {argv[1]}"


@pytest.mark.parametrize("value", [[123], 5, [None], "run_0.mcap", {"a": 1}, [""]])
def test_relative_file_paths_of_a_wrong_type_is_named_in_one_line(tmp_path, capsys, value):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    _set_metadata(bag, "relative_file_paths", value)
    for argv in _commands(bag, tmp_path):
        assert _error_of(capsys, argv) == (
            f"{_prefix(argv)}: {bag / 'metadata.yaml'}: relative_file_paths = {value!r} is "
            "not allowed; expected a list of file names")


def test_ros_distro_of_a_wrong_type_is_named_in_one_line(tmp_path, capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    _set_metadata(bag, "ros_distro", ["jazzy"])
    assert _error_of(capsys, ["bag", "info", str(bag)]) == (
        f"bag info: {bag / 'metadata.yaml'}: ros_distro = ['jazzy'] is not allowed; "
        "expected a name such as 'jazzy'")


def test_metadata_that_is_not_utf8_names_the_file_and_the_byte(tmp_path, capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    text = b"rosbag2_bagfile_information:\n  version: 9\n  ros_distro: "
    (bag / "metadata.yaml").write_bytes(text + b"\xff\n")
    for argv in _commands(bag, tmp_path):
        assert _error_of(capsys, argv) == (
            f"{_prefix(argv)}: {bag / 'metadata.yaml'} is not UTF-8 text (byte 0xff at "
            f"offset {len(text)})")


def test_metadata_that_is_not_yaml_is_reported_in_one_line(tmp_path, capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    assert _error_of(capsys, ["bag", "info", str(bag)]).startswith(
        f"bag info: {bag / 'metadata.yaml'} is not valid YAML: ")


def _break_chunk_crc(path, index: int) -> int:
    """Change the CRC of the file's chunk ``index``, so the chunk fails its check;
    returns the chunk's offset."""
    with open(path, "rb") as stream:
        offset = make_reader(stream).get_summary().chunk_indexes[index].chunk_start_offset
    data = bytearray(path.read_bytes())
    data[offset + _CHUNK_CRC_AT] ^= 0xFF
    path.write_bytes(bytes(data))
    return offset


def test_recover_reads_every_chunk_of_a_closed_file_and_keeps_what_is_readable(tmp_path,
                                                                               capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=30, flush_every=10)   # 61 messages in 3 chunks
    path = bag / "run_0.mcap"
    offset = _break_chunk_crc(path, 1)
    damaged = path.read_bytes()
    # beside its metadata.yaml it is refused, as a cut file is, and left as it is
    assert _error_of(capsys, ["bag", "recover", str(bag)]) == (
        f"bag recover: {path} is damaged at offset {offset} (a chunk fails its CRC check) "
        f"but {bag / 'metadata.yaml'} exists (recover writes metadata.yaml only for a bag "
        "without one); move the file or metadata.yaml away first")
    assert path.read_bytes() == damaged
    (bag / "metadata.yaml").unlink()
    report = recover(bag)
    assert not report.was_complete and report.messages == 21 and report.chunks == 1
    assert report.damage.offset == offset
    assert "a chunk fails its CRC check" in report.describe()
    assert (bag / "run_0.mcap.truncated").read_bytes() == damaged
    assert bag_metadata.read_metadata_yaml(bag)["message_count"] == 21
    with AnyReader([bag]) as reader:
        assert reader.message_count == 21
    assert "nothing to recover" in recover(bag).describe()


def test_info_of_a_closed_file_says_its_chunks_were_not_checked(tmp_path):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=30, flush_every=10)
    _break_chunk_crc(bag / "run_0.mcap", 1)
    info = bag_info(bag)
    assert info.complete and info.counts.total == 61   # the summary's, as ros2 bag info
    assert "State:             complete (closed with a summary; counted from it, chunks " \
           "not CRC-checked)" in format_info(info)


def test_info_of_a_closed_file_counted_by_reading_reports_its_damage(tmp_path):
    path = tmp_path / "other_0.mcap"
    # a summary without statistics: counted by reading it
    write_chatter_file(path, 20, chunk_size=64, use_statistics=False)
    assert "State:             complete (closed with a summary; every chunk read and " \
           "CRC-checked)" in format_info(bag_info(path))
    offset = _break_chunk_crc(path, 2)
    info = bag_info(path)
    assert info.complete and info.damage.offset == offset
    assert f"State:             closed but damaged: counted up to offset {offset}, where a " \
           "chunk fails its CRC check; run 'matter-transport bag recover' to keep what is " \
           "readable" in format_info(info)


def test_a_bag_compressed_as_whole_files_is_refused_saying_so(tmp_path, capsys):
    """rosbag2's --compression-mode file writes run_0.mcap.zstd: every command used to call
    it "not an MCAP file (no MCAP magic at its start)"."""
    import zstandard
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    mcap = bag / "run_0.mcap"
    (bag / "run_0.mcap.zstd").write_bytes(zstandard.compress(mcap.read_bytes()))
    mcap.unlink()
    _set_metadata(bag, "relative_file_paths", ["run_0.mcap.zstd"])
    _set_metadata(bag, "compression_mode", "FILE")
    _set_metadata(bag, "compression_format", "zstd")
    for argv in _commands(bag, tmp_path)[::2]:   # not "bag info run_0.mcap": there is none
        assert _error_of(capsys, argv) == (
            f"{_prefix(argv)}: {bag / 'metadata.yaml'}: a bag compressed as whole files "
            "(rosbag2 compression_mode file) is not read; decompress it first (ros2 bag "
            "convert, or zstd -d on each file and its name in metadata.yaml)")
    (bag / "metadata.yaml").unlink()
    assert _error_of(capsys, ["bag", "info", str(bag)]).startswith(
        f"bag info: {bag} has no metadata.yaml and no .mcap file but run_0.mcap.zstd: a bag "
        "compressed as whole files")


def test_an_unknown_compression_is_named_in_one_line(tmp_path, capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    _set_metadata(bag, "compression_mode", "MESSAGE")
    _set_metadata(bag, "compression_format", "lz4")
    for argv in _commands(bag, tmp_path):
        assert _error_of(capsys, argv) == (
            f"{_prefix(argv)}: {bag / 'metadata.yaml'}: compression_mode 'MESSAGE' with "
            "compression_format 'lz4' is not allowed; expected message compression with "
            "zstd, or none")
