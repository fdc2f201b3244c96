"""One bus as the driver uses it: send, receive, count, and recover from failures.

A :class:`BusLink` is ``up`` while frames can be sent. A failing send or receive, or an
error frame reporting bus-off, takes it down: the bus is closed and reopened after a
back-off that doubles from ``backoff_initial`` up to ``backoff_max`` on every further
failure. A reopened link is ``recovering`` until the driver confirms a valid reply on it,
which makes it ``up`` again and resets the back-off. The node never restarts for this.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Callable

import can

from mt_robot.can.bus import (BusConfig, BusOpenError, describe_error_frame, frame_bits,
                              is_bus_off, open_bus)

#: How long one send may wait for room in the interface's transmit queue (s). A queue that
#: stays full means frames are not leaving (no ACK, bus-off): the send fails.
SEND_TIMEOUT = 0.002


class LinkState(str, Enum):
    """Where a :class:`BusLink` is in its recovery cycle."""

    CLOSED = "closed"
    UP = "up"
    BACKOFF = "backoff"
    RECOVERING = "recovering"


@dataclass
class LinkCounters:
    """What happened on one bus since it was first opened."""

    frames_sent: int = 0
    frames_received: int = 0
    send_errors: int = 0
    receive_errors: int = 0
    error_frames: int = 0
    bus_off: int = 0
    malformed: int = 0
    unexpected: int = 0
    recoveries: int = 0
    bits: int = 0

    @property
    def errors(self) -> int:
        """Send and receive failures plus error frames."""
        return self.send_errors + self.receive_errors + self.error_frames


class BusLink:
    """A named bus with counters and back-off recovery (see the module docstring).

    ``opener`` turns a :class:`BusConfig` into a python-can bus (:func:`open_bus` unless a
    test injects another). Not thread-safe: the driver serialises access.
    """

    def __init__(self, config: BusConfig, opener: Callable[[BusConfig], can.BusABC] = open_bus,
                 backoff_initial: float = 0.02, backoff_max: float = 1.0):
        self.config = config
        self.opener = opener
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.bus: can.BusABC | None = None
        self.state = LinkState.CLOSED
        self.counters = LinkCounters()
        self.last_error = ""
        self.retry_at = 0.0
        self._attempts = 0
        self._load_window = (0.0, 0)

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def up(self) -> bool:
        """True while frames can be sent (``up`` or ``recovering``)."""
        return self.state in (LinkState.UP, LinkState.RECOVERING)

    def open(self, now: float) -> None:
        """Open the bus (its back-off starting afresh); raises :class:`BusOpenError`."""
        self.bus = self.opener(self.config)
        self.state = LinkState.UP
        self._attempts = 0
        self._load_window = (now, self.counters.bits)

    def close(self) -> None:
        """Close the bus (idempotent)."""
        self._shutdown_bus()
        self.state = LinkState.CLOSED

    def send(self, msg: can.Message, now: float) -> bool:
        """Send one frame; False if the link is down or the send failed (which takes the
        link down)."""
        if not self.up:
            return False
        try:
            self.bus.send(msg, timeout=SEND_TIMEOUT)
        # any error, as open_bus takes any: an interface that raises OSError (not every
        # plugin wraps it in CanOperationError) escaped the cycle and the E-stop every cycle
        except Exception as err:  # noqa: BLE001 - counted, and the link taken down
            self.counters.send_errors += 1
            self._fail(now, f"send failed: {err}")
            return False
        self.counters.frames_sent += 1
        self.counters.bits += frame_bits(msg)
        return True

    def receive(self, now: float, limit: int) -> list[can.Message]:
        """Up to ``limit`` waiting data frames, without blocking. Error frames are counted
        here, and bus-off takes the link down."""
        frames: list[can.Message] = []
        while self.up and len(frames) < limit:
            try:
                msg = self.bus.recv(timeout=0.0)
            except Exception as err:  # noqa: BLE001 - as in send()
                self.counters.receive_errors += 1
                self._fail(now, f"receive failed: {err}")
                break
            if msg is None:
                break
            if msg.is_error_frame:
                self._on_error_frame(msg, now)
                continue
            self.counters.frames_received += 1
            self.counters.bits += frame_bits(msg)
            frames.append(msg)
        return frames

    def service(self, now: float) -> None:
        """Reopen a link whose back-off has expired."""
        if self.state is not LinkState.BACKOFF or now < self.retry_at:
            return
        try:
            self.bus = self.opener(self.config)
        except BusOpenError as err:
            self._fail(now, str(err))
            return
        self.state = LinkState.RECOVERING

    def confirm(self) -> None:
        """A valid reply arrived: a recovering link is up again."""
        if self.state is LinkState.RECOVERING:
            self.state = LinkState.UP
            self.counters.recoveries += 1
            self._attempts = 0

    def load(self, now: float) -> float:
        """Bus load in percent of the bitrate since the previous call."""
        since, bits = self._load_window
        self._load_window = (now, self.counters.bits)
        elapsed = now - since
        return 100.0 * (self.counters.bits - bits) / (self.config.bitrate * elapsed) \
            if elapsed > 0 else 0.0

    def _on_error_frame(self, msg: can.Message, now: float) -> None:
        self.counters.error_frames += 1
        self.last_error = f"error frame: {describe_error_frame(msg)}"
        if is_bus_off(msg):
            self.counters.bus_off += 1
            self._fail(now, self.last_error)

    def _fail(self, now: float, reason: str) -> None:
        self.last_error = reason
        self._shutdown_bus()
        delay = min(self.backoff_initial * 2 ** min(self._attempts, 30), self.backoff_max)
        self._attempts += 1
        self.retry_at = now + delay
        self.state = LinkState.BACKOFF

    def _shutdown_bus(self) -> None:
        if self.bus is not None:
            try:
                self.bus.shutdown()
            except (can.CanError, OSError):
                pass
            self.bus = None
