"""A bad metadata.yaml: one-line errors naming the file and the field."""
from __future__ import annotations

import pytest
import yaml

from mt_robot.tools import cli
from mt_robot.bag import metadata as bag_metadata
from test_bag_writer import write_sample_bag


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
            f"{_prefix(argv)}: {bag / 'metadata.yaml'} is not UTF-8 text: byte 0xff at "
            f"offset {len(text)} (invalid start byte)")


def test_metadata_that_is_not_yaml_is_reported_in_one_line(tmp_path, capsys):
    bag = tmp_path / "run"
    write_sample_bag(bag, count=3)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n")
    assert _error_of(capsys, ["bag", "info", str(bag)]).startswith(
        f"bag info: {bag / 'metadata.yaml'} is not valid YAML: ")
