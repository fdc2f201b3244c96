"""argparse types shared by every ``matter-transport`` command (pure).

A bad value becomes argparse's one line naming the option, the value and what is allowed
(exit code 2), never a traceback.
"""
from __future__ import annotations

import argparse


def integer(low: int, high: int | None = None):
    """An argparse type: an integer from ``low`` to ``high`` (no upper bound if None)."""
    allowed = f">= {low}" if high is None else f"from {low} to {high}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed; expected an integer "
                                             f"{allowed}")
        return value
    return parse
