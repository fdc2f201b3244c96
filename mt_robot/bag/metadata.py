"""rosbag2's ``metadata.yaml`` (version 9) for a one-file MCAP bag.

The same mapping is written twice, as rosbag2 does: to ``<bag>/metadata.yaml`` under the
key ``rosbag2_bagfile_information``, and into the MCAP file as a Metadata record named
``rosbag2`` whose ``serialized_metadata`` entry is the mapping's YAML text (rosbag2 reads
it back from there when ``metadata.yaml`` is missing). Times are nanoseconds of the log
(receive) clock.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mt_robot.bag.qos import profiles_to_list
from mt_robot.bag.topic import Topic
from mt_robot.contract.paramfile import read_text

VERSION = 9
STORAGE_ID = "mcap"
FILE_NAME = "metadata.yaml"
#: libyaml's safe dumper where PyYAML was built with it, 4.5x faster than the pure-Python
#: one (5.5 -> 1.2 ms for an experiment trial's metadata, written twice per bag). Both give
#: the same data; the text is the same for metadata like the stack's (ASCII names), though
#: the two fold long non-ASCII strings differently (test/bag/test_bag_metadata.py).
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
ROOT_KEY = "rosbag2_bagfile_information"
#: Name and key of the MCAP Metadata record that carries the same mapping.
MCAP_RECORD = "rosbag2"
MCAP_KEY = "serialized_metadata"


def ros_distro() -> str:
    """The ROS distribution recorded in bags: ``$ROS_DISTRO``, else ``jazzy`` (the wheels)."""
    return os.environ.get("ROS_DISTRO", "jazzy")


@dataclass(frozen=True)
class TopicCount:
    """A topic and how many of its messages the file holds."""

    topic: Topic
    message_count: int


def bag_metadata(file_name: str, topics: list[TopicCount], start_ns: int, end_ns: int,
                 distro: str | None = None) -> dict[str, Any]:
    """The version-9 mapping for a bag of one MCAP file ``file_name``.

    ``start_ns`` / ``end_ns`` are the first and last log times (both 0 for an empty bag).
    """
    count = sum(t.message_count for t in topics)
    duration = max(0, end_ns - start_ns)
    return {
        "version": VERSION,
        "storage_identifier": STORAGE_ID,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start_ns},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {
                "name": t.topic.name,
                "type": t.topic.type,
                "serialization_format": t.topic.serialization_format,
                "offered_qos_profiles": profiles_to_list(list(t.topic.qos_profiles)),
                "type_description_hash": t.topic.type_hash,
            }, "message_count": t.message_count}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start_ns},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": None,
        "ros_distro": distro or ros_distro(),
    }


def dump(metadata: dict[str, Any]) -> str:
    """YAML text of the mapping (block style, rosbag2's key order): PyYAML's, emitted here
    (:func:`_block_lines`) when every key and string is a plain word, as in the stack's
    bags, else by PyYAML. An experiment trial's metadata takes 0.2 ms here against 1 ms
    with libyaml's dumper, whose representer is Python (written twice per bag: 2 ms of
    an N = 3 trial's cost beyond its physics)."""
    try:
        return "".join(_block_lines(metadata, ""))
    except _NotPlain:
        return yaml.dump(metadata, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


class _NotPlain(Exception):
    """A value :func:`_block_lines` leaves to PyYAML."""


# A word PyYAML writes unquoted and reads back as a string: letters, digits and _/.- from a
# letter, '_' or '/' on (or '.' and a letter: not a float), and none of YAML 1.1's booleans,
# nulls and special floats in any case (PyYAML quotes some case patterns of them; leaving
# every case to it only sends a few more words there).
_PLAIN_WORD = re.compile(r"(?:[A-Za-z_/]|\.[A-Za-z])[A-Za-z0-9_/.-]*")
_RESERVED = {"yes", "no", "true", "false", "on", "off", "null", "y", "n", ".inf", ".nan"}


def _scalar(value: Any) -> str:
    """The text of a scalar as PyYAML's safe dumper writes it."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        if value == "":
            return "''"
        if _PLAIN_WORD.fullmatch(value) and value.lower() not in _RESERVED:
            return value
    if value == {} or value == []:
        return "{}" if isinstance(value, dict) else "[]"
    raise _NotPlain(value)


def _block_lines(mapping: dict, indent: str):
    """The lines of ``mapping`` in PyYAML's block style at ``indent``: a nested mapping two
    spaces further in, a sequence in a mapping at the mapping's indentation."""
    for key, value in mapping.items():
        if not isinstance(key, str):
            raise _NotPlain(key)
        key = _scalar(key)
        if isinstance(value, dict) and value:
            yield f"{indent}{key}:\n"
            yield from _block_lines(value, indent + "  ")
        elif isinstance(value, list) and value:
            yield f"{indent}{key}:\n"
            for item in value:
                if isinstance(item, dict) and item:
                    lines = _block_lines(item, indent + "  ")
                    yield f"{indent}- {next(lines)[len(indent) + 2:]}"
                    yield from lines
                else:
                    yield f"{indent}- {_scalar(item)}\n"
        else:
            yield f"{indent}{key}: {_scalar(value)}\n"


def write_metadata_yaml(directory: Path, metadata: dict[str, Any]) -> Path:
    """Write ``<directory>/metadata.yaml`` atomically (temporary file, then rename)."""
    path = Path(directory) / FILE_NAME
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(dump({ROOT_KEY: metadata}), encoding="utf-8")
    tmp.replace(path)
    return path


def read_metadata_yaml(directory: Path) -> dict[str, Any] | None:
    """The mapping of ``<directory>/metadata.yaml``, or None if there is none; NotText when
    it is not UTF-8."""
    path = Path(directory) / FILE_NAME
    if not path.is_file():
        return None
    document = yaml.safe_load(read_text(path))
    if not isinstance(document, dict) or not isinstance(document.get(ROOT_KEY), dict):
        raise ValueError(f"{path} has no {ROOT_KEY} mapping: not a rosbag2 metadata file")
    return document[ROOT_KEY]
