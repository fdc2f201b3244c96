"""rosbag2's ``metadata.yaml`` (version 9) for a one-file MCAP bag.

The same mapping is written twice, as rosbag2 does: to ``<bag>/metadata.yaml`` under the
key ``rosbag2_bagfile_information``, and into the MCAP file as a Metadata record named
``rosbag2`` whose ``serialized_metadata`` entry is the mapping's YAML text (rosbag2 reads
it back from there when ``metadata.yaml`` is missing). Times are nanoseconds of the log
(receive) clock.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mt_robot.bag.qos import profiles_to_list
from mt_robot.bag.topic import Topic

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
    """YAML text of the mapping (block style, rosbag2's key order)."""
    return yaml.dump(metadata, Dumper=_DUMPER, default_flow_style=False, sort_keys=False)


def write_metadata_yaml(directory: Path, metadata: dict[str, Any]) -> Path:
    """Write ``<directory>/metadata.yaml`` atomically (temporary file, then rename)."""
    path = Path(directory) / FILE_NAME
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(dump({ROOT_KEY: metadata}), encoding="utf-8")
    tmp.replace(path)
    return path


def read_metadata_yaml(directory: Path) -> dict[str, Any] | None:
    """The mapping of ``<directory>/metadata.yaml``, or None if there is none."""
    path = Path(directory) / FILE_NAME
    if not path.is_file():
        return None
    document = yaml.safe_load(path.read_text(encoding="utf-8"))
    if not isinstance(document, dict) or not isinstance(document.get(ROOT_KEY), dict):
        raise ValueError(f"{path} has no {ROOT_KEY} mapping: not a rosbag2 metadata file")
    return document[ROOT_KEY]
