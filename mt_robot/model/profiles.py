"""Thrust profiles f(t) of one bac, as functions of the phase s = t / tau in [0, 1).

A profile is periodic in the bac duration tau: a contact that starts at phase c1 / tau and
lasts past the bac's end keeps drawing thrust from the start of the next bac. Every profile
offers, in phase units (force times fraction of tau):

* ``window_integral(start, duration)``: the integral of f over [start, start + duration],
  vectorized over numpy arrays, for start in [0, 1) and duration in [0, 1]. The impulse of a
  contact is ``f_u = tau * window_integral(c1 / tau, tau_u / tau)``.
* ``impulse(start, duration)``: the same integral for one contact, in plain Python floats
  (the per-trial reference loop of the benchmark uses it; tests compare the two).
* ``mean``, ``minimum``, ``maximum`` (N) and ``__call__(phase)`` (the force itself).

Two profiles exist: :class:`RaisedParabola` (the documented default) and
:class:`TabulatedProfile` (piecewise linear through samples, e.g. the simulator's
calibration or a CSV file).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from mt_robot.common.checks import UNIT_INTERVAL
from mt_robot.model.limits import THRUST, THRUST_SAMPLE
from mt_robot.model.workspace import Workspace


@dataclass(frozen=True)
class RaisedParabola:
    """f(s) = F [(1 - a) + 6 a s (1 - s)] on s in [0, 1), repeated every bac.

    ``mean_force`` F (N) is the mean thrust over a bac; ``ripple`` a in [0, 1] is the share
    of it delivered as a parabolic stance pulse (zero at touch-down and lift-off, peak at
    mid-bac) on top of a steady push. a = 0 is constant thrust F; a = 1 is the pure pulse
    6 F s (1 - s). The default a = 1/2 ranges from F / 2 at the bac's start to 5 F / 4 at
    its middle.
    """

    mean_force: float = 1.0
    ripple: float = 0.5

    def __post_init__(self) -> None:
        THRUST.check("mean_force", self.mean_force)
        UNIT_INTERVAL.check("ripple", self.ripple)

    @property
    def mean(self) -> float:
        return float(self.mean_force)

    @property
    def minimum(self) -> float:
        return self.mean_force * (1.0 - self.ripple)

    @property
    def maximum(self) -> float:
        return self.mean_force * (1.0 + self.ripple / 2.0)

    def __call__(self, phase):
        s = np.mod(phase, 1.0)
        return self.mean_force * ((1.0 - self.ripple) + 6.0 * self.ripple * s * (1.0 - s))

    def window_integral(self, start: np.ndarray, duration: np.ndarray,
                        work: Workspace | None = None) -> np.ndarray:
        """Integral of f over [start, start + duration], elementwise, in the inputs' dtype.

        With m = floor(start + duration) (1 when the window passes the bac's end),
        x = start + duration - m and the cumulative pulse g(s) = 3 s^2 - 2 s^3, the integral
        is F [(1 - a) duration + a (m + g(x) - g(start))]. g(x) - g(start) is computed as
        (duration - m) h with h = S (3 - 2 S) + 2 x start, S = x + start, so that short
        contacts lose no precision to cancellation. With ``work`` the result and the
        temporaries live in its arrays (valid until the next call with the same ``work``).
        """
        start, duration = np.asarray(start), np.asarray(duration)
        work = Workspace() if work is None else work
        shape = np.broadcast_shapes(start.shape, duration.shape)
        dtype = np.result_type(start, duration)
        x = np.add(start, duration, out=work.get("x", shape, dtype))
        wrapped = np.floor(x, out=work.get("wrapped", shape, dtype))
        x -= wrapped
        spread = np.add(x, start, out=work.get("spread", shape, dtype))
        x *= start
        h = np.multiply(spread, -2.0, out=work.get("h", shape, dtype))
        h += 3.0
        h *= spread
        h += x
        h += x
        pulse = np.subtract(duration, wrapped, out=spread)
        pulse *= h
        pulse += wrapped
        pulse *= self.ripple * self.mean_force
        steady = np.multiply(duration, (1.0 - self.ripple) * self.mean_force, out=x)
        pulse += steady
        return pulse

    def impulse(self, start: float, duration: float) -> float:
        """Integral of f over [start, start + duration] for one contact (plain floats)."""
        end = start + duration
        wrapped = 1.0 if end >= 1.0 else 0.0
        x = end - wrapped
        shape = wrapped + (3.0 * (x * x - start * start) - 2.0 * (x ** 3 - start ** 3))
        return self.mean_force * ((1.0 - self.ripple) * duration + self.ripple * shape)

    def describe(self) -> str:
        return (f"raised parabola, mean {self.mean_force:g} N, ripple {self.ripple:g} "
                f"(f from {self.minimum:g} to {self.maximum:g} N)")


@dataclass(frozen=True, eq=False)
class TabulatedProfile:
    """f through samples (phase_i, force_i), linear in between and periodic in the phase.

    ``phase`` must be strictly increasing in [0, 1); between the last sample and the first
    of the next bac (phase_0 + 1) f is linear too, so the profile is continuous. The
    integrals are exact for this piecewise-linear f.
    """

    phase: np.ndarray
    force: np.ndarray
    source: str = "table"
    _knots: np.ndarray = field(init=False, repr=False)
    _values: np.ndarray = field(init=False, repr=False)
    _cumulative: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        phase = np.asarray(self.phase, dtype=float)
        force = np.asarray(self.force, dtype=float)
        check_samples(phase, force)
        knots = np.concatenate(([phase[-1] - 1.0], phase, [phase[0] + 1.0]))
        values = np.concatenate(([force[-1]], force, [force[0]]))
        steps = np.diff(knots) * (values[:-1] + values[1:]) / 2.0
        cumulative = np.concatenate(([0.0], np.cumsum(steps)))
        # shift so that the cumulative integral is zero at phase 0
        cumulative -= self._integral_from_knot0(0.0, knots, values, cumulative)
        for name, value in (("phase", phase), ("force", force), ("_knots", knots),
                            ("_values", values), ("_cumulative", cumulative)):
            object.__setattr__(self, name, value)

    @staticmethod
    def _integral_from_knot0(s, knots, values, cumulative):
        i = np.clip(np.searchsorted(knots, s, side="right") - 1, 0, len(knots) - 2)
        d = s - knots[i]
        slope = (values[i + 1] - values[i]) / (knots[i + 1] - knots[i])
        return cumulative[i] + values[i] * d + slope * d * d / 2.0

    @property
    def mean(self) -> float:
        # one period: from knot 0 (phase_last - 1) to the last sample (phase_last)
        return float(self._cumulative[-2] - self._cumulative[0])

    @property
    def minimum(self) -> float:
        return float(self.force.min())

    @property
    def maximum(self) -> float:
        return float(self.force.max())

    def __call__(self, phase):
        return np.interp(np.mod(phase, 1.0), self._knots, self._values)

    def _cumulative_at(self, s):
        """Integral of f from phase 0 to s, for s in [0, 2)."""
        whole = np.floor(s)
        part = self._integral_from_knot0(s - whole, self._knots, self._values,
                                         self._cumulative)
        return whole * self.mean + part

    def window_integral(self, start: np.ndarray, duration: np.ndarray,
                        work: Workspace | None = None) -> np.ndarray:
        """Integral of f over [start, start + duration], elementwise, in float64.

        ``work`` is accepted for symmetry with :class:`RaisedParabola` and not used.
        """
        start = np.asarray(start, dtype=float)
        end = start + np.asarray(duration, dtype=float)
        return self._cumulative_at(end) - self._cumulative_at(start)

    def impulse(self, start: float, duration: float) -> float:
        """Integral of f over [start, start + duration] for one contact (plain floats)."""
        return self._cumulative_scalar(start + duration) - self._cumulative_scalar(start)

    def _cumulative_scalar(self, s: float) -> float:
        whole = float(int(s))
        part = s - whole
        knots = self._knots
        i = min(max(bisect.bisect_right(knots, part) - 1, 0), len(knots) - 2)
        d = part - knots[i]
        slope = (self._values[i + 1] - self._values[i]) / (knots[i + 1] - knots[i])
        cum = self._cumulative[i] + self._values[i] * d + slope * d * d / 2.0
        return whole * self.mean + float(cum)

    def describe(self) -> str:
        return (f"{len(self.phase)} samples from {self.source}, mean {self.mean:.4g} N "
                f"(f from {self.minimum:.4g} to {self.maximum:.4g} N)")


def check_samples(phase: np.ndarray, force: np.ndarray) -> None:
    """Raise ValueError unless (phase, force) describe a usable periodic thrust profile,
    with forces and mean thrust within the scale of :mod:`mt_robot.model.limits`."""
    if phase.ndim != 1 or force.ndim != 1 or len(phase) != len(force):
        raise ValueError(f"phase and force must be 1-D lists of the same length, got "
                         f"{phase.shape} and {force.shape}")
    if len(phase) < 2:
        raise ValueError(f"a thrust profile needs at least 2 samples, got {len(phase)}")
    if not (np.all(np.isfinite(phase)) and np.all(np.isfinite(force))):
        raise ValueError("phase and force must be finite numbers")
    if phase[0] < 0.0 or phase[-1] >= 1.0 or np.any(np.diff(phase) <= 0.0):
        raise ValueError("phase (t/tau) must be strictly increasing within [0, 1)")
    for i, value in enumerate(force):
        THRUST_SAMPLE.check(f"force[{i}]", float(value))
    mean = np.trapezoid(np.append(force, force[0]), np.append(phase, phase[0] + 1.0))
    if not mean > 0.0:
        raise ValueError(f"the mean thrust over a bac must be positive, got {mean:.6g} N")
    THRUST.check("the mean thrust over a bac", float(mean))
