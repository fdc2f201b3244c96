"""Input rules shared by the model functions and the command line.

A :class:`Rule` says what values are allowed. ``rule.check(name, value)`` raises ValueError
with a message naming the input, the value and the rule, e.g.
``b = 1.5 is not allowed: b must be in [0, 1)``; the command line reuses ``rule.allowed``
for its own messages.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Callable


def is_number(value) -> bool:
    """True for a finite real number (bool excluded)."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value))


def is_integer(value) -> bool:
    """True for an integer (bool excluded)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


@dataclass(frozen=True)
class Rule:
    """Allowed values: a test and its description (completing "must be ...")."""

    allowed: str
    test: Callable[[object], bool]

    def check(self, name: str, value) -> None:
        """Raise ValueError unless ``value`` is allowed."""
        if not self.test(value):
            raise ValueError(f"{name} = {value!r} is not allowed: {name} must be {self.allowed}")


NOISE = Rule("in [0, 1)", lambda v: is_number(v) and 0.0 <= v < 1.0)
PROBABILITY = Rule("in (0, 1)", lambda v: is_number(v) and 0.0 < v < 1.0)
UNIT_INTERVAL = Rule("in [0, 1]", lambda v: is_number(v) and 0.0 <= v <= 1.0)
POSITIVE = Rule("a positive number", lambda v: is_number(v) and v > 0.0)
POSITIVE_INT = Rule("a positive integer", lambda v: is_integer(v) and v >= 1)
SEED = Rule("a non-negative integer", lambda v: is_integer(v) and v >= 0)


# Size limits (docs/model.md, "Limits"). Memory: the contacts of one trial are simulated
# together, about 40 bytes each, and simulate keeps one number per trial (per bac for the
# bac-level runs). Time: about 10^8 contacts per second here.
#: Most leg pairs N of a simulated robot (and of plan's search).
MAX_LEGS = 4096
#: Most contacts N x T of one trial (170 MB of working arrays).
MAX_TRIAL_CONTACTS = 1 << 22
#: Most values a run keeps: trials (simulate) or trials x T (the bac-level runs), 8 bytes each.
MAX_KEPT_VALUES = 10**7
#: Most contacts N x T x trials of one run (about 3 hours here).
MAX_RUN_CONTACTS = 10**12


def check_sizes(names: tuple[str, str, str], n_legs: int, n_periods: int, n_trials: int,
                kept_per_trial: int | None = 1) -> None:
    """Raise ValueError, naming the inputs as ``names`` (legs, periods, trials), when a run
    would pass a size limit; ``kept_per_trial`` values are kept per trial (None: none)."""
    legs, periods, trials = names
    if n_legs > MAX_LEGS:
        raise ValueError(f"{legs} = {n_legs} is not allowed: {legs} must be at most {MAX_LEGS}")
    if n_legs * n_periods > MAX_TRIAL_CONTACTS:
        raise ValueError(f"{legs} x {periods} = {n_legs} x {n_periods} is not allowed: one "
                         f"trial's contacts must be at most {MAX_TRIAL_CONTACTS:,}")
    if kept_per_trial is not None and n_trials * kept_per_trial > MAX_KEPT_VALUES:
        what = trials if kept_per_trial == 1 else f"{trials} x {periods}"
        raise ValueError(f"{what} = {n_trials * kept_per_trial} is not allowed: a run keeps "
                         f"at most {MAX_KEPT_VALUES:,} values")
    if n_legs * n_periods * n_trials > MAX_RUN_CONTACTS:
        raise ValueError(f"{legs} x {periods} x {trials} = {n_legs * n_periods * n_trials:.3g} "
                         f"is not allowed: a run simulates at most {MAX_RUN_CONTACTS:.0e} "
                         "contacts (about 3 hours)")
