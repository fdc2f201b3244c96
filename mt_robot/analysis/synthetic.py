"""Synthetic bags with bacs placed exactly: the ground truth for tests and benchmarks.

:func:`write_synthetic_bag` writes, through :class:`~mt_robot.bag.writer.BagWriter`, the
topics a simulated run records (``contacts/intended``, ``contacts/measured``,
``joint_states``, ``odom``, ``gait_parameters``, ``robot_description``, and with
``realistic`` also ``joint_commands`` and ``/clock``), all sampled on one time grid so
every bac boundary falls on a sample and the extracted bacs must equal the planned ones
exactly. Messages are serialized with rosbags (exact CDR, no padding garbage).

Timeline: the robot stands idle (every leg intended and measured down) until ``t0``; leg
k's bac of cycle c is intended on ``[t0 + c T + offset_k, ... + tau)`` with
``offset_k = T/4`` for left legs and ``3T/4`` for right legs (so each bac has swing on
both sides, for ``tau <= T / 2``); one period after the last cycle the robot stands idle
again. The measured contact of a
bac is ``[s + c1, s + c1 + tau_u)`` as planned (nothing for a lost bac), optionally
extended past the window (``overrun``) to exercise the carry-over rule. The body moves along
x at ``v_open`` times the fraction of the cycle's planned contact time (so lost bacs slow
it down); ``joint_states`` carries a lift effort of :data:`STANCE_EFFORT` in contact and
:data:`SWING_EFFORT` otherwise.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from mt_robot.analysis.bacs import Bac
from mt_robot.bag.qos import LATCHED, VOLATILE
from mt_robot.bag.topic import installed_topic
from mt_robot.bag.writer import BagWriter
from mt_robot.contract.description import load_robot

MS = 1_000_000
STANCE_EFFORT = 0.2   # N*m, far above the default threshold (~0.03 N*m for robot.yaml)
SWING_EFFORT = 0.005  # N*m


@dataclass(frozen=True)
class Placement:
    """What the leg does in one bac: onset delay ``c1`` and contact ``tau_u`` (ns; 0 =
    lost), and ``overrun``: how long the contact continues past the window's end."""

    c1: int = 0
    tau_u: int | None = None  # None: the rest of the window (tau - c1)
    overrun: int = 0


@dataclass(frozen=True)
class SyntheticRun:
    """The run to synthesize; every time is a multiple of ``step`` (ns)."""

    n_modules: int = 2
    period: int = 1000 * MS
    bac: int = 500 * MS        # tau, at most period / 2
    step: int = 10 * MS        # sample spacing of every topic
    cycles: int = 6
    idle: int = 500 * MS       # standing before t0 and after the last cycle
    v_open: float = 0.05       # m/s
    v_open_in_bag: bool = True  # put v_open into gait_parameters
    placements: dict[tuple[int, int], Placement] = field(default_factory=dict)
    realistic: bool = False    # also joint_commands and /clock

    @property
    def t0(self) -> int:
        return self.idle

    @property
    def gait_end(self) -> int:
        """End of the gait: one period after the last cycle, so every bac ends in swing."""
        return self.t0 + (self.cycles + 1) * self.period

    @property
    def end(self) -> int:
        return self.gait_end + self.idle

    def offset(self, leg_index: int) -> int:
        return self.period // 4 if leg_index % 2 == 0 else 3 * self.period // 4


def random_placements(run: SyntheticRun, loss: float, seed: int = 0) -> \
        dict[tuple[int, int], Placement]:
    """Placements with probability ``loss`` of a lost bac, else c1 and tau_u uniform on
    the sample grid (c1 + tau_u <= tau), for every leg and cycle."""
    rng = np.random.default_rng(seed)
    slots = run.bac // run.step
    result = {}
    for leg in range(2 * run.n_modules):
        for cycle in range(run.cycles):
            if rng.random() < loss:
                result[leg, cycle] = Placement(0, 0)
                continue
            c1 = int(rng.integers(0, slots)) * run.step
            tau_u = int(rng.integers(1, slots - c1 // run.step + 1)) * run.step
            result[leg, cycle] = Placement(c1, tau_u)
    return result


def planned_contacts(run: SyntheticRun, leg_index: int) -> list[tuple[int, int]]:
    """The contact intervals ``[on, off)`` of one leg during the gait, overruns included,
    merged where an overrun reaches the next planned contact."""
    intervals = []
    for cycle in range(run.cycles):
        start = run.t0 + cycle * run.period + run.offset(leg_index)
        placement = run.placements.get((leg_index, cycle), Placement())
        tau_u = run.bac - placement.c1 if placement.tau_u is None else placement.tau_u
        if tau_u:
            on = start + placement.c1
            intervals.append((on, on + tau_u + placement.overrun))
    merged: list[tuple[int, int]] = []
    for on, off in sorted(intervals):
        if merged and on <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], off))
        else:
            merged.append((on, off))
    return merged


def expected_bacs(run: SyntheticRun) -> list[Bac]:
    """The bacs the analysis must extract, sorted like :func:`extract_bacs` sorts them.

    Each bac's window is measured against the leg's planned contacts, so a contact that
    overruns its bac is carried into the later bacs it reaches (``c1 = 0`` there)."""
    robot = load_robot(run.n_modules)
    bacs = []
    for leg_index, leg in enumerate(robot.leg_names):
        contacts = planned_contacts(run, leg_index)
        for cycle in range(run.cycles):
            start = run.t0 + cycle * run.period + run.offset(leg_index)
            end = start + run.bac
            overlaps = [(max(on, start), min(off, end)) for on, off in contacts
                        if on < end and off > start]
            tau_u = sum(off - on for on, off in overlaps)
            bacs.append(Bac(leg, leg_index, cycle, start, run.bac,
                            overlaps[0][0] - start if overlaps else None, tau_u))
    bacs.sort(key=lambda bac: (bac.start, bac.leg_index))
    return bacs


