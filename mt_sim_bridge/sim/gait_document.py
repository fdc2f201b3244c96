"""What the bridge reads from gait_node's ``gait_parameters`` (pure: no rclpy).

gait_node latches a JSON object of every gait parameter in force (README.md, "Topics");
the bridge needs two figures of it for the trial summary: the gait ``period`` (speed in body
lengths per cycle) and the sim time the gait's start ramp ends (``start_time +
ramp_time``), from which the trial's steady speed is measured. A message that is not a JSON
object is ignored, and a field that is missing or not a usable number leaves its figure
unknown.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

from mt_robot.common import checks


@dataclass(frozen=True)
class GaitDocument:
    """One ``gait_parameters`` document (empty: nothing known yet)."""

    values: dict = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str) -> GaitDocument | None:
        """The document in the JSON ``text``, or None if it is not a JSON object."""
        try:
            values = json.loads(text)
        except json.JSONDecodeError:
            return None
        return cls(values) if isinstance(values, dict) else None

    def period(self) -> float | None:
        """The gait period (s), if the document gives a positive finite one."""
        period = _number(self.values.get("period"))
        return period if period is not None and period > 0 else None

    def steady_start(self) -> float | None:
        """Sim time (s) the gait's start ramp ends, ``start_time + ramp_time`` (no ramp if
        ``ramp_time`` is absent), if the gait has started."""
        start = _number(self.values.get("start_time"))
        ramp = _number(self.values.get("ramp_time", 0.0))
        return start + ramp if start is not None and ramp is not None else None


def _number(value) -> float | None:
    """``value`` as a finite float, or None for anything else (booleans included)."""
    return float(value) if checks.is_number(value) else None
