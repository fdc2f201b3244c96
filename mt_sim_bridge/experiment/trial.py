"""One simulated trial in this process, as the nodes would run it, into a bag (pure: no rclpy).

:func:`simulate` runs the same pure code that ``gait_node`` and ``sim_bridge_node`` wrap
(:class:`~mt_gait.gait.GaitRunner`, :class:`~mt_sim_bridge.sim.session.SimSession`) in the
order lock-step pacing imposes on them, so a trial gives the odometry of
``matter-transport bringup --sim`` with the same settings bit for bit:

* sim time starts at 0; the bridge publishes ``/clock`` and the state at 0, then steps with
  the initial command (every joint at 0) until a tick of gait_node's ``rate_hz`` grid falls
  due (:class:`~mt_sim_bridge.sim.commands.LockstepSchedule`);
* at each control step where a tick falls due the bridge publishes ``/clock`` and waits;
  gait_node ticks at that clock value (its ticker's grid, late by less than a control step),
  starts the gait at its first tick with t > 0 (``autostart``), and publishes the setpoints
  stamped with it; the bridge merges them (:class:`~mt_sim_bridge.sim.commands.CommandFilter`;
  the command names every joint, so its values replace the command in force: the trial
  commands them itself) and steps on;
* every ``publish_rate`` the bridge publishes ``joint_states``, ``contacts/measured`` and
  ``odom`` (:class:`~mt_sim_bridge.sim.state_frames.StateFrames`) and the session's outcome
  monitor looks at the robot; when the session has finished the gait ticks once more at the
  last clock value and the bridge publishes the state and ``trial_summary`` again.

The bag holds what ``recorder_node`` records of the stack's topics (:data:`TOPICS`; not
``/clock``, which every stamp already carries) on sim time: the same message types, CDR
bytes, QoS metadata (one offered profile per publisher, as the graph reports it) and
publisher sequence numbers; log time and publish time are the sim time of the publication
(the recorder logs its node's sim clock at reception, a little later, and the source
timestamp of a live publisher is wall time). Unlike a live recording, which misses what
the nodes publish before the recorder has subscribed, it holds the whole trial from sim
time 0. For speed the trial keeps the values of the frequent messages (setpoints, intended
contacts and, without contact feedback, the state) and lays their bytes out thousands at
a time (:class:`TrialBag`); they are the bytes the nodes' per-message frames give.

**Speed** (``matter-transport bench experiment``, docs/experiments.md, "Speed"): what a
trial costs beyond stepping the world is the bookkeeping of each control step, tick and
state sample; every hand-made shortcut here says what it saved.

**Contact feedback** (a gait with ``feedback: true``, README.md, "Contact feedback"): the
tick runs gait_node's :class:`~mt_gait.feedback.GaitFeedback` on the gait sample's intended
contacts and the newest measured sample: the ``contacts/measured`` (or, with
``feedback_source: effort``, ``joint_states``) message the bridge last published, decoded
from its bytes by :class:`~mt_gait.feedback.ContactSource` into a
:class:`~mt_gait.feedback.LatestContacts` with its stamp, as gait_node's subscription
stores it. So the controller sees 60 Hz samples at 100 Hz ticks, stale after
:data:`~mt_gait.feedback.STALE_AFTER`, like the node. Every sample the bridge published
before a tick's ``/clock`` is there at that tick; over DDS one may still be on its way, and
gait_node on sim time waits for it (:class:`~mt_gait.feedback.SampleGrid`), so the
node's ``feedback/state`` is this trial's bit for bit. A new A_v
is cross-faded from the tick's time and republished on ``gait_parameters``, and each control
update writes ``feedback/state`` (gait_node's message: the leg names, then
:data:`~mt_gait.feedback.STATE_NAMES`).

The trial ends at ``max_sim_time`` (``period_cap`` gait periods after the start ramp, as
``bringup --periods``: ``stalled``) or earlier, at the first state sample where the
session's :class:`~mt_sim_bridge.sim.outcome.OutcomeMonitor` decides: rolled over, left the
terrain, or (the one thing the bridge's monitor does not watch) reached the largest
distance, counted from the head's position at the gait's start.
"""
from __future__ import annotations

