"""What the model predicts: speed statistics, displacement intervals, p0, N_min and the bound.

Conventions. Distances are in metres; a transport of distance D runs for the whole number
of bacs T = round(k D) (at least 1) closest to what the nominal gait needs, with
k = 1 / (v_open tau) bacs per metre. It succeeds when |D-hat - D| < epsilon, with
D-hat = tau sum_i v-hat_i. p0(N) is the probability of success with N leg pairs and
N_{epsilon,p0} the smallest N whose estimated p0(N) reaches p0.

The paper's bound N_{epsilon,p0} <= ceil(log(1 - p0^(1/(k D))) / log(b)) (the paper writes
it without the ceiling, which N, whole, needs) counts k D bacs, each
lost only when all N legs are lost (probability b^N): a transport in which no bac is lost
succeeds with probability at least (1 - b^N)^(k D). That is a guarantee when a bac with any
contact always lands within tolerance, i.e. when
|T tau v_open - D| + T tau max|f / gamma - v_open| < epsilon and T <= k D
(see :func:`bound_premise`); it always holds for constant thrust with v_open = C_s when
k D is whole.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from mt_robot.common.checks import NOISE, POSITIVE, POSITIVE_INT, PROBABILITY
from mt_robot.model.limits import LENGTH, MAX_RUN_CONTACTS, MAX_TRIAL_CONTACTS
from mt_robot.model.transport import TransportModel, map_blocks, simulate, simulate_bacs


def theory_mean_speed(model: TransportModel, b: float, n_legs: int) -> float:
    """<v-hat^[N]> = (1 - b^N) C_s: a bac moves at C_s on average unless all N legs are lost.

    Given the contact durations, each impulse averages tau_u mean(f) over the uniform start
    c1, so sum f_u / sum tau_u averages mean(f) whenever some tau_u > 0.
    """
    return (1.0 - b ** n_legs) * model.c_s


def speed_summary(speeds: np.ndarray, model: TransportModel, b: float, n_legs: int,
                  n_periods: int) -> dict:
    """Statistics of v-hat^[N]_T samples (m/s) and of D-hat = T tau v-hat (m)."""
    displacement = n_periods * model.tau * speeds
    q05, q50, q95 = np.quantile(speeds, [0.05, 0.5, 0.95])
    d05, d95 = np.quantile(displacement, [0.05, 0.95])
    return {
        "mean": float(speeds.mean()),
        "std": float(speeds.std(ddof=1)) if len(speeds) > 1 else 0.0,
        "standard_error": float(speeds.std(ddof=1) / math.sqrt(len(speeds)))
        if len(speeds) > 1 else 0.0,
        "theory_mean": theory_mean_speed(model, b, n_legs),
        "quantiles_over_v_open": {"5%": q05 / model.v_open, "50%": q50 / model.v_open,
                                  "95%": q95 / model.v_open},
        "p_zero": float(np.mean(speeds == 0.0)),
        "displacement": {"mean": float(displacement.mean()), "5%": float(d05),
                         "95%": float(d95), "nominal": n_periods * model.stride},
    }


def displacement_intervals(model: TransportModel, b: float, n_legs: int, max_periods: int,
                           n_trials: int, seed: int = 0, level: float = 0.9) -> dict:
    """The central ``level`` interval of D-hat for T = 1 .. max_periods.

    One run of ``max_periods`` bacs per trial gives every shorter horizon as a prefix, so
    each T's distribution is exact (the horizons share their trials).
    """
    PROBABILITY.check("level", level)
    bacs = simulate_bacs(model, b, n_legs, max_periods, n_trials, seed)
    displacement = model.tau * np.cumsum(bacs, axis=1)
    tail = (1.0 - level) / 2.0
    low, median, high = np.quantile(displacement, [tail, 0.5, 1.0 - tail], axis=0)
    periods = np.arange(1, max_periods + 1)
    return {"periods": periods, "low": low, "median": median, "high": high,
            "mean": displacement.mean(axis=0), "nominal": periods * model.stride,
            "theory_mean": periods * model.tau * theory_mean_speed(model, b, n_legs)}


def periods_for(model: TransportModel, distance: float) -> int:
    """T = round(k D), at least 1: the whole bacs the nominal gait needs to cover D."""
    LENGTH.check("distance", distance)
    return max(1, round(model.k * distance))


#: What a progress callback of a search gets: (robots simulated up to N, trials done).
SearchProgress = Callable[[int, int], None]


def success_probabilities(model: TransportModel, b: float, max_legs: int, distance: float,
                          tolerance: float, n_trials: int, seed: int = 0,
                          progress: Callable[[int], None] | None = None
                          ) -> tuple[np.ndarray, np.ndarray]:
    """Estimated p0(N) and its standard error for N = 1 .. max_legs.

    The robots of 1 .. max_legs legs are the leg prefixes of one simulated robot, so one
    run estimates every N (each estimate exact in distribution; they share trials).
    ``progress`` is called with the trials of each finished block.
    """
    LENGTH.check("tolerance", tolerance)
    n_periods = periods_for(model, distance)

    def successes(speeds: np.ndarray) -> np.ndarray:
        error = np.abs(model.tau * speeds.sum(axis=-1) - distance)
        return np.count_nonzero(error < tolerance, axis=-1)

    counts = np.zeros(max_legs, dtype=np.int64)
    for _, block in map_blocks(model, b, max_legs, n_periods, n_trials, seed, successes,
                               nested=True, progress=progress):
        counts += block
    p = counts / n_trials
    return p, np.sqrt(p * (1.0 - p) / n_trials)


@dataclass(frozen=True)
class MinimalLegs:
    """The numerical N_{epsilon,p0} and how sure the Monte Carlo is of it.

    ``legs`` is the smallest N with p0-hat(N) >= p0 (None if no N up to ``searched`` does),
    ``p_hat`` and ``standard_error`` its estimate; ``low`` and ``high`` are the smallest N
    with p0-hat + 2 SE >= p0 and with p0-hat - 2 SE >= p0 (None if none), the range the
    answer could take with another seed.
    """

    legs: int | None
    p_hat: float
    standard_error: float
    low: int | None
    high: int | None
    searched: int
    periods: int


def _first_reaching(p: np.ndarray, p0: float) -> int | None:
    """1-based index of the first entry >= p0, or None."""
    hits = np.flatnonzero(p >= p0)
    return int(hits[0]) + 1 if hits.size else None


def searchable_legs(max_legs: int, n_periods: int, n_trials: int) -> int:
    """The largest N a search may simulate: ``max_legs``, or fewer where N x T or
    N x T x trials would pass the size limits (docs/model.md, "Limits")."""
    return max(1, min(max_legs, MAX_TRIAL_CONTACTS // n_periods,
                      MAX_RUN_CONTACTS // (n_periods * n_trials)))


def minimal_legs(model: TransportModel, b: float, distance: float, tolerance: float,
                 p0: float, n_trials: int, seed: int = 0, max_legs: int = 256,
                 progress: SearchProgress | None = None) -> MinimalLegs:
    """Smallest N with estimated p0(N) >= p0, searching N = 1 .. max_legs.

    The search simulates robots of up to 8 legs, then doubles the range until p0-hat - 2 SE
    reaches p0 somewhere in it (or max_legs, capped by the size limits, is reached); the
    answer comes from the last, widest run. ``progress(reach, trials)`` follows each run.
    """
    PROBABILITY.check("p0", p0)
    POSITIVE_INT.check("max_legs", max_legs)
    max_legs = searchable_legs(max_legs, periods_for(model, distance), n_trials)
    reach = min(8, max_legs)
    while True:
        report = None if progress is None else (lambda done, at=reach: progress(at, done))
        p, se = success_probabilities(model, b, reach, distance, tolerance, n_trials, seed,
                                      report)
        if _first_reaching(p - 2.0 * se, p0) or reach == max_legs:
            break
        reach = min(2 * reach, max_legs)
    legs = _first_reaching(p, p0)
    at = (legs or reach) - 1
    return MinimalLegs(legs, float(p[at]), float(se[at]), _first_reaching(p + 2.0 * se, p0),
                       _first_reaching(p - 2.0 * se, p0), reach, periods_for(model, distance))


def legs_bound(p0: float, b: float, bacs: float) -> float:
    """The paper's bound log(1 - p0^(1/(k D))) / log(b), with bacs = k D (0 when b = 0)."""
    PROBABILITY.check("p0", p0)
    NOISE.check("b", b)
    POSITIVE.check("bacs", bacs)
    if b == 0.0:
        return 0.0
    return math.log(-math.expm1(math.log(p0) / bacs)) / math.log(b)


