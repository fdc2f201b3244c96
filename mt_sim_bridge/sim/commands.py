"""Joint commands for the simulated robot (pure: no rclpy).

:class:`CommandFilter` checks an incoming ``joint_commands`` message (its name, position,
velocity and stamp fields, or its serialized bytes) and merges it into the command in
force; a bad message is rejected whole with the reason, so the world keeps the last good
command.
:class:`LockstepSchedule` says at which sim times a command falls due, so lock-step pacing
waits exactly where the commanding node's timer fires.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from mt_robot.common import checks
from mt_robot.ros.wire import JointStateReader


#: How far after the sim clock a command's stamp may be: a commander on sim time stamps
#: with the /clock value it last received, never after it.
MAX_LEAD_NS = 1_000_000_000


class BadCommand(ValueError):
    """A joint command was rejected; the message says why."""


@dataclass(frozen=True)
class JointTargets:
    """The command in force: positions and velocities (description order) and the stamp
    (sim time, ns) of the message that last changed it (-1 before any message)."""

    positions: np.ndarray
    velocities: np.ndarray
    stamp_ns: int

    @classmethod
    def before_any_message(cls, n_joints: int) -> "JointTargets":
        """The bridge's command before any message: every joint at 0."""
        return cls(np.zeros(n_joints), np.zeros(n_joints), -1)


class CommandFilter:
    """Validates joint commands for the actuated joints ``joint_names``.

    A message may name any subset of the joints, in any order, each at most once;
    ``position`` must have one finite value per name; ``velocity`` is optional (empty, or one
    finite value per name; joints without one get 0). Joints the message does not name keep
    their command.
    """

    def __init__(self, joint_names: Sequence[str]):
        self.joint_names = list(joint_names)
        self._index = {name: k for k, name in enumerate(self.joint_names)}
        self.command = JointTargets.before_any_message(len(self.joint_names))
        self.rejected = 0
        self._reader = JointStateReader()
        # The last name list that passed its checks and its indices: a commander sends the
        # same names every time, and the reader returns the same tuple for them.
        self._names: tuple[str, ...] | None = None
        self._indices = np.zeros(0, dtype=int)

    def accept(self, names: Sequence[str], positions: Sequence[float],
               velocities: Sequence[float], stamp_ns: int) -> JointTargets:
        """Merge a message into the command in force and return it; raise
        :class:`BadCommand` (and count it) if the message is invalid."""
        try:
            indices, pos, vel = self._check(names, positions, velocities)
        except BadCommand:
            self.rejected += 1
            raise
        new_positions = self.command.positions.copy()
        new_velocities = self.command.velocities.copy()
        new_positions[indices] = pos
        new_velocities[indices] = vel
        self.command = JointTargets(new_positions, new_velocities, int(stamp_ns))
        return self.command

    def accept_serialized(self, data: bytes, now_ns: int | None = None) -> JointTargets:
        """:meth:`accept` for a serialized (CDR) JointState; a malformed one is a
        :class:`BadCommand` too, and so is one stamped more than :data:`MAX_LEAD_NS` after
        sim time ``now_ns`` (if given): its commander is on another clock (use_sim_time
        off: the wall clock, 1.8e9 s), and lock-step, which waits for a command stamped for
        the current time, would take it as current at every step and run free."""
        try:
            msg = self._reader.read(data)
        except ValueError as err:
            self.rejected += 1
            raise BadCommand(f"malformed message: {err}") from None
        if now_ns is not None and msg.stamp_ns - now_ns > MAX_LEAD_NS:
            self.rejected += 1
            raise BadCommand(f"stamped t = {msg.stamp_ns * 1e-9:.3f} s, "
                             f"{(msg.stamp_ns - now_ns) * 1e-9:.3f} s after the sim clock "
                             f"(t = {now_ns * 1e-9:.3f} s): is its commander on use_sim_time?")
        return self.accept(msg.names, msg.position, msg.velocity, msg.stamp_ns)

    def _check(self, names, positions, velocities):
        indices = self._indices_of(names)
        try:
            positions = np.asarray(positions, dtype=float)
            velocities = np.asarray(velocities, dtype=float)
        except (TypeError, ValueError):
            raise BadCommand("a position or velocity is not a number") from None
        if positions.shape != indices.shape:
            raise BadCommand(f"{positions.size} positions for {indices.size} names")
        if velocities.size and velocities.shape != indices.shape:
            raise BadCommand(f"{velocities.size} velocities for {indices.size} names")
        if not all_finite(positions, velocities):
            raise BadCommand(_not_finite(names, positions, velocities))
        return indices, positions, (velocities if velocities.size else 0.0)

    def _indices_of(self, names) -> np.ndarray:
        """The description indices of ``names``; :class:`BadCommand` unless each is a joint
        named once."""
        names = tuple(names)
        if names is self._names or names == self._names:
            return self._indices
        if not names:
            raise BadCommand("no joint names")
        unknown = [name for name in names if name not in self._index]
        if unknown:
            raise BadCommand(f"unknown joint(s) {unknown}")
        if len(set(names)) != len(names):
            raise BadCommand("a joint is named twice")
        self._names = names
        self._indices = np.array([self._index[name] for name in names])
        return self._indices


def _not_finite(names, positions: np.ndarray, velocities: np.ndarray) -> str:
    """The vocabulary's refusal of the first value that is not finite (there is one),
    naming its joint."""
    field, name, value = next(
        (field, name, value)
        for field, values in (("position", positions), ("velocity", velocities))
        for name, value in zip(names, values.tolist()) if not checks.FINITE.test(value))
    return checks.not_allowed(f"{field} of {name}", value, checks.FINITE.allowed)


def all_finite(*arrays: np.ndarray) -> bool:
    """True if every value of the float ``arrays`` is finite (for the few dozen values of a
    command, plain floats are quicker than numpy's reductions)."""
    return all(math.isfinite(value) for array in arrays for value in array.tolist())


class LockstepSchedule:
    """When a ticker of ``rate`` Hz on the sim clock fires.

    gait_node ticks on the grid ``k * T`` of its clock (``mt_robot.ros.clock_ticker``, with the
    semantics of an rcl timer created at sim time 0: every node is created before it has
    received a /clock message): at the first clock value at or after each multiple of
    ``T``, dropping missed periods. The period in ns is computed as the ticker does
    (``round(1e9 / rate)``), so the grid is the same to the nanosecond.
    """

    def __init__(self, rate: float):
        self.period_ns = round(1e9 / rate)

    def due(self, previous_ns: int, now_ns: int) -> bool:
        """True if a tick falls in ``(previous_ns, now_ns]``, i.e. the timer fires when the
        clock moves from ``previous_ns`` to ``now_ns``."""
        return now_ns // self.period_ns > previous_ns // self.period_ns


class Throttle:
    """Allows an action at most once per ``interval`` seconds of wall time."""

    def __init__(self, interval: float, clock=time.monotonic):
        self.interval = interval
        self._clock = clock
        self._last = -math.inf

    def ready(self) -> bool:
        """True (and restart the interval) if ``interval`` has passed since the last True."""
        now = self._clock()
        if now - self._last < self.interval:
            return False
        self._last = now
        return True
