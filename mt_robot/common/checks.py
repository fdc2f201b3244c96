"""One vocabulary of input checks: rules for allowed values and the one wording of a refusal.

Every refused setting, parameter, config-file value or command-line option of the stack
says the same thing in the same words::

    <name> = <value> is not allowed; expected <allowed>

e.g. ``b = 1.5 is not allowed; expected a number in [0, 1)``. A :class:`Rule` holds a test
and its ``allowed`` text (a noun phrase completing "expected ..."); ``rule.check(name,
value)`` raises :class:`NotAllowed`, or the subclass the caller gives (a config file's
:class:`~mt_robot.contract.paramfile.SettingError`), with that message and the name, value
and allowed text as attributes. On the command line argparse names the option itself
(``argument --b: '1.5' is not allowed; expected ...``), so
:mod:`mt_robot.common.argtypes` words its refusals with :func:`refusal`, the same words
after the name.

The rule makers :func:`number`, :func:`integer` and :func:`one_of` word ranges alike
everywhere: ``a number from 0.2 to 20.0 s`` (closed), ``a number in (0, 0.01] s`` (an open
end), ``a finite number > 0`` (one bound), ``an integer from 1 to 16``, ``an integer >= 0``,
``one of ['uniform', 'normal']``.
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any, Callable, Iterable


def is_number(value) -> bool:
    """True for a finite real number (bool excluded)."""
    return (isinstance(value, numbers.Real) and not isinstance(value, bool)
            and math.isfinite(value))


def is_integer(value) -> bool:
    """True for an integer (bool excluded)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def refusal(shown: str, allowed: str) -> str:
    """The refusal after the name: ``<shown> is not allowed; expected <allowed>``."""
    return f"{shown} is not allowed; expected {allowed}"


def not_allowed(name: str, value: Any, allowed: str) -> str:
    """The whole refusal: ``<name> = <value!r> is not allowed; expected <allowed>``."""
    return f"{name} = {refusal(repr(value), allowed)}"


class NotAllowed(ValueError):
    """A value is not allowed; the message is :func:`not_allowed`'s, and ``name``, ``value``
    and ``allowed`` are kept so a caller can name the input its own way."""

    def __init__(self, name: str, value: Any, allowed: str):
        super().__init__(not_allowed(name, value, allowed))
        self.name, self.value, self.allowed = name, value, allowed


@dataclass(frozen=True)
class Rule:
    """Allowed values: a test and its description (completing "expected ...")."""

    allowed: str
    test: Callable[[Any], bool]

    def check(self, name: str, value, error: type[NotAllowed] = NotAllowed):
        """Return ``value`` if allowed, else raise ``error(name, value, self.allowed)``."""
        if not self.test(value):
            raise error(name, value, self.allowed)
        return value

    def explained(self, why: str) -> "Rule":
        """The same rule with the reason for it after its description."""
        return Rule(f"{self.allowed} ({why})", self.test)


def _range(noun: str, low: str | None, high: str | None, open_low: bool = False,
           open_high: bool = False) -> str:
    """The words of a range of ``noun`` values from ``low`` to ``high`` (shown as given;
    None: unbounded on that side)."""
    if low is not None and high is not None:
        if open_low or open_high:
            return f"{noun} in {'(' if open_low else '['}{low}, {high}{')' if open_high else ']'}"
        return f"{noun} from {low} to {high}"
    if low is not None:
        return f"{noun} {'>' if open_low else '>='} {low}"
    if high is not None:
        return f"{noun} {'<' if open_high else '<='} {high}"
    return noun


def number(low: float | None = None, high: float | None = None, *, open_low: bool = False,
           open_high: bool = False, unit: str = "", low_name: str = "",
           high_name: str = "") -> Rule:
    """A finite number within ``low`` .. ``high`` (None: unbounded on that side), each end
    included unless ``open_low`` / ``open_high``; ``unit`` ends the description, and a
    bound that is another input's value is shown with its name (``low_name``)."""
    def shown(value, name):
        if value is None:
            return None
        # another input's value, or a derived one: named, in a short form
        return f"{name} ({value:g})" if name else f"{value}"

    def test(value) -> bool:
        return is_number(value) \
            and (low is None or (value > low if open_low else value >= low)) \
            and (high is None or (value < high if open_high else value <= high))

    # "a number from 0 to 1" is finite; "a number >= 0" alone would allow infinity
    noun = "a number" if low is not None and high is not None else "a finite number"
    allowed = _range(noun, shown(low, low_name), shown(high, high_name), open_low, open_high)
    return Rule(f"{allowed} {unit}" if unit else allowed, test)


def integer(low: int | None = None, high: int | None = None) -> Rule:
    """An integer (bool excluded) from ``low`` to ``high``, both included (None: unbounded)."""
    return Rule(_range("an integer", None if low is None else f"{low}",
                       None if high is None else f"{high}"),
                lambda value: is_integer(value)
                and (low is None or value >= low) and (high is None or value <= high))


def one_of(choices: Iterable) -> Rule:
    """One of ``choices`` (compared with ``==``; bool and int kept apart)."""
    choices = list(choices)
    return Rule(f"one of {choices}", lambda value: any(
        value == choice and type(value) is type(choice) for choice in choices))


FINITE = number()
POSITIVE = number(0, open_low=True)
NON_NEGATIVE = number(0)
NOISE = number(0, 1, open_high=True)
PROBABILITY = number(0, 1, open_low=True, open_high=True)
UNIT_INTERVAL = number(0, 1)
POSITIVE_INT = integer(1)
SEED = integer(0)
BOOLEAN = Rule("true or false", lambda value: isinstance(value, bool))
