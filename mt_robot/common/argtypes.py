"""argparse types shared by every ``matter-transport`` command (pure), built on the rules of
:mod:`mt_robot.common.checks`.

A bad value becomes argparse's one line naming the option, the value and what is allowed,
in the vocabulary's words (``argument --n: '0' is not allowed; expected an integer >= 1``;
exit code 2), never a traceback. Text that is not a number at all is refused the same way.
"""
from __future__ import annotations

import argparse
from typing import Callable

from mt_robot.common import checks


def from_rule(rule: checks.Rule, convert: Callable[[str], object] = float):
    """An argparse type: ``convert`` the text (``float`` or ``int``), then apply ``rule``."""
    def parse(text: str):
        try:
            value = convert(text)
        except ValueError:
            value = None   # not a number at all: refused with the same words
        if value is None or not rule.test(value):
            raise argparse.ArgumentTypeError(checks.refusal(repr(text), rule.allowed))
        return value
    return parse


def integer(low: int, high: int | None = None):
    """An argparse type: an integer from ``low`` to ``high`` (no upper bound if None)."""
    return from_rule(checks.integer(low, high), int)


def number_list(parse_one: Callable[[str], float]):
    """An argparse type: comma-separated values, each parsed by ``parse_one`` (a refusal
    names the part that is not allowed); empty parts are skipped."""
    def parse(text: str) -> tuple:
        return tuple(parse_one(part.strip()) for part in text.split(",") if part.strip())
    return parse


#: A finite number > 0.
positive_number = from_rule(checks.POSITIVE)
