"""The harness every ``matter-transport bench`` uses (pure: no rclpy, no numpy).

The machines are shared and noisy, so a bench measures a reference in the same run, repeats
each measurement and quotes medians (README.md, "Benchmarks"). What that takes, once:

* :func:`timed` and :func:`timed_runs`: wall and CPU seconds of a call, repeated;
* :func:`median`, :func:`median_timing`, :func:`median_rate`: medians over the runs;
* :func:`median_ratio`: a figure against its reference, both measured in each run;
* :func:`against_target`: the one line that puts a figure beside its target with the
  verdict, ``<figure>: <value> <unit> (<note>; target >= <target> <unit>): met|missed``;
* :func:`reference_lines`: a measured rate beside its reference's, with their ratio;
* :func:`add_runs`: the ``--runs`` option, on :mod:`mt_robot.common.argtypes` (a bad value:
  one line, exit code 2);
* :func:`wait_for` and :class:`BenchError`: waiting on a condition with a deadline;
* :func:`keep_ros_local`: DDS stays on this machine, in a domain of the bench's own.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from mt_robot.common.argtypes import integer

#: The most runs ``--runs`` allows: enough for a stable median, bounded for a shared machine.
MAX_RUNS = 20
#: Bench runs take domain ids 200.. (the tests take 100..199), so neither sees the other.
FIRST_DOMAIN_ID, DOMAIN_IDS = 200, 30
POLL_SECONDS = 0.05


@dataclass(frozen=True)
class Timing:
    """How long something took: wall seconds and CPU seconds of this process (all threads)."""

    wall: float
    cpu: float


def timed(function: Callable, *args, **kwargs) -> tuple[Timing, Any]:
    """``(Timing, result)`` of one call ``function(*args, **kwargs)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args, **kwargs)
    return Timing(time.perf_counter() - wall, time.process_time() - cpu), result


def timed_runs(runs: int, function: Callable[[int], Any]) -> list[tuple[Timing, Any]]:
    """:func:`timed` of ``function(k)`` for k = 0 .. runs - 1, one after the other (the run's
    index lets each run take its own seed or folder)."""
    return [timed(function, k) for k in range(runs)]


def median(values: Iterable[float]) -> float:
    """The median of ``values`` (the middle one, or the mean of the middle two)."""
    values = list(values)
    if not values:
        raise ValueError("a median of no values: a bench made no run")
    return statistics.median(values)


def median_timing(timings: Iterable[Timing]) -> Timing:
    """The median wall and the median CPU seconds, each over the runs on its own."""
    timings = list(timings)
    return Timing(median(t.wall for t in timings), median(t.cpu for t in timings))


def median_rate(count: float, timings: Iterable[Timing]) -> float:
    """The median over the runs of ``count`` per wall second (each run did ``count``)."""
    return median(count / t.wall for t in timings)


def median_ratio(figures: Iterable[float], references: Iterable[float]) -> float:
    """The median over the runs of each run's figure over its reference (in run order).

    Both are measured in the same run, so a change of the machine's speed between runs
    hits both; the ratio of their separate medians can set one run's figure against
    another's reference (with the VM's speed changing 1.8-fold between the runs of
    ``bench experiment``, raw stepping / trial read 1.47 that way, 0.90 run by run)."""
    figures, references = list(figures), list(references)
    if len(figures) != len(references):
        raise ValueError(f"{len(figures)} figures for {len(references)} references: "
                         "each run measures both")
    return median(f / r for f, r in zip(figures, references))


def against_target(figure: str, value: float, target: float, *, at_most: bool = False,
                   unit: str = "", spec: str = ".2f", note: str = "") -> str:
    """``<figure>: <value> <unit> (<note>; target >= <target> <unit>): met`` (or ``missed``).

    ``at_most`` makes the target an upper bound (``<=``); ``spec`` formats the value, the
    target is printed as few digits as it has (``,g``); ``note`` adds a figure that goes
    with the value (the same ratio per CPU second, say).
    """
    def meets(number: float) -> bool:
        return number <= target if at_most else number >= target

    met, shown = meets(value), f"{value:{spec}}"
    digits = 3
    while meets(float(shown.replace(",", ""))) != met and digits <= 12:
        # 0.7499 printed as 0.75 would read as meeting 0.75: the fewest digits that do not
        shown, digits = f"{value:.{digits}g}", digits + 1
    unit = f" {unit}" if unit else ""
    note = f"{note}; " if note else ""
    return (f"{figure}: {shown}{unit} ({note}target {'<=' if at_most else '>='} "
            f"{target:,g}{unit}): {'met' if met else 'missed'}")


def reference_lines(reference: tuple[str, float], measured: tuple[str, float],
                    unit: str) -> list[str]:
    """Two aligned lines: the reference's rate, then the measured rate and its ratio to the
    reference. Each pair is ``(name, rate)``."""
    width = max(len(reference[0]), len(measured[0])) + 2
    return [f"  {reference[0]:<{width}}{reference[1]:10.0f} {unit}",
            f"  {measured[0]:<{width}}{measured[1]:10.0f} {unit}   ratio "
            f"{measured[1] / reference[1]:.2f}"]


def add_runs(parser: argparse.ArgumentParser, default: int, what: str,
             aliases: tuple[str, ...] = ()) -> None:
    """The ``--runs K`` option (1 .. :data:`MAX_RUNS`, into ``args.runs``): how often each
    measurement is repeated for its median. ``what`` says what one run is."""
    parser.add_argument("--runs", *aliases, dest="runs", type=integer(1, MAX_RUNS),
                        default=default, metavar="K",
                        help=f"{what}; medians quoted (default {default}, 1..{MAX_RUNS})")


class BenchError(RuntimeError):
    """A measurement could not be made; the message says why."""


def wait_for(condition: Callable[[], Any], timeout: float, what: str) -> None:
    """Poll ``condition`` until it is true; :class:`BenchError` naming ``what`` after
    ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise BenchError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(POLL_SECONDS)


def keep_ros_local() -> None:
    """Keep DDS on this machine and, unless one is set, in a domain of this process's own.
    Call it before rclpy is imported; the processes a bench starts inherit both."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(FIRST_DOMAIN_ID + os.getpid() % DOMAIN_IDS))
