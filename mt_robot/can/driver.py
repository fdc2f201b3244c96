"""The CAN driver core: joint commands in, one frame per actuator per cycle out, replies in,
joint states out; with the limits, watchdog, E-stop, staleness and fault accounting that make
it the safe last step before the motors. No rclpy: the node is a thin shell around it.

Per cycle (:meth:`Driver.cycle`): reopen links whose back-off expired, read every waiting
frame (replies update the joints, anything else is counted and dropped), mark joints whose
reply has been missing for ``stale_cycles`` cycles stale, then send each actuator one frame.

What each joint is sent (its :class:`JointMode`):

* ``follow`` while its last accepted command is at most ``command_timeout`` old: the
  setpoint moves towards the commanded position by at most ``min(rate_limit, joint
  velocity limit) / rate_hz`` per cycle, with gains ``kp``, ``kd``. The commanded position
  is where the joint should be at the command's stamp: it is carried along the commanded
  velocity to the cycle's time, by at most ``max_extrapolation`` s and within the joint's
  limits, since commands come slower than the cycle and late (a joint that only held the
  position of a 100 Hz command 10 ms late lagged the gait by a p95 of 0.050 rad in the
  simulated chain, against 0.029 carried);
* ``hold`` when the command is older: the setpoint stays where it is, velocity zero, same
  gains: the joint is held with damping;
* ``limp`` when the command is older than ``limp_timeout``, or while the joint is stale (a
  joint the driver cannot see is not pushed towards a setpoint it may have left): no
  stiffness, damping ``limp_kd``; the setpoint follows the measured position, so that when
  commands resume the setpoint moves from where the joint is, never jumping;
* ``estop`` after :meth:`Driver.estop`: zero gains and exit motor mode at once on every
  actuator, then exit-motor-mode frames every cycle (their replies keep the joint states
  fresh) until :meth:`Driver.reset_estop`.

Handshakes (the probe, entering motor mode at enable and at an E-stop reset) send their
frame to every actuator, then again every :data:`HANDSHAKE_RETRY` to those that have not
replied, until all have or the timeout is over: one lost frame costs a retry, not the
transition. An actuator that never replied is named, and the handshake fails as a whole
(enable and the reset leave every actuator out of motor mode); the driver's diagnostics
name it until the next handshake succeeds.

After enabling and after an E-stop reset the setpoint is the measured position and each
joint behaves as if just commanded to stay there; a stale joint's first fresh reply also
moves its setpoint to the measured position (the watchdog's clock is not reset).
Commands that are not finite or outside the joint's limits (position range, velocity,
effort) are rejected per joint and counted; the joint keeps its previous target.
"""
from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Callable, Iterable, Mapping, Sequence

import can

from mt_robot.can.bus import BusConfig, open_bus
from mt_robot.can.diagnostics import Status, actuator_status, driver_status, link_status
from mt_robot.can.link import BusLink, LinkState
from mt_robot.can.protocol import (ActuatorCodec, Command, Feedback, MalformedFrame,
                                   codec_for)
from mt_robot.common import checks
from mt_robot.contract.description import Joint
from mt_robot.contract.paramfile import ConfigError, SettingError

#: The neutral command (``7F FF 7F F0 00 00 07 FF``), sent as the E-stop's zero gains.
NEUTRAL = Command(0.0, 0.0, 0.0, 0.0, 0.0)
#: Frames read per bus per cycle at most, per actuator on it (plus a margin), so a flood of
#: frames cannot stall the cycle; the rest waits for the next cycle.
FRAMES_PER_ACTUATOR = 4
FRAME_MARGIN = 64
#: How many recent command-to-frame latencies :attr:`Driver.latencies` keeps.
LATENCY_WINDOW = 1000
#: Seconds a handshake waits for replies before sending its frame again to the actuators
#: that have not answered: long beside a reply's round trip (well under 1 ms at 1 Mbit/s),
#: short enough for 25 attempts within the default ``probe_timeout`` of 0.5 s.
HANDSHAKE_RETRY = 0.02
#: Seconds a handshake first reads and drops what comes in, so that replies still on the
#: way to earlier frames do not count as answers to it: a cycle's replies take about 5 ms
#: to arrive from 24 actuators at 1 Mbit/s. It ends early once a read finds nothing for
#: :data:`HANDSHAKE_QUIET`.
HANDSHAKE_DRAIN, HANDSHAKE_QUIET = 0.02, 0.003



