"""The bridge's physics loop and what the node's callbacks share with it (pure: no rclpy).

``sim_bridge_node`` is a shell around :class:`BridgeLoop`: its executor thread hands in what
arrives (gait parameters, pause, resume and reset requests, parameter changes) through the
loop's methods, and its main thread runs :meth:`BridgeLoop.run`: take the joint commands
that arrived, do what :class:`~mt_sim_bridge.sim.pacing.Pacer` says (step, sleep, wait for
a command, stand still while paused, republish ``/clock``), advance the
:class:`~mt_sim_bridge.sim.session.SimSession` and publish ``/clock`` and, at
``publish_rate``, the measured state. Everything ROS does for it goes through
:class:`BridgePorts` (publishers, logger, the ``joint_commands`` subscription), so the
loop runs in tests with ports of their own.
"""
from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from typing import Any, Callable, Mapping, Protocol

from mt_robot.contract.paramfile import ConfigError, SettingError
from mt_sim_bridge.sim.commands import BadCommand, CommandFilter, Throttle
from mt_sim_bridge.sim.config import SETTINGS, SimConfig, config_from_values
from mt_sim_bridge.sim.gait_document import GaitDocument
from mt_sim_bridge.sim.pacing import (PAUSED, WAIT_FOR_COMMAND, Decision, Pacer, TrialTimer,
                                      counts_for_trial)
from mt_sim_bridge.sim.session import SimSession
from mt_sim_bridge.sim.state_frames import StateFrames, settings_document
from mt_sim_bridge.sim.terrain import Terrain

#: Wall seconds between two warnings about rejected commands (or a long wait for one).
WARN_INTERVAL = 2.0
#: Wall seconds a reset request waits for the physics loop.
RESET_TIMEOUT = 10.0
#: The reply to a reset request once the physics loop has ended.
NOT_RUNNING = "the simulation is not running (its physics loop has ended)"

SETTING_NAMES = tuple(s.name for s in SETTINGS)
#: The settings a live change applies to at once; the others wait for the next reset.
IMMEDIATE = tuple(s.name for s in SETTINGS if s.applies == "now")


class BridgePorts(Protocol):
    """What the loop needs of ROS (the node implements it)."""

    def publish_clock(self, data: bytes) -> None:
        """Publish a serialized ``/clock`` message."""

    def publish_state(self, joints: bytes, contacts: bytes, odom: bytes) -> None:
        """Publish serialized ``joint_states``, ``contacts/measured`` and ``odom``."""

    def publish_summary(self, text: str) -> None:
        """Latch ``trial_summary``."""

    def publish_settings(self, text: str) -> None:
        """Latch ``sim_settings``."""

    def info(self, text: str) -> None:
        """Log at info level."""

    def warning(self, text: str) -> None:
        """Log a warning."""

    def wait_for_recording(self) -> None:
        """Return once the trial may start: at once, or when the recorder the bridge was
        told to wait for records what the stack publishes (the node: ``wait_for_recorder``)."""

    def take_command(self) -> bytes | None:
        """The next serialized ``joint_commands`` message, or None."""

    def wait_for_command(self, timeout: float) -> None:
        """Block until a command arrives, :meth:`wake_command_wait` or ``timeout`` s."""

    def wake_command_wait(self) -> None:
        """End a :meth:`wait_for_command` now."""

    def commander_count(self) -> int:
        """The number of ``joint_commands`` publishers."""

    def ok(self) -> bool:
        """False once the process shuts down."""

    def flush(self) -> None:
        """Wait (bounded) until subscribers have every message published so far."""


