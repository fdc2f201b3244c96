"""Joints past their limits: how far the measured positions went beyond the URDF's (pure).

A joint beyond its limit is a fault on a robot (a broken stop, a slipped horn) and, in the
simulator, a solver that does not hold the stop (docs/sim.md, "The knees' hard stop"). From
the bag's ``robot_description`` (the ``<limit lower upper>`` of each revolute and prismatic
joint) and its ``joint_states`` positions from a start time on (the analysis's measured
stretch), :func:`limit_excursions` gives each limited joint's largest excursion past either
limit (rad or m) and the share of the samples in which some joint was more than
:data:`TOLERANCE` past its limit.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from mt_robot.analysis.run import JointSeries

#: Excursion (rad or m) a sample may have before it counts as past the limit: 0.05 rad,
#: 3 degrees, about what a stop gives and a hobby servo's gear backlash. (The simulator's
#: knees on flat ground go past theirs by 0.02 to 0.06 rad for N = 3..8 on fig4's measured
#: stretch, since the stop holds; by 0.03 to 0.13 before.)
TOLERANCE = 0.05
LIMITED_TYPES = ("revolute", "prismatic")


@dataclass(frozen=True)
class LimitExcursions:
    """``largest``: each limited joint's largest excursion past a limit (0 if it stayed
    within), description order; ``share``: the fraction of the samples with some joint more
    than ``tolerance`` past its limit; ``samples``: how many samples were read."""

    largest: dict[str, float]
    share: float
    samples: int
    tolerance: float = TOLERANCE

    @property
    def worst(self) -> tuple[str, float]:
        """The joint that went furthest past its limit, and how far."""
        name = max(self.largest, key=self.largest.get)
        return name, self.largest[name]


@lru_cache(maxsize=16)
def joint_limits(urdf: str) -> tuple[tuple[str, float, float], ...]:
    """``(name, lower, upper)`` of each revolute and prismatic joint of the URDF document
    with a ``<limit>`` that bounds it (lower < upper), document order; ValueError if it is
    not XML. Kept for the last documents read: a sweep's worker reads the same robot's
    (parsing it is 1 to 3 ms, a tenth of an N = 3 trial's cost beyond its physics)."""
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as err:
        raise ValueError(f"robot_description is not XML ({err})") from None
    limits = []
    for joint in root.iter("joint"):
        limit = joint.find("limit")
        if joint.get("type") not in LIMITED_TYPES or limit is None:
            continue
        lower, upper = (float(limit.get(bound, 0.0)) for bound in ("lower", "upper"))
        if lower < upper:
            limits.append((joint.get("name"), lower, upper))
    return tuple(limits)


def limit_excursions(urdf: str, states: JointSeries, start_ns: int | None = None,
                     tolerance: float = TOLERANCE) -> LimitExcursions | None:
    """The excursions of the ``states`` positions (those stamped at ``start_ns`` or later;
    None: all) past the limits of ``urdf``; None when no limited joint of the URDF is in
    the states or there is no such sample."""
    limits = [limit for limit in joint_limits(urdf) if limit[0] in states.names]
    rows = np.ones(len(states), dtype=bool) if start_ns is None else states.stamps >= start_ns
    if not limits or not rows.any():
        return None
    names, lower, upper = zip(*limits)
    positions = states.position[rows][:, [states.names.index(name) for name in names]]
    # NaN (a message without that joint's value) is within its limits
    past = np.nan_to_num(np.maximum(np.array(lower) - positions, positions - np.array(upper)),
                         nan=0.0)
    past = np.maximum(past, 0.0)
    largest = dict(zip(names, past.max(axis=0).tolist()))
    share = float(np.mean(np.any(past > tolerance, axis=1)))
    return LimitExcursions(largest, share, len(positions), tolerance)
