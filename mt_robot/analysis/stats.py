"""Statistics of the bacs and of the velocity against the paper's model (pure: numpy; scipy
for the fit test only).

* **b-hat**: the fraction of lost bacs among the observed ones, with an exact
  (Clopper-Pearson) confidence interval, computed here with numpy (:func:`clopper_pearson`).
* **G**: the model's distribution of ``u = tau_u / tau``
  (:func:`mt_robot.model.transport.duration_cdf`),
  ``G(u) = (1 - b) u + b`` on ``[0, 1]``: a bac is lost (``u = 0``) with probability ``b``,
  else ``u`` is uniform on ``(0, 1]``. The empirical CDF of ``u`` is compared with G at
  ``b = b-hat``. Goodness of fit: the atom at 0 is what b-hat estimates, so the test is on
  the rest: the one-sample Kolmogorov-Smirnov test of the non-lost ``u`` against the
  uniform distribution on [0, 1] (``scipy.stats.kstest``; no parameter is estimated from
  those values, so its p-value is exact). scipy.stats is imported only for it: its import
  takes 1.4 to 2.3 s on this 2-core VM, more than an N = 3 trial, and every sweep worker
  computes b-hat for its rows but never the fit.
* **v / v_open**: summary statistics of the per-cycle velocity over the open-loop velocity.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LossRate:
    """``lost`` of ``n`` observed bacs; ``b_hat`` with its ``confidence`` interval."""

    lost: int
    n: int
    b_hat: float
    low: float
    high: float
    confidence: float


#: Relative tolerance of the interval's bounds.
TOLERANCE = 1e-14


def loss_rate(lost: int, n: int, confidence: float = 0.95) -> LossRate | None:
    """b-hat and its Clopper-Pearson interval; None without observed bacs."""
    if n == 0:
        return None
    low, high = clopper_pearson(lost, n, confidence)
    return LossRate(lost, n, lost / n, low, high, confidence)


def clopper_pearson(k: int, n: int, confidence: float) -> tuple[float, float]:
    """The exact two-sided interval for a binomial proportion after ``k`` of ``n``: the
    ``p`` at which P(X >= k) and P(X <= k) are each ``(1 - confidence) / 2``, X ~ B(n, p).
    scipy's ``binomtest(k, n).proportion_ci(method="exact")`` solves the same equations, to
    2e-12 (by root finding on the binomial tails too); this agrees with it to 5e-13 over
    n = 1..15000 and takes 0.5 ms for n = 237 on this 2-core VM, against 7 ms."""
    tail = (1 - confidence) / 2
    i = np.arange(n + 1)
    log_factorial = np.array([math.lgamma(j + 1) for j in range(n + 1)])
    log_comb = log_factorial[n] - log_factorial - log_factorial[::-1]   # C(n, i) overflows

    def pmf(p: float) -> np.ndarray:   # P(X = i), i = 0..n
        return np.exp(log_comb + i * math.log(p) + (n - i) * math.log1p(-p))

    def density(a: int, p: float) -> float:   # d/dp P(X >= a) = n P(Y = a - 1), Y ~ B(n-1, p)
        log_comb_y = log_factorial[n - 1] - log_factorial[a - 1] - log_factorial[n - a]
        return n * math.exp(log_comb_y + (a - 1) * math.log(p) + (n - a) * math.log1p(-p))

    low = 0.0 if k == 0 else _increasing_root(lambda p: pmf(p)[k:].sum() - tail,
                                              lambda p: density(k, p), k / n)
    high = 1.0 if k == n else _increasing_root(lambda p: tail - pmf(p)[:k + 1].sum(),
                                               lambda p: density(k + 1, p), k / n)
    return low, high


def _increasing_root(f, df, start: float) -> float:
    """The root in (0, 1) of ``f``, increasing there with derivative ``df``: Newton steps
    from ``start``, each kept strictly inside the bracket that the signs of ``f`` have
    narrowed (a step that would not be bisects instead), until a step or the bracket is
    within 1e-14 relative: past that the roundoff of the tail sums decides."""
    low, high = 0.0, 1.0
    p = min(max(start, 1e-3), 1 - 1e-3)
    while True:
        value = f(p)
        if value == 0:
            return p
        if value < 0:
            low = p
        else:
            high = p
        slope = df(p)
        step = value / slope if slope > 0 else math.inf
        if abs(step) <= TOLERANCE * p:
            return p - step
        guess = p - step
        p = guess if low < guess < high else (low + high) / 2
        if high - low <= TOLERANCE * high:
            return p


def ecdf(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values and the empirical CDF at each (right-continuous steps)."""
    x = np.sort(np.asarray(values, dtype=float))
    return x, np.arange(1, len(x) + 1) / len(x)


@dataclass(frozen=True)
class FitTest:
    """A goodness-of-fit test: its name, statistic, p-value and sample size; and, for data
    measured on a grid, the grid's step (``resolution``) and the p-value that allows for it
    (``p_value_sampled``; the same as ``p_value`` without a step)."""

    test: str
    statistic: float
    p_value: float
    n: int
    resolution: float = 0.0
    p_value_sampled: float | None = None


#: How far (in steps of the grid) sampling can move the empirical CDF of the non-lost
#: tau_u / tau: a measured ratio is within one step of the true one (G rises at slope 1
#: there), and a contact shorter than a step is seen with probability w / step, so the
#: missed ones take at most half a step of mass from the bottom.
SAMPLING_SLACK = 1.5


def duration_fit(ratios: np.ndarray, resolution: float = 0.0) -> FitTest | None:
    """KS test of the non-lost ``tau_u / tau`` against U(0, 1); None with none.

    ``p_value`` is the test's for continuous data. tau_u is measured on the contact
    samples' grid, ``resolution`` (sample period / tau) apart, which alone makes the test
    reject G-distributed durations once there are thousands (at 60 Hz in a 1 s window a
    rejection rate of 0.36 at n = 3000, 1.0 at 8000, against 0.05). The empirical CDF of
    the true durations is within :data:`SAMPLING_SLACK` steps of the measured one, so their
    D is at least the measured D less that: ``p_value_sampled`` = P(D_n >= D - slack)
    under G, a conservative p-value that allows for the sampling."""
    kept = np.asarray(ratios, dtype=float)
    kept = kept[kept > 0]
    if not len(kept):
        return None
    from scipy import stats  # only here: see the module's docstring
    result = stats.kstest(kept, "uniform")
    statistic = float(result.statistic)
    sampled = float(stats.kstwo.sf(max(statistic - SAMPLING_SLACK * resolution, 0.0),
                                   len(kept))) if resolution > 0 else float(result.pvalue)
    return FitTest("Kolmogorov-Smirnov, non-lost tau_u/tau vs U(0, 1)", statistic,
                   float(result.pvalue), len(kept), resolution, sampled)


@dataclass(frozen=True)
class Distribution:
    """Sample size, mean, standard deviation and quantiles of a sample."""

    n: int
    mean: float
    std: float
    minimum: float
    q10: float
    median: float
    q90: float
    maximum: float


def describe(values: np.ndarray) -> Distribution | None:
    """Summary of ``values``; None when empty."""
    values = np.asarray(values, dtype=float)
    if not len(values):
        return None
    q10, median, q90 = np.quantile(values, [0.1, 0.5, 0.9])
    return Distribution(len(values), float(values.mean()),
                        float(values.std(ddof=1)) if len(values) > 1 else 0.0,
                        float(values.min()), float(q10), float(median), float(q90),
                        float(values.max()))
