"""The bridge's pacing policy and trial timing (pure: no rclpy).

``sim_bridge_node``'s physics loop asks :class:`Pacer` before every control step what to do
next, and does it: step now, sleep first (``realtime``), wait for a joint command, or stand
still while paused, republishing ``/clock`` when it is due again. The pacer decides from the
pacing mode, the wall clock (injected, so the policy is tested without sleeping), sim time,
whether a commander (a ``joint_commands`` publisher) has been seen, whether the session
waits for a command (:meth:`mt_sim_bridge.sim.session.SimSession.must_wait`) and when
``/clock`` was last published.

Pacing modes: ``fast`` steps as fast as it can; ``realtime`` keeps sim time on the wall
clock, re-anchoring after a pause, a reset or a lag of more than :data:`REALTIME_MAX_LAG`
instead of racing to catch up; ``lockstep`` waits at every command tick for the command
stamped with that tick's time (the session says when). Whenever the bridge holds its clock
for a commander (lock-step, or ``wait_for_commander``), sim time stays at 0 until a
``joint_commands`` publisher has existed for :data:`COMMANDER_GRACE` s.

:class:`TrialTimer` measures the wall and CPU time the trial's real-time factor and CPU
factor count: from the first joint command (or the start, when the bridge does not hold its
clock for one), pauses excluded.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable

#: Wall seconds between publications of /clock while the clock stands still (paused, or
#: waiting for a command), so a node that joins late still learns the time.
CLOCK_REPEAT = 0.05
#: Wall seconds a joint_commands publisher must have been seen before a bridge that waits
#: for its commander leaves sim time 0: the commander then surely saw the clock at 0, so
#: its tick grid starts there whether it takes its origin at creation or at its first
#: look at the clock.
COMMANDER_GRACE = 0.5
#: Wall seconds a wait for a command lasts before the bridge warns that none arrives.
LOCKSTEP_PATIENCE = 3.0
#: Realtime pacing re-anchors when it falls this many wall seconds behind.
REALTIME_MAX_LAG = 0.5

#: What the loop does next (:attr:`Decision.action`).
STEP, WAIT_FOR_COMMAND, PAUSED = "step", "wait_for_command", "paused"


def holds_for_commander(pacing: str, wait_for_commander: bool) -> bool:
    """Whether the clock waits for a commander before it runs: always in lock-step, in
    the other modes with ``wait_for_commander``."""
    return pacing == "lockstep" or wait_for_commander


@dataclass(frozen=True)
class Decision:
    """What the physics loop does next.

    ``STEP``: sleep ``seconds`` (realtime pacing; 0 otherwise), then advance one control
    step. ``WAIT_FOR_COMMAND`` and ``PAUSED``: the clock stands still; publish ``/clock``
    first if ``repeat_clock``, then wait at most ``seconds`` for a wake-up (a command, a
    service call, a parameter change) before asking again. ``waited``: wall seconds the
    clock has waited for a command so far; ``warn``: it waited longer than
    :data:`LOCKSTEP_PATIENCE` (set with ``repeat_clock`` only, at most every
    :data:`CLOCK_REPEAT` s).
    """

    action: str
    seconds: float = 0.0
    repeat_clock: bool = False
    waited: float = 0.0
    warn: bool = False


#: The decision of most control steps, made once.
STEP_NOW = Decision(STEP)


class Pacer:
    """Decides, control step by control step, how the bridge's clock runs.

    ``clock`` gives wall time in seconds (monotonic); ``publisher_count`` the number of
    ``joint_commands`` publishers, asked only while the clock waits for a commander at
    sim time 0. The loop reports every ``/clock`` publication with :meth:`clock_published`
    and a reset of the world with :meth:`reanchor`.
    """

    def __init__(self, publisher_count: Callable[[], int],
                 clock: Callable[[], float] = time.monotonic):
        self._publisher_count = publisher_count
        self._clock = clock
        self._clock_at = -math.inf      # wall time /clock was last published
        self._anchor: tuple[float, float] | None = None   # (wall, sim) realtime follows
        self._wait_began: float | None = None   # wall time the clock began waiting
        self._commander_seen: float | None = None   # wall time a commander appeared

    def clock_published(self) -> None:
        """``/clock`` was published now: the next repeat is due :data:`CLOCK_REPEAT` s
        later."""
        self._clock_at = self._clock()

    def reanchor(self) -> None:
        """Realtime pacing starts a new time line at the next step (after a reset)."""
        self._anchor = None

    def next(self, *, pacing: str, wait_for_commander: bool, paused: bool, started: bool,
             command_missing: bool, sim_time: float) -> Decision:
        """What to do next at sim time ``sim_time`` (s) with pacing mode ``pacing``:
        ``started``: a control step has run since the bridge began; ``command_missing``: the
        session must wait for a newer command before this step."""
        now = self._clock()
        if paused:
            self._anchor = self._wait_began = None
            return Decision(PAUSED, *self._repeat(now))
        ready = started or not holds_for_commander(pacing, wait_for_commander) \
            or self._commander_ready(now)
        if not ready or command_missing:
            return self._wait(now)
        self._wait_began = None
        if pacing != "realtime":
            self._anchor = None
            return STEP_NOW
        return self._pace_realtime(now, sim_time)

    def _repeat(self, now: float) -> tuple[float, bool]:
        """(seconds until /clock is due again, whether it is due now)."""
        due_at = self._clock_at + CLOCK_REPEAT
        return (CLOCK_REPEAT, True) if now >= due_at else (due_at - now, False)

    def _wait(self, now: float) -> Decision:
        if self._wait_began is None:
            self._wait_began = now
        waited = now - self._wait_began
        seconds, due = self._repeat(now)
        return Decision(WAIT_FOR_COMMAND, seconds, due, waited,
                        due and waited > LOCKSTEP_PATIENCE)

    def _commander_ready(self, now: float) -> bool:
        """Whether a commander has had a ``joint_commands`` publisher for
        :data:`COMMANDER_GRACE` s (without a break)."""
        if self._publisher_count() == 0:
            self._commander_seen = None
            return False
        if self._commander_seen is None:
            self._commander_seen = now
        return now - self._commander_seen >= COMMANDER_GRACE

    def _pace_realtime(self, now: float, sim_time: float) -> Decision:
        """Step when the wall clock reaches ``sim_time`` on the anchor's time line; a new
        anchor at the start and after a lag of more than :data:`REALTIME_MAX_LAG`."""
        if self._anchor is not None:
            wall, sim = self._anchor
            target = wall + (sim_time - sim)
            if now - target <= REALTIME_MAX_LAG:
                return Decision(STEP, target - now) if target > now else STEP_NOW
        self._anchor = (now, sim_time)
        return STEP_NOW


def counts_for_trial(pacing: str, wait_for_commander: bool, paused: bool,
                     commanded: bool) -> bool:
    """Whether wall time counts for the trial's real-time factor: not while paused, nor
    before the first joint command (``commanded``) while the bridge holds its clock for
    one."""
    return not paused and (commanded or not holds_for_commander(pacing, wait_for_commander))


class TrialTimer:
    """Wall and CPU time of a trial, lap by lap: each lap counts only if the previous one
    said so (the loop's state when the lap began decides)."""

    def __init__(self, wall: Callable[[], float] = time.perf_counter,
                 cpu: Callable[[], float] = time.process_time):
        self._wall, self._cpu = wall, cpu
        self._since: tuple[float, float] | None = None   # start of a counted lap

    def lap(self, counting: bool) -> tuple[float, float]:
        """(wall s, CPU s) since the previous lap if that one was counting, else (0, 0);
        the lap that begins now counts if ``counting``."""
        now = (self._wall(), self._cpu())
        since, self._since = self._since, now if counting else None
        if since is None:
            return 0.0, 0.0
        return now[0] - since[0], now[1] - since[1]
