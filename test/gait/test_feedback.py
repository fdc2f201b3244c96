"""The contact estimator and the A_v controller (mt_gait.feedback) on synthetic contacts."""
import math

import numpy as np
import pytest

from mt_gait.feedback import (ACTIVE, HOLDING, STALE_AFTER, TIMED_OUT, WAITING,
                              ContactEstimator, FeedbackController, FeedbackSettings,
                              LatestContacts, SampleGrid, check_feedback_settings)

RATE = 100.0   # Hz, gait_node's default tick
PERIOD = 2.0   # s
DUTY = 0.5
N_LEGS = 4


def schedule(t: float) -> list[bool]:
    """Intended contacts of N_LEGS legs phased evenly over the period: stance for DUTY of it."""
    return [((t / PERIOD + k / N_LEGS) % 1.0) < DUTY for k in range(N_LEGS)]


def bac_phase(t: float, leg: int) -> tuple[int, float]:
    """(index of the leg's current cycle, fraction of its bac elapsed) at time ``t``."""
    cycle = t / PERIOD + leg / N_LEGS
    return math.floor(cycle), (cycle % 1.0) / DUTY


def run(consumer, seconds: float, measured, start: float = 0.0) -> float:
    """Tick ``consumer.update`` at RATE with the schedule and ``measured(t)`` (a list of
    flags or None); returns the time after the last tick."""
    ticks = round(seconds * RATE)
    for tick in range(ticks):
        t = start + tick / RATE
        consumer.update(t, schedule(t), measured(t))
    return start + ticks / RATE


def contact_for(fraction_of):
    """Measured contacts: leg in contact for the first ``fraction_of(leg, cycle)`` of
    each of its bacs."""
    def measured(t):
        flags = []
        for leg, intended in enumerate(schedule(t)):
            cycle, elapsed = bac_phase(t, leg)
            flags.append(intended and elapsed < fraction_of(leg, cycle))
        return flags
    return measured


def test_ratio_per_leg_is_the_contact_time_inside_the_bacs():
    fractions = [1.0, 0.75, 0.5, 0.2]
    estimator = ContactEstimator(N_LEGS, window=3)
    run(estimator, 10 * PERIOD, contact_for(lambda leg, cycle: fractions[leg]))
    # one tick of 10 ms in a 1 s bac is the resolution
    np.testing.assert_allclose(estimator.leg_ratios(), fractions, atol=0.011)
    assert estimator.b_hat() == 0.0


def test_idle_standing_and_a_bac_in_progress_at_the_start_are_no_bacs():
    estimator = ContactEstimator(N_LEGS, window=10)
    for tick in range(300):  # every leg down, as gait_node's idle gait: no bac
        estimator.update(tick / RATE, [True] * N_LEGS, [True] * N_LEGS)
    assert estimator.counts() == (0, 0)
    estimator = ContactEstimator(N_LEGS, window=10)
    run(estimator, 0.99 * PERIOD * DUTY, contact_for(lambda leg, cycle: 1.0))
    assert estimator.counts() == (0, 0)  # leg 0 was in stance from t = 0: not seen whole


@pytest.mark.parametrize("b", [0.1, 0.3])
def test_b_is_recovered_within_its_interval(b):
    rng = np.random.default_rng(7)
    cycles = 150
    lost = rng.random((N_LEGS, cycles + 2)) < b
    kept = rng.uniform(0.3, 1.0, (N_LEGS, cycles + 2))
    estimator = ContactEstimator(N_LEGS, window=cycles)
    run(estimator, cycles * PERIOD,
        contact_for(lambda leg, cycle: 0.0 if lost[leg, cycle] else kept[leg, cycle]))
    rate = estimator.loss_rate()
    assert rate.n >= N_LEGS * (cycles - 2)
    assert rate.low <= b <= rate.high, rate
    assert abs(rate.b_hat - estimator.b_hat()) < 1e-12


def test_a_bac_with_a_gap_in_the_data_is_not_measured():
    estimator = ContactEstimator(1, window=10)
    intended = [False] * 10 + [True] * 100 + [False] * 10
    for tick, flag in enumerate(intended):
        stale = 50 <= tick < 60
        estimator.update(tick / RATE, [flag], None if stale else [flag])
    assert estimator.counts() == (0, 0)


def test_latest_contacts_go_stale():
    latest = LatestContacts()
    assert latest.get(0.0) is None
    latest.put(1.0, [True, False])
    assert latest.get(1.0 + STALE_AFTER) == (True, False)
    assert latest.get(1.0 + STALE_AFTER + 0.01) is None


def test_the_sample_grid_owes_the_next_sample_only():
    """The bridge's 60 Hz grid of a 240 Hz step: stamps round(4 k / 240 * 1e9), intervals
    of 16666667 and 16666666 ns. A tick owes a sample from the next grid point (within
    1 us) until the one after it; not before two samples gave the step."""
    stamps = [round(4 * k / 240 * 1e9) for k in range(4)]
    grid = SampleGrid()
    assert not grid.owes(stamps[1])
    grid.saw(stamps[0])
    assert not grid.owes(stamps[1])      # one stamp: no step yet
    grid.saw(stamps[1])
    assert not grid.owes(stamps[2] - 2000)
    assert grid.owes(stamps[2]) and grid.owes(stamps[2] - 1)   # due, at 1 ns from its place
    assert grid.owes(stamps[3] - 2000)
    assert not grid.owes(stamps[3])      # two missing: the source stopped, no waiting
    grid.saw(stamps[2])
    assert not grid.owes(stamps[2]) and grid.owes(stamps[3])
    grid.saw(stamps[1])                  # an older one changes nothing
    assert grid.owes(stamps[3])


