"""Actuator protocols on CAN: the codec interface the driver uses and the MIT-mode codec.

The driver never looks inside a frame. It asks an :class:`ActuatorCodec` for the frames that
enable, disable, probe and command one actuator, which motor a received frame comes from,
and what that frame says (:class:`Feedback`). A second protocol family (ODrive CAN Simple,
CANopen CiA 402) is a new codec class registered in :data:`PROTOCOLS` and named in the
motor table's ``protocol`` column; the driver does not change.

MIT mode
--------
The protocol of the Mini Cheetah motor controller (Ben Katz's reference firmware), also
spoken by CubeMars AK-series actuators with pre-V3 firmware and T-motor's (not Damiao's,
whose replies carry a state in byte 0 and temperatures in bytes 6-7: docs/can.md). All
frames are classic CAN with an 11-bit identifier.

* Special frames, sent to the motor's id: enter motor mode ``FF FF FF FF FF FF FF FC``, exit
  motor mode ``... FD``, set the current position as zero ``... FE``. The firmware answers
  every frame addressed to it, special frames included, with a reply.
* Command, sent to the motor's id, 8 bytes, big-endian bit fields::

      byte  0        1        2        3         4        5        6         7
            p[15:8]  p[7:0]   v[11:4]  v[3:0]    kp[7:0]  kd[11:4] kd[3:0]   t[7:0]
                                       kp[11:8]                    t[11:8]

  position p 16 bit over ``-p_max..p_max``, velocity v 12 bit over ``-v_max..v_max``, kp
  12 bit over ``0..kp_max``, kd 12 bit over ``0..kd_max``, feed-forward torque t 12 bit
  over ``-t_max..t_max``; the ranges are the motor model's (``config/motors.yaml``).
  Neutral command (0 rad, 0 rad/s, no gains, no torque): ``7F FF 7F F0 00 00 07 FF``.
* Reply, sent to the master id (``reply_id``, 0 by default), 6 bytes: motor id, position
  16 bit, velocity 12 bit, torque 12 bit (same ranges)::

      byte  0   1        2        3        4         5
            id  p[15:8]  p[7:0]   v[11:4]  v[3:0]    t[7:0]
                                           t[11:8]

  The 8-byte variant (CubeMars) adds byte 6, the temperature in degrees Celsius as a
  signed byte, and byte 7, an error code (:data:`MIT_ERRORS`).

Float/integer mapping: exactly the reference firmware's ``float_to_uint``, i.e. the value is
clamped to its range and the scaled value **truncated** (``(int)`` in C, so towards zero,
which is down since the scaled value is never negative), not rounded; ``uint_to_float`` maps
back. A decoded value therefore lies up to one step *below* the value that was encoded.
This module computes in double precision where the firmware uses single precision; the two
agree except for values within float32 rounding (~1e-7 relative) of a step boundary.

No command frame can equal a special frame: a special frame would need position, velocity,
kp and kd all at their maximum code, so the position code is clamped to ``0xFFFE`` (``p_max``
itself is commanded one step, 0.38 mrad at 12.5 rad, lower).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar, NamedTuple

import can

from mt_robot.common import checks
from mt_robot.contract.motors import MotorModel
from mt_robot.contract.paramfile import ConfigError

SPECIAL_PREFIX = b"\xff" * 7
ENTER_MOTOR_MODE = SPECIAL_PREFIX + b"\xfc"
EXIT_MOTOR_MODE = SPECIAL_PREFIX + b"\xfd"
SET_ZERO = SPECIAL_PREFIX + b"\xfe"
#: Special frame payload -> its name.
SPECIAL_FRAMES = {ENTER_MOTOR_MODE: "enter", EXIT_MOTOR_MODE: "exit", SET_ZERO: "zero"}
#: Largest position code a command may carry (see the module docstring).
MAX_POSITION_CODE = 0xFFFE
#: Error codes of the 8-byte reply (CubeMars AK-series driver manual, MIT mode).
MIT_ERRORS = {
    0: "no fault",
    1: "motor over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "MOSFET over-temperature",
    7: "motor stall",
}


class Command(NamedTuple):
    """One servo setpoint: the motor applies tau = kp (position - p) + kd (velocity - v) +
    torque. Units: rad, rad/s, N*m/rad, N*m*s/rad, N*m."""

    position: float
    velocity: float
    kp: float
    kd: float
    torque: float


class Feedback(NamedTuple):
    """What one reply says; ``temperature`` (deg C) and ``error`` are None when the reply
    does not carry them."""

    motor_id: int
    position: float
    velocity: float
    torque: float
    temperature: float | None = None
    error: int | None = None


class MalformedFrame(ValueError):
    """A frame that claims to be a reply but cannot be decoded (length, flags)."""


def float_to_uint(x: float, x_min: float, x_max: float, bits: int) -> int:
    """Map ``x`` to an unsigned ``bits``-bit code like the reference firmware: clamp to
    ``[x_min, x_max]``, scale, truncate. Raises ValueError for NaN."""
    if x != x:
        raise ValueError("cannot encode NaN")
    if x < x_min:
        x = x_min
    elif x > x_max:
        x = x_max
    return int((x - x_min) * ((1 << bits) - 1) / (x_max - x_min))


def uint_to_float(code: int, x_min: float, x_max: float, bits: int) -> float:
    """Map a ``bits``-bit code back to a value in ``[x_min, x_max]`` (reference firmware)."""
    return code * (x_max - x_min) / ((1 << bits) - 1) + x_min


class ActuatorCodec(ABC):
    """The frames of one protocol family for one motor model: all the driver needs.

    Frames to send are :class:`can.Message` objects; received frames are classified with
    :meth:`reply_source` (whose reply is it?) and read with :meth:`decode`.
    """

    #: Name of the family in the motor table's ``protocol`` column.
    family: ClassVar[str]

    def __init__(self, motor: MotorModel, reply_id: int = 0):
        """``reply_id``: the arbitration id the actuators reply on (the firmware's master
        id; :func:`codec_for` passes the driver's ``reply_id`` to every family)."""
        self.motor = motor
        self.reply_id = reply_id

    @abstractmethod
    def enable(self, motor_id: int) -> can.Message:
        """The frame that makes the actuator follow commands."""

    @abstractmethod
    def disable(self, motor_id: int) -> can.Message:
        """The frame that makes the actuator stop producing torque (rest mode)."""

    @abstractmethod
    def probe(self, motor_id: int) -> can.Message:
        """A frame the actuator answers without moving (used to find it at configure)."""

    @abstractmethod
    def command(self, motor_id: int, command: Command) -> can.Message:
        """The frame carrying ``command``; values outside the motor's ranges are clamped."""

    @abstractmethod
    def reply_source(self, msg: can.Message) -> int | None:
        """The motor id a received frame is a reply from, or None if it is not a reply of
        this family. Raises :class:`MalformedFrame` for a reply too short to say."""

    @abstractmethod
    def decode(self, msg: can.Message) -> Feedback:
        """Decode a reply (one :meth:`reply_source` accepted); raises MalformedFrame."""

    @abstractmethod
    def error_name(self, code: int) -> str:
        """The name of an actuator error code."""


class MitCodec(ActuatorCodec):
    """MIT-mode frames for one motor model (see the module docstring for the layouts).

    ``reply_id`` is the arbitration id the actuators reply on (the firmware's master id).
    Besides the :class:`ActuatorCodec` methods it offers the actuator side (:meth:`unpack`,
    :meth:`pack_reply`) for emulators and tests.
    """

    family = "mit"

    def __init__(self, motor: MotorModel, reply_id: int = 0):
        if not 0 <= reply_id <= 0x7FF:
            raise ValueError(f"reply_id {reply_id} is not an 11-bit CAN id")
        super().__init__(motor, reply_id)
        self._p = (-motor.p_max, motor.p_max)
        self._v = (-motor.v_max, motor.v_max)
        self._kp = (0.0, motor.kp_max)
        self._kd = (0.0, motor.kd_max)
        self._t = (-motor.t_max, motor.t_max)
        # (low, high, span) of each command field, flat, for the hot path of pack()
        self._pack_limits = tuple(value for low, high in (self._p, self._v, self._kp,
                                                          self._kd, self._t)
                                  for value in (low, high, high - low))

    # -- command side --------------------------------------------------------------------

    def pack(self, command: Command) -> bytes:
        """The 8 data bytes of ``command`` (values outside the ranges are clamped; NaN
        raises ValueError)."""
        position, velocity, kp, kd, torque = command
        (p_lo, p_hi, p_span, v_lo, v_hi, v_span, kp_lo, kp_hi, kp_span,
         kd_lo, kd_hi, kd_span, t_lo, t_hi, t_span) = self._pack_limits
        if not (p_lo <= position <= p_hi and v_lo <= velocity <= v_hi
                and kp_lo <= kp <= kp_hi and kd_lo <= kd <= kd_hi and t_lo <= torque <= t_hi):
            return self._pack_clamped(command)
        # float_to_uint inlined (the hot path of every cycle): same arithmetic, no clamping
        p = int((position - p_lo) * 65535 / p_span)
        return (((p if p < MAX_POSITION_CODE else MAX_POSITION_CODE) << 48)
                | (int((velocity - v_lo) * 4095 / v_span) << 36)
                | (int((kp - kp_lo) * 4095 / kp_span) << 24)
                | (int((kd - kd_lo) * 4095 / kd_span) << 12)
                | int((torque - t_lo) * 4095 / t_span)).to_bytes(8, "big")

    def _pack_clamped(self, command: Command) -> bytes:
        p = min(float_to_uint(command.position, *self._p, 16), MAX_POSITION_CODE)
        v = float_to_uint(command.velocity, *self._v, 12)
        kp = float_to_uint(command.kp, *self._kp, 12)
        kd = float_to_uint(command.kd, *self._kd, 12)
        t = float_to_uint(command.torque, *self._t, 12)
        return ((p << 48) | (v << 36) | (kp << 24) | (kd << 12) | t).to_bytes(8, "big")

    def unpack(self, data: bytes) -> Command:
        """Decode the 8 data bytes of a command frame (the actuator's side)."""
        if len(data) != 8:
            raise MalformedFrame(f"command of {len(data)} bytes; expected 8")
        raw = int.from_bytes(data, "big")
        return Command(uint_to_float(raw >> 48, *self._p, 16),
                       uint_to_float((raw >> 36) & 0xFFF, *self._v, 12),
                       uint_to_float((raw >> 24) & 0xFFF, *self._kp, 12),
                       uint_to_float((raw >> 12) & 0xFFF, *self._kd, 12),
                       uint_to_float(raw & 0xFFF, *self._t, 12))

    def command(self, motor_id: int, command: Command) -> can.Message:
        return _frame(motor_id, self.pack(command))

    def enable(self, motor_id: int) -> can.Message:
        return _frame(motor_id, ENTER_MOTOR_MODE)

    def disable(self, motor_id: int) -> can.Message:
        return _frame(motor_id, EXIT_MOTOR_MODE)

    def probe(self, motor_id: int) -> can.Message:
        """Exit motor mode: answered with a reply, and the motor stays (or goes) at rest."""
        return self.disable(motor_id)

    def set_zero(self, motor_id: int) -> can.Message:
        """The frame that makes the motor's current position its zero."""
        return _frame(motor_id, SET_ZERO)

    # -- reply side ----------------------------------------------------------------------

    def pack_reply(self, feedback: Feedback) -> bytes:
        """Reply bytes: 6, or 8 when ``feedback`` has a temperature and an error code."""
        p = float_to_uint(feedback.position, *self._p, 16)
        v = float_to_uint(feedback.velocity, *self._v, 12)
        t = float_to_uint(feedback.torque, *self._t, 12)
        data = bytes([feedback.motor_id]) + ((p << 24) | (v << 12) | t).to_bytes(5, "big")
        if feedback.temperature is None or feedback.error is None:
            return data
        temperature = max(-128, min(127, int(feedback.temperature)))
        return data + bytes([temperature & 0xFF, feedback.error])

    def reply_source(self, msg: can.Message) -> int | None:
        if msg.arbitration_id != self.reply_id or msg.is_extended_id:
            return None
        if msg.is_remote_frame or not msg.data:
            raise MalformedFrame("reply without data")
        return msg.data[0]

    def decode(self, msg: can.Message) -> Feedback:
        data = msg.data
        if len(data) not in (6, 8) or msg.is_remote_frame:
            raise MalformedFrame(f"reply of {len(data)} bytes; expected 6 or 8")
        raw = int.from_bytes(data[1:6], "big")
        position = uint_to_float(raw >> 24, *self._p, 16)
        velocity = uint_to_float((raw >> 12) & 0xFFF, *self._v, 12)
        torque = uint_to_float(raw & 0xFFF, *self._t, 12)
        if len(data) == 6:
            return Feedback(data[0], position, velocity, torque)
        temperature = data[6] - 256 if data[6] > 127 else data[6]
        return Feedback(data[0], position, velocity, torque, float(temperature), data[7])

    def error_name(self, code: int) -> str:
        return MIT_ERRORS.get(code, f"unknown error {code}")

    def step(self, field: str) -> float:
        """The size of one code step of ``position``, ``velocity``, ``kp``, ``kd`` or
        ``torque`` (command side)."""
        low, high = {"position": self._p, "velocity": self._v, "kp": self._kp,
                     "kd": self._kd, "torque": self._t}[field]
        bits = 16 if field == "position" else 12
        return (high - low) / ((1 << bits) - 1)


def special_frame(data: bytes) -> str | None:
    """``enter``, ``exit`` or ``zero`` if ``data`` is an MIT special frame, else None."""
    return SPECIAL_FRAMES.get(bytes(data))


#: Protocol family name (motor table ``protocol`` column) -> codec class.
PROTOCOLS: dict[str, type[ActuatorCodec]] = {MitCodec.family: MitCodec}


def codec_for(motor: MotorModel, reply_id: int = 0) -> ActuatorCodec:
    """The codec of ``motor``'s protocol family; ConfigError names an unknown family."""
    family = PROTOCOLS.get(motor.protocol)
    if family is None:
        raise ConfigError(f"motor {motor.name}: " + checks.not_allowed(
            "protocol", motor.protocol, checks.one_of(sorted(PROTOCOLS)).allowed))
    return family(motor, reply_id)


def _frame(motor_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=motor_id, is_extended_id=False, data=data)
