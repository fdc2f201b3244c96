"""Read ROS 2 parameter files (the ``ros__parameters`` YAML format) without rclpy.

The stack keeps its configuration in ``config/*.yaml`` in the format ``ros2 run ...
--ros-args --params-file`` takes, so the same file configures a node and the pure modules
(robot description, motor table) that tests and offline tools load directly.
"""
from __future__ import annotations

import fnmatch
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from mt_robot.common.checks import FINITE, POSITIVE, NotAllowed, Rule


class ConfigError(ValueError):
    """A configuration value is missing or invalid; the message names the key and the rule."""


class SettingError(ConfigError, NotAllowed):
    """One configuration value is not allowed: a :class:`ConfigError` worded and kept as the
    vocabulary's :class:`~mt_robot.common.checks.NotAllowed` (``name``, ``value``,
    ``allowed``)."""


class NotText(ValueError):
    """A file's bytes are not UTF-8 text; the message says where the first bad byte is."""


def read_text(path: str | Path) -> str:
    """The text of a UTF-8 file: OSError if it cannot be read, :class:`NotText` if it is
    not UTF-8 (``not UTF-8 text (byte 0xff at offset 8)``)."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        # decoded whole, so the offset is the file's, not that of a buffered chunk
        raise NotText(f"not UTF-8 text (byte 0x{data[err.start]:02x} at offset "
                      f"{err.start})") from None


#: The safe loader on libyaml's parser where PyYAML has it: the same documents (the same
#: constructor and resolver), and every node start and worker's first trial reads the
#: stack's params file, which the pure-Python parser took 7.9 ms over and libyaml 1.3.
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def yaml_error_text(err: yaml.YAMLError) -> str:
    """PyYAML's message on one line, without the name of the stream it parsed (``in
    "<unicode string>",``: the caller names the file)."""
    return " ".join(str(err).replace(' in "<unicode string>",', " at").split())


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file, turning I/O, encoding and syntax errors into :class:`ConfigError`."""
    try:
        return yaml.load(read_text(path), Loader=SAFE_LOADER)
    except OSError as err:
        raise ConfigError(f"cannot read {path}: {err.strerror}") from err
    except NotText as err:
        raise ConfigError(f"{path} is {err}") from None
    except yaml.YAMLError as err:   # its text spans lines (where, the line, a caret)
        raise ConfigError(f"{path} is not valid YAML: {yaml_error_text(err)}") from None


def node_parameters(path: str | Path, node_name: str = "") -> dict[str, Any]:
    """Return the nested ``ros__parameters`` that apply to ``node_name`` in a param file.

    Sections are matched like rcl does: ``/**`` and wildcard patterns first, then the exact
    node name (with or without a leading slash), later sections overriding earlier keys.
    """
    document = read_yaml(path)
    if not isinstance(document, Mapping):
        raise ConfigError(f"{path}: expected a mapping of node names to ros__parameters")
    merged: dict[str, Any] = {}
    for section, body in document.items():
        pattern = str(section).lstrip("/") or "**"
        if not fnmatch.fnmatchcase(node_name.lstrip("/"), pattern.replace("**", "*")):
            continue
        _deep_merge(merged, section_parameters(path, section, body))
    return merged


#: What a section's ``ros__parameters`` may be: a mapping, or nothing (no parameters).
PARAMETERS_MAPPING = Rule("a mapping of parameter names to values",
                          lambda value: value is None or isinstance(value, Mapping))


def section_parameters(path: str | Path, section: Any, body: Any) -> Mapping[str, Any]:
    """The nested ``ros__parameters`` of one section of params file ``path`` (empty if
    null); :class:`ConfigError` naming the file and section if the section has none or
    they are not a mapping (a list would otherwise fail deep in the merging code)."""
    if not isinstance(body, Mapping) or "ros__parameters" not in body:
        raise ConfigError(f"{path}: section '{section}' has no 'ros__parameters' mapping")
    return PARAMETERS_MAPPING.check(f"{path}: section '{section}': ros__parameters",
                                    body["ros__parameters"], SettingError) or {}


#: Section keys (without slashes) that apply to every node.
SHARED_SECTIONS = ("**", "*")


def is_shared_section(section: Any) -> bool:
    """Whether a params-file section applies to every node (``/**``)."""
    return str(section).strip("/") in SHARED_SECTIONS