import json
import struct
from array import array
from contextlib import ExitStack
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from mt_gait.feedback import (STATE_NAMES, ContactSource, FeedbackSettings, GaitFeedback,
                               LatestContacts, TickResult, body_pitch_limit,
                               check_feedback_settings)
from mt_gait.gait import GaitParams, GaitRunner, GaitSample, check_gait_params
from mt_robot.analysis.run import RunData
from mt_robot.analysis.stretch import (GAIT_START, PAD_EXIT, flat_pad, foot_reach,
                                        pad_exit_distance)
from mt_robot.bag.qos import LATCHED, VOLATILE
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import BagWriter, MessageRows
from mt_robot.contract.description import RobotDescription, load_robot
from mt_robot.contract.paramfile import ConfigError, node_parameters
from mt_robot.contract.paths import config_file
from mt_robot.ros.wire import ENCAPSULATION, JointStateFrames, JointStateReader
from mt_sim_bridge.sim.commands import JointTargets
from mt_sim_bridge.sim.config import SimConfig, read_params_file
from mt_sim_bridge.experiment.run_data import RunCollector
from mt_sim_bridge.experiment.spec import rugosity_label
from mt_sim_bridge.sim.outcome import STALLED
from mt_sim_bridge.sim.session import COMPLETED, SimSession
from mt_sim_bridge.sim.state_frames import StateFrames, reading_values, settings_document
from mt_sim_bridge.sim.trial import TrialSummary

GAIT_NODE, BRIDGE = "gait_node", "sim_bridge_node"
#: topic -> (type, publishing nodes, offered QoS): what the recorder sees of the stack.
TOPICS = {
    "/robot_description": ("std_msgs/msg/String", (GAIT_NODE, BRIDGE), LATCHED),
    "/gait_parameters": ("std_msgs/msg/String", (GAIT_NODE,), LATCHED),
    "/sim_settings": ("std_msgs/msg/String", (BRIDGE,), LATCHED),
    "/trial_summary": ("std_msgs/msg/String", (BRIDGE,), LATCHED),
    "/joint_commands": ("sensor_msgs/msg/JointState", (GAIT_NODE,), VOLATILE),
    "/contacts/intended": ("sensor_msgs/msg/JointState", (GAIT_NODE,), VOLATILE),
    "/joint_states": ("sensor_msgs/msg/JointState", (BRIDGE,), VOLATILE),
    "/contacts/measured": ("sensor_msgs/msg/JointState", (BRIDGE,), VOLATILE),
    "/odom": ("nav_msgs/msg/Odometry", (BRIDGE,), VOLATILE),
}
#: gait_node's extra topic with contact feedback on.
FEEDBACK_STATE = "/feedback/state"
#: the bridge's state messages, in the order it publishes them.
STATE_TOPICS = ("/joint_states", "/contacts/measured", "/odom")
FEEDBACK_TOPICS = {FEEDBACK_STATE: ("sensor_msgs/msg/JointState", (GAIT_NODE,), VOLATILE)}


@dataclass(frozen=True)
class TrialSpec:
    """Everything that determines one trial (picklable: it travels to worker processes).

    ``gait_overrides`` apply to gait_node's section of the stack's params file; the terrain
    is ``rugosity``, ``seed`` and ``distribution`` over the bridge's other settings.
    ``distances`` (m): the largest one ends the trial as ``reached`` (none for a
    ``reference`` trial, which measures v_open on flat ground over all its periods).
    ``measure_from``: where the distances and the ``period_cap`` count from
    (:data:`~mt_robot.analysis.stretch.MEASURE_FROM`): the gait's start, its first
    ``ramp_time`` included, or the start pad's start line (:func:`simulate`).
    """

    gait: str
    gait_overrides: tuple[tuple[str, Any], ...]
    n_modules: int
    rugosity: float
    seed: int
    distribution: str
    distances: tuple[float, ...]
    period_cap: int
    reference: bool = False
    measure_from: str = GAIT_START

    @property
    def trial_id(self) -> str:
        """``<gait>-N<n>-R<R_g>-s<seed>``, or ``v_open-<gait>-N<n>`` for a reference."""
        if self.reference:
            return f"v_open-{self.gait}-N{self.n_modules}"
        return f"{self.gait}-N{self.n_modules}-R{rugosity_label(self.rugosity)}-s{self.seed}"


