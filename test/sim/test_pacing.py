"""mt_sim_bridge.sim.pacing: the bridge's pacing policy on an injected wall clock (no
sleeping), and the trial's wall and CPU timing."""
from __future__ import annotations

import math

import pytest

from mt_sim_bridge.sim.pacing import (CLOCK_REPEAT, COMMANDER_GRACE, LOCKSTEP_PATIENCE, PAUSED,
                                      REALTIME_MAX_LAG, STEP, WAIT_FOR_COMMAND, Pacer,
                                      TrialTimer, counts_for_trial)


def just_below(x: float) -> float:
    return math.nextafter(x, -math.inf)


def just_above(x: float) -> float:
    return math.nextafter(x, math.inf)


class Stage:
    """A wall clock set by hand and a count of joint_commands publishers, asked by a
    :class:`Pacer`; :meth:`next` asks the pacer at wall time ``at``."""

    def __init__(self, publishers: int = 1):
        self.wall = 0.0
        self.publishers = publishers
        self.publisher_questions = 0
        self.pacer = Pacer(self._count, clock=lambda: self.wall)

    def _count(self) -> int:
        self.publisher_questions += 1
        return self.publishers

    def next(self, at: float, *, pacing: str = "lockstep", wait_for_commander: bool = True,
             paused: bool = False, started: bool = True, command_missing: bool = False,
             sim_time: float = 0.0):
        self.wall = at
        return self.pacer.next(pacing=pacing, wait_for_commander=wait_for_commander,
                               paused=paused, started=started,
                               command_missing=command_missing, sim_time=sim_time)

    def publish_clock(self, at: float) -> None:
        self.wall = at
        self.pacer.clock_published()


# -- commander -------------------------------------------------------------------------


@pytest.mark.parametrize("pacing, wait_for_commander", [
    ("lockstep", True), ("lockstep", False), ("fast", True), ("realtime", True)])
def test_a_clock_held_for_a_commander_leaves_0_after_the_grace_exactly(pacing,
                                                                      wait_for_commander):
    stage = Stage(publishers=0)
    assert stage.next(0.0, pacing=pacing, started=False,
                      wait_for_commander=wait_for_commander).action == WAIT_FOR_COMMAND
    stage.publishers = 1
    assert stage.next(1.0, pacing=pacing, started=False,
                      wait_for_commander=wait_for_commander).action == WAIT_FOR_COMMAND
    late = stage.next(just_below(1.0 + COMMANDER_GRACE), pacing=pacing, started=False,
                      wait_for_commander=wait_for_commander)
    assert late.action == WAIT_FOR_COMMAND
    assert stage.next(1.0 + COMMANDER_GRACE, pacing=pacing, started=False,
                      wait_for_commander=wait_for_commander).action == STEP


def test_a_commander_seen_at_wall_time_0_counts_from_0():
    stage = Stage(publishers=1)
    assert stage.next(0.0, started=False).action == WAIT_FOR_COMMAND
    assert stage.next(COMMANDER_GRACE, started=False).action == STEP


def test_a_commander_that_goes_away_starts_the_grace_again():
    stage = Stage(publishers=1)
    stage.next(0.0, started=False)
    stage.publishers = 0
    assert stage.next(0.25, started=False).action == WAIT_FOR_COMMAND
    stage.publishers = 1
    stage.next(0.375, started=False)
    assert stage.next(just_below(0.375 + COMMANDER_GRACE), started=False).action \
        == WAIT_FOR_COMMAND
    assert stage.next(0.375 + COMMANDER_GRACE, started=False).action == STEP


def test_fast_without_wait_for_commander_steps_at_once_and_asks_for_no_publisher():
    stage = Stage(publishers=0)
    decision = stage.next(0.0, pacing="fast", wait_for_commander=False, started=False)
    assert decision.action == STEP and decision.seconds == 0.0
    assert stage.publisher_questions == 0