def section_node_name(section: Any) -> str:
    """The node-name part of a section key: ``/robot1/gait_node`` -> ``gait_node``."""
    return str(section).rstrip("/").rsplit("/", 1)[-1]


def params_sections(path: str | Path) -> dict[str, dict[str, Any]]:
    """Every section of a params file with its flattened ``ros__parameters``."""
    document = read_yaml(path)
    if not isinstance(document, Mapping):
        raise ConfigError(f"{path}: expected a mapping of node names to ros__parameters")
    sections = {}
    for section, body in document.items():
        sections[str(section)] = flatten(section_parameters(path, section, body))
    return sections


def shared_parameter_names(path: str | Path) -> set[str]:
    """The (dotted) parameter names of a params file's ``/**`` sections."""
    return {name for section, params in params_sections(path).items()
            if is_shared_section(section) for name in params}


@dataclass(frozen=True)
class RosArguments:
    """The parameter sources in a process's ROS arguments: ``--params-file`` paths and
    ``-p`` rules (``name:=value`` or ``node:name:=value``), in the order given."""

    params_files: tuple[str, ...] = ()
    param_rules: tuple[str, ...] = ()

    def check_files(self) -> None:
        """Raise :class:`ConfigError` for a params file that cannot be read (rcl's own
        error names neither the reason nor the file alone)."""
        for path in self.params_files:
            if not os.access(path, os.R_OK) or not os.path.isfile(path):
                raise ConfigError(f"--params-file {path}: no such readable file")
            params_sections(path)

    def own_parameter_names(self, node_name: str, namespace: str = "/") -> set[str]:
        """Names given to this node by name: in a params-file section that is not ``/**``
        and matches the node, or by a ``-p`` rule (a plain one applies to every node of the
        process, which is the one being started)."""
        full_name = f"{namespace.rstrip('/')}/{node_name}".lstrip("/")
        names = set()
        for path in self.params_files:
            for section, params in params_sections(path).items():
                pattern = section.strip("/").replace("**", "*")
                if not is_shared_section(section) and (
                        fnmatch.fnmatchcase(full_name, pattern)
                        or fnmatch.fnmatchcase(node_name, pattern)):
                    names.update(params)
        for rule in self.param_rules:
            target, _, name = rule.split(":=", 1)[0].rpartition(":")
            if target in ("", node_name, full_name, "/" + full_name):
                names.add(name)
        return names


def parse_ros_arguments(argv: list[str]) -> RosArguments:
    """The :class:`RosArguments` of a command line (``--ros-args ... [--]`` blocks)."""
    files, rules = [], []
    inside = False
    tokens = iter(argv)
    for token in tokens:
        if token == "--ros-args":
            inside = True
        elif token == "--":
            inside = False
        elif inside and token == "--params-file":
            files.append(next(tokens, ""))
        elif inside and token in ("-p", "--param"):
            rules.append(next(tokens, ""))
    return RosArguments(tuple(files), tuple(rules))


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested parameters into ROS 2 dotted names (``robot.module.mass``)."""
    flat: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def require(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    """Return ``mapping[key]`` or raise a :class:`ConfigError` naming ``where.key``."""
    if not isinstance(mapping, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(mapping).__name__}")
    if key not in mapping:
        raise ConfigError(f"{where}.{key}: missing")
    return mapping[key]


def checked(mapping: Mapping[str, Any], key: str, where: str, rule: Rule) -> Any:
    """Return ``mapping[key]`` if ``rule`` allows it, else raise :class:`SettingError`
    naming ``where.key``, the value and the rule."""
    return rule.check(f"{where}.{key}", require(mapping, key, where), SettingError)


def positive_number(mapping: Mapping[str, Any], key: str, where: str) -> float:
    """Return a finite number > 0 (:func:`checked` by the vocabulary's ``POSITIVE``)."""
    return float(checked(mapping, key, where, POSITIVE))


def number(mapping: Mapping[str, Any], key: str, where: str) -> float:
    """Return a finite number (:func:`checked` by the vocabulary's ``FINITE``)."""
    return float(checked(mapping, key, where, FINITE))


def _deep_merge(target: dict[str, Any], source: Mapping[str, Any]) -> None:
    for key, value in source.items():
        if isinstance(value, Mapping) and isinstance(target.get(key), dict):
            _deep_merge(target[key], value)
        else:
            target[key] = dict(value) if isinstance(value, Mapping) else value
