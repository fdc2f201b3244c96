"""Gait cycles, displacement per cycle and transport over the run (pure).

* **Gait start** ``t0``: the gait's phase origin, ``start_time`` of the first
  ``gait_parameters`` that has one (gait_node publishes it in its clock, the clock of the
  header stamps); without it, the first ``contacts/intended`` sample in which some leg is
  not intended down (before it the robot stands idle; a recording that starts mid-gait
  starts counting at its first sample).
* **Cycles**: ``[t0, t0 + T), [t0 + T, t0 + 2T), ...`` with the gait period ``T`` in force
  at each cycle's start, from ``gait_parameters`` (a change applies from the first intended
  sample received after it); without ``gait_parameters`` ``T`` is the median time between
  consecutive bac starts of the same leg. Every bac belongs to the cycle it starts in.
* **Displacement** of a cycle: ``d * (x(end) - x(start))``, ``x`` the odometry position
  along the ``odom`` frame's x axis (the robot's heading at the start) interpolated at the
  cycle bounds, ``d`` the gait direction (+1 forward, -1 backward); velocity = displacement
  over the cycle's duration. Only cycles inside the odometry's time span are measured.
* **Transport**: ``D_hat(T)`` = displacement from ``t0`` after time ``T``; the transport
  time ``T_[D]`` is the first ``T`` with ``D_hat(T) >= D`` (linear between odometry
  samples), None if never reached.
* **Heading and lateral position at the end**: the time average of the odometry's yaw and y
  over the run's last gait period (:func:`period_mean`). The head swings with the body's
  wave once a cycle (on flat ground its yaw by +-0.24 to 0.32 rad about a steady heading),
  so a single sample says where in the swing the run stopped, not where the robot went.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mt_robot.analysis.bacs import Bac, intended_windows
from mt_robot.analysis.run import OdomSeries

NS = 1_000_000_000


def gait_start(stamps: np.ndarray, intended: np.ndarray) -> int | None:
    """``t0`` (ns), or None if every leg is intended down in every sample (no gait)."""
    moving = np.flatnonzero(~intended.all(axis=1))
    return int(stamps[moving[0]]) if len(moving) else None


def gait_origin(gait_parameters: list[tuple[int, dict]], stamps: np.ndarray,
                intended: np.ndarray) -> tuple[int | None, str]:
    """``(t0 in ns, where it came from)``: ``start_time`` of the gait parameters if any,
    else :func:`gait_start`."""
    for _, document in gait_parameters:
        start = document.get("start_time")
        if isinstance(start, (int, float)) and not isinstance(start, bool):
            return int(round(start * NS)), "gait_parameters start_time"
    return gait_start(stamps, intended), "first sample with a leg intended up"


def period_schedule(gait_parameters: list[tuple[int, dict]], stamps: np.ndarray,
                    log_times: np.ndarray) -> list[tuple[int, int]]:
    """``(from stamp, period ns)`` for every ``gait_parameters`` message with a period.

    A message logged at time L applies from the earliest intended sample logged at or after
    L (so the header-stamp clock and the log clock need not be the same). A period shorter
    than the intended samples' median interval is left out: no cycle of it can be seen in
    them (and one under 0.5 ns, rounded to 0, would never end a cycle).
    """
    shortest = float(np.median(np.diff(stamps))) if len(stamps) > 1 else 1.0
    schedule = []
    for log_time, document in gait_parameters:
        period = document.get("period")
        if not isinstance(period, (int, float)) or isinstance(period, bool) \
                or not period * NS >= shortest:
            continue
        later = stamps[log_times >= log_time]
        applies = int(later.min()) if len(later) else int(stamps[-1]) + 1
        schedule.append((applies, int(round(period * NS))))
    schedule.sort()
    return schedule


def estimated_period(stamps: np.ndarray, intended: np.ndarray) -> int | None:
    """Median time (ns) between consecutive bac starts of the same leg, or None."""
    gaps = []
    for leg in range(intended.shape[1]):
        starts = [w.start for w in intended_windows(stamps, intended[:, leg])]
        gaps.extend(np.diff(starts).tolist())
    return int(np.median(gaps)) if gaps else None


def cycle_boundaries(t0: int, t_end: int, schedule: list[tuple[int, int]]) -> np.ndarray:
    """Cycle start times from ``t0`` through ``t_end`` (ns), stepping by the period in
    force at each start (the first scheduled period before any entry applies)."""
    applies = [entry[0] for entry in schedule]
    bounds, t = [], t0
    while t <= t_end:
        bounds.append(t)
        k = max(int(np.searchsorted(applies, t, side="right")) - 1, 0)
        t += schedule[k][1]
    return np.array(bounds, dtype=np.int64)


@dataclass(frozen=True)
class Cycle:
    """One gait cycle ``[start, end)`` (ns) with its displacement (m), velocity (m/s) and
    its bacs: how many, how many were lost, and whether all were full (``clean``)."""

    index: int
    start: int
    end: int
    displacement: float
    velocity: float
    bacs: int
    lost: int
    clean: bool


#: A cycle is clean when each of its bacs reached at least this fraction of tau.
CLEAN_RATIO = 0.95


def cycles(boundaries: np.ndarray, odom: OdomSeries, bacs: list[Bac],
           direction: float) -> list[Cycle]:
    """Every complete cycle inside the odometry's time span."""
    result = []
    lo, hi = int(odom.stamps[0]), int(odom.stamps[-1])
    by_cycle: dict[int, list[Bac]] = {}
    for bac in bacs:
        by_cycle.setdefault(bac.cycle, []).append(bac)
    for index in range(len(boundaries) - 1):
        start, end = int(boundaries[index]), int(boundaries[index + 1])
        if start < lo or end > hi:
            continue
        x0, x1 = np.interp([start, end], odom.stamps, odom.x)
        displacement = float(direction * (x1 - x0))
        members = by_cycle.get(index, [])
        clean = bool(members) and all(
            b.observed and not b.lost and b.ratio >= CLEAN_RATIO for b in members)
        result.append(Cycle(index, start, end, displacement, displacement * NS / (end - start),
                            len(members), sum(1 for b in members if b.lost), clean))
    return result