def test_once_a_step_ran_the_publishers_are_not_asked_for():
    """After the first step the commander no longer gates the clock (the count costs an rcl
    call per step)."""
    stage = Stage(publishers=0)
    assert stage.next(0.0, started=True).action == STEP
    assert stage.publisher_questions == 0


# -- waiting for a command and /clock repeats ------------------------------------------------


def test_lockstep_waits_while_the_session_misses_the_command_and_steps_when_it_is_there():
    stage = Stage()
    decision = stage.next(0.0, command_missing=True)
    assert decision.action == WAIT_FOR_COMMAND and decision.waited == 0.0
    assert stage.next(0.125, command_missing=True).waited == 0.125
    assert stage.next(0.25, command_missing=False).action == STEP
    assert stage.next(1.0, command_missing=True).waited == 0.0   # a new wait


def test_clock_repeats_exactly_every_clock_repeat_seconds_after_its_last_publication():
    stage = Stage()
    stage.publish_clock(0.0)            # the step before the wait published it
    before = stage.next(just_below(CLOCK_REPEAT), command_missing=True)
    assert not before.repeat_clock
    assert before.seconds == pytest.approx(CLOCK_REPEAT - just_below(CLOCK_REPEAT))
    due = stage.next(CLOCK_REPEAT, command_missing=True)
    assert due.repeat_clock and due.seconds == CLOCK_REPEAT
    stage.publish_clock(CLOCK_REPEAT)
    assert not stage.next(CLOCK_REPEAT, command_missing=True).repeat_clock


def test_a_clock_never_published_is_due_at_once():
    decision = Stage().next(0.0, command_missing=True)
    assert decision.repeat_clock and decision.seconds == CLOCK_REPEAT


def test_a_wait_warns_only_after_the_patience_and_only_when_the_clock_repeats():
    stage = Stage()
    stage.publish_clock(0.0)
    stage.next(0.0, command_missing=True)                  # the wait begins
    at_patience = stage.next(LOCKSTEP_PATIENCE, command_missing=True)
    assert at_patience.repeat_clock and not at_patience.warn
    stage.publish_clock(LOCKSTEP_PATIENCE)
    quiet = stage.next(just_above(LOCKSTEP_PATIENCE), command_missing=True)
    assert not quiet.repeat_clock and not quiet.warn      # between two repeats
    late = stage.next(LOCKSTEP_PATIENCE + 1.0, command_missing=True)
    assert late.repeat_clock and late.warn and late.waited == LOCKSTEP_PATIENCE + 1.0


def test_paused_the_clock_stands_still_and_repeats():
    stage = Stage()
    stage.publish_clock(0.0)
    paused = stage.next(0.0, paused=True, command_missing=True)
    assert paused.action == PAUSED and not paused.repeat_clock
    assert paused.seconds == CLOCK_REPEAT
    again = stage.next(CLOCK_REPEAT, paused=True)
    assert again.action == PAUSED and again.repeat_clock


def test_a_pause_does_not_count_as_waiting_for_a_command():
    stage = Stage()
    stage.next(0.0, command_missing=True)
    stage.next(1.0, paused=True)
    assert stage.next(10.0, command_missing=True).waited == 0.0


# -- realtime ----------------------------------------------------------------------------


def test_realtime_sleeps_until_the_wall_clock_reaches_sim_time_on_its_anchor():
    stage = Stage()
    assert stage.next(0.0, pacing="realtime", sim_time=0.0).seconds == 0.0   # the anchor
    decision = stage.next(0.0625, pacing="realtime", sim_time=0.125)
    assert decision.action == STEP and decision.seconds == 0.0625
    assert stage.next(0.125, pacing="realtime", sim_time=0.125).seconds == 0.0   # on time
    assert stage.next(0.25, pacing="realtime", sim_time=0.125).seconds == 0.0    # behind


