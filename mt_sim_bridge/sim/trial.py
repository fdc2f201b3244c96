"""The figures of a simulated trial (pure: no rclpy, no pybullet).

A trial runs from the world's (re)start to ``max_sim_time``. :class:`TrialMeter` follows
the head (``base_link``) and reports

* the distance travelled: displacement of ``base_link`` along +x (the start heading) since
  the start, m;
* the speed over the steady part of the trial, after the gait's start ramp (from
  ``gait_parameters``: ``start_time + ramp_time``; from the start if unknown), in m/s and,
  when the gait period is known, in body lengths per gait cycle: v * period / body length;
* the real-time factor: sim time over the wall time of the trial, from the first joint
  command (or the start, when the bridge does not wait for one), pauses excluded; in
  lock-step and realtime pacing it includes the waiting;
* the sim time per CPU second of the bridge process over the same span: what the
  simulation costs, whatever else loads the machine;
* the outcome: how the trial ended (``completed`` at ``max_sim_time``, ``rolled_over``,
  ``left_terrain``; ``running`` before its end).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class TrialSummary:
    """The figures of one trial; ``bl_per_cycle`` is None when the period is unknown."""

    sim_time: float        # s simulated since the start
    distance: float        # m along +x since the start
    lateral: float         # m along y since the start
    speed: float | None    # m/s over the steady part; None if it ended before that began
    bl_per_cycle: float | None
    real_time_factor: float
    cpu_factor: float      # sim seconds per CPU second of the bridge process
    steady_from: float     # sim time the steady part began, s
    outcome: str           # completed, rolled_over, left_terrain or running

    def line(self) -> str:
        """The one-line report the bridge logs at the end of a trial."""
        cycles = " (body lengths per cycle unknown: no gait period)" \
            if self.bl_per_cycle is None \
            else f" = {self.bl_per_cycle:.4f} body lengths per cycle"
        speed = f"no steady speed (the trial ended before the gait's start ramp did, at " \
            f"t = {self.steady_from:.3f} s)" if self.speed is None else \
            f"speed {self.speed:.5f} m/s{cycles} (from t = {self.steady_from:.3f} s)"
        return (f"trial {self.outcome}: {self.sim_time:.3f} s sim, distance travelled "
                f"{self.distance:.4f} m along x ({self.lateral:+.4f} m along y), {speed}, "
                f"real-time factor {self.real_time_factor:.2f} "
                f"({self.cpu_factor:.2f} sim s per CPU s)")

    def as_dict(self) -> dict:
        """The figures as a JSON-ready dict (an infinite factor, for a trial that took no
        time, as None)."""
        return {name: None if isinstance(value, float) and math.isinf(value) else value
                for name, value in asdict(self).items()}


class TrialMeter:
    """Accumulates the trial of a robot of ``body_length`` m that started at sim time
    ``start_time`` at ``(x0, y0)``."""

    def __init__(self, body_length: float, start_time: float, x0: float, y0: float):
        self.body_length = body_length
        self.start_time, self.x0, self.y0 = start_time, x0, y0
        self.steady_from = start_time
        self._steady_x: tuple[float, float] | None = None
        self._last = (start_time, x0, y0)
        self.wall_time = 0.0
        self.cpu_time = 0.0

    def set_steady_from(self, t: float) -> None:
        """Measure the speed from sim time ``t`` on (the end of the gait's start ramp)."""
        self.steady_from = max(t, self.start_time)
        if self._steady_x is not None and self._steady_x[0] < self.steady_from:
            self._steady_x = None

    def needs_sample(self, t: float) -> bool:
        """Whether a sample at sim time ``t`` is needed before the summary: the first one
        of the steady part is (the summary samples the end itself)."""
        return self._steady_x is None and t >= self.steady_from

    def sample(self, t: float, x: float, y: float) -> None:
        """The head was at ``(x, y)`` at sim time ``t``."""
        if self.needs_sample(t):
            self._steady_x = (t, x)
        self._last = (t, x, y)

    def add_time(self, wall: float, cpu: float) -> None:
        """Count ``wall`` seconds of the trial's wall time and ``cpu`` s of process CPU."""
        self.wall_time += wall
        self.cpu_time += cpu

    def summary(self, period: float | None, outcome: str) -> TrialSummary:
        """The figures so far; ``period`` (s) gives the speed in body lengths per cycle."""
        t, x, y = self._last
        t0, xs = self._steady_x if self._steady_x is not None else (t, x)
        speed = (x - xs) / (t - t0) if t > t0 else None
        cycles = speed * period / self.body_length if period and speed is not None else None
        sim = t - self.start_time
        rtf = sim / self.wall_time if self.wall_time > 0 else math.inf
        cpu = sim / self.cpu_time if self.cpu_time > 0 else math.inf
        return TrialSummary(sim, x - self.x0, y - self.y0, speed, cycles, rtf, cpu, t0,
                            outcome)
