"""MIT-mode actuators emulated on a python-can bus, with injectable faults.

An :class:`ActuatorEmulator` answers for the actuators of one bus like their firmware
would: special frames switch motor mode (``FC``/``FD``) or set the zero (``FE``); command
frames set the servo command of the motor's :class:`~mt_sim_bridge.standins.plant.Plant`; every frame
addressed to a motor is answered with a reply (6 bytes, or 8 with temperature and error
code); a motor that hears nothing for ``can_timeout`` (25 ms, as the firmware) stops
producing torque until the next command.

Faults, per actuator (:class:`ActuatorFaults`, changeable at any time): a frame drop rate,
a reply delay, a silent (unplugged) motor, an error code, a rate of corrupt replies; per
bus: :meth:`ActuatorEmulator.bus_off` for a while and :meth:`ActuatorEmulator.send_garbage`.

Run it in a background thread (:meth:`~ActuatorEmulator.start`) or pump it by hand with
:meth:`~ActuatorEmulator.poll` and an injected clock for deterministic tests.
:class:`RobotEmulator` builds one emulator per bus of a robot description, all moving one
shared plant, so a simulator's :class:`Plant` can back the whole robot.
"""
from __future__ import annotations

import heapq
import itertools
import math
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping

import can

from mt_robot.can.bus import ERR_BUS_OFF, ERR_RESTARTED, error_frame
from mt_robot.common import checks
from mt_sim_bridge.standins.plant import Plant, ServoPlant
from mt_robot.can.protocol import Command, Feedback, MalformedFrame, MitCodec, special_frame
from mt_robot.contract.description import Joint
from mt_robot.contract.motors import MotorModel

#: The reference firmware's CAN timeout: no frame for this long and the motor goes limp.
CAN_TIMEOUT = 0.025
#: Arbitration ids used for garbage frames: clear of motor ids (1..127) and reply ids.
GARBAGE_IDS = range(0x200, 0x700)


@dataclass
class ActuatorFaults:
    """Faults of one emulated actuator; all off by default."""

    drop_rate: float = 0.0     # probability that a frame to the motor is lost (no reply)
    reply_delay: float = 0.0   # s between a frame and its reply
    silent: bool = False       # unplugged: hears nothing, says nothing
    error_code: int = 0        # reported in byte 7 of every 8-byte reply
    corrupt_rate: float = 0.0  # probability that a reply is corrupted


@dataclass
class EmulatedActuator:
    """One emulated motor: where it is, its firmware state and what it saw."""

    name: str
    motor_id: int
    motor: MotorModel
    faults: ActuatorFaults = field(default_factory=ActuatorFaults)
    temperature: float = 30.0
    motor_mode: bool = False
    command: Command | None = None
    zero: float = 0.0
    last_frame: float = -math.inf
    frames: int = 0
    replies: int = 0
    timeouts: int = 0