class ResetRequest:
    """One ``~/reset`` request on its way from the service to the physics loop. Either the
    loop takes it (:meth:`take`) or the service withdraws it (:meth:`withdraw`), never
    both; the request has a lock of its own because the loop holds :attr:`BridgeLoop.wake`
    while it builds the new world, which may take longer than the service waits."""

    def __init__(self):
        self._lock = threading.Lock()
        self._state = "queued"        # then "taken" by the loop or "withdrawn" by the service
        self._done = threading.Event()
        self.ok, self.message = False, ""

    def take(self) -> bool:
        """Claim the request for the loop: False if the service withdrew it."""
        return self._move_to("taken")

    def withdraw(self) -> bool:
        """Cancel the request: False if the loop has taken it (it is carried out)."""
        return self._move_to("withdrawn")

    def _move_to(self, state: str) -> bool:
        with self._lock:
            moved = self._state == "queued"
            if moved:
                self._state = state
            return moved

    def finish(self, ok: bool, message: str) -> None:
        """The outcome, for :meth:`reply`."""
        self.ok, self.message = ok, message
        self._done.set()

    def reply(self, timeout: float) -> tuple[bool, str]:
        """The service's answer, waiting up to ``timeout`` s: the outcome; else, withdrawn
        (never carried out), a failure; else the loop is building the world: a success, as
        the reset takes place, saying it is still in progress."""
        if self._done.wait(timeout):
            return self.ok, self.message
        if self.withdraw():
            return False, (f"reset withdrawn, world unchanged: the physics loop did not take "
                           f"the request within {timeout:g} s")
        if self._done.is_set():     # finished between the wait and the withdrawal
            return self.ok, self.message
        return True, (f"reset in progress: the new world is still being built after "
                      f"{timeout:g} s; sim_settings is republished when the new trial starts")