def controller(**changes) -> FeedbackController:
    return FeedbackController(FeedbackSettings(**changes), N_LEGS, 0.0, PERIOD)


def flat_ground(ctl: FeedbackController):
    """The flat-ground contact at the A_v in force (the reference the controller holds)."""
    return contact_for(lambda leg, cycle: ctl.reference(ctl.amplitude))


def test_flat_ground_keeps_the_open_loop_amplitude():
    ctl = controller()
    run(ctl, 12 * PERIOD, flat_ground(ctl))
    assert ctl.mode == ACTIVE and ctl.updates == 11
    assert abs(ctl.amplitude) < 0.02 and abs(ctl.deviation) < 0.02


def test_rugged_ground_raises_the_amplitude_to_gain_times_deviation():
    ctl = controller(max_amplitude=0.6)
    # contact 0.15 short of flat ground at every A_v: the deviation is the ground's
    measured = contact_for(lambda leg, cycle: ctl.reference(ctl.amplitude) - 0.15)
    run(ctl, 30 * PERIOD, measured)
    assert ctl.amplitude == pytest.approx(ctl.settings.gain * 0.15, abs=0.02)


def test_amplitude_is_bounded_and_rate_limited():
    ctl = controller()
    history = []
    t = 0.0
    for _ in range(20):  # no contact at all: the largest deviation
        t = run(ctl, PERIOD, lambda t: [False] * N_LEGS, start=t)
        history.append(ctl.amplitude)
    steps = np.diff([0.0, *history])
    assert np.all(steps <= ctl.settings.rate_limit * PERIOD + 1e-12)
    assert max(history) == ctl.settings.max_amplitude == history[-1]
    # full contact, better than the reference: from an open-loop 0.1 rad down to 0, no lower
    ctl = FeedbackController(FeedbackSettings(), N_LEGS, 0.1, PERIOD)
    run(ctl, 10 * PERIOD, schedule)
    assert ctl.mode == ACTIVE and ctl.deviation < -0.05
    assert ctl.amplitude == pytest.approx(0.0, abs=1e-12) and ctl.amplitude >= 0.0


def test_stale_data_holds_then_returns_to_open_loop_after_the_timeout():
    ctl = controller(timeout=5.0)
    assert ctl.mode == WAITING
    t = run(ctl, 20 * PERIOD, lambda t: [False] * N_LEGS)
    held = ctl.amplitude
    assert held > 0.2
    t = run(ctl, 2 * PERIOD, lambda t: None, start=t)  # 4 s without data < timeout
    assert ctl.mode == HOLDING and ctl.amplitude == held
    modes = []
    for _ in range(10):
        t = run(ctl, PERIOD, lambda t: None, start=t)
        modes.append(ctl.mode)
    assert modes[-1] == TIMED_OUT and ctl.amplitude == 0.0  # the open-loop value
    # it went back at the rate limit, not at once
    assert modes.count(TIMED_OUT) >= held / (ctl.settings.rate_limit * PERIOD)


def test_updates_stay_on_the_period_grid_after_a_late_tick():
    ctl = controller()
    ctl.update(0.0, schedule(0.0), None)
    ctl.update(5.1, schedule(5.1), None)  # 2.5 periods late: one update
    assert ctl.updates == 1
    ctl.update(5.9, schedule(5.9), None)
    assert ctl.updates == 1
    ctl.update(6.0, schedule(6.0), None)  # the next multiple of the period
    assert ctl.updates == 2


def test_max_amplitude_beyond_the_pitch_joints_is_refused():
    check_feedback_settings(FeedbackSettings(max_amplitude=0.6), 0.6, 0.0)
    with pytest.raises(ValueError, match="feedback_max_amplitude: 0.7 rad exceeds"):
        check_feedback_settings(FeedbackSettings(max_amplitude=0.7), 0.6, 0.0)


def test_an_open_loop_amplitude_beyond_max_amplitude_is_refused():
    """The controller would clamp it at its first update, a jump past the rate limit."""
    check_feedback_settings(FeedbackSettings(max_amplitude=0.3), 0.6, 0.3)
    with pytest.raises(ValueError, match="vertical_amplitude: 0.4 rad exceeds "
                                         "feedback_max_amplitude 0.3 rad"):
        check_feedback_settings(FeedbackSettings(max_amplitude=0.3), 0.6, 0.4)


def test_after_a_stop_the_estimator_resyncs_and_counts_no_idle_time():
    """The node feeds the controller only while the gait runs: a bac open at a stop must
    not close after the restart with the idle time inside it."""
    half = contact_for(lambda leg, cycle: 0.5)
    ctl = controller()
    stopped = run(ctl, 2.3 * PERIOD, half)   # stops in the second half of some legs' bacs
    before = ctl.estimator.counts()
    ctl.resync()
    run(ctl, 3 * PERIOD, half, start=stopped + 20.0)
    assert ctl.estimator.counts()[1] > before[1]
    np.testing.assert_allclose(ctl.estimator.leg_ratios(), 0.5, atol=0.011)
    assert ctl.updates == 2 + 2   # before the stop; after it, a period on, then the next