def bound_legs(bound: float) -> int:
    """The smallest whole number of leg pairs that satisfies the bound (at least 1)."""
    return max(1, math.ceil(bound - 1e-9))


@dataclass(frozen=True)
class BoundPremise:
    """Whether every bac with a contact keeps the transport within tolerance."""

    holds: bool
    worst_error: float
    reason: str


def bound_premise(model: TransportModel, distance: float, tolerance: float) -> BoundPremise:
    """Check the bound's premise for this model, distance and tolerance.

    With no bac lost, each bac moves at a speed between min f / gamma and max f / gamma, so
    |D-hat - D| <= |T tau v_open - D| + T tau max|f / gamma - v_open| (the worst error). When
    that is below epsilon and T <= k D, P(success) >= (1 - b^N)^T >= (1 - b^N)^(k D).
    """
    LENGTH.check("tolerance", tolerance)
    periods = periods_for(model, distance)
    spread = max(model.profile.maximum / model.gamma - model.v_open,
                 model.v_open - model.profile.minimum / model.gamma, 0.0)
    worst = abs(periods * model.stride - distance) + periods * model.tau * spread
    bacs = model.k * distance
    if periods > bacs * (1.0 + 1e-9):
        return BoundPremise(False, worst, f"T = {periods} bacs exceeds k D = {bacs:.4g}")
    if worst >= tolerance:
        return BoundPremise(False, worst, f"the worst error of a transport without lost bacs, "
                                          f"{worst:.4g} m, is not below epsilon = {tolerance:g} m")
    return BoundPremise(True, worst, f"the worst error of a transport without lost bacs, "
                                     f"{worst:.4g} m, is below epsilon = {tolerance:g} m")