def check_reply_id(joints: Iterable[Joint], reply_id) -> int:
    """``reply_id`` if it is an 11-bit CAN id that no actuator is addressed on, else
    :class:`~mt_robot.contract.paramfile.SettingError`: an actuator takes every frame on
    its own id as a command, so the others' replies on it would drive it."""
    in_use = sorted({joint.actuator.motor_id for joint in joints})
    return checks.Rule(
        f"an 11-bit CAN id (0 to 2047) that is no actuator's motor id (in use: "
        f"{_id_ranges(in_use)})",
        lambda value: checks.is_integer(value) and 0 <= value <= 0x7FF
        and value not in in_use).check("reply_id", reply_id, SettingError)


def _id_ranges(ids: Sequence[int]) -> str:
    """Sorted ids in short form: ``1-12, 20``."""
    runs: list[list[int]] = []
    for motor_id in ids:
        if runs and motor_id == runs[-1][-1] + 1:
            runs[-1].append(motor_id)
        else:
            runs.append([motor_id])
    return ", ".join(f"{run[0]}-{run[-1]}" if len(run) > 1 else f"{run[0]}" for run in runs)


class JointMode(str, Enum):
    """What the driver does with one joint (see the module docstring)."""

    DISABLED = "disabled"
    FOLLOW = "follow"
    HOLD = "hold"
    LIMP = "limp"
    ESTOP = "estop"


class EstopLatched(RuntimeError):
    """The E-stop is latched: actuators cannot be enabled before :meth:`Driver.reset_estop`."""


@dataclass(frozen=True)
class DriverSettings:
    """The driver's tunables (the node's parameters of the same names)."""

    rate_hz: float = 150.0
    command_timeout: float = 0.1
    limp_timeout: float = 1.0
    kp: float = 20.0
    kd: float = 0.5
    limp_kd: float = 0.0
    rate_limit: float = 10.0
    max_extrapolation: float = 0.05
    stale_cycles: int = 5
    backoff_initial: float = 0.02
    backoff_max: float = 1.0

    def check(self) -> None:
        """Raise ValueError naming the parameters when they do not fit together (single
        values are range-checked by the node's parameter descriptors)."""
        if self.limp_timeout <= self.command_timeout:
            raise ValueError(f"limp_timeout {self.limp_timeout} must be greater than "
                             f"command_timeout {self.command_timeout}")
        if self.command_timeout * self.rate_hz < 1.0:
            raise ValueError(f"command_timeout {self.command_timeout} s is shorter than one "
                             f"cycle at rate_hz {self.rate_hz}")
        if self.backoff_max < self.backoff_initial:
            raise ValueError(f"backoff_max {self.backoff_max} must be at least "
                             f"backoff_initial {self.backoff_initial}")


@dataclass(frozen=True)
class CommandResult:
    """What :meth:`Driver.set_commands` did with one message."""

    accepted: int = 0
    rejected: Mapping[str, str] = field(default_factory=dict)   # joint -> reason
    unknown: tuple[str, ...] = ()
    error: str = ""   # the whole message was refused (array lengths)


@dataclass(frozen=True)
class EstopReport:
    """What :meth:`Driver.estop` got onto the buses: per bus, how many actuators were sent
    both the zero-gains and the exit-motor-mode frame, and the joints of those that were
    not, with the bus's state (``closed``, or ``down: <last error>``)."""

    sent: Mapping[str, int]
    unsent: Mapping[str, list[str]]
    reasons: Mapping[str, str]

    def message(self) -> str:
        """One line saying what was sent where (the ``~/estop`` reply)."""
        parts = []
        for bus, count in self.sent.items():
            missed = self.unsent.get(bus, [])
            if not missed:
                parts.append(f"bus {bus}: all {count}")
            elif not count:
                parts.append(f"bus {bus}: none of {len(missed)} ({self.reasons[bus]})")
            else:
                parts.append(f"bus {bus}: {count} of {count + len(missed)}, not "
                             f"{', '.join(missed)} ({self.reasons[bus]})")
        sent = sum(self.sent.values())
        total = sent + sum(len(names) for names in self.unsent.values())
        if sent == total:
            return (f"E-stop latched: zero gains and exit motor mode sent to all {total} "
                    f"actuators ({'; '.join(parts)})")
        reached = f"{sent} of {total} actuators" if sent else "no actuator"
        return (f"E-stop latched, but zero gains and exit motor mode reached {reached}: "
                f"{'; '.join(parts)}")


