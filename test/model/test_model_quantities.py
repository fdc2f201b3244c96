"""Quantities: displacement intervals, p0(N), the numerical N_{eps,p0} and the paper's bound."""
import math

import numpy as np
import pytest

from mt_robot.model.profiles import RaisedParabola
from mt_robot.model.quantities import (bound_legs, bound_premise, displacement_intervals,
                                      legs_bound, minimal_legs, periods_for, plan,
                                      success_probabilities)
from mt_robot.model.transport import TransportModel

DEFAULT = TransportModel()  # raised parabola, ripple 1/2: contact speeds in [0.5, 1.25] m/s
CONSTANT = TransportModel(RaisedParabola(ripple=0.0))


def test_bound_formula():
    assert legs_bound(0.9, 0.5, 1.0) == pytest.approx(math.log(0.1) / math.log(0.5))
    assert legs_bound(0.9, 0.5, 10.0) == pytest.approx(math.log(1 - 0.9 ** 0.1) / math.log(0.5))
    assert legs_bound(0.9, 0.0, 3.0) == 0.0
    assert bound_legs(3.0000000000000004) == 3 and bound_legs(3.2) == 4 and bound_legs(0.4) == 1


def test_p0_rises_towards_one_with_N():
    p, se = success_probabilities(DEFAULT, 0.5, 32, 1.0, 0.2, 20_000, seed=1)
    picked = p[[0, 1, 3, 7, 15, 31]]
    assert all(a < b for a, b in zip(picked, picked[1:]))
    assert np.all(np.diff(p) > -4 * np.maximum(se[1:], 1 / 20_000))
    assert p[-1] > 0.99


def test_p0_at_T_1_is_one_minus_b_to_the_N_when_any_contact_lands_within_tolerance():
    # tolerance 0.6 stride > worst contact error 0.5 stride: success iff some leg touches down
    p, se = success_probabilities(DEFAULT, 0.6, 12, 1.0, 0.6, 40_000, seed=2)
    theory = 1 - 0.6 ** np.arange(1, 13)
    assert np.all(np.abs(p - theory) < 4 * np.maximum(se, 1e-4))


def untied(b: float, bacs: float, legs: int) -> tuple[float, int]:
    """A p0 whose bound is ``legs``, halfway between the guarantees of legs - 1 and legs.

    At p0 = (1 - b^N)^(kD) exactly the Monte Carlo cannot tell N from N + 1; halfway, and
    with enough trials for 5 standard errors, it can. Returns (p0, trials).
    """
    floor = [(1 - b ** n) ** bacs for n in (legs - 1, legs)]
    p0 = sum(floor) / 2
    half_gap = (floor[1] - floor[0]) / 2
    return p0, max(20_000, math.ceil((5 * math.sqrt(p0 * (1 - p0)) / half_gap) ** 2))


CASES = [(b, d, e) for b in (0.1, 0.3, 0.5, 0.7, 0.8)
         for d, e in ((1.0, 0.5), (5.0, 0.5), (5.0, 2.5), (10.0, 1.0))] + [(0.9, 1.0, 0.5)]


@pytest.mark.parametrize("b,distance,tolerance", CASES)
def test_minimal_N_is_never_above_the_bound_for_constant_thrust(b, distance, tolerance):
    premise = bound_premise(CONSTANT, distance, tolerance)
    assert premise.holds and premise.worst_error == 0.0
    bacs = CONSTANT.k * distance
    p0, trials = untied(b, bacs, bound_legs(legs_bound(0.9, b, bacs)))
    legs = bound_legs(legs_bound(p0, b, bacs))
    found = minimal_legs(CONSTANT, b, distance, tolerance, p0, trials, seed=3)
    assert found.legs is not None and found.legs <= legs
    if tolerance < CONSTANT.stride:  # success iff no bac is lost: the bound is exact
        assert found.legs == legs
    # p0(N) >= (1 - b^N)^(kD) for every N the search simulated
    p, se = success_probabilities(CONSTANT, b, found.searched, distance, tolerance, trials, 3)
    n = np.arange(1, found.searched + 1)
    assert np.all(p >= (1 - b ** n) ** bacs - 4 * np.maximum(se, 1 / trials))


@pytest.mark.parametrize("b", [0.2, 0.45, 0.6, 0.8])
def test_minimal_N_is_never_above_the_bound_when_its_premise_holds(b):
    distance, tolerance = 2.0, 1.1  # worst contact error 2 x 0.5 m < 1.1 m
    assert bound_premise(DEFAULT, distance, tolerance).holds
    p0, trials = untied(b, 2.0, bound_legs(legs_bound(0.9, b, 2.0)))
    found = minimal_legs(DEFAULT, b, distance, tolerance, p0, trials, seed=4)
    assert found.legs <= bound_legs(legs_bound(p0, b, 2.0))