@dataclass(frozen=True)
class Feedback:
    """gait_node's contact feedback settings: the controller's, ``feedback_source`` and
    ``feedback_effort_threshold`` (N*m; 0: the analysis's default)."""

    settings: FeedbackSettings
    source: str = "contacts"
    effort_threshold: float = 0.0


@dataclass(frozen=True)
class Stack:
    """The robot, gait and simulator settings a trial runs with (``feedback`` None: the
    open-loop gait)."""

    robot: RobotDescription
    gait: GaitParams
    rate_hz: float
    config: SimConfig
    feedback: Feedback | None = None

    @property
    def topics(self) -> dict:
        """The stack's topics as :data:`TOPICS` gives them, ``feedback/state`` with
        feedback on."""
        return {**TOPICS, **FEEDBACK_TOPICS} if self.feedback else TOPICS

    @property
    def max_sim_time_ns(self) -> int:
        return round(self.config.max_sim_time * 1e9)


def build_stack(trial: TrialSpec, params: str | Path | None = None) -> Stack:
    """The stack of ``trial`` over the params file ``params`` (default: the installed
    ``config/matter_transport.yaml``), bridge pacing lock-step; raises ConfigError naming
    the setting."""
    params = Path(params or config_file("matter_transport.yaml"))
    gait_values, config = _params_file(*_file_stamp(params))
    values = {**gait_values, **dict(trial.gait_overrides)}
    gait = GaitParams(**{name: values[name] for name in GaitParams.__dataclass_fields__
                         if name in values})
    robot_config = values.get("robot_config") or None
    robot = _robot(trial.n_modules, robot_config,
                   _file_stamp(Path(robot_config or config_file("robot.yaml"))),
                   _file_stamp(config_file("motors.yaml")))
    try:
        check_gait_params(gait, robot)
        feedback = feedback_of(values, robot, gait.vertical_amplitude)
    except ValueError as err:
        raise ConfigError(f"gait {trial.gait}, N = {trial.n_modules}: {err}") from None
    rate_hz = float(values.get("rate_hz", 100.0))
    terrain = replace(config.terrain, rugosity=trial.rugosity, seed=trial.seed,
                      distribution=trial.distribution).validate()
    # bringup --periods; from the start line a trial also has period_cap periods to reach
    # it (the session's monitor ends it earlier: _Watch)
    caps = 2 if trial.measure_from == PAD_EXIT and not trial.reference else 1
    duration = round(gait.ramp_time + caps * trial.period_cap * gait.period, 6)
    config = replace(config, terrain=terrain, terrain_file="", pacing="lockstep",
                     command_rate=rate_hz, max_sim_time=duration)
    return Stack(robot, gait, rate_hz, config, feedback)


def _file_stamp(path: Path) -> tuple[str, int, int]:
    """``(path, modification time ns, size)`` of a file, so a cache of what was parsed from
    it misses once the file changes (a missing file: the parser says so)."""
    try:
        stat = path.stat()
    except OSError:
        return str(path), -1, -1
    return str(path), stat.st_mtime_ns, stat.st_size


# A sweep's worker builds every trial's stack from the same files: parsing them (the params
# file twice, robot.yaml, motors.yaml) cost 12 ms a trial, a tenth of an N = 3 trial's cost
# beyond its physics, so each is parsed once per process and version of the file.
@lru_cache(maxsize=8)
def _params_file(path: str, mtime_ns: int, size: int) -> tuple[dict, SimConfig]:
    """gait_node's parameter values and the bridge's settings in the params file ``path``
    (the values are shared: callers copy before changing them)."""
    gait_values = node_parameters(path, GAIT_NODE)
    return gait_values, read_params_file(path)[2]


