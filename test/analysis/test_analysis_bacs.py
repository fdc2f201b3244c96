"""Bac extraction, contact inference, cycles and statistics on arrays (no bags, no rclpy)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats as scipy_stats

from mt_robot.analysis import motion, stats
from mt_robot.analysis.bacs import (Interval, contact_intervals, extract_bacs,
                                    intended_windows, measure, runs)
from mt_robot.analysis.contacts import (EFFORT_THRESHOLD_FACTOR, default_effort_threshold,
                                        unloaded_leg_torque)
from mt_robot.analysis.run import OdomSeries
from mt_robot.analysis.synthetic import MS, Placement, SyntheticRun, expected_bacs, signals
from mt_robot.contract.description import load_robot
from mt_robot.model.transport import duration_cdf

LEGS = ("leg_0_left", "leg_0_right", "leg_1_left", "leg_1_right")


def test_runs_and_windows():
    flags = np.array([1, 1, 0, 1, 1, 1, 0, 0, 1, 0, 1], dtype=bool)
    stamps = np.arange(len(flags)) * 10
    assert runs(flags) == [(0, 2), (3, 6), (8, 9), (10, 11)]
    # The first run (idle standing at the start) and the last (no 0 after it) are no bacs.
    assert intended_windows(stamps, flags) == [Interval(30, 60), Interval(80, 90)]
    assert contact_intervals(stamps, flags) == [Interval(0, 20), Interval(30, 60),
                                                Interval(80, 90), Interval(100, 100)]
    assert intended_windows(stamps, np.ones(5, bool)) == []


@pytest.mark.parametrize("contacts, c1, tau_u", [
    ([Interval(100, 200)], 0, 100),                       # full bac
    ([Interval(130, 180)], 30, 50),                       # late and short
    ([], None, 0),                                        # lost
    ([Interval(50, 120)], 0, 20),                         # down before the window: c1 = 0
    ([Interval(150, 260)], 50, 50),                       # runs past the end: clipped
    ([Interval(110, 120), Interval(140, 170)], 10, 40),   # two touches: c1 of the first
    ([Interval(20, 60), Interval(200, 250)], None, 0),    # contact only outside the window
])
def test_measure_one_window(contacts, c1, tau_u):
    window = Interval(100, 200)
    assert measure(window, contacts, [c.start for c in contacts]) == (c1, tau_u)


def test_contact_running_past_a_bac_is_carried_into_the_next():
    run = SyntheticRun(n_modules=1, cycles=3, placements={
        (0, 0): Placement(100 * MS, None, 900 * MS)})  # leg 0 stays down until cycle 1 ends
    stamps, intended, contact, _ = signals(run)
    bacs = [b for b in extract_bacs(LEGS[:2], stamps, intended, stamps, contact,
                                    np.array([run.t0 + k * run.period for k in range(4)]))
            if b.leg_index == 0]
    assert [(b.cycle, b.c1, b.tau_u) for b in bacs] == [
        (0, 100 * MS, 400 * MS),   # clipped at its own end
        (1, 0, 500 * MS),          # carried over: already down when it starts
        (2, 0, 500 * MS)]


STEP = 10 * MS   # SyntheticRun's sample spacing; a bac is 50 samples, a period 100

#: A bac's placement on the sample grid: lost, or late and short, with an overrun past the
#: bac's end from none to 1.6 periods (into the swing, or through the next bacs).
placement = st.one_of(
    st.just(Placement(0, 0)),
    st.tuples(st.integers(0, 49), st.integers(1, 50), st.integers(0, 160)).map(
        lambda p: Placement(p[0] * STEP, min(p[1], 50 - p[0]) * STEP, p[2] * STEP)))


def brute_force_bacs(leg_names, stamps, intended, contact):
    """The bacs, sample by sample, straight from their definition (docs/bags.md): a bac is
    a run of intended samples with a not-intended sample on each side; c1 is the time of
    its first sample in contact, tau_u the time of its samples in contact."""
    bacs = []
    for k, leg in enumerate(leg_names):
        first = None
        for i in range(1, len(stamps)):
            if intended[i, k] and not intended[i - 1, k]:
                first = i
            elif not intended[i, k] and intended[i - 1, k] and first is not None:
                touching = [j for j in range(first, i) if contact[j, k]]
                bacs.append((leg, int(stamps[first]), int(stamps[i] - stamps[first]),
                             int(stamps[touching[0]] - stamps[first]) if touching else None,
                             len(touching) * STEP))
                first = None
    return sorted(bacs, key=lambda bac: (bac[1], leg_names.index(bac[0])))


def as_tuples(bacs):
    return [(b.leg, b.start, b.tau, b.c1, b.tau_u) for b in bacs]


@settings(max_examples=40, deadline=None)
@given(st.lists(placement, min_size=12, max_size=12))
def test_placed_bacs_come_back_exactly(placements):
    run = SyntheticRun(n_modules=2, cycles=3, placements={
        (k % 4, k // 4): p for k, p in enumerate(placements)})
    stamps, intended, contact, _ = signals(run)
    reference = brute_force_bacs(LEGS, stamps, intended, contact)
    bounds = np.array([run.t0 + k * run.period for k in range(run.cycles + 2)])
    assert as_tuples(extract_bacs(LEGS, stamps, intended, stamps, contact, bounds)) == \
        reference
    assert as_tuples(expected_bacs(run)) == reference


def test_the_strategy_makes_contacts_that_carry_over():
    """A contact running through the next bac, as the strategy above draws them."""
    run = SyntheticRun(n_modules=2, cycles=3, placements={
        (0, 0): Placement(0, 50 * STEP, 160 * STEP), (0, 2): Placement(0, 0),
        (2, 1): Placement(10 * STEP, 5 * STEP, 30 * STEP)})
    stamps, intended, contact, _ = signals(run)
    reference = brute_force_bacs(LEGS, stamps, intended, contact)
    leg_0 = [bac for bac in reference if bac[0] == LEGS[0]]
    assert [(c1, tau_u) for *_, c1, tau_u in leg_0] == [
        (0, 50 * STEP), (0, 50 * STEP), (0, 10 * STEP)]   # carried into cycles 1 and 2,
    # where the leg itself would have lost its bac
    assert as_tuples(expected_bacs(run)) == reference


def test_bacs_outside_the_contact_series_are_unobserved():
    run = SyntheticRun(n_modules=2, cycles=3)
    stamps, intended, contact, _ = signals(run)
    late = stamps >= run.t0 + run.period  # the contact topic starts one period late
    bacs = extract_bacs(LEGS, stamps, intended, stamps[late], contact[late], np.array([0]))
    assert [b.observed for b in bacs] == [b.start >= run.t0 + run.period for b in bacs]
    assert extract_bacs(LEGS, stamps, intended, None, None, np.array([0]))[0].tau_u is None


def test_effort_threshold_from_the_urdf():
    robot = load_robot(3)
    leg = robot.leg
    half = leg.length / 2
    # Upper leg: half the leg mass at a quarter length; lower leg and foot at 3/4.
    by_hand = 9.81 * (leg.mass / 2 * half / 2 + (leg.mass / 2 + leg.foot_mass) * 1.5 * half)
    urdf = robot.to_urdf()
    assert unloaded_leg_torque(urdf, tuple(robot.leg_names)) == pytest.approx(by_hand)
    assert default_effort_threshold(urdf, tuple(robot.leg_names)) == \
        pytest.approx(EFFORT_THRESHOLD_FACTOR * by_hand)
    with pytest.raises(ValueError, match="leg_9_left_lift"):
        unloaded_leg_torque(urdf, ("leg_9_left",))


def test_period_changes_apply_from_the_next_sample_received():
    stamps = np.arange(0, 100, 10, dtype=np.int64) * 10**8      # header stamps
    log_times = stamps + 5 * 10**12                              # another clock
    params = [(log_times[0] - 1, {"period": 2.0}), (log_times[4] + 1, {"period": 1.0}),
              (log_times[5], {"period": "bad"})]
    assert motion.period_schedule(params, stamps, log_times) == [(0, 2 * 10**9),
                                                                 (int(stamps[5]), 10**9)]
    bounds = motion.cycle_boundaries(0, 9 * 10**9, motion.period_schedule(params, stamps,
                                                                          log_times))
    assert bounds.tolist() == [0, 2 * 10**9, 4 * 10**9, 6 * 10**9, 7 * 10**9, 8 * 10**9,
                               9 * 10**9]


def test_a_period_the_samples_cannot_resolve_is_left_out():
    """Samples every 0.1 s: a period of under 0.1 s is no period of theirs (one of 1e-10 s
    rounds to 0 ns and made cycle_boundaries loop for ever)."""
    stamps = np.arange(0, 100, dtype=np.int64) * 10**8
    params = [(0, {"period": 1e-10}), (0, {"period": 0.09}), (0, {"period": 0.1})]
    assert motion.period_schedule(params, stamps, stamps) == [(0, 10**8)]


def test_gait_start_and_estimated_period():
    run = SyntheticRun(n_modules=1, cycles=4)
    stamps, intended, _, _ = signals(run)
    assert motion.gait_start(stamps, intended) == run.t0
    assert motion.gait_origin([], stamps, intended) == \
        (run.t0, "first sample with a leg intended up")
    params = [(0, {"period": 1.0, "start_time": None}), (5, {"start_time": 0.25})]
    assert motion.gait_origin(params, stamps, intended) == \
        (250 * MS, "gait_parameters start_time")
    assert motion.estimated_period(stamps, intended) == run.period
    assert motion.gait_start(stamps, np.ones_like(intended)) is None


def test_transport_curve_and_times():
    stamps = np.arange(0, 11, dtype=np.int64) * 10**9
    x = np.concatenate(([0.0, 0.0], np.arange(1, 10) * 0.1))     # starts moving at t = 1 s
    odom = OdomSeries(stamps, x, np.zeros(11), np.zeros(11))
    times, d = motion.transport_curve(odom, 10**9, 1.0)
    assert times.tolist() == list(range(10)) and d[0] == 0.0
    assert motion.transport_times(times, d, [0.25, 0.9, 2.0]) == \
        [pytest.approx(2.5), pytest.approx(9.0), None]
    backwards = motion.transport_curve(OdomSeries(stamps, -x, x, x), 10**9, -1.0)[1]
    assert np.allclose(backwards, d)


def test_loss_rate_interval_is_clopper_pearson():
    rate = stats.loss_rate(7, 50)
    exact = scipy_stats.beta.ppf([0.025, 0.975], [7, 8], [44, 43])
    assert rate.b_hat == 7 / 50
    assert (rate.low, rate.high) == pytest.approx(tuple(exact))
    assert stats.loss_rate(0, 0) is None


@pytest.mark.parametrize("n", [1, 2, 5, 50, 237, 1031, 15000])
@pytest.mark.parametrize("confidence", [0.5, 0.95, 0.999999])
def test_clopper_pearson_matches_scipys_binomtest(n, confidence):
    """The hand-made interval against scipy's exact one (which solves to 2e-12), at the
    edges (none and all lost, n = 1, past float overflow of C(n, i) at 1030) and inside."""
    for k in sorted({0, 1, 2, n // 7, n // 2, n - 1, n} & set(range(n + 1))):
        expected = scipy_stats.binomtest(k, n).proportion_ci(confidence, method="exact")
        low, high = stats.clopper_pearson(k, n, confidence)
        assert (low, high) == pytest.approx((expected.low, expected.high), abs=2e-12), (k, n)
        assert (low == 0.0) == (k == 0) and (high == 1.0) == (k == n)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 400).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))),
       st.floats(0.5, 0.9999))
def test_clopper_pearson_bounds_are_the_tail_roots(kn, confidence):
    """Each bound is where its binomial tail is (1 - confidence) / 2, and b-hat lies
    between them."""
    k, n = kn
    low, high = stats.clopper_pearson(k, n, confidence)
    tail = (1 - confidence) / 2
    assert 0.0 <= low <= k / n <= high <= 1.0
    if k > 0:
        assert scipy_stats.binom.sf(k - 1, n, low) == pytest.approx(tail, rel=1e-8)
    if k < n:
        assert scipy_stats.binom.cdf(k, n, high) == pytest.approx(tail, rel=1e-8)


def test_model_cdf_and_duration_fit():
    assert duration_cdf(np.array([-1, 0, 0.5, 1, 2]), 0.2).tolist() == \
        pytest.approx([0, 0.2, 0.6, 1, 1])
    rng = np.random.default_rng(3)
    from_model = np.where(rng.random(400) < 0.2, 0.0, rng.random(400))
    fit = stats.duration_fit(from_model)
    assert fit.n == int((from_model > 0).sum()) and fit.p_value > 0.01
    assert stats.duration_fit(np.full(100, 0.97)).p_value < 1e-6
    assert stats.duration_fit(np.zeros(5)) is None


def test_describe():
    summary = stats.describe(np.array([1.0, 2.0, 3.0, 4.0]))
    assert (summary.n, summary.mean, summary.median, summary.minimum, summary.maximum) == \
        (4, 2.5, 2.5, 1.0, 4.0)
    assert summary.std == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    assert stats.describe(np.zeros(0)) is None


def test_the_duration_fit_allows_for_the_contact_samples_step():
    """G-distributed durations measured as whole contact samples (60 Hz, a 1 s window: the
    samples of [c, c + w) on the grid): the continuous test rejects them at this n, the
    p-value that allows for the step does not; durations far from G it still rejects."""
    rng = np.random.default_rng(7)
    step = 1 / 60
    start, width = rng.random(8000), rng.random(8000)
    measured = (np.ceil((start + width) / step) - np.ceil(start / step)) * step
    fit = stats.duration_fit(measured, resolution=step)
    assert fit.p_value < 0.05 < fit.p_value_sampled
    assert fit.resolution == step and fit.n == np.count_nonzero(measured)
    full = np.clip(rng.normal(0.9, 0.05, 8000), step, 1.0)   # most feet land fully
    assert stats.duration_fit(np.round(full / step) * step, resolution=step) \
        .p_value_sampled < 1e-50
    plain = stats.duration_fit(measured)                      # no step given: the plain test
    assert plain.p_value_sampled == plain.p_value