def test_outside_its_premise_the_bound_can_be_too_small():
    # tolerance 0.2 stride: contacted bacs that are slow or fast also fail
    premise = bound_premise(DEFAULT, 1.0, 0.2)
    assert not premise.holds and "not below epsilon" in premise.reason
    found = minimal_legs(DEFAULT, 0.3, 1.0, 0.2, 0.9, 20_000, seed=5)
    assert found.high is not None and found.low > bound_legs(legs_bound(0.9, 0.3, 1.0))


def test_premise_accounts_for_speed_spread_and_rounding_to_whole_bacs():
    slow = TransportModel(RaisedParabola(ripple=0.0), v_open=0.4)  # stride 0.4 m, C_s 1 m/s
    assert periods_for(slow, 1.0) == 2  # k D = 2.5 rounds to 2
    premise = bound_premise(slow, 1.0, 0.5)  # |0.8 - 1| + 2 x |1 - 0.4|
    assert not premise.holds and premise.worst_error == pytest.approx(1.4)
    rounded_down = bound_premise(CONSTANT, 2.4, 0.5)
    assert rounded_down.holds and rounded_down.worst_error == pytest.approx(0.4)
    rounded_up = bound_premise(CONSTANT, 2.6, 1.0)
    assert not rounded_up.holds and "exceeds k D" in rounded_up.reason


def test_displacement_interval_grows_around_the_theoretical_mean():
    d = displacement_intervals(DEFAULT, 0.5, 4, 20, 20_000, seed=6)
    assert np.array_equal(d["periods"], np.arange(1, 21))
    assert np.all(d["low"] <= d["median"]) and np.all(d["median"] <= d["high"])
    assert np.allclose(d["nominal"], np.arange(1, 21) * 1.0)
    assert np.allclose(d["theory_mean"], np.arange(1, 21) * (1 - 0.5 ** 4))
    width = d["high"] - d["low"]
    assert width[-1] > width[4] > width[0] > 0
    spread = width[-1] / 3.29  # 90 % interval ~ 3.29 sigma
    assert abs(d["mean"][-1] - d["theory_mean"][-1]) < 4 * spread / math.sqrt(20_000)


def test_plan_reports_numerical_and_bound():
    result = plan(CONSTANT, 10.0, 0.5, 0.9, 0.5, n_trials=20_000, seed=0)
    assert result.periods == 10 and result.bacs == pytest.approx(10.0)
    assert result.bound == pytest.approx(math.log(1 - 0.9 ** 0.1) / math.log(0.5))
    assert result.numerical.legs == result.bound_legs == 7  # exact: success iff no bac lost
    assert result.premise.holds
    data = result.as_dict()
    assert data["minimal_legs"] == 7 and data["bound_guaranteed"] is True


def test_plan_reports_when_the_search_range_is_too_small():
    found = minimal_legs(DEFAULT, 0.9, 1.0, 0.6, 0.9, 2_000, seed=0, max_legs=4)
    assert found.legs is None and found.searched == 4 and found.p_hat < 0.9


@pytest.mark.parametrize("call,message", [
    (lambda: legs_bound(1.0, 0.5, 1.0), r"p0 = 1.0 is not allowed; expected a number in \(0, 1\)"),
    (lambda: legs_bound(0.0, 0.5, 1.0), r"p0 = 0.0 is not allowed"),
    (lambda: legs_bound(0.9, 1.0, 1.0), r"b = 1.0 is not allowed"),
    (lambda: plan(DEFAULT, 0.0, 0.5, 0.9, 0.5), r"distance = 0.0 is not allowed; expected a "
                                                 r"number from 1e-30 to 1e\+30 m"),
    (lambda: plan(DEFAULT, 1e308, 0.5, 0.9, 0.5), r"distance = 1e\+308 is not allowed"),
    (lambda: plan(DEFAULT, 1.0, -0.5, 0.9, 0.5), r"tolerance = -0.5 is not allowed"),
    (lambda: plan(DEFAULT, 1.0, 0.5, 1.5, 0.5), r"p0 = 1.5 is not allowed"),
    (lambda: plan(DEFAULT, 1.0, 0.5, 0.9, 1.5), r"b = 1.5 is not allowed"),
    (lambda: plan(DEFAULT, 1.0, 0.5, 0.9, 0.5, max_legs=0), r"max_legs = 0 is not allowed"),
    (lambda: displacement_intervals(DEFAULT, 0.5, 2, 3, 10, level=1.0), r"level = 1.0"),
])
def test_quantities_reject_invalid_inputs(call, message):
    with pytest.raises(ValueError, match=message):
        call()
