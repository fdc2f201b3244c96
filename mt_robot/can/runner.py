"""A fixed-rate cycle in its own thread, with the timing figures the driver reports.

Cycle k is due at ``t0 + k / rate_hz``; it counts as *on time* when its work ended before
cycle k + 1 was due. A cycle that overruns by more than a period skips the slots it missed
(it never runs a burst of late cycles). A failing step is counted and reported, and the
cycle goes on.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Callable

from mt_robot.can.diagnostics import percentile

#: How many recent cycles the figures cover.
WINDOW = 1000


class CycleStats:
    """Timing of the recent cycles: start lateness, duration and CPU time of each."""

    def __init__(self, rate_hz: float):
        self.rate_hz = rate_hz
        self.cycles = 0
        self.skipped = 0
        self.errors = 0
        self.last_error = ""
        self.last_error_cycle = 0   # cycles recorded when the last failure came
        self._starts: deque[float] = deque(maxlen=WINDOW)
        self._late: deque[float] = deque(maxlen=WINDOW)
        self._durations: deque[float] = deque(maxlen=WINDOW)
        self._cpu: deque[float] = deque(maxlen=WINDOW)
        self._on_time: deque[bool] = deque(maxlen=WINDOW)

    def record(self, start: float, lateness: float, duration: float, cpu: float,
               on_time: bool) -> None:
        self.cycles += 1
        self._starts.append(start)
        self._late.append(lateness)
        self._durations.append(duration)
        self._cpu.append(cpu)
        self._on_time.append(on_time)

    @property
    def failing(self) -> bool:
        """True when a cycle failed within the last :data:`WINDOW` cycles."""
        return self.errors > 0 and self.cycles - self.last_error_cycle < WINDOW

    def summary(self) -> dict[str, float]:
        """Figures over the last :data:`WINDOW` cycles (times in milliseconds)."""
        starts = list(self._starts)
        span = starts[-1] - starts[0] if len(starts) > 1 else 0.0
        return {
            "cycles": self.cycles,
            "skipped": self.skipped,
            "rate_hz": (len(starts) - 1) / span if span > 0 else 0.0,
            "on_time_percent": 100.0 * sum(self._on_time) / len(self._on_time)
            if self._on_time else 0.0,
            "late_p50_ms": percentile(self._late, 50),
            "late_p99_ms": percentile(self._late, 99),
            "duration_p50_ms": percentile(self._durations, 50),
            "duration_p99_ms": percentile(self._durations, 99),
            "cpu_p50_ms": percentile(self._cpu, 50),
        }


class CycleRunner:
    """Calls ``step(now)`` at ``rate_hz`` in a background thread."""

    def __init__(self, step: Callable[[float], None], rate_hz: float,
                 clock: Callable[[], float] = time.monotonic):
        self.step = step
        self.rate_hz = rate_hz
        self.clock = clock
        self.stats = CycleStats(rate_hz)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="can-driver-cycle",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop after the current cycle and wait for the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        due = self.clock()
        while True:
            delay = due - self.clock()
            if self._stop.wait(delay) if delay > 0 else self._stop.is_set():
                return
            start, cpu = self.clock(), time.thread_time()
            self._step(start)
            end = self.clock()
            following = due + period
            self.stats.record(start, start - due, end - start, time.thread_time() - cpu,
                              end <= following)
            if end - following > period:
                missed = int((end - following) / period)
                self.stats.skipped += missed
                following += missed * period
            due = following

    def _step(self, now: float) -> None:
        try:
            self.step(now)
        except Exception as err:  # noqa: BLE001 - a failing cycle must not stop the cycle
            self.stats.errors += 1
            self.stats.last_error = f"{type(err).__name__}: {err}"
            self.stats.last_error_cycle = self.stats.cycles
