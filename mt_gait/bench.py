"""``matter-transport bench gait``: gait_node tick timing beside a bare sleep loop.

Both loops run in this process, one after the other, for the same duration and rate:
``gait_node`` (N = 8 by default) spun by an rclpy executor, and a plain ``time.sleep`` loop
that does nothing. For each tick the phase error is the lateness against the tick
schedule (t0 + k / rate, k the last scheduled tick), in milliseconds and in radians of gait
phase (2 pi lateness / period). CPU time per tick is the process CPU time over the run
divided by the ticks (executor overhead included) and the thread CPU time inside the tick.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from mt_robot.common.argtypes import integer
from mt_robot.common.benchmark import against_target, keep_ros_local, timed

TARGET_P99_RATIO, TARGET_CPU_US = 1.5, 150.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    # the ranges of gait_node's n_modules and rate_hz
    parser.add_argument("--n-modules", type=integer(1, 16), default=8, metavar="N",
                        help="leg pairs (default 8)")
    parser.add_argument("--rate", type=integer(1, 1000), default=500, metavar="HZ",
                        help="tick rate (default 500 Hz)")
    parser.add_argument("--duration", type=integer(1, 3600), default=20, metavar="S",
                        help="whole seconds per loop (default 20)")


def run(args: argparse.Namespace) -> int:
    keep_ros_local()
    bare = bare_loop(args.rate, args.duration)
    gait = gait_node_loop(args.n_modules, args.rate, args.duration)
    period = 2.0  # the default gait period, for the error in radians
    print(f"bench gait: N = {args.n_modules}, {args.rate:g} Hz, {args.duration:g} s per loop")
    print(f"{'':12}{'ticks/s':>9}{'p50 ms':>9}{'p99 ms':>9}{'max ms':>9}"
          f"{'p99 rad':>9}{'CPU/tick us':>13}{'in tick us':>12}")
    for name, result in (("bare loop", bare), ("gait_node", gait)):
        p50, p99, worst = np.percentile(result["lateness"], [50, 99, 100]) * 1e3
        print(f"{name:12}{result['rate']:9.1f}{p50:9.3f}{p99:9.3f}{worst:9.3f}"
              f"{2 * math.pi * p99 / 1e3 / period:9.4f}{result['cpu'] * 1e6:13.1f}"
              f"{result.get('tick_cpu', 0.0) * 1e6:12.1f}")
    ratio = np.percentile(gait["lateness"], 99) / np.percentile(bare["lateness"], 99)
    print(against_target("p99 phase error ratio gait_node / bare loop", ratio,
                         TARGET_P99_RATIO, at_most=True))
    print(against_target("CPU per tick", gait["cpu"] * 1e6, TARGET_CPU_US, at_most=True,
                         unit="us", spec=".1f"))
    return 0


def lateness(times: np.ndarray, t0: float, dt: float) -> np.ndarray:
    """How late each tick ran after the last scheduled tick time t0 + k dt."""
    return np.mod(times - t0, dt)


def bare_loop(rate: float, duration: float) -> dict:
    """A plain sleep loop ticking on the same schedule, doing nothing."""
    dt, t0 = 1.0 / rate, time.monotonic()
    timing, times = timed(sleep_ticks, t0, dt, duration)
    return {"lateness": lateness(times, t0, dt), "rate": len(times) / duration,
            "cpu": timing.cpu / len(times)}


def sleep_ticks(t0: float, dt: float, duration: float) -> np.ndarray:
    """Sleep from tick to tick of the grid t0 + k dt for ``duration`` s; the wake-up times."""
    times = []
    next_tick = t0
    while next_tick - t0 < duration:
        next_tick += dt
        now = time.monotonic()
        if next_tick > now:
            time.sleep(next_tick - now)
        else:  # skip missed ticks, as rcl timers do
            next_tick = now - lateness(np.array([now]), t0, dt)[0]
        times.append(time.monotonic())
    return np.array(times)


def gait_node_loop(n_modules: int, rate: float, duration: float) -> dict:
    """gait_node spun by an executor, its ticks timed from inside."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future

    from mt_gait.gait_node import GaitNode

    class TimedGaitNode(GaitNode):
        def __init__(self):
            self.tick_times, self.tick_cpu = [], 0.0
            super().__init__()

        def _tick(self, now_ns):
            self.tick_times.append(time.time())  # the ticker runs on the (system) ROS clock
            cpu = time.thread_time()
            super()._tick(now_ns)
            self.tick_cpu += time.thread_time() - cpu

    rclpy.init(args=["--ros-args", "-p", f"n_modules:={n_modules}", "-p", f"rate_hz:={rate}"])
    try:
        node = TimedGaitNode()
        executor = SingleThreadedExecutor()  # as gait_node's main() spins it
        executor.add_node(node)
        timing, _ = timed(executor.spin_until_future_complete, Future(), timeout_sec=duration)
        node.destroy_node()
    finally:
        rclpy.shutdown()
    times = np.array(node.tick_times)
    # the ticker's grid: multiples of the period on the ROS (system) clock
    return {"lateness": lateness(times, 0.0, 1.0 / rate), "rate": len(times) / duration,
            "cpu": timing.cpu / max(len(times), 1), "tick_cpu": node.tick_cpu / max(len(times), 1)}