@lru_cache(maxsize=32)
def _robot(n_modules: int, robot_config: str | None, *file_stamps) -> RobotDescription:
    """load_robot(n_modules, robot_config); ``file_stamps`` of the files it reads key the
    cache."""
    return load_robot(n_modules, robot_config)


def feedback_of(values: dict, robot: RobotDescription,
                open_loop_amplitude: float) -> Feedback | None:
    """The contact feedback of gait_node's parameter ``values`` (its defaults where one is
    missing) for a gait of A_v ``open_loop_amplitude``, None when ``feedback`` is off;
    ValueError as gait_node refuses it."""
    if not values.get("feedback", False):
        return None
    settings = FeedbackSettings(**{name: values[f"feedback_{name}"]
                                   for name in FeedbackSettings.__dataclass_fields__
                                   if f"feedback_{name}" in values})
    check_feedback_settings(settings, body_pitch_limit(robot), open_loop_amplitude)
    return Feedback(settings, values.get("feedback_source", "contacts"),
                    float(values.get("feedback_effort_threshold", 0.0)))


# Every trial's bag has the same topics: their definitions and type hashes were read from
# the interface files for each trial (4 ms, 3 % of an N = 3 trial's cost beyond physics).
_installed_topic = lru_cache(maxsize=64)(installed_topic)


@lru_cache(maxsize=16)
def _description_message(robot: RobotDescription) -> bytes:
    """``robot_description`` of ``robot``, made once per robot in a process (1 ms)."""
    return string_message(robot.to_urdf())


def string_message(text: str) -> bytes:
    """A serialized std_msgs/String, padded with zeros to a multiple of 4 bytes as rclpy's
    serializer pads it."""
    data = text.encode("utf-8") + b"\x00"
    message = ENCAPSULATION + struct.pack("<I", len(data)) + data
    return message + bytes(-len(message) % 4)