@dataclass(frozen=True)
class Plan:
    """How many leg pairs a transport needs: numerically and by the paper's bound."""

    distance: float
    tolerance: float
    p0: float
    b: float
    periods: int
    bacs: float
    numerical: MinimalLegs
    bound: float
    bound_legs: int
    premise: BoundPremise

    def as_dict(self) -> dict:
        numerical = self.numerical
        return {"distance": self.distance, "tolerance": self.tolerance, "p0": self.p0,
                "b": self.b, "periods": self.periods, "k_times_distance": self.bacs,
                "minimal_legs": numerical.legs, "p_hat": numerical.p_hat,
                "standard_error": numerical.standard_error,
                "minimal_legs_range": [numerical.low, numerical.high],
                "searched_up_to": numerical.searched,
                "bound": self.bound, "bound_legs": self.bound_legs,
                "bound_guaranteed": self.premise.holds, "bound_premise": self.premise.reason}


def plan(model: TransportModel, distance: float, tolerance: float, p0: float, b: float,
         n_trials: int = 20_000, seed: int = 0, max_legs: int = 256,
         progress: SearchProgress | None = None) -> Plan:
    """N_{epsilon,p0} for carrying over ``distance`` within ``tolerance`` with probability p0
    (``progress`` as for :func:`minimal_legs`)."""
    numerical = minimal_legs(model, b, distance, tolerance, p0, n_trials, seed, max_legs,
                             progress)
    bacs = model.k * distance
    bound = legs_bound(p0, b, bacs)
    return Plan(distance, tolerance, p0, b, numerical.periods, bacs, numerical, bound,
                bound_legs(bound), bound_premise(model, distance, tolerance))


def normalized_speeds(model: TransportModel, b: float, n_legs: int, n_periods: int,
                      n_trials: int, seed: int = 0) -> np.ndarray:
    """Samples of v-hat^[N]_T / v_open."""
    return simulate(model, b, n_legs, n_periods, n_trials, seed) / model.v_open