def test_realtime_keeps_its_anchor_at_the_allowed_lag_and_reanchors_beyond_it():
    kept = Stage()
    kept.next(0.0, pacing="realtime", sim_time=0.0)
    assert kept.next(1.0 + REALTIME_MAX_LAG, pacing="realtime", sim_time=1.0).seconds == 0.0
    # still on the first time line: 2 s of sim time are due at wall time 2 s
    assert kept.next(1.5, pacing="realtime", sim_time=2.0).seconds == 0.5

    moved = Stage()
    moved.next(0.0, pacing="realtime", sim_time=0.0)
    lagging = just_above(1.0 + REALTIME_MAX_LAG)
    assert moved.next(lagging, pacing="realtime", sim_time=1.0).seconds == 0.0
    # a new time line from (lagging, 1 s): 2 s of sim time are due 1 s of wall time later
    assert moved.next(1.5, pacing="realtime", sim_time=2.0).seconds == \
        pytest.approx(lagging + 1.0 - 1.5)


def realtime_after(interruption) -> float:
    """The sleep before the step to sim 0.25 s at wall 0.5 s, on a time line anchored at
    (0, 0), after a step to sim 0.125 s at wall 0.125 s and ``interruption(stage)``."""
    stage = Stage()
    stage.next(0.0, pacing="realtime", sim_time=0.0)
    stage.next(0.125, pacing="realtime", sim_time=0.125)
    interruption(stage)
    stage.next(0.5, pacing="realtime", sim_time=0.125)
    return stage.next(0.5, pacing="realtime", sim_time=0.25).seconds


def test_realtime_reanchors_after_a_pause_a_reset_or_another_pacing():
    """Each interruption starts a new time line at the next step, so the clock does not race
    to catch up (0.375 s behind is less than the allowed lag)."""
    assert realtime_after(lambda stage: None) == 0.0                  # racing: 0.25 < 0.5
    assert realtime_after(lambda stage: stage.next(0.25, paused=True)) == 0.125
    assert realtime_after(lambda stage: stage.pacer.reanchor()) == 0.125
    assert realtime_after(lambda stage: stage.next(0.25, pacing="fast")) == 0.125


def test_a_wait_for_a_command_keeps_the_realtime_anchor():
    """Realtime waits only for the first command; sim time stood still meanwhile, so the
    wait is lag like any other."""
    stage = Stage()
    stage.next(0.0, pacing="realtime", sim_time=0.0)
    stage.next(0.25, pacing="realtime", command_missing=True, sim_time=0.0)
    assert stage.next(0.25, pacing="realtime", sim_time=0.5).seconds == 0.25


# -- trial timing ------------------------------------------------------------------------


@pytest.mark.parametrize("pacing, wait_for_commander, paused, commanded, counts", [
    ("lockstep", False, False, False, False),   # lock-step always holds for a command
    ("lockstep", False, False, True, True),
    ("fast", True, False, False, False),
    ("fast", False, False, False, True),
    ("realtime", False, True, True, False),     # paused
])
def test_wall_time_counts_for_the_trial_once_commanded_and_not_paused(
        pacing, wait_for_commander, paused, commanded, counts):
    assert counts_for_trial(pacing, wait_for_commander, paused, commanded) is counts


def test_a_trial_timer_counts_the_laps_that_began_counting():
    clock = {"wall": 10.0, "cpu": 1.0}
    timer = TrialTimer(wall=lambda: clock["wall"], cpu=lambda: clock["cpu"])
    assert timer.lap(counting=False) == (0.0, 0.0)      # the first lap
    clock.update(wall=11.0, cpu=1.5)
    assert timer.lap(counting=True) == (0.0, 0.0)       # the lap before did not count
    clock.update(wall=13.0, cpu=2.5)
    assert timer.lap(counting=True) == (2.0, 1.0)
    clock.update(wall=14.0, cpu=3.0)
    assert timer.lap(counting=False) == (1.0, 0.5)      # began counting, so it counts
    clock.update(wall=20.0, cpu=4.0)
    assert timer.lap(counting=False) == (0.0, 0.0)
