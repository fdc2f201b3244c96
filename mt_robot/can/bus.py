"""Opening python-can buses from configuration, and what the driver reads off a bus.

A bus is configured the way python-can configures one: an ``interface`` (``socketcan``,
``pcan``, ``slcan``, ``virtual``, ``udp_multicast``, ...), a ``channel``, a ``bitrate`` and
any further keyword arguments of that interface, passed through unchanged. python-can's
own configuration files (``~/.canrc``, ``$CAN_INTERFACE``) are ignored so that the params
file alone decides what the robot talks to.

Error frames follow SocketCAN's layout (``linux/can/error.h``): the error class is in the
arbitration id, details in the data bytes. Interfaces that report errors differently raise
on send instead, which the driver treats the same way.
"""
from __future__ import annotations

import keyword
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import can
import yaml

from mt_robot.common import checks
from mt_robot.contract.paramfile import ConfigError, SettingError

#: Error classes (arbitration id bits of an error frame), from linux/can/error.h.
ERR_TX_TIMEOUT = 0x001
ERR_LOST_ARBITRATION = 0x002
ERR_CONTROLLER = 0x004
ERR_PROTOCOL = 0x008
ERR_TRANSCEIVER = 0x010
ERR_NO_ACK = 0x020
ERR_BUS_OFF = 0x040
ERR_BUS_ERROR = 0x080
ERR_RESTARTED = 0x100
ERROR_CLASSES = {
    ERR_TX_TIMEOUT: "tx timeout", ERR_LOST_ARBITRATION: "lost arbitration",
    ERR_CONTROLLER: "controller problem", ERR_PROTOCOL: "protocol violation",
    ERR_TRANSCEIVER: "transceiver problem", ERR_NO_ACK: "no ack", ERR_BUS_OFF: "bus-off",
    ERR_BUS_ERROR: "bus error", ERR_RESTARTED: "controller restarted",
}
#: Keys with their own parameter; they may not appear among the pass-through options.
OWN_KEYS = ("interface", "channel", "bitrate")
DEFAULT_INTERFACE = "socketcan"
DEFAULT_BITRATE = 1_000_000
MIN_BITRATE = 10_000
MAX_BITRATE = 8_000_000
INTERFACE = checks.one_of(sorted(can.VALID_INTERFACES)).explained("python-can's interfaces")
BITRATE = checks.integer(MIN_BITRATE, MAX_BITRATE).explained("bit/s")


class BusOpenError(RuntimeError):
    """A bus could not be opened; the message names the bus, interface and channel."""


@dataclass(frozen=True)
class BusConfig:
    """How to open one named bus of the robot description."""

    name: str
    interface: str
    channel: str
    bitrate: int = DEFAULT_BITRATE
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"buses.{self.name}"
        INTERFACE.check(f"{where}.interface", self.interface, SettingError)
        if not self.channel:
            raise ConfigError(f"{where}.channel: empty; expected the interface's channel "
                              "(can0, PCAN_USBBUS1, /dev/ttyACM0, ...)")
        BITRATE.check(f"{where}.bitrate", self.bitrate, SettingError)
        _check_options(self.options, f"{where}.options")

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments for :func:`can.Bus`."""
        return {"interface": self.interface, "channel": self.channel,
                "bitrate": self.bitrate, **self.options}


def bus_config(name: str, fields: Mapping[str, Any]) -> BusConfig:
    """The configuration of bus ``name`` from its ``buses.<name>`` parameters (``interface``,
    ``channel``, ``bitrate``, ``options``), with the node's defaults for missing ones."""
    return BusConfig(name, fields.get("interface", DEFAULT_INTERFACE),
                     fields.get("channel", name), fields.get("bitrate", DEFAULT_BITRATE),
                     parse_options(fields.get("options", ""), f"buses.{name}.options"))


def bus_names(joints: Iterable) -> list[str]:
    """The buses a robot description's joints use, in joint order."""
    return list(dict.fromkeys(joint.actuator.bus for joint in joints))


def parse_options(text: str, where: str) -> dict[str, Any]:
    """Parse pass-through options written as a YAML mapping, e.g.
    ``{receive_own_messages: false, fd: true}``; an empty string means none."""
    if not isinstance(text, str):
        raise ConfigError(checks.not_allowed(where, text, "a YAML mapping written as a "
                                             "string, e.g. '{fd: true}'"))
    if not text.strip():
        return {}
    try:
        options = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: {text!r} is not a YAML mapping: {err}") from None
    if not isinstance(options, dict):
        raise ConfigError(checks.not_allowed(where, text, "a YAML mapping of python-can "
                                             "keyword arguments such as '{fd: true}'"))
    return options


def open_bus(config: BusConfig) -> can.BusABC:
    """Open the bus described by ``config``; raises :class:`BusOpenError`.

    Any exception of the interface's constructor counts: python-can's backends raise more
    than CanError and OSError (kvaser without canlib a NameError, udp_multicast without
    msgpack a RuntimeError), and one that escaped here failed configure without a word
    (rclpy's lifecycle swallows the error of a transition)."""
    try:
        return can.Bus(ignore_config=True, **config.kwargs())
    except Exception as err:  # noqa: BLE001 - named in the BusOpenError, never lost
        raise BusOpenError(f"bus {config.name}: cannot open {config.interface} channel "
                           f"{config.channel!r}: {type(err).__name__}: {err}") from err


def frame_bits(msg: can.Message) -> int:
    """Bits one frame occupies on the wire, without stuff bits: 47 + 8 per data byte for an
    11-bit id (111 for 8 bytes, so 1 Mbit/s carries about 9,000 such frames a second),
    67 + 8 per byte for a 29-bit id; frame, CRC, ACK, end of frame and intermission."""
    return (67 if msg.is_extended_id else 47) + 8 * len(msg.data)


def is_bus_off(msg: can.Message) -> bool:
    """True for an error frame that reports the controller went bus-off."""
    return msg.is_error_frame and bool(msg.arbitration_id & ERR_BUS_OFF)


def describe_error_frame(msg: can.Message) -> str:
    """The error classes an error frame reports, e.g. ``bus-off, no ack``."""
    names = [name for bit, name in ERROR_CLASSES.items() if msg.arbitration_id & bit]
    return ", ".join(names) or f"error class 0x{msg.arbitration_id:03x}"


def error_frame(error_class: int) -> can.Message:
    """An error frame of ``error_class`` as SocketCAN delivers it (for emulators)."""
    return can.Message(arbitration_id=error_class, is_extended_id=False, is_error_frame=True,
                       data=bytes(8))


def _check_options(options: Mapping[str, Any], where: str) -> None:
    for key in options:
        if not isinstance(key, str) or not key.isidentifier() or keyword.iskeyword(key):
            raise ConfigError(f"{where}: key {key!r} is not a keyword argument name")
        if key in OWN_KEYS or key == "ignore_config":
            raise ConfigError(f"{where}: {key!r} is not allowed here; "
                              f"{', '.join(OWN_KEYS)} have their own parameters")
