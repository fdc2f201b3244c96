"""How a simulated trial ends (pure: no rclpy, no pybullet).

:class:`OutcomeMonitor` is fed one sample at a time (sim time, the head's ``base_link`` x
and y in the world frame, and each module's up-axis z from ``World.module_up_z()``, or
only their lower bound ``World.lowest_up_z()``: what counts is whether one is below 0) and
says, at the first sample where one applies, how the trial ended:

* ``rolled_over``: some module's up axis points below the horizontal (z < 0; z = 0, a
  module on its side, is not yet rolled over);
* ``left_terrain``: the head is outside the terrain rectangle ``extent``
  (``TerrainSpec.extent``: x < x_min or x > x_max or y < y_min or y > y_max; on the edge
  is still on the terrain);
* ``reached``: the head's x displacement from ``x0`` is at least ``distance``;
* ``stalled``: sim time is at ``deadline`` or later (the period cap) without any of the
  above.

When several apply at the same sample the first of that list wins: a robot upside down
or off the blocks has not transported anything, whatever its x. ``distance`` and
``deadline`` may be None (never reached, never stalled), e.g. for a bridge that only
watches for roll-overs and the terrain edge.
"""
from __future__ import annotations

from typing import Sequence

ROLLED_OVER = "rolled_over"
LEFT_TERRAIN = "left_terrain"
REACHED = "reached"
STALLED = "stalled"
#: Every outcome, in the order of precedence at one sample.
OUTCOMES = (ROLLED_OVER, LEFT_TERRAIN, REACHED, STALLED)


class OutcomeMonitor:
    """Watches one trial: terrain ``extent`` (x_min, x_max, y_min, y_max) in m, the x
    displacement ``distance`` (m) from ``x0`` that counts as arrival, and the sim time
    ``deadline`` (s) of the period cap."""

    def __init__(self, extent: Sequence[float], distance: float | None = None,
                 deadline: float | None = None, x0: float = 0.0):
        self.x_min, self.x_max, self.y_min, self.y_max = (float(v) for v in extent)
        self.distance, self.deadline, self.x0 = distance, deadline, x0
        self.outcome: str | None = None   # the first outcome found, then kept
        self.time: float | None = None    # sim time of the sample that decided it

    def update(self, t: float, x: float, y: float, up_z: Sequence[float]) -> str | None:
        """Feed the sample at sim time ``t``; returns the outcome once decided (and the same
        one for every later sample), else None."""
        if self.outcome is None:
            self.outcome = self._judge(t, x, y, up_z)
            self.time = t if self.outcome is not None else None
        return self.outcome

    def _judge(self, t: float, x: float, y: float, up_z: Sequence[float]) -> str | None:
        if any(z < 0.0 for z in up_z):
            return ROLLED_OVER
        if not (self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max):
            return LEFT_TERRAIN
        if self.distance is not None and x - self.x0 >= self.distance:
            return REACHED
        if self.deadline is not None and t >= self.deadline:
            return STALLED
        return None
