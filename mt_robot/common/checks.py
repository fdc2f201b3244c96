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