class TrialBag:
    """The bag of one trial: a channel per topic of :data:`TOPICS` and a sequence number per
    publisher, as the recorder writes them; every message also goes to :attr:`collector`.

    Messages wait and go to the writer and the collector about :data:`BATCH` at a time
    (:meth:`write_batch`, and at :meth:`close`) as tables of rows
    (:class:`~mt_robot.bag.writer.MessageRows`), each message keeping its place in the
    order of publication. The frequent ones are laid out together by the source that holds
    their values (:meth:`lay_out`), so a topic's messages come either all from a source or
    all by :meth:`write`. One at a time, each message cost the trial a few calls with their
    code cold after a physics step (the writer alone 7 us a message with mcap's Writer);
    handing the writer, the sequence numbers and the collector a table at a time instead
    of a message at a time took 3 ms off an N = 3 trial of 3433 messages (its cost beyond
    raw stepping 34.3 -> 31.4 ms, medians of three A/B runs of 15 pairs).

    A batch has a fixed cost of about 1 ms besides its messages' (numpy's per-call cost on
    each table, the chunk's indexes, caches gone cold between physics steps), so batches
    are large. A trial publishes 380 messages a second of sim time (two a tick at 100 Hz,
    three a state sample at 60 Hz): one of up to 21 s (10 periods after the ramp) writes
    them all at :meth:`close`, a few MB of rows. At 1024, the N = 3 trial of 3433
    messages wrote four batches and cost 4.5 ms more (median of 40 paired runs), an N = 3
    reference trial of 40 periods 36 ms more (4 paired runs).
    """

    BATCH = 8192   # messages

    def __init__(self, directory: Path, topics: dict = TOPICS, file_name: str | None = None):
        self.directory = Path(directory)
        self.writer = BagWriter(directory, file_name)
        self.topics = topics
        self.collector = RunCollector({name: spec[0] for name, spec in topics.items()})
        self._channels = {}
        for name, (type_name, publishers, qos) in topics.items():
            topic = _installed_topic(name, type_name, tuple(qos for _ in publishers))
            self._channels[name] = self.writer.add_topic(topic)
        self._sequence = {(name, node): 0 for name, spec in topics.items() for node in spec[1]}
        self._first_publisher = {name: spec[1][0] for name, spec in topics.items()}
        self._count = 0   # messages waiting
        self._written: list[tuple[int, str, bytes, int, str | None]] = []   # by write()
        self._sources: list = []
        self._laid_out: set[str] = set()

    def write(self, name: str, data: bytes, time_ns: int, publisher: str | None = None) -> None:
        """Message ``data`` on topic ``name`` published at sim time ``time_ns`` by
        ``publisher`` (default: the topic's first publisher)."""
        if name in self._laid_out:
            raise ValueError(f"{name}: its messages come from a source of lay_out")
        self._written.append((self._count, name, data, time_ns, publisher))
        self._count += 1

    def reserve(self, count: int) -> int:
        """Places for ``count`` messages published now by a source of :meth:`lay_out`, in
        its topics' order; returns the first."""
        self._count += count
        return self._count - count

    def write_batch(self) -> None:
        """Write the waiting messages if they are :data:`BATCH` or more (call it where every
        source of :meth:`lay_out` has the values of the places it reserved)."""
        if self._count >= self.BATCH:
            self._write_pending()

    def lay_out(self, source):
        """Register and return ``source``: its ``topics`` are published through
        :meth:`reserve`, and its ``take()`` returns, by topic, the places, stamps (ns) and
        table of rows of the messages since its last call."""
        self._sources.append(source)
        self._laid_out.update(source.topics)
        return source

    def _write_pending(self) -> None:
        tables = []
        for source in self._sources:
            for name, (places, stamps, rows) in source.take().items():
                key = (name, self._first_publisher[name])
                first = self._sequence[key] + 1
                self._sequence[key] += len(places)
                tables.append((name, MessageRows(self._channels[name], rows, stamps, stamps,
                                                 np.arange(first, first + len(places)),
                                                 places)))
        for place, name, data, time_ns, publisher in self._written:
            key = (name, publisher or self._first_publisher[name])
            self._sequence[key] += 1
            tables.append((name, MessageRows.single(self._channels[name], data, time_ns,
                                                    time_ns, self._sequence[key], place)))
        self.writer.write_batch([table for _, table in tables])
        for name, table in tables:
            self.collector.add(name, table.rows, table.log_times)
        self._written, self._count = [], 0

    def close(self) -> None:
        self._write_pending()
        self.writer.close()


@dataclass(frozen=True)
class SimResult:
    """How a simulation went: outcome, gait start and last sim time (ns), the bridge's
    trial summary, what the analysis reads from the bag, and the terrain's load at each
    state publication (:class:`TerrainLoad`; the simulator's alone, not in the bag)."""

    outcome: str
    start_ns: int
    end_ns: int
    summary: TrialSummary
    run: RunData
    terrain_load: "TerrainLoad"


class TerrainLoad:
    """The weight the terrain carries on the feet (lower legs and feet, all legs) and on
    the rest of the robot (:meth:`~mt_sim_bridge.sim.world.World.vertical_load`), N, at
    each state publication: where the robot rests on the blocks besides its feet."""

    def __init__(self):
        self._rows = array("d")

    def sample(self, stamp_ns: int, world) -> None:
        """The load at the state just published (no pybullet call)."""
        self._rows.append(stamp_ns)
        self._rows.extend(world.vertical_load())

    def body_share(self, from_ns: int | None) -> float | None:
        """The rest of the robot's share of the vertical load summed over the samples from
        ``from_ns`` on (None: none there, or no load)."""
        if from_ns is None:
            return None
        rows = np.frombuffer(self._rows, dtype=float).reshape(-1, 3)
        feet, body = rows[rows[:, 0] >= from_ns, 1:].sum(axis=0)
        return float(body / (feet + body)) if feet + body > 0 else None