@dataclass(frozen=True)
class EstopReset:
    """What :meth:`Driver.reset_estop` did: whether the E-stop was latched, whether it is
    released now, and the actuators that did not confirm entering motor mode."""

    was_latched: bool
    released: bool = False
    missing: tuple[str, ...] = ()

    def message(self, timeout: float) -> str:
        """One line for the ``~/reset_estop`` reply (``timeout``: the reply wait used)."""
        if not self.was_latched:
            return "E-stop was not latched"
        if self.released:
            return "E-stop released"
        if self.missing:
            return (f"E-stop still latched: no reply to enter motor mode within {timeout} s "
                    f"from {', '.join(self.missing)}; every actuator was sent exit motor mode")
        return "E-stop still latched: a new E-stop came during the reset"


@dataclass
class Channel:
    """One actuated joint as the driver sees it."""

    joint: Joint
    codec: ActuatorCodec
    link: BusLink
    mode: JointMode = JointMode.DISABLED
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)   # position, velocity, torque
    target_time: float = -math.inf   # when the target is for: its command's stamp
    command_time: float = -math.inf  # when its command arrived
    setpoint: float = 0.0
    feedback: Feedback | None = None
    reply_time: float = -math.inf
    replied: bool = False
    missed: int = 0
    stale: bool = False
    replies: int = 0
    stale_events: int = 0
    rejected: int = 0
    last_rejection: str = ""

    @property
    def motor_id(self) -> int:
        return self.joint.actuator.motor_id

    @property
    def label(self) -> str:
        """``joint (bus can0, id 3)``: how messages name the actuator."""
        return f"{self.joint.name} (bus {self.link.name}, id {self.motor_id})"

    def check(self, position: float, velocity: float, effort: float) -> str:
        """Why a command is rejected, or "" if it is acceptable."""
        joint = self.joint
        if not (math.isfinite(position) and math.isfinite(velocity)
                and math.isfinite(effort)):
            return "not finite"
        if not joint.lower <= position <= joint.upper:
            return f"position {position:.4g} outside [{joint.lower}, {joint.upper}]"
        if abs(velocity) > joint.velocity:
            return f"velocity {velocity:.4g} beyond {joint.velocity}"
        if abs(effort) > joint.effort:
            return f"effort {effort:.4g} beyond {joint.effort}"
        return ""

    def resync(self, now: float) -> None:
        """Make the measured position the setpoint and a fresh command to stay there."""
        if self.feedback is not None:
            self.setpoint = self.feedback.position
        self.target = (self.setpoint, 0.0, 0.0)
        self.target_time = self.command_time = now