def signals(run: SyntheticRun) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(stamps, intended, contact, x)``: the sample times (ns), intended and actual
    contact (samples x legs, bool) and the body's x position (m)."""
    stamps = np.arange(0, run.end + 1, run.step, dtype=np.int64)
    n_legs = 2 * run.n_modules
    gait = (stamps >= run.t0) & (stamps < run.gait_end)
    intended = np.repeat(~gait[:, None], n_legs, axis=1)
    contact = intended.copy()
    speed = np.zeros(len(stamps))
    for leg in range(n_legs):
        for cycle in range(run.cycles):
            start = run.t0 + cycle * run.period + run.offset(leg)
            intended[(stamps >= start) & (stamps < start + run.bac), leg] = True
        for on, off in planned_contacts(run, leg):
            contact[(stamps >= on) & (stamps < off), leg] = True
    in_cycle = (stamps - run.t0) // run.period
    for cycle in range(run.cycles):
        planned = [run.placements.get((leg, cycle), Placement()) for leg in range(n_legs)]
        share = sum(run.bac - p.c1 if p.tau_u is None else p.tau_u for p in planned) \
            / (n_legs * run.bac)
        speed[gait & (in_cycle == cycle)] = run.v_open * share
    x = np.concatenate(([0.0], np.cumsum(speed[:-1] * run.step / 1e9)))
    return stamps, intended, contact, x


def write_synthetic_bag(directory: str | Path, run: SyntheticRun) -> Path:
    """Write the bag of ``run`` into the new folder ``directory``; return the folder."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    robot = load_robot(run.n_modules)
    legs, joints = robot.leg_names, robot.joint_names
    lift_columns = [joints.index(name) for name in robot.lift_joint_names]
    stamps, intended, contact, x = signals(run)

    def serialize(msg, type_name: str) -> bytes:
        return bytes(store.serialize_cdr(msg, type_name))

    def header(t: int, frame: str = ""):
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=int(t // 10**9),
                                                       nanosec=int(t % 10**9)),
            frame_id=frame)

    def joint_state(t: int, names, position, effort, velocity=()):
        return serialize(types["sensor_msgs/msg/JointState"](
            header=header(t), name=list(names), position=np.asarray(position, dtype=float),
            velocity=np.asarray(velocity, dtype=float), effort=np.asarray(effort, dtype=float)),
            "sensor_msgs/msg/JointState")

    def string(text: str) -> bytes:
        return serialize(types["std_msgs/msg/String"](data=text), "std_msgs/msg/String")

    with BagWriter(directory) as writer:
        def channel(name, type_name, qos=(VOLATILE,)):
            return writer.add_topic(installed_topic(name, type_name, qos))

        gait = {"period": run.period / 1e9, "duty_factor": run.bac / run.period,
                "bac_duration": run.bac / 1e9, "direction": 1, "n_modules": run.n_modules,
                "running": True, "start_time": run.t0 / 1e9,
                "joint_names": joints, "leg_names": legs}
        if run.v_open_in_bag:
            gait["v_open"] = run.v_open
        writer.write(channel("/robot_description", "std_msgs/msg/String", (LATCHED,)),
                     string(robot.to_urdf()), 0)
        writer.write(channel("/gait_parameters", "std_msgs/msg/String", (LATCHED,)),
                     string(json.dumps(gait)), 0)
        intended_ch = channel("/contacts/intended", "sensor_msgs/msg/JointState")
        measured_ch = channel("/contacts/measured", "sensor_msgs/msg/JointState")
        states_ch = channel("/joint_states", "sensor_msgs/msg/JointState")
        odom_ch = channel("/odom", "nav_msgs/msg/Odometry")
        if run.realistic:
            commands_ch = channel("/joint_commands", "sensor_msgs/msg/JointState")
            clock_ch = channel("/clock", "rosgraph_msgs/msg/Clock")
        zeros = np.zeros(len(joints))
        for i, t in enumerate(stamps.tolist()):
            if run.realistic:
                writer.write(clock_ch, serialize(types["rosgraph_msgs/msg/Clock"](
                    clock=header(t).stamp), "rosgraph_msgs/msg/Clock"), t)
                writer.write(commands_ch, joint_state(t, joints, zeros, (), zeros), t)
            writer.write(intended_ch, joint_state(t, legs, intended[i].astype(float), ()), t)
            force = np.where(contact[i], 2.0, 0.0)
            writer.write(measured_ch, joint_state(t, legs, contact[i].astype(float), force), t)
            effort = zeros.copy()
            effort[lift_columns] = np.where(contact[i], STANCE_EFFORT, SWING_EFFORT)
            writer.write(states_ch, joint_state(t, joints, zeros, effort, zeros), t)
            odom = types["nav_msgs/msg/Odometry"](
                header=header(t, "odom"), child_frame_id="base_link",
                pose=types["geometry_msgs/msg/PoseWithCovariance"](
                    pose=types["geometry_msgs/msg/Pose"](
                        position=types["geometry_msgs/msg/Point"](x=float(x[i]), y=0.0, z=0.0),
                        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                          w=1.0)),
                    covariance=np.zeros(36)),
                twist=types["geometry_msgs/msg/TwistWithCovariance"](
                    twist=types["geometry_msgs/msg/Twist"](
                        linear=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                        angular=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36)))
            writer.write(odom_ch, serialize(odom, "nav_msgs/msg/Odometry"), t)
    return Path(directory)
