"""The driver's diagnostics model: :class:`Status` records the node turns into
``diagnostic_msgs/DiagnosticStatus``, one for the driver, one per bus, one per actuator,
and one for the cycle timing.

Levels: the driver is ERROR while actuators that did not answer the last handshake (probe,
enter motor mode) are named, WARN while the E-stop is latched; an actuator is ERROR when
stale or reporting an error code, WARN while held or limp, OK while following; a bus is
ERROR while down (back-off), WARN while recovering.
"""
from __future__ import annotations

import math
import statistics
from collections import Counter
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mt_robot.can.driver import Channel, Driver, DriverSettings
    from mt_robot.can.link import BusLink
    from mt_robot.can.runner import CycleStats

PREFIX = "can_driver"


class Level(IntEnum):
    """diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True)
class Status:
    """One diagnostic status: what, how bad, why, which hardware, and key/value details."""

    name: str
    level: Level
    message: str
    hardware_id: str = ""
    values: tuple[tuple[str, str], ...] = ()


def driver_status(driver: "Driver") -> Status:
    """Enabled or not, E-stop, how many joints are in each mode, actuators that did not
    answer the last handshake (ERROR), refused input."""
    modes = Counter(channel.mode.value for channel in driver.channels)
    summary = ", ".join(f"{count} {mode}" for mode, count in sorted(modes.items()))
    if driver.estopped:
        level, message = Level.WARN, "E-stop latched"
    else:
        level, message = Level.OK, "enabled" if driver.enabled else "disabled"
    message = f"{message}: {summary}"
    handshake, unanswered = driver.last_handshake
    if unanswered:
        level = Level.ERROR
        message += f"; no reply to {handshake} from {', '.join(unanswered)}"
    latencies = list(driver.latencies)
    return Status(PREFIX, level, message, "", _values(
        enabled=driver.enabled, estop=driver.estopped, joints=len(driver.channels),
        modes=summary, last_handshake=handshake,
        no_reply_to_last_handshake=", ".join(unanswered),
        unknown_joint_names=driver.unknown_joints,
        bad_command_messages=driver.bad_messages,
        command_to_frame_p50_ms=f"{percentile(latencies, 50):.3f}",
        command_to_frame_p99_ms=f"{percentile(latencies, 99):.3f}"))


def link_status(link: "BusLink", now: float) -> Status:
    """State, frame and error counters and load of one bus."""
    counters = link.counters
    state = link.state.value
    if state == "backoff":
        level = Level.ERROR
        message = f"down: {link.last_error}; retry in {max(0.0, link.retry_at - now):.3f} s"
    elif state == "recovering":
        level, message = Level.WARN, f"recovering after: {link.last_error}"
    else:
        level, message = Level.OK, state
    config = link.config
    return Status(f"{PREFIX}: bus {link.name}", level, message,
                  f"{config.interface}:{config.channel}", _values(
                      state=state, frames_sent=counters.frames_sent,
                      frames_received=counters.frames_received, errors=counters.errors,
                      send_errors=counters.send_errors,
                      receive_errors=counters.receive_errors,
                      error_frames=counters.error_frames, bus_off=counters.bus_off,
                      malformed_frames=counters.malformed,
                      unexpected_frames=counters.unexpected,
                      recoveries=counters.recoveries,
                      load_percent=f"{link.load(now):.1f}", bitrate=config.bitrate,
                      last_error=link.last_error))


def actuator_status(channel: "Channel", now: float, settings: "DriverSettings") -> Status:
    """Mode, reply age, staleness, error code by name, temperature of one actuator."""
    feedback = channel.feedback
    error = feedback.error if feedback is not None else None
    error_name = channel.codec.error_name(error) if error is not None else "not reported"
    if channel.stale:
        level, message = Level.ERROR, f"stale: no reply for {channel.missed} cycles"
    elif error:
        level, message = Level.ERROR, f"error {error}: {error_name}"
    elif channel.mode.value in ("hold", "limp"):
        level, message = Level.WARN, f"{channel.mode.value}: no recent joint_commands"
    else:
        level, message = Level.OK, channel.mode.value
    age = now - channel.reply_time
    return Status(f"{PREFIX}: {channel.joint.name}", level, message,
                  f"{channel.link.name}/{channel.motor_id}", _values(
                      mode=channel.mode.value, motor=channel.joint.actuator.motor.name,
                      bus=channel.link.name, motor_id=channel.motor_id,
                      reply_age_ms=f"{1000.0 * age:.1f}" if math.isfinite(age) else "never",
                      replies=channel.replies, missed_cycles=channel.missed,
                      stale=channel.stale, timeouts=channel.stale_events,
                      stale_after_cycles=settings.stale_cycles,
                      error_code="" if error is None else error, error=error_name,
                      temperature_c=_optional(feedback and feedback.temperature),
                      position=_optional(feedback and feedback.position),
                      velocity=_optional(feedback and feedback.velocity),
                      torque=_optional(feedback and feedback.torque),
                      setpoint=f"{channel.setpoint:.4f}",
                      rejected_commands=channel.rejected,
                      last_rejection=channel.last_rejection))


def cycle_status(stats: "CycleStats") -> Status:
    """Achieved rate, share of cycles on time, cycle duration and CPU time."""
    summary = stats.summary()
    level = Level.OK
    if stats.failing:   # a failure long past stays counted, no longer an ERROR
        level = Level.ERROR
    elif summary["cycles"] and summary["on_time_percent"] < 95.0:
        level = Level.WARN
    message = (f"{summary['rate_hz']:.1f} Hz of {stats.rate_hz:.1f}, "
               f"{summary['on_time_percent']:.1f} % on time")
    if stats.errors:
        message += f"; {stats.errors} failed cycles, last: {stats.last_error}"
    return Status(f"{PREFIX}: cycle", level, message, "", _values(
        target_rate_hz=stats.rate_hz, **{key: f"{value:.4g}" if isinstance(value, float)
                                          else value for key, value in summary.items()},
        failed_cycles=stats.errors, last_failure=stats.last_error))


def percentile(seconds, percent: int) -> float:
    """The ``percent`` percentile of durations in seconds, in milliseconds (0 if none)."""
    data = list(seconds)
    if len(data) < 2:
        return 1000.0 * data[0] if data else 0.0
    return 1000.0 * statistics.quantiles(data, n=100, method="inclusive")[percent - 1]


def _optional(value: float | None) -> str:
    return "" if value is None else f"{value:.4f}"


def _values(**values) -> tuple[tuple[str, str], ...]:
    return tuple((key, str(value).lower() if isinstance(value, bool) else str(value))
                 for key, value in values.items())