class ActuatorEmulator:
    """The actuators of one bus (see the module docstring).

    ``reply_length`` 8 sends temperature and error code, 6 the reference firmware's short
    reply. ``plant`` defaults to a :class:`ServoPlant` of these actuators.
    """

    def __init__(self, bus: can.BusABC, actuators: Iterable[EmulatedActuator],
                 plant: Plant | None = None, reply_id: int = 0, reply_length: int = 8,
                 can_timeout: float = CAN_TIMEOUT, clock: Callable[[], float] = time.monotonic,
                 seed: int = 0):
        checks.one_of((6, 8)).check("reply_length", reply_length)
        self.bus = bus
        self.actuators = {actuator.motor_id: actuator for actuator in actuators}
        self.plant = plant if plant is not None else ServoPlant(
            {actuator.name: actuator.motor for actuator in self.actuators.values()})
        self.reply_length = reply_length
        self.can_timeout = can_timeout
        self.clock = clock
        self.frames_ignored = 0
        self._codecs = {motor_id: MitCodec(actuator.motor, reply_id)
                        for motor_id, actuator in self.actuators.items()}
        self._reply_id = reply_id
        self._random = random.Random(seed)
        self._pending: list[tuple[float, int, can.Message]] = []
        self._sequence = itertools.count()
        self._off_until: float | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def actuator(self, motor_id: int) -> EmulatedActuator:
        return self.actuators[motor_id]

    # -- running -------------------------------------------------------------------------

    def poll(self, timeout: float = 0.0) -> int:
        """Handle every frame waiting on the bus (waiting up to ``timeout`` s for the first),
        send the replies that are due and apply the CAN timeout; returns frames handled."""
        handled = 0
        msg = self.bus.recv(timeout=self._wait(timeout))
        while msg is not None:
            with self._lock:
                self._handle(msg, self.clock())
            handled += 1
            msg = self.bus.recv(timeout=0.0)
        with self._lock:
            now = self.clock()
            self._end_bus_off(now)
            self._send_due(now)
            self._apply_can_timeout(now)
        return handled

    def start(self) -> "ActuatorEmulator":
        """Run :meth:`poll` in a background thread until :meth:`stop`."""
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="actuator-emulator",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the background thread (if running)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> "ActuatorEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- bus faults ----------------------------------------------------------------------

    def bus_off(self, duration: float) -> None:
        """Report bus-off with an error frame, then hear and say nothing for ``duration`` s;
        a ``controller restarted`` error frame ends it."""
        with self._lock:
            self._off_until = self.clock() + duration
            self._send(error_frame(ERR_BUS_OFF))

    @property
    def is_bus_off(self) -> bool:
        return self._off_until is not None

    def send_garbage(self, count: int) -> None:
        """Send ``count`` random frames (random ids from :data:`GARBAGE_IDS`, lengths and
        bytes), as a misbehaving node on the bus would."""
        with self._lock:
            for _ in range(count):
                data = bytes(self._random.randrange(256)
                             for _ in range(self._random.randrange(9)))
                self._send(can.Message(arbitration_id=self._random.choice(GARBAGE_IDS),
                                       is_extended_id=False, data=data))

    # -- internals -----------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll(timeout=0.002)
            except can.CanError:
                if self._stop.wait(0.01):
                    return

    def _wait(self, timeout: float) -> float:
        if not self._pending or timeout <= 0.0:
            return max(timeout, 0.0)
        return max(0.0, min(timeout, self._pending[0][0] - self.clock()))

    def _handle(self, msg: can.Message, now: float) -> None:
        actuator = self.actuators.get(msg.arbitration_id)
        if actuator is None or msg.is_error_frame or msg.is_extended_id \
                or msg.is_remote_frame or self._off_until is not None \
                or actuator.faults.silent \
                or self._random.random() < actuator.faults.drop_rate:
            self.frames_ignored += 1
            return
        actuator.frames += 1
        actuator.last_frame = now
        self._execute(actuator, bytes(msg.data), now)
        self._reply(actuator, now)

    def _execute(self, actuator: EmulatedActuator, data: bytes, now: float) -> None:
        kind = special_frame(data)
        if kind == "enter" or kind == "exit":
            actuator.motor_mode = kind == "enter"
            self._set_command(actuator, None, now)
        elif kind == "zero":
            actuator.zero = self.plant.sample(actuator.name, now).position
        elif actuator.motor_mode:
            try:
                command = self._codecs[actuator.motor_id].unpack(data)
            except MalformedFrame:
                return
            self._set_command(actuator, command, now)

    def _set_command(self, actuator: EmulatedActuator, command: Command | None,
                     now: float) -> None:
        actuator.command = command
        plant_command = None if command is None else \
            command._replace(position=command.position + actuator.zero)
        self.plant.command(actuator.name, plant_command, now)

    def _reply(self, actuator: EmulatedActuator, now: float) -> None:
        sample = self.plant.sample(actuator.name, now)
        long = self.reply_length == 8
        feedback = Feedback(actuator.motor_id, sample.position - actuator.zero,
                            sample.velocity, sample.torque,
                            actuator.temperature if long else None,
                            actuator.faults.error_code if long else None)
        msg = can.Message(arbitration_id=self._reply_id, is_extended_id=False,
                          data=self._codecs[actuator.motor_id].pack_reply(feedback))
        if self._random.random() < actuator.faults.corrupt_rate:
            msg = self._corrupt(msg)
        actuator.replies += 1
        if actuator.faults.reply_delay > 0.0:
            heapq.heappush(self._pending,
                           (now + actuator.faults.reply_delay, next(self._sequence), msg))
        else:
            self._send(msg)

    def _corrupt(self, msg: can.Message) -> can.Message:
        kind = self._random.randrange(3)
        if kind == 0:    # truncated: malformed
            return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                               data=msg.data[:3])
        if kind == 1:    # wrong arbitration id: unexpected
            return can.Message(arbitration_id=self._random.choice(GARBAGE_IDS),
                               is_extended_id=False, data=msg.data)
        return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=False,
                           data=b"\x00" + bytes(msg.data[1:]))   # motor id 0: unexpected

    def _send_due(self, now: float) -> None:
        while self._pending and self._pending[0][0] <= now:
            self._send(heapq.heappop(self._pending)[2])

    def _apply_can_timeout(self, now: float) -> None:
        for actuator in self.actuators.values():
            if actuator.command is not None and now - actuator.last_frame > self.can_timeout:
                actuator.timeouts += 1
                self._set_command(actuator, None, now)

    def _end_bus_off(self, now: float) -> None:
        if self._off_until is not None and now >= self._off_until:
            self._off_until = None
            self._send(error_frame(ERR_RESTARTED))

    def _send(self, msg: can.Message) -> None:
        if self._off_until is not None and not msg.is_error_frame:
            return
        try:
            self.bus.send(msg)
        except can.CanError:
            self.frames_ignored += 1


class RobotEmulator:
    """One :class:`ActuatorEmulator` per bus of ``joints`` (a robot description's joints),
    all moving one ``plant`` keyed by joint name (a :class:`ServoPlant` by default).

    ``buses`` maps each bus name of the description to an open python-can bus; further
    keyword arguments go to every :class:`ActuatorEmulator`.
    """

    def __init__(self, joints: Iterable[Joint], buses: Mapping[str, can.BusABC],
                 plant: Plant | None = None, positions: Mapping[str, float] | None = None,
                 **options):
        joints = tuple(joints)
        self.plant = plant if plant is not None else ServoPlant(
            {joint.name: joint.actuator.motor for joint in joints}, positions=positions)
        self._actuators = {joint.name: EmulatedActuator(
            joint.name, joint.actuator.motor_id, joint.actuator.motor) for joint in joints}
        self.emulators = {
            name: ActuatorEmulator(bus, [self._actuators[joint.name] for joint in joints
                                         if joint.actuator.bus == name],
                                   self.plant, **options)
            for name, bus in buses.items()}

    def actuator(self, joint_name: str) -> EmulatedActuator:
        """The emulated actuator of a joint (to inspect it or set its faults)."""
        return self._actuators[joint_name]

    def poll(self) -> int:
        """Poll every bus once without waiting; returns frames handled."""
        return sum(emulator.poll() for emulator in self.emulators.values())

    def start(self) -> "RobotEmulator":
        for emulator in self.emulators.values():
            emulator.start()
        return self

    def stop(self) -> None:
        for emulator in self.emulators.values():
            emulator.stop()

    def __enter__(self) -> "RobotEmulator":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