class _Feedback:
    """gait_node's contact feedback: the newest measured sample, the controller driving the
    runner, and ``feedback/state``."""

    def __init__(self, stack: Stack, bag: TrialBag):
        robot, feedback = stack.robot, stack.feedback
        self.bag = bag
        self.loop = GaitFeedback(feedback.settings, 2 * robot.n_modules, stack.gait)
        self.source = ContactSource(feedback.source, robot.leg_names, feedback.effort_threshold,
                                    robot.to_urdf() if feedback.source == "effort" else "")
        self.topic = f"/{self.source.topic}"
        self.latest, self.reader = LatestContacts(), JointStateReader()
        self.state = JointStateFrames((*robot.leg_names, *STATE_NAMES), ("position",))

    def receive(self, name: str, data: bytes) -> None:
        """A message the bridge published: the source topic's contacts are stored with its
        stamp, as the node's subscription stores them."""
        if name == self.topic:
            message = self.reader.read(data)
            contacts = self.source.contacts(message.names, message.position, message.effort)
            if contacts is not None:
                self.latest.put(message.stamp_ns * 1e-9, contacts)

    def tick(self, runner: GaitRunner, now_ns: int, intended) -> TickResult:
        """One tick of the controller (it may change ``runner``'s A_v)."""
        now = now_ns * 1e-9
        return self.loop.tick(runner, now, intended, self.latest.get(now))

    def publish_state(self, now_ns: int) -> None:
        self.bag.write(FEEDBACK_STATE, self.state.pack(now_ns, self.loop.state_values()),
                       now_ns)


class _Gait:
    """gait_node's ticks: the runner, its autostart, the contact feedback and the per-tick
    messages (laid out when the bag writes them, :class:`_LaidOut`)."""

    TOPICS = ("/joint_commands", "/contacts/intended")

    def __init__(self, stack: Stack, bag: TrialBag):
        self.robot, self.bag = stack.robot, bag
        self.runner = GaitRunner(stack.robot, stack.gait)
        self.commands = JointStateFrames(stack.robot.joint_names, ("position", "velocity"))
        self.contacts = JointStateFrames(stack.robot.leg_names, ("position",))
        self._ticks = _LaidOut(bag, self.TOPICS, self._pack)
        joints = len(stack.robot.joint_names)
        self._field_ends = (joints, 2 * joints)   # of positions and velocities in a row
        self.feedback = _Feedback(stack, bag) if stack.feedback else None
        self.start_ns: int | None = None

    def publish_parameters(self, time_ns: int) -> None:
        self.bag.write("/gait_parameters",
                       string_message(json.dumps(self.runner.parameters_document())),
                       time_ns)

    def tick(self, now_ns: int) -> GaitSample:
        """One tick at clock value ``now_ns``: the joint command and intended contacts
        published; returns the sample they hold."""
        if self.start_ns is None and now_ns > 0:   # autostart at the first tick with t > 0
            self.start_ns = now_ns
            self.runner.start(now_ns * 1e-9)
            self.publish_parameters(now_ns)
        sample = self.runner.sample(now_ns * 1e-9)
        if self.feedback is not None and self.runner.running:   # as gait_node's tick
            result = self.feedback.tick(self.runner, now_ns, sample.contacts)
            if result.changed:
                self.publish_parameters(now_ns)
            if result.updated:
                self.feedback.publish_state(now_ns)
        self._ticks.add(now_ns, sample.positions.tolist() + sample.velocities.tolist()
                        + sample.contacts.tolist())
        return sample

    def _pack(self, stamps: list[int], values: np.ndarray) -> tuple[np.ndarray, ...]:
        """The joint commands and intended contacts of the ticks at ``stamps``, a row of
        ``values`` each: positions, velocities, contacts (1.0 and 0.0)."""
        positions, velocities, contacts = np.split(values, self._field_ends, axis=1)
        return (self.commands.pack_rows(stamps, positions, velocities),
                self.contacts.pack_rows(stamps, contacts))


