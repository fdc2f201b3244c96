"""What emulated actuators move: the :class:`Plant` interface and a servo-dynamics plant.

The actuator emulator decodes MIT-mode frames and hands each motor's servo command to a
plant, then reads the joint state back for the reply. :class:`ServoPlant` gives every
motor its own rigid inertia with viscous friction. Any object with the two methods of
:class:`Plant` can stand in for it: :class:`mt_sim_bridge.standins.world_plant.WorldPlant`
applies each motor's law to the pybullet robot's joint at every physics step and returns
the simulated joint states from :meth:`Plant.sample`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, NamedTuple, Protocol

from mt_robot.can.protocol import Command
from mt_robot.contract.motors import MotorModel


class MotorSample(NamedTuple):
    """The state of one joint: position (rad), velocity (rad/s), motor torque (N*m)."""

    position: float
    velocity: float
    torque: float


class Plant(Protocol):
    """The mechanics behind a set of emulated actuators, keyed by joint name."""

    def command(self, name: str, command: Command | None, now: float) -> None:
        """Apply ``command`` to the motor of joint ``name`` from time ``now`` (monotonic
        seconds) on; None means no torque (rest mode, or the motor's CAN timeout)."""

    def sample(self, name: str, now: float) -> MotorSample:
        """The state of joint ``name`` at time ``now``."""


def mit_torque(command: Command, position: float, velocity: float, t_max: float) -> float:
    """The MIT-mode motor's control law: kp (p_des - p) + kd (v_des - v) + tau_ff,
    limited to the motor's peak torque ``t_max``."""
    torque = (command.kp * (command.position - position)
              + command.kd * (command.velocity - velocity) + command.torque)
    return max(-t_max, min(t_max, torque))


@dataclass
class _Axis:
    t_max: float
    position: float = 0.0
    velocity: float = 0.0
    torque: float = 0.0
    time: float | None = None
    command: Command | None = None


class ServoPlant:
    """Each motor turns an inertia ``inertia`` (kg*m^2) against viscous friction
    ``damping`` (N*m*s/rad) under the MIT control law, limited to the motor's ``t_max``.

    Integration is semi-implicit (the PD terms use the new velocity), so it stays stable
    for any gain the protocol can carry; steps are at most ``max_step`` seconds, and at
    most :attr:`MAX_STEPS` per call (longer gaps take longer, still stable, steps).
    """

    MAX_STEPS = 64

    def __init__(self, motors: Mapping[str, MotorModel], inertia: float = 0.002,
                 damping: float = 0.02, positions: Mapping[str, float] | None = None,
                 max_step: float = 0.0005):
        if inertia <= 0 or damping < 0 or max_step <= 0:
            raise ValueError("inertia and max_step must be > 0 and damping >= 0")
        self.inertia = inertia
        self.damping = damping
        self.max_step = max_step
        positions = positions or {}
        self._axes = {name: _Axis(motor.t_max, positions.get(name, 0.0))
                      for name, motor in motors.items()}

    def command(self, name: str, command: Command | None, now: float) -> None:
        axis = self._advance(name, now)
        axis.command = command
        axis.torque = 0.0 if command is None else \
            mit_torque(command, axis.position, axis.velocity, axis.t_max)

    def sample(self, name: str, now: float) -> MotorSample:
        axis = self._advance(name, now)
        return MotorSample(axis.position, axis.velocity, axis.torque)

    def _advance(self, name: str, now: float) -> _Axis:
        axis = self._axes[name]
        if axis.time is None or now <= axis.time:
            axis.time = now if axis.time is None else axis.time
            return axis
        gap = now - axis.time
        steps = min(self.MAX_STEPS, math.ceil(gap / self.max_step))
        for _ in range(steps):
            self._step(axis, gap / steps)
        axis.time = now
        return axis

    def _step(self, axis: _Axis, dt: float) -> None:
        mass = self.inertia / dt
        momentum = mass * axis.velocity
        command = axis.command
        if command is None:
            torque = 0.0
            velocity = momentum / (mass + self.damping)
        else:
            velocity = ((momentum + command.kp * (command.position - axis.position)
                         + command.kd * command.velocity + command.torque)
                        / (mass + command.kp * dt + command.kd + self.damping))
            torque = (command.kp * (command.position - axis.position - dt * velocity)
                      + command.kd * (command.velocity - velocity) + command.torque)
            if abs(torque) > axis.t_max:
                torque = math.copysign(axis.t_max, torque)
                velocity = (momentum + torque) / (mass + self.damping)
        axis.velocity = velocity
        axis.torque = torque
        axis.position += dt * velocity
