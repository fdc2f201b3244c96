"""argparse types shared by every ``matter-transport`` command (pure), built on the rules of
:mod:`mt_robot.common.checks`.

A bad value becomes argparse's one line naming the option, the value and what is allowed,
in the vocabulary's words (``argument --n: '0' is not allowed; expected an integer >= 1``;
exit code 2), never a traceback. Text that is not a number at all is refused the same way.
"""
from __future__ import annotations

import argparse
from pathlib import Path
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


#: What :func:`number_list` allows, besides what ``parse_one`` allows of each value.
LIST_ALLOWED = "one or more comma-separated values, none of them empty"


def number_list(parse_one: Callable[[str], float]):
    """An argparse type: one or more comma-separated values, each parsed by ``parse_one`` (a
    refusal names the part that is not allowed). One trailing comma is allowed (``1,2,``);
    an empty list or an empty value within it (``0.3,,0.6``) is refused, as it is more
    likely a slip than a wish for fewer values."""
    def parse(text: str) -> tuple:
        parts = [part.strip() for part in text.split(",")]
        if len(parts) > 1 and not parts[-1]:
            parts.pop()
        if not all(parts):
            raise argparse.ArgumentTypeError(checks.refusal(repr(text), LIST_ALLOWED))
        return tuple(parse_one(part) for part in parts)
    return parse


def folder(text: str) -> Path:
    """An argparse type: a folder path that is not empty (``Path("")`` would be the working
    directory, which an empty ``--out ""``, e.g. an unset shell variable, does not mean)."""
    if not text:
        raise argparse.ArgumentTypeError(checks.refusal(repr(text), "a folder path that is "
                                                                    "not empty"))
    return Path(text)


#: A finite number > 0.
positive_number = from_rule(checks.POSITIVE)
