"""Load what the analysis needs from a bag into arrays (pure: no rclpy).

Topics (relative to the robot's namespace, see docs/bags.md): ``contacts/intended``,
``contacts/measured`` and ``joint_states`` (sensor_msgs/JointState), ``odom``
(nav_msgs/Odometry), ``gait_parameters``, ``sim_settings`` and ``trial_summary``
(std_msgs/String, JSON) and ``robot_description`` (std_msgs/String, URDF). Times are the
messages' header stamps in integer nanoseconds (the simulation clock in simulation); the
log (receive) time of each sample is kept only to order parameter changes against the
samples they apply to.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from mt_robot.analysis.decode import DecodeError, MessageDecoder
from mt_robot.bag.reader import BagReader, bag_file_paths, split_part
from mt_robot.common import checks

INTENDED = "contacts/intended"
MEASURED = "contacts/measured"
JOINT_STATES = "joint_states"
ODOM = "odom"
GAIT_PARAMETERS = "gait_parameters"
SIM_SETTINGS = "sim_settings"
TRIAL_SUMMARY = "trial_summary"
ROBOT_DESCRIPTION = "robot_description"
TOPICS = (INTENDED, MEASURED, JOINT_STATES, ODOM, GAIT_PARAMETERS, SIM_SETTINGS,
          TRIAL_SUMMARY, ROBOT_DESCRIPTION)
#: Stamps falling back more than this many sample spacings are reported (a clock step).
STEP_BACK_SPACINGS = 10
#: The message type each topic must have to be used.
TOPIC_TYPES = {INTENDED: "sensor_msgs/msg/JointState", MEASURED: "sensor_msgs/msg/JointState",
               JOINT_STATES: "sensor_msgs/msg/JointState", ODOM: "nav_msgs/msg/Odometry",
               GAIT_PARAMETERS: "std_msgs/msg/String", SIM_SETTINGS: "std_msgs/msg/String",
               TRIAL_SUMMARY: "std_msgs/msg/String", ROBOT_DESCRIPTION: "std_msgs/msg/String"}


@dataclass
class JointSeries:
    """A JointState topic as arrays: ``stamps`` (ns, sorted), ``names`` (column order of the
    first message), ``position`` and ``effort`` (samples x names; NaN where a message had no
    value), ``log_times`` (ns, same order as ``stamps``)."""

    stamps: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray
    effort: np.ndarray
    log_times: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps)


@dataclass
class OdomSeries:
    """Odometry as arrays: ``stamps`` (ns, sorted), planar position ``x``, ``y`` (m) and
    heading ``yaw`` (rad) of ``base_link`` in the ``odom`` frame."""

    stamps: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps)


@dataclass
class RunData:
    """Everything the analysis reads from one bag. ``None`` / empty for absent topics;
    ``problems`` lists what was wrong but did not stop the loading. ``complete`` is False
    for a bag not closed (``closed`` False: no footer) or damaged; ``damage`` then says why
    reading stopped at file offset ``damage_offset`` (None: it read to the data end)."""

    path: Path
    namespace: str
    complete: bool
    damage: str | None
    message_count: int
    intended: JointSeries | None = None
    measured: JointSeries | None = None
    joint_states: JointSeries | None = None
    odom: OdomSeries | None = None
    gait_parameters: list[tuple[int, dict]] = field(default_factory=list)
    sim_settings: dict | None = None
    trial_summary: dict | None = None   # the simulator's last word on the trial (outcome)
    robot_description: str | None = None
    topics: dict[str, str] = field(default_factory=dict)  # every topic of the bag -> type
    problems: list[str] = field(default_factory=list)
    closed: bool = True              # the file has its footer (its writer closed it)
    damage_offset: int | None = None
    unread_files: tuple[str, ...] = ()   # of a split bag of which one file was read

    @property
    def damage_text(self) -> str | None:
        """Where and why reading stopped (``damage at offset 10877: a chunk fails its CRC
        check``), or None if the data section was read to its end."""
        if self.damage is None:
            return None
        return f"damage at offset {self.damage_offset}: {self.damage}"


def find_namespace(topic_names, namespace: str | None) -> str:
    """The namespace prefix (``/`` or ``/robot1/``) under which the robot's topics are.

    With ``namespace`` None it is found from the topic names: the prefix of the only
    ``contacts/intended`` (else ``odom``) topic; ValueError if several robots are in the bag.
    A ``namespace`` given is ValueError when none of :data:`TOPICS` is under it, naming the
    namespaces that have them (or the bag's topics if none has): otherwise the run would be
    "nothing to analyse", which hides that the namespace is wrong.
    """
    if namespace is not None:
        prefix = "/" + "/".join(part for part in namespace.split("/") if part) + \
            ("/" if namespace.strip("/") else "")
        prefixes = sorted({name[:-len(kind)] for name in topic_names for kind in TOPICS
                           if name.endswith("/" + kind)})
        if prefix not in prefixes:
            if prefixes:
                allowed = checks.one_of(prefixes).explained(
                    "the namespaces of the bag's robot topics").allowed
            elif topic_names:
                allowed = ("a namespace of robot topics, but the bag has none (its topics: "
                           f"{', '.join(sorted(topic_names))})")
            else:
                # a channel is in the data section only before its first message
                allowed = "a namespace of robot topics, but the bag has no messages"
            raise checks.NotAllowed("--namespace", namespace, allowed)
        return prefix
    for anchor in (INTENDED, ODOM):
        prefixes = sorted(name[:-len(anchor)] for name in topic_names
                          if name.endswith("/" + anchor))
        if len(prefixes) > 1:
            raise ValueError(f"the bag holds {anchor} of several robots ({', '.join(prefixes)}"
                             "); choose one with --namespace")
        if prefixes:
            return prefixes[0]
    return "/"


def load_run(path: str | Path, namespace: str | None = None,
             progress: Callable[[int], None] | None = None,
             reader_class: type = BagReader) -> RunData:
    """Read the bag at ``path``; raises :class:`~mt_robot.bag.reader.BagError` if it is not
    a readable rosbag2 MCAP bag or ValueError for an ambiguous namespace. ``reader_class``
    reads it (``bench analyze`` passes mcap's reader to compare).

    The file is read once (a split bag's files one after the other, in the order its
    metadata.yaml lists them: a topic's messages span files). Topics are known only as
    their channels appear, so every topic whose name ends like one of :data:`TOPICS` is
    decoded into compact rows as it streams by, and the robot's namespace is chosen at the
    end. One file of a split bag read alone keeps the others' names in
    :attr:`RunData.unread_files`.
    """
    decoder = MessageDecoder()
    problems: list[str] = []
    collectors: dict[str, _Collector] = {}
    files = bag_file_paths(path)
    run = RunData(Path(path), "/", True, None, 0, problems=problems)
    count = 0
    for source in files:
        with reader_class(source) as reader:
            for message in reader.messages(progress=progress):
                count += 1
                collector = collectors.get(message.topic.name)
                if collector is None:
                    kind = next((t for t in TOPICS if message.topic.name.endswith("/" + t)),
                                None)
                    if kind is None:
                        continue
                    collector = collectors[message.topic.name] = _Collector(kind)
                # by message, not by topic name: a bag may hold channels of one name and two
                # types (two publishers disagreeing), and only those of the right type count
                if message.topic.type != TOPIC_TYPES[collector.kind]:
                    if message.topic.type not in collector.wrong_types:
                        collector.wrong_types.add(message.topic.type)
                        problems.append(wrong_type(message.topic.name, message.topic.type))
                    continue
                decoded = _decoded(decoder, message, problems)
                if decoded is not None:
                    collector.add(message, decoded, problems)
            _add_file(run, reader, len(files) > 1)
    run.message_count = count
    problems += [f"{name}: {collector.not_finite} messages with a non-finite pose left out"
                 for name, collector in collectors.items() if collector.not_finite]
    problems += [f"{name}: {step}" for name, collector in collectors.items()
                 if (step := collector.stamp_step_back()) is not None]
    part = split_part(path)
    if part is not None:
        index, names = part
        run.unread_files = tuple(name for k, name in enumerate(names) if k != index)
    run.namespace = find_namespace(run.topics, namespace)
    chosen = {kind: collectors.get(run.namespace + kind) for kind in TOPICS}
    run.intended = chosen[INTENDED] and chosen[INTENDED].joint_series()
    run.measured = chosen[MEASURED] and chosen[MEASURED].joint_series()
    run.joint_states = chosen[JOINT_STATES] and chosen[JOINT_STATES].joint_series()
    run.odom = chosen[ODOM] and chosen[ODOM].odom_series()
    if chosen[GAIT_PARAMETERS]:
        run.gait_parameters = sorted(chosen[GAIT_PARAMETERS].rows, key=lambda row: row[0])
    if chosen[SIM_SETTINGS] and chosen[SIM_SETTINGS].rows:
        run.sim_settings = max(chosen[SIM_SETTINGS].rows, key=lambda row: row[0])[1]
    if chosen[TRIAL_SUMMARY] and chosen[TRIAL_SUMMARY].rows:
        run.trial_summary = max(chosen[TRIAL_SUMMARY].rows, key=lambda row: row[0])[1]
    if chosen[ROBOT_DESCRIPTION] and chosen[ROBOT_DESCRIPTION].rows:
        run.robot_description = max(chosen[ROBOT_DESCRIPTION].rows, key=lambda row: row[0])[1]
    return run


def _add_file(run: RunData, reader, named: bool) -> None:
    """What ``reader`` read into ``run``: its topics, whether it was complete, the first
    damage (the file named when ``named``: a split bag's)."""
    run.topics.update({t.name: t.type for t in reader.topics.values()})
    run.closed = run.closed and reader.complete
    run.complete = run.complete and reader.damage is None and reader.complete
    if reader.damage is not None and run.damage is None:
        where = f"{reader.mcap_path.name}: " if named else ""
        run.damage, run.damage_offset = where + reader.damage.reason, reader.damage.offset


def wrong_type(topic: str, type_name: str) -> str:
    """Why a topic of one of :data:`TOPICS` is not used: it has another type."""
    kind = next(t for t in TOPICS if topic.endswith(t))
    return f"{topic} is {type_name}, not {TOPIC_TYPES[kind]}: not used"


def _decoded(decoder: MessageDecoder, message, problems: list[str]):
    try:
        return decoder.decode(message)
    except DecodeError as err:
        if str(err) not in problems:
            problems.append(str(err))
        return None


def _stamp(header) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class _Collector:
    """Compact rows of one topic: ``(stamp, log_time, names, position, effort)`` for
    JointState, ``(stamp, x, y, yaw)`` for odometry, ``(log_time, value)`` for the JSON and
    URDF strings."""

    def __init__(self, kind: str):
        self.kind = kind
        self.rows: list[tuple] = []
        self.wrong_types: set[str] = set()   # types of its channels other than TOPIC_TYPES[kind]
        self.not_finite = 0    # odometry messages left out: a NaN would spoil every figure

    def add(self, message, msg, problems: list[str]) -> None:
        if self.kind in (INTENDED, MEASURED, JOINT_STATES):
            self.rows.append((_stamp(msg.header), message.log_time, tuple(msg.name),
                              np.asarray(msg.position, dtype=float),
                              np.asarray(msg.effort, dtype=float)))
        elif self.kind == ODOM:
            pose = msg.pose.pose
            q = pose.orientation
            yaw = float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y),
                                   1.0 - 2.0 * (q.y * q.y + q.z * q.z)))
            if not all(map(math.isfinite, (pose.position.x, pose.position.y, yaw))):
                self.not_finite += 1
                return
            self.rows.append((_stamp(msg.header), pose.position.x, pose.position.y, yaw))
        elif self.kind == ROBOT_DESCRIPTION:
            self.rows.append((message.log_time, msg.data))
        else:
            try:
                document = json.loads(msg.data)
            except json.JSONDecodeError as err:
                problems.append(f"{message.topic.name}: not JSON ({err})")
                return
            if not isinstance(document, dict):
                problems.append(f"{message.topic.name}: the JSON is not an object")
                return
            self.rows.append((message.log_time, document))

    def stamp_step_back(self) -> str | None:
        """Where the header stamps, in the order the messages came, fall furthest behind
        the latest stamp before them, when that is more than ten of the topic's median
        sample spacings (a clock stepped back, not a late sample: the samples are then
        sorted by stamp, which interleaves the two stretches); None otherwise and for the
        JSON and URDF topics, whose rows hold receive times."""
        if self.kind not in (INTENDED, MEASURED, JOINT_STATES, ODOM) or len(self.rows) < 3:
            return None
        stamps = np.array([row[0] for row in self.rows], dtype=np.int64)
        behind = np.maximum.accumulate(stamps) - stamps
        worst = int(np.argmax(behind))
        spacing = float(np.median(np.abs(np.diff(stamps))))
        if behind[worst] <= STEP_BACK_SPACINGS * spacing:
            return None
        return (f"header stamps go back by {behind[worst] / 1e9:.3f} s at message {worst + 1} "
                f"of {len(stamps)} (a clock stepped back?); the samples are taken in stamp "
                "order")

    def joint_series(self) -> JointSeries | None:
        if not self.rows:
            return None
        rows = sorted(self.rows, key=lambda row: row[0])
        names = rows[0][2]
        column = {name: k for k, name in enumerate(names)}
        position = np.full((len(rows), len(names)), np.nan)
        effort = np.full((len(rows), len(names)), np.nan)
        for i, (_, _, row_names, row_position, row_effort) in enumerate(rows):
            if row_names == names:
                position[i, :len(row_position)] = row_position[:len(names)]
                effort[i, :len(row_effort)] = row_effort[:len(names)]
                continue
            for k, name in enumerate(row_names):  # another order or a subset: by name
                if name in column:
                    if k < len(row_position):
                        position[i, column[name]] = row_position[k]
                    if k < len(row_effort):
                        effort[i, column[name]] = row_effort[k]
        return JointSeries(np.array([row[0] for row in rows], dtype=np.int64), names,
                           position, effort, np.array([row[1] for row in rows], dtype=np.int64))

    def odom_series(self) -> OdomSeries | None:
        if not self.rows:
            return None
        rows = sorted(self.rows, key=lambda row: row[0])
        data = np.array([row[1:] for row in rows], dtype=float)
        return OdomSeries(np.array([row[0] for row in rows], dtype=np.int64), data[:, 0],
                          data[:, 1], data[:, 2])