class BridgeLoop:
    """The physics loop of ``session`` (built from the setting ``values``) on ``ports``;
    ``clock`` is the pacing's wall clock."""

    def __init__(self, session: SimSession, values: Mapping[str, Any], ports: BridgePorts,
                 clock: Callable[[], float] = time.monotonic):
        self.session, self.ports = session, ports
        self.wake = threading.Condition()   # guards everything the two threads share
        self._values = {name: values[name] for name in SETTING_NAMES}
        self._next_config = session.config      # applied at the next reset
        # the terrain of terrain_file as read when it was set (at start-up or live), which
        # the next reset builds; None: the reset generates the terrain from the spec
        self._file_terrain = session.terrain if session.config.terrain_file else None
        # executor thread only: what refusal() accepted last, for apply() (changes, values,
        # config, file terrain)
        self._accepted: tuple | None = None
        self.paused = False
        self._reset_requests: list[ResetRequest] = []
        self._ended = False                     # the physics loop has returned
        self.gait = GaitDocument()
        # physics thread only:
        self.filter = CommandFilter(session.robot.joint_names)
        self.pacer = Pacer(ports.commander_count, clock)
        self._warn = Throttle(WARN_INTERVAL)
        self._summary_throttle = Throttle(WARN_INTERVAL)
        self._rejection = ""                # the reason of the last rejected command
        self._reported_rejections = 0       # rejected commands in the last trial_summary
        self._steady_gait: GaitDocument | None = None   # the trial's steady part is from
        self._frames = StateFrames(session.robot)
        self._stamp_ns = 0                  # the last /clock value, the stamp of the state

    # -- executor thread: record what arrives ---------------------------------------------

    def set_gait(self, text: str) -> None:
        """A ``gait_parameters`` message arrived (ignored unless a JSON object)."""
        document = GaitDocument.parse(text)
        if document is not None:
            with self.wake:
                self.gait = document

    def pause(self) -> tuple[bool, str]:
        """Stop the clock: (success, message)."""
        with self.wake:
            paused, self.paused = not self.paused, True
            self._wake_loop()
        return paused, f"paused at t = {self.session.time:.6f} s" if paused \
            else "already paused"

    def resume(self) -> tuple[bool, str]:
        """Let the clock run again: (success, message)."""
        with self.wake:
            resumed, self.paused = self.paused, False
            self._wake_loop()
        return resumed, "resumed" if resumed else "not paused"

    def reset(self) -> tuple[bool, str]:
        """Have the loop rebuild the world with the settings in force (a new trial; sim
        time goes on) and wait up to :data:`RESET_TIMEOUT` s for it: (success, message),
        see :meth:`ResetRequest.reply`."""
        return self.request_reset().reply(RESET_TIMEOUT)

    def request_reset(self) -> ResetRequest:
        """Queue a reset for the loop (one that has ended answers it at once)."""
        request = ResetRequest()
        with self.wake:
            if self._ended:
                request.finish(False, NOT_RUNNING)
            else:
                self._reset_requests.append(request)
                self._wake_loop()
        return request

    def refusal(self, changes: Mapping[str, Any]) -> str | None:
        """Why the parameter ``changes`` are refused, or None. A ``terrain_file`` they set
        is read here, once: a file that cannot be read or is not a terrain is refused as at
        start-up, and the terrain read is the one :meth:`apply` keeps for the next reset
        (a file rewritten after the change does not count until terrain_file is set
        again, even to the same path)."""
        try:
            self._accepted = (dict(changes), *self._validated(changes))
        except ConfigError as err:
            self._accepted = None
            if isinstance(err, SettingError) and err.name not in changes:
                # a rule between two settings, worded from the one not changed: say which
                # change broke it (contact_off_force above the contact_on_force in force)
                asked = ", ".join(f"{name} = {value!r}" for name, value in changes.items())
                return f"refused: {asked}: {err}"
            return f"refused: {err}"
        return None

    def apply(self, changes: Mapping[str, Any]) -> None:
        """Take accepted parameter ``changes``: pacing, rates of the trial and its end at
        once, world and terrain settings at the next reset. Changes that :meth:`refusal`
        has just accepted (the node's order) are not validated, nor their file read, again."""
        accepted, self._accepted = self._accepted, None
        if accepted is not None and accepted[0] == changes:
            values, config, file_terrain = accepted[1:]
        else:
            values, config, file_terrain = self._validated(changes)
        with self.wake:
            self._values, self._next_config = values, config
            self._file_terrain = file_terrain
            now = {name: getattr(config, name) for name in IMMEDIATE}
            self.session.config = replace(self.session.config, **now)
            self._wake_loop()

    def _validated(self, changes: Mapping[str, Any]) -> tuple[dict, SimConfig,
                                                              Terrain | None]:
        """The values with ``changes``, their config and the terrain of its terrain_file:
        read now if the changes set it, else the one read before. Raises ConfigError."""
        values = {**self._values, **{name: value for name, value in changes.items()
                                     if name in SETTING_NAMES}}
        config = config_from_values(values)
        if not config.terrain_file:
            return values, config, None
        if "terrain_file" in changes:
            return values, config, Terrain.load(config.terrain_file)
        return values, config, self._file_terrain

    def _wake_loop(self) -> None:
        """Wake the physics loop wherever it waits: paused, or for a command."""
        self.wake.notify_all()
        self.ports.wake_command_wait()

    # -- physics thread -------------------------------------------------------------------

    def run(self) -> None:
        """The physics loop until the trial ends or the ports shut down."""
        session, timer = self.session, TrialTimer()
        self.ports.wait_for_recording()   # a recording that misses the start lacks t = 0
        self._publish_start()
        while self.ports.ok():
            session.trial.add_time(*timer.lap(self._trial_counts()))
            self._take_commands()
            with self.wake:
                while self._reset_requests:
                    request = self._reset_requests.pop(0)
                    if request.take():
                        self._handle_reset(request)
                if session.finished():
                    break
                decision = self._decide()
                if decision.action == PAUSED:
                    self._repeat_clock(decision)
                    self.wake.wait(decision.seconds)
                    continue
            if decision.action == WAIT_FOR_COMMAND:
                self._repeat_clock(decision)
                # until a command arrives, a service or parameter change wakes the loop,
                # or the clock is due again
                self.ports.wait_for_command(decision.seconds)
                continue
            self._step(decision)
        with self.wake:
            self._ended = True
            for request in self._reset_requests:
                if request.withdraw():
                    request.finish(False, NOT_RUNNING)
            self._reset_requests.clear()
        session.trial.add_time(*timer.lap(False))
        if session.finished():
            self._publish_state()
            self._publish_summary()
            self.ports.info(session.summary(self._gait_period()).line())
            self.ports.flush()

    def _decide(self) -> Decision:
        session, config = self.session, self.session.config
        return self.pacer.next(pacing=config.pacing,
                               wait_for_commander=config.wait_for_commander,
                               paused=self.paused, started=session.control_steps > 0,
                               command_missing=session.must_wait(self.filter.command),
                               sim_time=session.time)

    def _step(self, decision: Decision) -> None:
        if decision.seconds > 0:
            time.sleep(decision.seconds)     # realtime pacing
        publish = self.session.advance(self.filter.command)
        # Every stamp on a topic and every command tick is a clock value; other steps
        # need no /clock, and each publication costs about as much as a physics step.
        if publish or self.session.command_due():
            self._publish_clock()
        if publish:
            self._publish_state()
        if self.gait is not self._steady_gait:   # new gait parameters, or a new trial
            self._steady_gait = self.gait
            start = self.gait.steady_start()
            if start is not None and start != self.session.trial.steady_from:
                self.session.trial.set_steady_from(start)

    def _repeat_clock(self, decision: Decision) -> None:
        """Republish the standing clock if it is due, and warn about a long wait."""
        if not decision.repeat_clock or not self.ports.ok():
            return
        self._publish_clock()
        if decision.warn and self._warn.ready():
            config = self.session.config
            self.ports.warning(
                f"{config.pacing}: waited {decision.waited:.1f} s for joint_commands stamped "
                f"t = {self.session.time:.6f} s (command_rate {config.command_rate:g} Hz); "
                "is gait_node running on sim time with the same rate_hz?")

    def _trial_counts(self) -> bool:
        config = self.session.config
        return counts_for_trial(config.pacing, config.wait_for_commander, self.paused,
                                self.filter.command.stamp_ns >= 0)

    def _take_commands(self) -> None:
        """Merge every joint command that arrived into the command in force; a bad one is
        counted and warned about (throttled), and changes nothing."""
        while (data := self.ports.take_command()) is not None:
            try:
                self.filter.accept_serialized(data, self.session.time_ns)
            except BadCommand as err:
                self._rejection = str(err)
                if self._warn.ready():
                    self.ports.warning(
                        f"rejected joint command ({self.filter.rejected} so far): {err}; "
                        "keeping the last good command")
        # the warnings are throttled; the latched counts catch up within WARN_INTERVAL, so
        # a recorder keeps every burst whole
        if self.filter.rejected != self._reported_rejections \
                and self._summary_throttle.ready():
            self._publish_summary()

    def _handle_reset(self, request: ResetRequest) -> None:
        """Rebuild the world with the settings in force, but the immediate ones as they
        stand, on the terrain_file's terrain as read when it was set (so nothing here can
        refuse the reset)."""
        config = replace(self._next_config, **{name: getattr(self.session.config, name)
                                                for name in IMMEDIATE})
        terrain = self._file_terrain if self._file_terrain is not None \
            else Terrain.generate(config.terrain)
        self.session.reset(config, terrain)
        self.pacer.reanchor()
        self._steady_gait = None
        self._publish_start()
        message = (f"world reset at t = {self.session.time:.6f} s: R_g = "
                   f"{terrain.spec.rugosity}, seed {terrain.spec.seed}, "
                   f"friction {config.world.friction}")
        self.ports.info(message)
        request.finish(True, message)

    def _gait_period(self) -> float | None:
        """The gait period for the trial summary: the parameter, else gait_parameters'."""
        return self.session.config.gait_period or self.gait.period()

    def _publish_start(self) -> None:
        """What a trial starts with: the settings, /clock, the state and the summary."""
        self.ports.publish_settings(settings_document(
            self.session.config, self.session.terrain, self.session.robot))
        self._publish_clock()
        self._publish_state()
        self._publish_summary()

    def _publish_clock(self) -> None:
        self._stamp_ns = self.session.time_ns
        self.ports.publish_clock(self._frames.clock_message(self._stamp_ns))
        self.pacer.clock_published()

    def _publish_state(self) -> None:
        """The measured state, stamped with the last /clock value."""
        self.ports.publish_state(*self._frames.state_messages(self.session.world,
                                                              self._stamp_ns))

    def _publish_summary(self) -> None:
        """Latch the trial's figures so far (``running``) or final: its outcome, distance,
        speed, and the rejected joint commands (count and last reason), JSON."""
        document = self.session.summary(self._gait_period()).as_dict()
        document.update(rejected_commands=self.filter.rejected,
                        last_rejection=self._rejection)
        self._reported_rejections = self.filter.rejected
        self.ports.publish_summary(json.dumps(document))