def simulate(trial: TrialSpec, stack: Stack, bag_dir: Path,
             file_name: str | None = None) -> SimResult:
    """Run ``trial`` with ``stack`` and write its bag to ``bag_dir`` (created), in the file
    ``file_name`` (default: rosbag2's name in that folder)."""
    robot, config = stack.robot, stack.config
    with ExitStack() as cleanup:   # the session, then the bag, closed however it ends
        bag = TrialBag(bag_dir, stack.topics, file_name)
        cleanup.callback(bag.close)
        session = SimSession(robot, config, config.load_terrain())
        cleanup.callback(session.close)
        frames = StateFrames(robot)
        command = JointTargets.before_any_message(len(robot.joint_names))
        gait = _Gait(stack, bag)
        urdf = _description_message(robot)
        for node in (GAIT_NODE, BRIDGE):
            bag.write("/robot_description", urdf, 0, node)
        gait.publish_parameters(0)
        bag.write("/sim_settings", string_message(
            settings_document(config, session.terrain, robot)), 0)
        watch = _Watch(trial, stack, session)
        load = TerrainLoad()
        # with feedback on, gait_node takes the state messages one by one
        states = _LaidOut(bag, STATE_TOPICS, frames.pack_readings) if gait.feedback is None \
            else None

        def publish_state() -> None:
            if states is not None:
                states.add(session.time_ns, reading_values(session.world.state_reading()))
                return
            for name, data in zip(STATE_TOPICS,   # gait_node's feedback takes one of them
                                  frames.state_messages(session.world, session.time_ns)):
                bag.write(name, data, session.time_ns)
                gait.feedback.receive(name, data)

        def publish_summary() -> TrialSummary:
            summary = session.summary(stack.gait.period)
            bag.write("/trial_summary", string_message(summary_document(summary)),
                      session.time_ns)
            return summary

        publish_state()
        publish_summary()
        while not session.finished():
            if session.command_due():   # the bridge holds the clock until the tick's command
                starting = gait.start_ns is None
                # gait_node's command names every joint, so the bridge's CommandFilter
                # replaces the command in force with its values (decoded from the bytes: the
                # same float64 numbers); a non-finite one, which the filter refuses, makes
                # the world raise. Decoding and merging cost 17 to 25 us a tick (N = 3 to 8),
                # 16 to 22 ms of a 9 s trial.
                sample = gait.tick(session.time_ns)
                command = JointTargets(sample.positions, sample.velocities, session.time_ns)
                if starting and gait.start_ns is not None:   # as the bridge on gait_parameters
                    session.trial.set_steady_from(gait.start_ns * 1e-9 + stack.gait.ramp_time)
            if session.advance(command):
                publish_state()
                watch.sample(session, gait.start_ns)
                load.sample(session.time_ns, session.world)
                bag.write_batch()
        if session.command_due():   # gait_node sees the last clock value too
            gait.tick(session.time_ns)
        publish_state()             # the bridge's end of trial: the state once more
        summary = publish_summary()
        outcome = session.trial_outcome()
        outcome, end_ns = STALLED if outcome == COMPLETED else outcome, session.time_ns
    return SimResult(outcome, gait.start_ns or 0, end_ns, summary,
                     bag.collector.run_data(bag_dir), load)


class _LaidOut:
    """Messages of ``topics`` whose values are kept, a row of floats per publication, until
    the bag writes them, then laid out together by ``pack(stamps, table)`` (a table of rows
    per topic). Packing a tick's two messages at once cost 4 to 9 us, a state
    publication's 10 us (6 ms of an N = 3 trial, more with the code cold after physics
    steps). The values go into one flat array as they come, while their objects are fresh
    in the cache: kept as pybullet's tuples and the gait's arrays until the batch, reading
    and freeing them cost an N = 3 trial 7 ms more (its cost beyond raw stepping 43.2 ->
    36.3 ms, medians of 8 interleaved processes of 5 pairs)."""

    def __init__(self, bag: TrialBag, topics: tuple[str, ...], pack):
        self.bag, self.topics, self.pack = bag, topics, pack
        self._places: list[int] = []
        self._stamps: list[int] = []
        self._values = array("d")
        bag.lay_out(self)

    def add(self, stamp_ns: int, values: list[float]) -> None:
        """The messages of the row ``values``, published at ``stamp_ns``."""
        self._places.append(self.bag.reserve(len(self.topics)))
        self._stamps.append(stamp_ns)
        self._values.fromlist(values)   # 2 against 2.9 us for a reading by extend()

    def take(self) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """The places, stamps and rows of the messages added since the last call, by
        topic."""
        if not self._stamps:
            return {}
        values = np.frombuffer(self._values, dtype=float).reshape(len(self._stamps), -1)
        tables = self.pack(self._stamps, values)
        places, stamps = np.array(self._places), np.array(self._stamps, dtype=np.int64)
        self._places, self._stamps, self._values = [], [], array("d")
        return {name: (places + k, stamps, rows)
                for k, (name, rows) in enumerate(zip(self.topics, tables))}


