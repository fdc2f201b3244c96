"""A node parameter's declaration, without rclpy: :class:`ParamSpec`.

Every node of the stack describes its parameters as ``ParamSpec`` tuples (the simulator's
settings, :class:`mt_sim_bridge.sim.config.Setting`, are ParamSpecs too).
:mod:`mt_robot.ros.node_support` declares them on a node with descriptors rclpy enforces;
the pure code checks values against the same :meth:`ParamSpec.rule`, in the one wording of
:mod:`mt_robot.common.checks`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mt_robot.common import checks

_KINDS = {bool: "boolean", int: "integer", float: "number", str: "string"}
ANY_STRING = checks.Rule("a string", lambda value: isinstance(value, str))


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter: default (its type is the parameter's type), documentation,
    an optional inclusive range [low, high] with an optional integer step, the allowed
    string values ``choices`` (empty: any), read-only flag, and ``also``: a rule the node
    checks beyond these, against the robot or another parameter, in words (the
    descriptor's range alone would promise more than the node takes)."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    step: int | None = None
    read_only: bool = False
    choices: tuple[str, ...] = ()
    also: str = ""

    def rule(self) -> checks.Rule:
        """The values this parameter allows: its default's type, range, step and choices."""
        default = self.default
        if self.choices:
            return checks.one_of(self.choices)
        if isinstance(default, bool):
            return checks.BOOLEAN
        if isinstance(default, str):
            return ANY_STRING
        if isinstance(default, (list, tuple)):
            return self._list_rule()
        if isinstance(default, int):
            if self.step and self.low is not None:
                values = list(range(int(self.low), int(self.high) + 1, self.step))
                if len(values) <= 4:
                    return checks.one_of(values)
            return checks.integer(self.low, self.high)
        return checks.number(self.low, self.high, unit=self.unit)

    def allowed(self) -> str:
        """What values are allowed, in words (completing "expected ...")."""
        return self.rule().allowed

    def refusal(self, value: Any) -> str | None:
        """Why ``value`` is refused by a check rclpy does not make (``choices``), or None."""
        if self.choices and not self.rule().test(value):
            return f"parameter {checks.not_allowed(self.name, value, self.allowed())}"
        return None

    def _list_rule(self) -> checks.Rule:
        kinds = {type(item) for item in self.default}
        kind = _KINDS.get(kinds.pop(), "value") if len(kinds) == 1 else "value"
        bounds = "" if self.low is None else \
            f" from {self.low} to {self.high}{' ' + self.unit if self.unit else ''}"
        return checks.Rule(f"a list of {kind}s{bounds}", lambda value: isinstance(
            value, (list, tuple)) and all(
            self.low is None or (checks.is_number(x) and self.low <= x <= self.high)
            for x in value))
