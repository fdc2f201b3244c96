"""Message definitions and type hashes of installed ROS 2 interfaces, without rclpy.

rosbag2 stores, for every topic type, the complete ``.msg`` text with the text of every type
it depends on (the MCAP schema, encoding ``ros2msg``), so a bag can be decoded without the
interfaces installed. :func:`message_definition` builds that text exactly as rosbag2's
``LocalMessageDefinitionSource`` does:

* the root type's ``.msg`` file as it is on disk;
* then, depth first, for each dependency in sorted order that was not seen before, a line of
  80 ``=``, a line ``MSG: <package>/<Type>`` and that type's text (with its own dependencies
  appended the same way).

Dependencies are the non-primitive field types found by rosbag2's regular expression (a type
without a package belongs to the package of the file it appears in).

:func:`type_hash` returns the RIHS01 type hash that rosidl generated next to the ``.msg``
file (``<Type>.json``, key ``type_hashes``): the same value rclpy reports for publishers as
``TopicEndpointInfo.topic_type_hash`` and rosbag2 stores as ``topic_type_hash``.

Interface files are looked up in ``<prefix>/share/<package>/msg/`` for every prefix of
``AMENT_PREFIX_PATH`` (a ROS install, a colcon workspace), then ``sys.prefix`` (the PyPI
wheels install them into the virtual environment).
"""
from __future__ import annotations

import importlib
import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

#: rosbag2's pattern for the field types of a ``.msg`` text (``foo_msgs/Bar`` in
#: ``foo_msgs/Bar[] bar``).
MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = frozenset((
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring"))
DELIMITER = "=" * 80 + "\n"


class DefinitionNotFound(LookupError):
    """No interface file for a type; the message names the type and where it was looked for."""


def share_prefixes() -> list[Path]:
    """Install prefixes searched for interface files, in search order."""
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return list(dict.fromkeys(prefixes))


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> (package, namespace, type)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise DefinitionNotFound(f"type name {type_name!r} is not of the form package/msg/Type")


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` (rclpy needs it for the type support; the
    interface package is imported, rclpy itself is not)."""
    package, namespace, name = split_type_name(type_name)
    return getattr(importlib.import_module(f"{package}.{namespace}"), name)


@lru_cache(maxsize=None)
def interface_file(type_name: str, suffix: str) -> Path:
    """The installed ``<Type><suffix>`` file of ``type_name`` (``.msg`` or ``.json``)."""
    package, namespace, name = split_type_name(type_name)
    tried = []
    for prefix in share_prefixes():
        path = prefix / "share" / package / namespace / f"{name}{suffix}"
        if path.is_file():
            return path
        tried.append(str(path.parent))
    raise DefinitionNotFound(f"no {name}{suffix} for {type_name} in {', '.join(tried)}")


def dependencies(text: str, package: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, sorted, as written (``pkg/Type``)."""
    found = set()
    for match in MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(found)


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The full ``ros2msg`` definition of ``type_name`` in rosbag2's concatenated format."""
    seen: set[str] = set()

    def append(name: str) -> str:
        text = interface_file(name, ".msg").read_text(encoding="utf-8")
        result = text
        for dep in dependencies(text, split_type_name(name)[0]):
            if dep not in seen:
                seen.add(dep)
                result += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep)
        return result

    return append(type_name)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 hash string of ``type_name`` from rosidl's generated type description."""
    package, namespace, name = split_type_name(type_name)
    full_name = f"{package}/{namespace}/{name}"
    document = json.loads(interface_file(type_name, ".json").read_text(encoding="utf-8"))
    for entry in document.get("type_hashes", []):
        if entry.get("type_name") == full_name:
            return entry["hash_string"]
    raise DefinitionNotFound(f"no type hash for {full_name} in its type description")