def summary_document(summary: TrialSummary) -> str:
    """The JSON text the bridge latches on ``trial_summary`` (no command is ever rejected
    here)."""
    return json.dumps({**summary.as_dict(), "rejected_commands": 0, "last_rejection": ""})


class _Watch:
    """Has the session, at the first state sample after the gait's start, also watch for
    the largest distance, counted from the start position the analysis takes (the odometry
    interpolated at the gait's start time), or with ``pad_exit`` from the start line
    beyond it (:mod:`mt_robot.analysis.stretch`). Then the trial has ``period_cap``
    periods after the start ramp to reach the line, and ``period_cap`` periods from the
    time the head crosses it (linear between samples, as the analysis finds it); the watch
    judges the run-up's end itself, after looking for the crossing, so a sample that
    crosses the line is never the one that stalls the trial. A reference trial keeps the
    session's own monitor: it runs all its periods."""

    def __init__(self, trial: TrialSpec, stack: Stack, session: SimSession):
        self.distance = None if trial.reference else max(trial.distances)
        self.pad_exit = trial.measure_from == PAD_EXIT
        self.cap = trial.period_cap * stack.gait.period   # s
        self.run_up_end = stack.config.max_sim_time - self.cap   # s: the ramp and the cap
        self.line: float | None = None   # x of the start line until the head crosses it
        self._previous = (session.time_ns, session.world.base_xy()[0])

    def sample(self, session: SimSession, start_ns: int | None) -> None:
        """The state sample just published (``start_ns``: the gait's start, None before)."""
        if (self.distance is None and self.line is None) or session.outcome.outcome is not None:
            return
        # the position the state messages published (read once per step)
        x, y, _ = session.world.state_reading().base_position
        now, (before, x_before) = session.time_ns, self._previous
        self._previous = (now, x)
        if start_ns is None:
            return
        if self.distance is not None:   # the first sample since the gait's start
            x0 = float(np.interp(start_ns, [before, now], [x_before, x]))
            offset = 0.0
            if self.pad_exit:
                # the pad as the analysis reads it from the bag's sim_settings
                offset = pad_exit_distance(flat_pad(session.terrain.settings()),
                                           _foot_reach(session.robot), x0, 1.0)
                self.line = x0 + offset
            session.watch_arrival(offset + self.distance, x0)   # fed from now on
            self.distance = None
        elif x >= self.line:   # the crossing: period_cap periods from it
            crossing = before + (self.line - x_before) / (x - x_before) * (now - before)
            session.outcome.deadline = crossing * 1e-9 + self.cap
            self.line = None
        elif now * 1e-9 >= self.run_up_end:   # the run-up's cap: stalled before the line
            session.outcome.deadline = self.run_up_end
        else:
            return
        session.outcome.update(now * 1e-9, x, y, (session.world.lowest_up_z(),))  # this one too


@lru_cache(maxsize=16)
def _foot_reach(robot: RobotDescription) -> float:
    """:func:`~mt_robot.analysis.stretch.foot_reach` of ``robot``, once per robot in a
    process (its URDF made and parsed: 1 to 3 ms)."""
    return foot_reach(robot.to_urdf(), tuple(robot.leg_names))