def period_mean(stamps: np.ndarray, values: np.ndarray, start: int, end: int,
                period: int) -> float:
    """Time average of ``values`` (sampled at ``stamps``, ns; linear between samples)
    over the last ``period`` ns up to ``end``, or over ``[start, end]`` where that is
    shorter: the level about which a signal that oscillates with that period swings."""
    first = max(end - period, start)
    if end <= first:
        return float(np.interp(end, stamps, values))
    inside = (stamps > first) & (stamps < end)
    times = np.concatenate(([first], stamps[inside], [end])).astype(float)
    return float(np.trapezoid(np.interp(times, stamps, values), times) / (end - first))


def transport_curve(odom: OdomSeries, t0: int, direction: float) -> \
        tuple[np.ndarray, np.ndarray]:
    """``(T, D_hat)``: seconds since ``t0`` and displacement (m) at each odometry sample
    from ``t0`` on (the position at ``t0`` interpolated)."""
    after = odom.stamps >= t0
    x0 = float(np.interp(t0, odom.stamps, odom.x))
    times = (odom.stamps[after] - t0) / NS
    return times, direction * (odom.x[after] - x0)


def starts_late(odom: OdomSeries, t0: int) -> float | None:
    """Seconds by which the odometry begins after ``t0`` when it misses more than one of its
    own sample spacings (median) there, else None: :func:`transport_curve` then holds the
    first sample's position as the position at ``t0``."""
    late = int(odom.stamps[0]) - t0
    spacing = float(np.median(np.diff(odom.stamps))) if len(odom) > 1 else 0.0
    return late / NS if late > spacing else None


def transport_times(times: np.ndarray, displacement: np.ndarray,
                    distances: list[float]) -> list[float | None]:
    """``T_[D]`` for each distance D (m): first time ``D_hat`` reaches D, or None."""
    result = []
    for distance in distances:
        reached = np.flatnonzero(displacement >= distance)
        if not len(reached):
            result.append(None)
            continue
        i = int(reached[0])
        if i == 0:
            result.append(float(times[0]))
            continue
        d0, d1, t_0, t_1 = displacement[i - 1], displacement[i], times[i - 1], times[i]
        result.append(float(t_0 + (distance - d0) / (d1 - d0) * (t_1 - t_0)))
    return result
