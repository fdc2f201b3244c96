"""Drive a :class:`~mt_sim_bridge.sim.world.World` with a gait, without ROS (pure).

What gait_node and the bridge do together, in one process: every ``1 / command_rate`` s of
sim time the gait is sampled at the world's time and commanded; the world steps until the
next command falls due. Calibration and the benchmark's raw figures use it.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from mt_gait.gait import Gait
from mt_sim_bridge.sim.world import World


class GaitDriver:
    """Runs ``gait`` on ``world`` at ``command_rate`` Hz, command ticks counted from the
    world's time when the driver was made."""

    def __init__(self, world: World, gait: Gait, command_rate: float = 100.0):
        self.world = world
        self.gait = gait
        self.command_period = 1.0 / command_rate
        self._origin = world.time
        self._ticks = 0

    def run(self, seconds: float,
            per_step: Callable[[World], object] | None = None) -> np.ndarray:
        """Advance ``seconds`` of sim time (whole command periods). With ``per_step``,
        return its value (a number or a sequence of numbers) averaged over the physics
        steps of each command period."""
        means = []
        world, start = self.world, self._ticks
        for tick in range(start, start + round(seconds / self.command_period)):
            sample = self.gait.sample(world.time)
            world.command(sample.positions, sample.velocities)
            values = []
            # 1e-9 s of slack: the time grid of the steps and of the commands are floats
            while world.time < self._origin + (tick + 1) * self.command_period - 1e-9:
                world.step()
                if per_step is not None:
                    values.append(per_step(world))
            if per_step is not None:
                means.append(np.mean(values, axis=0))
        self._ticks = start + round(seconds / self.command_period)
        return np.array(means)
