"""Statistics of the bacs and of the velocity against the paper's model (pure, scipy).

* **b-hat**: the fraction of lost bacs among the observed ones, with an exact
  (Clopper-Pearson) confidence interval (``scipy.stats.binomtest``).
* **G**: the model's distribution of ``u = tau_u / tau``
  (:func:`mt_robot.model.transport.duration_cdf`),
  ``G(u) = (1 - b) u + b`` on ``[0, 1]``: a bac is lost (``u = 0``) with probability ``b``,
  else ``u`` is uniform on ``(0, 1]``. The empirical CDF of ``u`` is compared with G at
  ``b = b-hat``. Goodness of fit: the atom at 0 is what b-hat estimates, so the test is on
  the rest: the one-sample Kolmogorov-Smirnov test of the non-lost ``u`` against the
  uniform distribution on [0, 1] (``scipy.stats.kstest``; no parameter is estimated from
  those values, so its p-value is exact).
* **v / v_open**: summary statistics of the per-cycle velocity over the open-loop velocity.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class LossRate:
    """``lost`` of ``n`` observed bacs; ``b_hat`` with its ``confidence`` interval."""

    lost: int
    n: int
    b_hat: float
    low: float
    high: float
    confidence: float


def loss_rate(lost: int, n: int, confidence: float = 0.95) -> LossRate | None:
    """b-hat and its Clopper-Pearson interval; None without observed bacs."""
    if n == 0:
        return None
    interval = stats.binomtest(lost, n).proportion_ci(confidence_level=confidence,
                                                       method="exact")
    return LossRate(lost, n, lost / n, float(interval.low), float(interval.high), confidence)


def ecdf(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sorted values and the empirical CDF at each (right-continuous steps)."""
    x = np.sort(np.asarray(values, dtype=float))
    return x, np.arange(1, len(x) + 1) / len(x)


@dataclass(frozen=True)
class FitTest:
    """A goodness-of-fit test: its name, statistic, p-value and sample size."""

    test: str
    statistic: float
    p_value: float
    n: int


def duration_fit(ratios: np.ndarray) -> FitTest | None:
    """KS test of the non-lost ``tau_u / tau`` against U(0, 1); None with none."""
    kept = np.asarray(ratios, dtype=float)
    kept = kept[kept > 0]
    if not len(kept):
        return None
    result = stats.kstest(kept, "uniform")
    return FitTest("Kolmogorov-Smirnov, non-lost tau_u/tau vs U(0, 1)", float(result.statistic),
                   float(result.pvalue), len(kept))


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