class Driver:
    """Drives the actuators of ``joints`` over the buses named in their actuators.

    ``buses`` gives the python-can configuration of every bus the joints use; ``opener``
    opens one (tests inject failing buses). ``clock`` and ``sleep`` are the time source and
    the wait used while probing, so tests can run on simulated time. ``stopping`` says the
    process is shutting down: a handshake then ends at once, as if no actuator had replied
    (enable and reset_estop send exit motor mode), rather than run to its timeout while a
    supervisor's SIGKILL may come. Thread-safe: the cycle,
    commands, E-stop and diagnostics may come from different threads. A ``reply_id`` that
    :func:`check_reply_id` refuses, or a joint on a bus ``buses`` lacks, raises
    :class:`~mt_robot.contract.paramfile.ConfigError`.
    """

    def __init__(self, joints: Iterable[Joint], buses: Mapping[str, BusConfig],
                 settings: DriverSettings = DriverSettings(),
                 opener: Callable[[BusConfig], can.BusABC] = open_bus, reply_id: int = 0,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 stopping: Callable[[], bool] = lambda: False):
        settings.check()
        joints = tuple(joints)
        check_reply_id(joints, reply_id)
        self.settings = settings
        self.clock = clock
        self._sleep = sleep
        self._stopping = stopping
        self._lock = threading.RLock()
        self.links: dict[str, BusLink] = {}
        self.channels: list[Channel] = []
        for joint in joints:
            self.channels.append(Channel(joint, codec_for(joint.actuator.motor, reply_id),
                                         self._link(joint, buses, opener)))
        self._by_name = {channel.joint.name: channel for channel in self.channels}
        self._by_id = {name: {} for name in self.links}
        for channel in self.channels:
            self._by_id[channel.link.name][channel.motor_id] = channel
        self._routers = {name: self._router(name) for name in self.links}
        self.enabled = False
        self.estopped = False
        #: The last handshake ("probe", "enter motor mode") and the actuators that never
        #: replied to it (diagnostics report them).
        self.last_handshake: tuple[str, tuple[str, ...]] = ("", ())
        self._resetting = False   # an E-stop reset's handshake runs: the cycle pauses
        self.unknown_joints = 0
        self.bad_messages = 0
        #: Seconds from accepting a command message to the end of the cycle that sent it.
        self.latencies: deque[float] = deque(maxlen=LATENCY_WINDOW)
        self._unsent_command: float | None = None

    # -- set-up --------------------------------------------------------------------------

    def open(self) -> None:
        """Open every bus; raises :class:`~mt_robot.can.bus.BusOpenError` (after closing
        the ones already open)."""
        with self._lock:
            try:
                for link in self.links.values():
                    link.open(self.clock())
            except Exception:
                self.close()
                raise

    def close(self) -> None:
        """Close every bus (the actuators are left as they are)."""
        with self._lock:
            self.enabled = False
            for link in self.links.values():
                link.close()

    def probe(self, timeout: float) -> list[str]:
        """Ask every actuator for a reply without moving it; the labels of those that did
        not answer within ``timeout`` s (empty when all did)."""
        return [channel.label for channel in
                self._handshake("probe", lambda channel: channel.codec.probe(channel.motor_id),
                                timeout)]

    def enable(self, timeout: float) -> list[str]:
        """Enter motor mode on every actuator, holding where each joint is. Returns the
        labels of actuators that did not answer (then every actuator is disabled again);
        raises :class:`EstopLatched` while the E-stop is latched or when it latches during
        the handshake."""
        if self.estopped:
            raise EstopLatched("E-stop is latched; call reset_estop first")
        try:
            missing = self._handshake("enter motor mode", self._enter_frame, timeout,
                                      cancelled=lambda: self.estopped)
        except BaseException:   # Ctrl-C mid-handshake: some actuators may be in motor mode
            with self._lock:
                self._send_all(self._exit_frame)
            raise
        with self._lock:
            if missing or self.estopped:
                self._send_all(self._exit_frame)
                if self.estopped:
                    raise EstopLatched("E-stop latched while entering motor mode")
                return [channel.label for channel in missing]
            self._hold_where_measured()
            self.enabled = True
            return []

    def disable(self) -> None:
        """Safe state, then exit motor mode: one limp frame and one exit frame each."""
        with self._lock:
            if not self.enabled:
                return
            kd = self.settings.limp_kd
            self._send_all(lambda channel: channel.codec.command(
                channel.motor_id, Command(channel.setpoint, 0.0, 0.0, kd, 0.0)))
            self._send_all(self._exit_frame)
            for channel in self.channels:
                channel.mode = JointMode.DISABLED
            self.enabled = False

    def update(self, settings: DriverSettings) -> None:
        """Apply new settings from the next cycle on; raises ValueError if inconsistent."""
        settings.check()
        with self._lock:
            self.settings = settings
            for link in self.links.values():
                link.backoff_initial = settings.backoff_initial
                link.backoff_max = settings.backoff_max

    # -- commands and safety -------------------------------------------------------------

    def set_commands(self, names: Sequence[str], positions: Sequence[float],
                     velocities: Sequence[float] = (), efforts: Sequence[float] = (),
                     now: float | None = None, age: float = 0.0) -> CommandResult:
        """Take the targets of one ``joint_commands`` message (any subset of joints, any
        order; velocities and efforts may be empty); ``age``: how old the message's stamp
        was when it arrived, s (a stamp from the future counts as 0)."""
        count = len(names)
        if len(positions) != count or len(velocities) not in (0, count) \
                or len(efforts) not in (0, count):
            with self._lock:
                self.bad_messages += 1
            return CommandResult(error=f"{count} names but {len(positions)} positions, "
                                       f"{len(velocities)} velocities, {len(efforts)} efforts")
        with self._lock:
            now = self.clock() if now is None else now
            stamp = now - max(age, 0.0)
            accepted, rejected, unknown = 0, {}, []
            for index, name in enumerate(names):
                channel = self._by_name.get(name)
                if channel is None:
                    unknown.append(name)
                    continue
                target = (float(positions[index]),
                          float(velocities[index]) if velocities else 0.0,
                          float(efforts[index]) if efforts else 0.0)
                reason = channel.check(*target)
                if reason:
                    channel.rejected += 1
                    channel.last_rejection = reason
                    rejected[name] = reason
                    continue
                channel.target = target
                channel.target_time, channel.command_time = stamp, now
                accepted += 1
            self.unknown_joints += len(unknown)
            if accepted:
                self._unsent_command = now
            return CommandResult(accepted, rejected, tuple(unknown))

    def estop(self) -> EstopReport:
        """Zero gains and exit motor mode on every actuator now; latched (also cancels an
        E-stop reset in progress). Returns what reached which bus."""
        with self._lock:
            self.estopped = True
            self._resetting = False
            unsent = self._send_all(lambda channel: channel.codec.command(channel.motor_id,
                                                                          NEUTRAL))
            unsent += self._send_all(self._exit_frame)
            for channel in self.channels:
                channel.mode = JointMode.ESTOP
            return self._estop_report(unsent)

    def reset_estop(self, timeout: float) -> EstopReset:
        """Release the E-stop. When enabled, every actuator must first confirm entering
        motor mode (a handshake of up to ``timeout`` s); if one does not, or a new E-stop
        comes meanwhile, every actuator is sent exit motor mode and the E-stop stays
        latched. Released, every joint holds where it is."""
        with self._lock:
            if not self.estopped:
                return EstopReset(was_latched=False)
            if not self.enabled:
                self.estopped = False
                for channel in self.channels:
                    channel.mode = JointMode.DISABLED
                return EstopReset(was_latched=True, released=True)
            self._resetting = True
        missing = self._handshake("enter motor mode", self._enter_frame, timeout,
                                  cancelled=lambda: not self._resetting)
        with self._lock:
            cancelled, self._resetting = not self._resetting, False
            if missing or cancelled:
                self._send_all(self._exit_frame)
                return EstopReset(True, missing=() if cancelled else
                                  tuple(channel.label for channel in missing))
            self.estopped = False
            self._hold_where_measured()
            return EstopReset(was_latched=True, released=True)

    # -- the cycle -----------------------------------------------------------------------

    def cycle(self, now: float | None = None) -> None:
        """One control cycle (see the module docstring); does nothing unless enabled."""
        with self._lock:
            if not self.enabled or self._resetting:
                return
            now = self.clock() if now is None else now
            self._service_links(now)
            for link in self.links.values():
                self._receive(link, now)
            for channel in self.channels:
                if self._track_replies(channel) and not self.estopped:
                    # back after stale_cycles without a reply: it may have rebooted, in rest
                    # mode (an MIT reply does not say), and would follow nothing; enter
                    # motor mode is harmless to one that stayed in it
                    channel.link.send(self._enter_frame(channel), now)
                channel.link.send(self._frame(channel, now), now)
            if self._unsent_command is not None and not self.estopped:
                self.latencies.append(self.clock() - self._unsent_command)
            self._unsent_command = None

    def joint_states(self) -> tuple[list[float], list[float], list[float]]:
        """Measured positions, velocities and efforts in joint order (NaN before the first
        reply)."""
        with self._lock:
            samples = [channel.feedback for channel in self.channels]
        nan = math.nan
        return ([s.position if s else nan for s in samples],
                [s.velocity if s else nan for s in samples],
                [s.torque if s else nan for s in samples])

    def diagnostics(self, now: float | None = None) -> list[Status]:
        """One status for the driver, one per bus, one per actuator."""
        with self._lock:
            now = self.clock() if now is None else now
            return ([driver_status(self)]
                    + [link_status(link, now) for link in self.links.values()]
                    + [actuator_status(channel, now, self.settings)
                       for channel in self.channels])

    # -- internals -----------------------------------------------------------------------

    def _link(self, joint: Joint, buses: Mapping[str, BusConfig],
              opener: Callable[[BusConfig], can.BusABC]) -> BusLink:
        name = joint.actuator.bus
        if name not in self.links:
            if name not in buses:
                raise ConfigError(f"joint {joint.name}: bus {name!r} has no configuration; "
                                  f"configured buses: {sorted(buses)}")
            self.links[name] = BusLink(replace(buses[name], name=name), opener,
                                       self.settings.backoff_initial,
                                       self.settings.backoff_max)
        return self.links[name]

    def _router(self, link_name: str) -> ActuatorCodec:
        codecs = [channel.codec for channel in self.channels if channel.link.name == link_name]
        families = sorted({codec.family for codec in codecs})
        if len(families) > 1:
            raise ConfigError(f"bus {link_name}: actuators of several protocols {families}; "
                              "one bus carries one protocol")
        return codecs[0]

    def _handshake(self, name: str, frame: Callable[[Channel], can.Message], timeout: float,
                   cancelled: Callable[[], bool] = lambda: False) -> list[Channel]:
        """Send ``frame`` to every actuator, and again every :data:`HANDSHAKE_RETRY` to
        those that have not replied, until all have, ``timeout`` is over or ``cancelled``
        holds; the channels that never replied (recorded as :attr:`last_handshake`).
        Before its first frame it drains what is still coming (:data:`HANDSHAKE_DRAIN`), and
        it reopens a bus whose back-off has expired, as a cycle does. Cancelled before that
        first frame (an E-stop, served by another thread, during the drain), it sends none:
        every channel is returned as missing. The driver's ``stopping`` cancels it too."""
        def over() -> bool:
            return cancelled() or self._stopping()

        self._drain(over)
        with self._lock:
            start = self.clock()
            for channel in self.channels:
                channel.replied = False
            missing = list(self.channels)
            if over():
                self.last_handshake = (name, tuple(channel.label for channel in missing))
                return missing
            self._service_links(start)
            self._send_to(missing, frame, start)
        deadline, resend_at = start + timeout, start + HANDSHAKE_RETRY
        while True:
            self._sleep(0.001)
            with self._lock:
                now = self.clock()
                self._service_links(now)
                for link in self.links.values():
                    self._receive(link, now)
                missing = [channel for channel in missing if not channel.replied]
                done = not missing or now >= deadline or over()
                if not done and now >= resend_at:
                    self._send_to(missing, frame, now)
                    resend_at = now + HANDSHAKE_RETRY
                if done:
                    self.last_handshake = (name, tuple(channel.label for channel in missing))
                    return missing

    def _drain(self, cancelled: Callable[[], bool]) -> None:
        """Read and drop every frame that comes in until none has for
        :data:`HANDSHAKE_QUIET`, for :data:`HANDSHAKE_DRAIN` at most or until ``cancelled``
        holds (the lock taken per read, so an E-stop is not held up)."""
        start = quiet_since = self.clock()
        while True:
            with self._lock:
                now = self.clock()
                self._service_links(now)
                if any([self._receive(link, now) for link in self.links.values()]):
                    quiet_since = now
            if (now - quiet_since >= HANDSHAKE_QUIET or now - start >= HANDSHAKE_DRAIN
                    or cancelled()):
                return
            self._sleep(0.001)

    def _service_links(self, now: float) -> None:
        for link in self.links.values():
            link.service(now)

    def _send_all(self, frame: Callable[[Channel], can.Message]) -> list[Channel]:
        """Send every actuator its ``frame``; the channels whose frame was not sent."""
        return self._send_to(self.channels, frame, self.clock())

    @staticmethod
    def _send_to(channels: Iterable[Channel], frame: Callable[[Channel], can.Message],
                 now: float) -> list[Channel]:
        return [channel for channel in channels if not channel.link.send(frame(channel), now)]

    @staticmethod
    def _enter_frame(channel: Channel) -> can.Message:
        return channel.codec.enable(channel.motor_id)

    @staticmethod
    def _exit_frame(channel: Channel) -> can.Message:
        return channel.codec.disable(channel.motor_id)

    def _hold_where_measured(self) -> None:
        """Every joint holds its measured position, fresh (after enabling or a reset)."""
        now = self.clock()
        for channel in self.channels:
            channel.resync(now)
            channel.missed = 0
            channel.stale = False
            channel.mode = JointMode.HOLD

    def _estop_report(self, unsent: list[Channel]) -> EstopReport:
        failed = {id(channel) for channel in unsent}
        sent = {name: 0 for name in self.links}
        missed: dict[str, list[str]] = {}
        for channel in self.channels:
            if id(channel) in failed:
                missed.setdefault(channel.link.name, []).append(channel.joint.name)
            else:
                sent[channel.link.name] += 1
        reasons = {name: "closed" if link.state is LinkState.CLOSED
                   else f"down: {link.last_error}" for name, link in self.links.items()}
        return EstopReport(sent, missed, {name: reasons[name] for name in missed})

    def _receive(self, link: BusLink, now: float) -> int:
        """Handle up to a cycle's share of waiting frames; how many there were."""
        limit = FRAMES_PER_ACTUATOR * len(self._by_id[link.name]) + FRAME_MARGIN
        frames = link.receive(now, limit)
        for msg in frames:
            self._on_frame(link, msg, now)
        return len(frames)

    def _on_frame(self, link: BusLink, msg: can.Message, now: float) -> None:
        try:
            motor_id = self._routers[link.name].reply_source(msg)
            channel = None if motor_id is None else self._by_id[link.name].get(motor_id)
            if channel is None:
                link.counters.unexpected += 1
                return
            feedback = channel.codec.decode(msg)
        except MalformedFrame:
            link.counters.malformed += 1
            return
        channel.feedback = feedback
        channel.reply_time = now
        channel.replied = True
        channel.replies += 1
        link.confirm()

    def _track_replies(self, channel: Channel) -> bool:
        """Count the cycle's reply or its absence; True when ``channel`` replied again after
        being stale (its setpoint resynced to where it is)."""
        back = False
        if channel.replied:
            channel.missed = 0
            if channel.stale:
                channel.stale, back = False, True
                channel.setpoint = channel.feedback.position
        else:
            channel.missed += 1
            if channel.missed >= self.settings.stale_cycles and not channel.stale:
                channel.stale = True
                channel.stale_events += 1
        channel.replied = False
        return back

    def _frame(self, channel: Channel, now: float) -> can.Message:
        if self.estopped:
            channel.mode = JointMode.ESTOP
            return channel.codec.disable(channel.motor_id)
        settings = self.settings
        age = now - channel.command_time
        if age > settings.limp_timeout or channel.stale:
            channel.mode = JointMode.LIMP
            if channel.feedback is not None:
                channel.setpoint = channel.feedback.position
            command = Command(channel.setpoint, 0.0, 0.0, settings.limp_kd, 0.0)
        elif age > settings.command_timeout:
            channel.mode = JointMode.HOLD
            command = Command(channel.setpoint, 0.0, settings.kp, settings.kd, 0.0)
        else:
            channel.mode = JointMode.FOLLOW
            command = self._follow(channel, now)
        return channel.codec.command(channel.motor_id, command)

    def _follow(self, channel: Channel, now: float) -> Command:
        settings = self.settings
        position, velocity, torque = channel.target
        joint = channel.joint
        age = now - channel.target_time
        lead = min(max(age, 0.0), settings.max_extrapolation)
        position = min(max(position + velocity * lead, joint.lower), joint.upper)
        # the velocity sent is the target's own: none once the target has stopped,
        # max_extrapolation past its stamp or at a joint limit the velocity points past
        # (sent anyway, kd * velocity pushed the joint on: 0.05 rad past the upper limit for
        # 2 rad/s with the default gains, 0.2 rad for 8 rad/s)
        if 0.0 < settings.max_extrapolation <= age or _outward(velocity, position, joint):
            velocity = 0.0
        limit = min(settings.rate_limit, joint.velocity)
        step = limit / settings.rate_hz
        error = position - channel.setpoint
        if abs(error) <= step:
            channel.setpoint = position
            velocity = max(-limit, min(limit, velocity))
        else:
            channel.setpoint += math.copysign(step, error)
            # the setpoint's own speed over the next cycle: full rate, less before the last,
            # partial step (full rate there sent 8 rad/s with a setpoint 0.1 mrad short of a
            # limit it then stopped at: kd * v pushed the joint past it for a cycle)
            remaining = abs(position - channel.setpoint)
            velocity = math.copysign(min(limit, remaining * settings.rate_hz), error)
        # nor a feed-forward torque pointing past the limit the setpoint is at (25 N*m
        # outward at the yaw's 0.8 rad limit held the joint at 0.8 + t / kp = 2.06 rad)
        if _outward(torque, channel.setpoint, joint):
            torque = 0.0
        return Command(channel.setpoint, velocity, settings.kp, settings.kd, torque)


def _outward(value: float, setpoint: float, joint: Joint) -> bool:
    """True when a velocity or torque ``value`` points past the limit ``setpoint`` is at."""
    return (value > 0.0 and setpoint >= joint.upper) or (value < 0.0 and setpoint <= joint.lower)
