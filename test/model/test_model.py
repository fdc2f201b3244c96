"""The Monte Carlo model itself: profiles, sampling, eq. 2, exact cases, mean, variance, seeds."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate, stats

from mt_robot.model.profiles import RaisedParabola, TabulatedProfile
from mt_robot.model.quantities import theory_mean_speed
from mt_robot.model.transport import (TransportModel, bac_speeds, block_trials, contact_sums,
                                     draw_contacts, simulate, simulate_bacs)

ASYMMETRIC = TabulatedProfile([0.1, 0.3, 0.55, 0.9], [0.2, 2.5, 1.0, 0.4])
PROFILES = [RaisedParabola(), RaisedParabola(mean_force=2.0, ripple=1.0),
            RaisedParabola(ripple=0.0), ASYMMETRIC]
WINDOWS = [(0.1, 0.3), (0.9, 0.5), (0.99, 1.0), (0.0, 1.0), (0.5, 0.0), (0.95, 0.9),
           (1e-3, 1e-6), (0.7, 0.3)]


def quadrature(profile, start, duration):
    """The integral of the periodic profile over [start, start + duration] by scipy."""
    breaks = [1.0] + [p + k for p in getattr(profile, "phase", []) for k in (0.0, 1.0)]
    points = [x for x in breaks if start < x < start + duration]
    return integrate.quad(profile, start, start + duration, points=points or None,
                          limit=200, epsabs=1e-13)[0]


@pytest.mark.parametrize("profile", PROFILES, ids=lambda p: p.describe()[:24])
@pytest.mark.parametrize("start,duration", WINDOWS)
def test_window_integral_is_the_periodic_integral_of_f(profile, start, duration):
    expected = quadrature(profile, start, duration)
    assert profile.impulse(start, duration) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    vector = profile.window_integral(np.array([start]), np.array([duration]))
    assert vector[0] == pytest.approx(expected, rel=1e-9, abs=1e-12)
    single = profile.window_integral(np.float32([start]), np.float32([duration]))
    assert single[0] == pytest.approx(expected, rel=2e-5, abs=1e-6)


@settings(max_examples=60, deadline=None)
@given(start=st.floats(0.0, 0.999), first=st.floats(0.0, 0.5), second=st.floats(0.0, 0.5),
       which=st.sampled_from(range(len(PROFILES))))
def test_window_integral_is_additive_across_the_bac_boundary(start, first, second, which):
    profile = PROFILES[which]
    joined = profile.impulse(start, first + second)
    split = profile.impulse(start, first) + profile.impulse((start + first) % 1.0, second)
    assert joined == pytest.approx(split, rel=1e-9, abs=1e-12)


def test_profile_mean_minimum_maximum():
    p = RaisedParabola(mean_force=2.0, ripple=0.5)
    assert (p.mean, p.minimum, p.maximum) == (2.0, 1.0, 2.5)
    assert p(0.5) == pytest.approx(2.5) and p(0.0) == pytest.approx(1.0)
    assert ASYMMETRIC.mean == pytest.approx(integrate.quad(ASYMMETRIC, 0, 1, points=[.1, .3,
                                                                                  .55, .9])[0])
    assert (ASYMMETRIC.minimum, ASYMMETRIC.maximum) == (0.2, 2.5)
    # periodic and linear across the wrap from phase 0.9 to 1.1
    assert ASYMMETRIC(0.0) == pytest.approx(0.4 + (0.2 - 0.4) * 0.5)


def test_contacts_follow_G_and_start_uniformly():
    b = 0.3
    start, duration = draw_contacts(np.random.default_rng(5), b, (200_000,))
    n = duration.size
    assert start.dtype == duration.dtype == np.float32
    assert 0.0 <= duration.min() and duration.max() <= 1.0 and 0.0 <= start.min() < 1.0
    for x in (0.0, 0.1, 0.5, 0.9):  # G(x tau) = (1 - b) x + b
        expected = (1 - b) * x + b
        assert abs(np.mean(duration <= x) - expected) < 4 * math.sqrt(expected * (1 - expected) / n)
    assert stats.kstest(duration[duration > 0], "uniform").pvalue > 1e-3
    assert stats.kstest(start, "uniform").pvalue > 1e-3


class Words:
    """A stand-in generator whose stream is the given 32-bit words (two per 64-bit draw)."""

    def __init__(self, words):
        raw = np.array(words, dtype=np.uint32).view(np.uint64)
        self.bit_generator = type("Stream", (), {"random_raw": lambda _, size: raw[:size]})()


def test_a_contact_is_lost_when_u_is_at_most_b():
    # u = m / 2^23 for a word m << 9: just below b = 1/2, at it, one step above
    steps = [(1 << 22) - 1, 1 << 22, (1 << 22) + 1]
    words = [m << 9 for m in steps] + [0, 0, 0]  # durations' words, then the starts'
    _, duration = draw_contacts(Words(words), 0.5, (3,))
    assert duration.tolist() == [0.0, 0.0, 2.0 ** -22]  # (u - b) / (1 - b) above b


def test_contact_sums_and_bac_speeds_follow_eq_2_on_the_same_draws():
    profile, gamma = ASYMMETRIC, 2.5
    start, duration = draw_contacts(np.random.default_rng(1), 0.8, (5, 7, 3))
    sums = contact_sums(profile, start, duration)
    speeds = bac_speeds(gamma, *sums)
    nested = contact_sums(profile, start, duration, nested=True)
    for trial in range(7):
        for bac in range(3):
            c, w = start[:, trial, bac].astype(float), duration[:, trial, bac].astype(float)
            impulses = [profile.impulse(ci, wi) for ci, wi in zip(c, w)]
            expected = sum(impulses) / sum(w) / gamma if sum(w) > 0 else 0.0
            assert speeds[trial, bac] == pytest.approx(expected, rel=1e-6)
            assert nested[1][:, trial, bac] == pytest.approx(np.cumsum(impulses), rel=1e-6)
    assert np.any(speeds == 0.0) and np.any(speeds > 0.0)  # b = 0.8 loses whole bacs


@pytest.mark.parametrize("n_periods", [1, 5])
def test_constant_thrust_one_leg_moves_at_v_open_or_not_at_all(n_periods):
    b = 0.4
    model = TransportModel(RaisedParabola(mean_force=3.0, ripple=0.0), gamma=2.0)
    assert model.v_open == model.c_s == 1.5
    speeds = simulate(model, b, 1, n_periods, 50_000, seed=3)
    steps = speeds / model.v_open * n_periods  # whole number of bacs with contact
    assert np.allclose(steps, np.round(steps), atol=1e-5)
    lost = np.round(n_periods - steps)
    assert np.all((0 <= lost) & (lost <= n_periods))
    p_all_lost = b ** n_periods
    assert abs(np.mean(lost == n_periods) - p_all_lost) < 4 * math.sqrt(
        p_all_lost * (1 - p_all_lost) / len(speeds))
    # each bac is lost independently with probability b: the lost count is binomial
    assert np.mean(lost) == pytest.approx(n_periods * b, abs=4 * math.sqrt(
        n_periods * b * (1 - b) / len(speeds)))


@pytest.mark.parametrize("n_legs", range(1, 17))
def test_mean_speed_is_one_minus_b_to_the_N_times_C_s(n_legs):
    model = TransportModel()
    speeds = simulate(model, 0.5, n_legs, 1, 40_000, seed=n_legs)
    error = speeds.std(ddof=1) / math.sqrt(len(speeds))
    assert abs(speeds.mean() - theory_mean_speed(model, 0.5, n_legs)) < 3 * error


@pytest.mark.parametrize("n_legs,b", [(1, 0.3), (3, 0.7), (8, 0.3)])
def test_mean_speed_theory_holds_for_a_tabulated_profile(n_legs, b):
    model = TransportModel(ASYMMETRIC, gamma=0.5, v_open=1.7)
    speeds = simulate(model, b, n_legs, 2, 30_000, seed=11)
    error = speeds.std(ddof=1) / math.sqrt(len(speeds))
    assert model.c_s == pytest.approx(ASYMMETRIC.mean / 0.5)
    assert abs(speeds.mean() - (1 - b ** n_legs) * model.c_s) < 3 * error


def test_variance_falls_with_N_and_with_T():
    model = TransportModel()
    by_legs = [simulate(model, 0.5, n, 1, 30_000, seed=1).var() for n in (1, 2, 4, 8, 16)]
    by_bacs = [simulate(model, 0.5, 2, t, 30_000, seed=2).var() for t in (1, 2, 4, 8, 16)]
    assert all(a > b for a, b in zip(by_legs, by_legs[1:]))
    assert all(a > b for a, b in zip(by_bacs, by_bacs[1:]))


@pytest.mark.parametrize("n_legs,n_periods", [(1, 1), (2, 4), (3, 10)])
def test_constant_thrust_variance_is_binomial(n_legs, n_periods):
    b, model = 0.5, TransportModel(RaisedParabola(ripple=0.0))
    speeds = simulate(model, b, n_legs, n_periods, 60_000, seed=4)
    lost = b ** n_legs
    assert speeds.var() == pytest.approx(lost * (1 - lost) / n_periods, rel=0.05)


def test_same_seed_same_numbers_and_threads_do_not_matter():
    model = TransportModel()
    first = simulate(model, 0.5, 3, 4, 30_000, seed=7, workers=1)
    assert np.array_equal(first, simulate(model, 0.5, 3, 4, 30_000, seed=7, workers=2))
    assert not np.array_equal(first, simulate(model, 0.5, 3, 4, 30_000, seed=8))
    bacs = simulate_bacs(model, 0.5, 3, 4, 30_000, seed=7)
    assert np.allclose(bacs.mean(axis=1), first)


def test_more_trials_leave_the_earlier_blocks_unchanged():
    model, block = TransportModel(), block_trials(4, 2)
    assert np.array_equal(simulate(model, 0.2, 4, 2, 3 * block, seed=1)[:block],
                          simulate(model, 0.2, 4, 2, block, seed=1))


def test_b_zero_never_loses_a_bac():
    speeds = simulate(TransportModel(), 0.0, 1, 1, 20_000, seed=0)
    assert speeds.min() >= 0.5 and speeds.max() <= 1.25  # between min f and max f


@pytest.mark.parametrize("kwargs,message", [
    ({"b": 1.0}, r"b = 1.0 is not allowed; expected a number in \[0, 1\)"),
    ({"b": -0.1}, r"b = -0.1 is not allowed"),
    ({"b": float("nan")}, r"b = nan is not allowed"),
    ({"b": "0.5"}, r"b = '0.5' is not allowed"),
    ({"n_legs": 0}, r"n_legs = 0 is not allowed; expected an integer >= 1"),
    ({"n_legs": 1.5}, r"n_legs = 1.5 is not allowed"),
    ({"n_legs": True}, r"n_legs = True is not allowed"),
    ({"n_periods": 0}, r"n_periods = 0 is not allowed; expected an integer >= 1"),
    ({"n_trials": -3}, r"n_trials = -3 is not allowed"),
    ({"seed": -1}, r"seed = -1 is not allowed; expected an integer >= 0"),
    ({"workers": 0}, r"workers = 0 is not allowed"),
])
def test_simulate_rejects_invalid_inputs(kwargs, message):
    arguments = {"b": 0.5, "n_legs": 2, "n_periods": 2, "n_trials": 10, "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=message):
        simulate(TransportModel(), **arguments)


@pytest.mark.parametrize("build,message", [
    (lambda: TransportModel(gamma=0.0),
     r"gamma = 0.0 is not allowed; expected a number from 1e-30 to 1e\+30 N s/m"),
    (lambda: TransportModel(tau=-1.0), r"tau = -1.0 is not allowed"),
    (lambda: TransportModel(tau=1e-200),
     r"tau = 1e-200 is not allowed; expected a number from 1e-30 to 1e\+30 s"),
    (lambda: TransportModel(v_open=float("inf")), r"v_open = inf is not allowed"),
    (lambda: TransportModel(v_open=1e300),
     r"v_open = 1e\+300 is not allowed; expected a number from 1e-30 to 1e\+30 m/s"),
    (lambda: RaisedParabola(mean_force=1e31),
     r"mean_force = 1e\+31 is not allowed; expected a number from 1e-30 to 1e\+30 N"),
    (lambda: RaisedParabola(ripple=1.5),
     r"ripple = 1.5 is not allowed; expected a number from 0 to 1"),
    (lambda: RaisedParabola(mean_force=0.0), r"mean_force = 0.0 is not allowed"),
    (lambda: TabulatedProfile([0.0, 0.5], [1.0]), r"same length"),
    (lambda: TabulatedProfile([0.5], [1.0]), r"at least 2 samples"),
    (lambda: TabulatedProfile([0.0, 1.0], [1.0, 1.0]), r"strictly increasing within \[0, 1\)"),
    (lambda: TabulatedProfile([0.5, 0.2], [1.0, 1.0]), r"strictly increasing"),
    (lambda: TabulatedProfile([0.0, 0.5], [1.0, float("nan")]), r"finite"),
    (lambda: TabulatedProfile([0.0, 0.5], [-1.0, 0.5]), r"mean thrust over a bac must be positive"),
])
def test_model_and_profiles_reject_invalid_inputs(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_figure_3e_keeps_the_backward_speeds_of_a_profile_that_pulls(tmp_path):
    """A tabulated profile from -1 to 3 N lets a lone leg's bac go backwards; the panel's
    histogram started at 0 and dropped those speeds (its mass and P(0) summed to 0.94)."""
    import csv
    from mt_robot.model.figures import Fig3Settings, panel_e
    profile = TabulatedProfile(np.array([0.0, 0.5]), np.array([-1.0, 3.0]))
    model = TransportModel(profile)
    panel_e(model, Fig3Settings(trials=500, legs_e=(1, 2)), tmp_path)
    with open(tmp_path / "fig3e.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    for n in ("1", "2"):
        mine = [r for r in rows if r["N"] == n]
        mass = sum(float(r["density"]) * (float(r["bin_high"]) - float(r["bin_low"]))
                   for r in mine)
        assert mass + float(mine[0]["p_zero"]) == pytest.approx(1.0, abs=1e-9)
    assert float(rows[0]["bin_low"]) < 0.0
