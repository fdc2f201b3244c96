"""A simulation session: the world, its sim clock and the trial (pure: no rclpy).

The bridge node is a thin shell around :class:`SimSession`: it hands in the command in
force, asks whether lock-step must wait, advances one control step and publishes what the
session measured. Sim time is an integer number of nanoseconds, ``round(steps * time_step
* 1e9)``, so the /clock values and the lock-step schedule agree to the nanosecond; it keeps
running through a reset (every node's clock stays monotonic).
"""
from __future__ import annotations

from mt_robot.contract.description import RobotDescription
from mt_sim_bridge.sim.commands import JointTargets, LockstepSchedule
from mt_sim_bridge.sim.config import SimConfig
from mt_sim_bridge.sim.outcome import OutcomeMonitor
from mt_sim_bridge.sim.terrain import Terrain
from mt_sim_bridge.sim.trial import TrialMeter, TrialSummary
from mt_sim_bridge.sim.world import World


#: Trial outcomes of the bridge besides those of :mod:`mt_sim_bridge.sim.outcome`.
RUNNING, COMPLETED = "running", "completed"


class SimSession:
    """The world of ``robot`` on ``terrain`` with ``config``, advanced control step by
    control step from sim time 0."""

    def __init__(self, robot: RobotDescription, config: SimConfig, terrain: Terrain):
        self.robot = robot
        self.steps = 0          # physics steps since the session began
        self.control_steps = 0  # control steps since the session began
        # sim time now, ns, and whether a command fell due with the last control step, set
        # as the session advances: each control step asks for them several times
        # (computing them each time cost 3 us a step, 7 ms of a 9 s trial; with the due
        # command kept too, and max_sim_time in ns, finished() and command_due() took an
        # N = 3 trial's loop 1.4 ms instead of 2.6)
        self._time_ns, self._command_due = 0, False
        self._schedule = LockstepSchedule(config.command_rate)
        self._steps_per_control = config.steps_per_control
        self._controls_per_publish = config.controls_per_publish
        self._applied: JointTargets | None = None
        self.world: World | None = None
        self.config = config
        self.reset(config, terrain)

    @property
    def config(self) -> SimConfig:
        """The settings in force (the bridge replaces them when a parameter changes)."""
        return self._config

    @config.setter
    def config(self, config: SimConfig) -> None:
        self._config = config
        # sim time of max_sim_time in ns (None: no limit), asked at every control step
        self._end_ns = round(config.max_sim_time * 1e9) if config.max_sim_time > 0 else None

    @property
    def time_ns(self) -> int:
        """Sim time in nanoseconds."""
        return self._time_ns

    @property
    def time(self) -> float:
        """Sim time in seconds."""
        return self.time_ns * 1e-9

    def _ns(self, steps: int) -> int:
        return round(steps * self.config.world.time_step * 1e9)

    def reset(self, config: SimConfig, terrain: Terrain) -> None:
        """Rebuild the world with ``config`` and ``terrain`` (robot back at the start, a new
        trial); sim time goes on. Physics rates are read-only, so the schedule stays."""
        world = World(self.robot, terrain, config.world)
        if self.world is not None:
            self.world.close()
        self.world, self.config, self.terrain = world, config, terrain
        self._applied = None
        base = world.base_state()
        self.trial = TrialMeter(self.robot.body_length, self.time, base.position[0],
                                base.position[1])
        # a trial also ends when the robot rolls over or leaves the blocks
        self.outcome = OutcomeMonitor(terrain.spec.extent)

    def command_due(self) -> bool:
        """True if a command falls due at the current time: the commanding timer fires when
        the clock reached this time, so lock-step must wait for its message."""
        return self._command_due

    def must_wait(self, command: JointTargets) -> bool:
        """True if the step must wait for a newer command than ``command``: lock-step at
        every tick that falls due, the other modes (with ``wait_for_commander``) only until
        the first command arrives."""
        waits = self.config.pacing == "lockstep" or (self.config.wait_for_commander
                                                     and command.stamp_ns < 0)
        return waits and self.command_due() and not self.is_current(command)

    def is_current(self, command: JointTargets) -> bool:
        """True if ``command`` is stamped for the current time or later."""
        return command.stamp_ns >= self.time_ns

    def advance(self, command: JointTargets) -> bool:
        """Apply ``command`` (if it changed) and advance one control step; True when the
        measured state is due for publication."""
        if command is not self._applied:
            self.world.command(command.positions, command.velocities)
            self._applied = command
        self.world.step(self._steps_per_control)
        self.steps += self._steps_per_control
        self.control_steps += 1
        previous_ns, self._time_ns = self._time_ns, self._ns(self.steps)
        self._command_due = self._schedule.due(previous_ns, self._time_ns)
        now = self._time_ns * 1e-9
        if self.trial.needs_sample(now):
            self.trial.sample(now, *self.world.base_xy())
        publish = self.control_steps % self._controls_per_publish == 0
        if publish:  # often enough to catch a roll-over, rarely enough to cost nothing
            # the base position of the reading the state messages publish next (one
            # pybullet read fewer than base_xy: 1.5 ms of an N = 3 trial)
            x, y, _ = self.world.state_reading().base_position
            self.outcome.update(now, x, y, (self.world.lowest_up_z(),))
        return publish

    def watch_arrival(self, distance: float, x0: float, deadline: float | None = None) -> None:
        """From now on the trial also ends as ``reached`` once the head's x displacement
        from ``x0`` is at least ``distance`` (m), and as ``stalled`` at sim time
        ``deadline`` (s; None: at ``max_sim_time`` only): an experiment's trial, whose
        distance counts from the gait's start or a start line."""
        self.outcome = OutcomeMonitor(self.terrain.spec.extent, distance, deadline, x0)

    def summary(self, period: float | None) -> TrialSummary:
        """The trial's figures up to now (``period``: the gait period, s, if known)."""
        self.trial.sample(self.time, *self.world.base_xy())
        return self.trial.summary(period, self.trial_outcome())

    def trial_outcome(self) -> str:
        """How the trial stands: ``rolled_over`` or ``left_terrain`` (the trial ended
        there), ``completed`` (``max_sim_time`` reached) or ``running``; with an
        experiment's :meth:`watch_arrival` also ``reached``, and ``stalled`` at a deadline
        the experiment set."""
        if self.outcome.outcome is not None:
            return self.outcome.outcome
        return COMPLETED if self._time_is_up() else RUNNING

    def finished(self) -> bool:
        """True once the trial has ended: ``max_sim_time`` (if not 0) reached, or the robot
        rolled over or left the terrain."""
        return self.outcome.outcome is not None or self._time_is_up()

    def _time_is_up(self) -> bool:
        return self._end_ns is not None and self._time_ns >= self._end_ns

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
