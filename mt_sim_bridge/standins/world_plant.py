"""The pybullet world as the plant behind emulated MIT-mode actuators.

:class:`WorldPlant` implements :class:`mt_sim_bridge.standins.plant.Plant`: the actuator emulator
hands it each motor's decoded servo command, and the world applies every motor's law
``kp (p_des - p) + kd (v_des - v) + tau_ff`` to its joint at every physics step
(:meth:`mt_sim_bridge.sim.world.World.servo`); replies report the simulated joint's position,
velocity and motor torque. So the chain gait -> driver -> CAN -> emulated actuators ->
driver -> joint_states runs against the same robot, terrain and physics as the bridge.

The world advances with the emulator's clock: every call steps it to ``now`` in whole time
steps. Its clock starts with the first motor command: until a motor is enabled the robot
stands in its start pose, as a robot is held above the ground until its motors hold it.
"""
from __future__ import annotations

import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from mt_sim_bridge.standins.plant import MotorSample
from mt_robot.can.protocol import Command
from mt_robot.contract.description import RobotDescription
from mt_sim_bridge.sim.config import read_params_file
from mt_sim_bridge.sim.servo import ServoLaw
from mt_sim_bridge.sim.world import World

#: Most physics steps one call may take: after a stall (a paused process, a loaded
#: machine) the world skips time instead of racing to catch up while the caller waits.
MAX_CATCH_UP = 48
#: A call that owes the world more physical time than this, s, came late (the driver's
#: cycle is 6.7 ms): the world then steps a motor law held that long, and the joints lag
#: the gait (late calls came with every tracking error over 0.05 rad at the 95th
#: percentile in 26 runs of the CAN chain test; at 240 Hz, more than 4 steps owed).
LATE_TIME = 0.017


class WorldPlant:
    """Emulated actuators' mechanics: the actuated joints of ``world``, by joint name.

    A joint without a command (rest mode, or the motor's own CAN timeout) gets no motor
    torque. Safe to call from several emulator threads (one per bus).
    """

    def __init__(self, world: World):
        self.world = world
        self._index = {name: k for k, name in enumerate(world.robot.joint_names)}
        self._law = ServoLaw.limp(len(self._index))
        self._law_changed = False
        self._origin: float | None = None  # emulator time at world time 0
        self._sample: tuple[int, MotorSample] | None = None  # (step_count, world sample)
        self.late_calls = 0      # calls that owed the world more than LATE_TIME
        self.skipped = 0.0       # world time skipped after stalls, s
        self._lock = threading.Lock()
        world.servo(self._law)

    @classmethod
    def from_params_file(cls, path: str | Path, robot: RobotDescription) -> "WorldPlant":
        """The world of ``robot`` with the terrain and physics that ``sim_bridge_node``
        would use with params file ``path``; raises ConfigError naming a bad setting."""
        config = read_params_file(path)[2]
        return cls(World(robot, config.load_terrain(), config.world))

    def close(self) -> None:
        """Close the world (its pybullet client)."""
        with self._lock:
            self.world.close()

    def command(self, name: str, command: Command | None, now: float) -> None:
        with self._lock:
            self._advance(now)
            if self._origin is None and command is not None:
                self._origin = now
            k = self._index[name]
            values = (0.0,) * 5 if command is None else \
                (command.kp, command.kd, command.position, command.velocity, command.torque)
            for array, value in zip((self._law.kp, self._law.kd, self._law.position,
                                     self._law.velocity, self._law.torque), values):
                array[k] = value
            self._law_changed = True   # handed to the world at its next step

    def sample(self, name: str, now: float) -> MotorSample:
        with self._lock:
            self._advance(now)
            state = self._world_sample()[1]
            k = self._index[name]
            return MotorSample(float(state.position[k]), float(state.velocity[k]),
                               float(state.effort[k]))

    def _world_sample(self):
        """The world's joint sample, read once per physics step (every motor of every
        bus asks for it in every cycle)."""
        if self._sample is None or self._sample[0] != self.world.step_count:
            self._sample = (self.world.step_count, self.world.joint_sample())
        return self._sample

    def _advance(self, now: float) -> None:
        """Step the world to ``now`` (seconds on the emulator's clock) in whole steps."""
        if self._origin is None:
            return
        step = self.world.settings.time_step
        due = int((now - self._origin) / step) - self.world.step_count
        if due * step > LATE_TIME:
            self.late_calls += 1
        if due > MAX_CATCH_UP:
            self._origin += (due - MAX_CATCH_UP) * step
            self.skipped += (due - MAX_CATCH_UP) * step
            due = MAX_CATCH_UP
        if due > 0:
            if self._law_changed:
                self.world.servo(self._law)
                self._law_changed = False
            self.world.step(due)

    @contextmanager
    def locked(self) -> Iterator[World]:
        """The world, for as long as the ``with`` block holds it: pybullet is not
        thread-safe, and the emulator threads step the world."""
        with self._lock:
            yield self.world
