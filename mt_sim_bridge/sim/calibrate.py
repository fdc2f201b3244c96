"""Calibration of the transport model against the simulator (pure: no rclpy).

For a gait and a robot of N modules on flat ground (R_g = 0) it measures, in the world the
bridge runs (same :class:`~mt_sim_bridge.sim.world.WorldSettings`):

* **thrust f(t)** over one gait period, as the paper defines it: the external force needed
  to keep the robot in place. ``base_link``'s (the head's) x is held by a stiff horizontal
  spring-damper (the head stays free to rise, fall and turn, see ``World.pin_base``) and
  the pin's force is read every physics step; f is the opposite of that force (positive
  when the robot pushes forward), averaged per command period and over ``periods`` periods
  after ``settle`` periods of settling;
* **each module's thrust** f_i(t) in the same pinned periods: the x component of the
  ground's force on the module's two feet (they sum to f on average; the pin also carries
  the body's inertia). Module i moves like module 0 delayed by ``i dphi / omega``, so
  ``module_profile`` is the mean of the f_i shifted back by that delay: the one module's
  thrust over a period, which the paper's robots share whatever N;
* **drag gamma**: the robot walks freely against constant opposing forces F applied at
  ``base_link`` (0 and fractions of the mean thrust); the cycle-averaged speed v(F) over
  ``periods`` periods, after ``settle``, is fitted by least squares to v = v0 - F / gamma;
* **v_open**: the cycle-averaged speed with no opposing force.

The result is written as YAML with the keys the transport model reads (``thrust.phase``
= t / period in [0, 1), ``thrust.force`` in N, ``gamma`` in N s/m, ``v_open`` in m/s) and
informational ones (the gait, N, the mean thrust, the drag points, the world settings).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mt_gait.gait import Gait, GaitParams
from mt_robot.contract.description import RobotDescription
from mt_sim_bridge.sim.gait_driver import GaitDriver
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
from mt_sim_bridge.sim.world import GRAVITY, World, WorldSettings

FILE_FORMAT = "matter_transport.sim_calibration"
#: Opposing forces of the drag measurement, as fractions of the mean thrust.
DRAG_FRACTIONS = (0.0, 1.0 / 3.0, 2.0 / 3.0)
#: Opposing forces when the gait gives no forward thrust: fractions of the robot's weight.
DRAG_WEIGHT_FRACTIONS = (0.0, 0.01, 0.02)
#: Physics steps the standing robot settles on its feet before it is pinned.
PIN_SETTLE_STEPS = 60


@dataclass(frozen=True)
class Calibration:
    """The measured figures; see the module docstring."""

    n_modules: int
    gait: GaitParams
    phase: np.ndarray          # t / period
    thrust: np.ndarray         # N
    module_thrust: np.ndarray  # N, (n_modules, samples): each module's f_i over the period
    phase_lag: float           # rad, the gait's effective lag dphi between modules
    drag_forces: np.ndarray    # N, opposing
    drag_speeds: np.ndarray    # m/s, cycle-averaged
    gamma: float               # N s / m
    v_open: float              # m/s
    body_length: float         # m
    settings: WorldSettings

    @property
    def module_profile(self) -> np.ndarray:
        """One module's thrust over a period (N): the f_i aligned on module 0's phase by
        their delay of i dphi / omega, averaged."""
        samples = self.module_thrust.shape[1]
        lag = self.phase_lag / (2.0 * np.pi)   # periods per module
        aligned = [np.roll(f, -round(i * lag * samples * self.gait.direction))
                   for i, f in enumerate(self.module_thrust)]
        return np.mean(aligned, axis=0)

    @property
    def mean_thrust(self) -> float:
        return float(np.mean(self.thrust))

    def to_dict(self) -> dict:
        """The YAML document (plain Python types)."""
        period = self.gait.period
        return {
            "format": FILE_FORMAT, "version": 1,
            "thrust": {"phase": self.phase.tolist(), "force": self.thrust.tolist()},
            "module_thrust": {"force": self.module_thrust.tolist(),
                              "profile": self.module_profile.tolist()},
            "gamma": self.gamma, "v_open": self.v_open,
            "mean_thrust": self.mean_thrust,
            "v_open_body_lengths_per_cycle": self.v_open * period / self.body_length,
            "drag": {"force": self.drag_forces.tolist(), "speed": self.drag_speeds.tolist()},
            "n_modules": self.n_modules, "body_length": self.body_length,
            "period": period,
            "bac_duration": self.gait.duty_factor * period,
            "gait": self.gait.as_dict(), "world": self.settings.settings(),
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(yaml.safe_dump(self.to_dict(), sort_keys=False),
                              encoding="utf-8")


def calibrate(robot: RobotDescription, params: GaitParams, settings: WorldSettings,
              command_rate: float = 100.0, periods: int = 2, settle: int = 1) -> Calibration:
    """Measure thrust, drag and open-loop speed of ``params`` on flat ground; ValueError
    for a gait period that is not a whole number of command periods (the thrust is
    sampled once a command period and averaged period by period)."""
    ticks = params.period * command_rate
    if abs(ticks - round(ticks)) > 1e-6:
        raise ValueError(f"period: {params.period} s is not a whole number of command "
                         f"periods ({1 / command_rate:g} s at {command_rate:g} Hz), as "
                         "calibration needs")
    gait = Gait(robot, params)
    flat = Terrain.generate(TerrainSpec())
    phase, thrust, module_thrust = measure_thrust(robot, gait, flat, settings, command_rate,
                                                  periods, settle)
    mean = float(np.mean(thrust))
    weight = robot.mass * GRAVITY
    forces = np.array([f * mean for f in DRAG_FRACTIONS]) if mean > 0 \
        else np.array([f * weight for f in DRAG_WEIGHT_FRACTIONS])
    speeds = np.array([measure_speed(robot, gait, flat, settings, command_rate, force,
                                     periods, settle) for force in forces])
    slope = float(np.polyfit(forces, speeds, 1)[0])
    gamma = -1.0 / slope if slope < 0 else float("inf")
    return Calibration(robot.n_modules, params, phase, thrust, module_thrust, gait.phase_lag,
                       forces, speeds, gamma,
                       float(speeds[0]), robot.body_length, settings)


def measure_thrust(robot, gait, terrain, settings, command_rate, periods, settle):
    """(t / period, f, f_i per module) over one period, averaged over ``periods`` pinned
    periods."""
    with World(robot, terrain, settings) as world:
        world.step(PIN_SETTLE_STEPS)
        world.pin_base()
        driver = GaitDriver(world, gait, command_rate)
        driver.run(settle * gait.params.period)
        samples = driver.run(periods * gait.params.period,
                             lambda w: [-w.holding_force()[0], *w.foot_forces_x()])
    per_period = samples.reshape(periods, -1, samples.shape[1]).mean(axis=0)
    legs = per_period[:, 1:]
    module_thrust = (legs[:, 0::2] + legs[:, 1::2]).T   # a module's left and right feet
    return np.arange(len(per_period)) / len(per_period), per_period[:, 0], module_thrust


def measure_speed(robot, gait, terrain, settings, command_rate, force, periods, settle):
    """Cycle-averaged forward speed against an opposing force ``force`` (N), m/s."""
    with World(robot, terrain, settings) as world:
        world.set_base_force((-float(force), 0.0, 0.0))
        driver = GaitDriver(world, gait, command_rate)
        driver.run(settle * gait.params.period)
        x0 = world.base_state().position[0]
        driver.run(periods * gait.params.period)
        x1 = world.base_state().position[0]
    return float(x1 - x0) / (periods * gait.params.period)
