"""``matter-transport bench sim``: bridge stepping rate beside raw pybullet, same run.

For each N (default 3, 6, 8) on the rugosity given (default R_g = 0.32) at the default
time step (1/240 s), with the default gait (``GaitParams()`` at 100 Hz):

* **raw**: the world stepped in this process with no ROS at all
  (:class:`~mt_sim_bridge.sim.gait_driver.GaitDriver`), timed in 1 s chunks of sim time;
* **bridge**: ``sim_bridge_node`` (pacing ``fast``) and ``gait_node`` as separate processes,
  as in a trial, ``--runs`` times (default :data:`BRIDGE_RUNS`); each trial's rate is the
  bridge's own real-time factor (its trial summary: sim time over wall time from the first
  command). The bridge is started first and holds its clock until gait_node commands it,
  so start-up is not counted;
* **lockstep** (for information): one such trial with pacing ``lockstep``, the default of
  the bring-up, whose rate is bounded by the gait node's round trip per command.

It prints medians (of the raw chunks, of the bridge trials): physics steps per second,
real-time factor (sim seconds per wall second) and the bridge / raw ratio, each also per
CPU second of the simulating process (this process for raw, the bridge process for the
bridge), which does not move with the load of other processes on a shared machine.
Targets: bridge >= 0.75 x raw for every N, real-time factor >= 10 for N = 8. No figure is
asserted.
"""
from __future__ import annotations

import argparse
import itertools
import re
import subprocess
import tempfile
import threading

from mt_robot.common import checks
from mt_robot.common.argtypes import from_rule, integer
from mt_robot.common.benchmark import (BenchError, add_runs, against_target, keep_ros_local,
                                       median, timed, wait_for)

RAW_CHUNK = 1.0       # s of sim time per raw rate sample
STEPS_PER_SECOND = 240.0  # physics steps per sim second at the default time step
BRIDGE_RUNS = 3       # fast-pacing bridge trials per N (median), by default
STARTUP_TIMEOUT = 30  # s for the gait node to appear
TARGET_RATIO, TARGET_RTF_N8 = 0.75, 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modules", type=integer(1, 16), nargs="+", default=[3, 6, 8],
                        metavar="N", help="robot sizes (default 3 6 8)")
    parser.add_argument("--rugosity", type=from_rule(checks.number(0, 2)), default=0.32,
                        help="R_g, 0 to 2 (default 0.32)")
    # whole seconds: the raw rate is timed in 1 s chunks, the first one left out
    parser.add_argument("--sim-time", type=integer(2, 120), default=6, metavar="S",
                        help="whole sim seconds per measurement (default 6)")
    add_runs(parser, BRIDGE_RUNS, "bridge trials per N")
    parser.add_argument("--no-lockstep", action="store_true",
                        help="skip the lock-step figures")


def run(args: argparse.Namespace) -> int:
    keep_ros_local()
    import rclpy
    rclpy.init()
    rows, failed = [], False
    try:
        for n in args.modules:
            raw = raw_rate(n, args.rugosity, args.sim_time)
            try:
                runs = [bridge_rate(n, args.rugosity, args.sim_time, "fast")
                        for _ in range(args.runs)]
                bridge = (median(r[0] for r in runs), median(r[1] for r in runs))
                lockstep = None if args.no_lockstep else \
                    bridge_rate(n, args.rugosity, min(args.sim_time, 4.0), "lockstep")[0]
            except BenchError as err:
                print(f"N = {n}: raw {raw[0]:5.0f} steps/s = "
                      f"{raw[0] / STEPS_PER_SECOND:5.2f}x real time | "
                      f"bridge not measured: {err}", flush=True)
                failed = True
                continue
            rows.append((n, raw, bridge, lockstep))
            print_row(*rows[-1])
    finally:
        rclpy.shutdown()
    if rows:
        print_verdict(rows)
    return 1 if failed else 0


def raw_rate(n: int, rugosity: float, sim_time: float) -> tuple[float, float]:
    """Median physics steps per wall second and per CPU second of the world stepped
    without ROS."""
    from mt_gait.gait import Gait, GaitParams
    from mt_robot.contract.description import load_robot
    from mt_sim_bridge.sim.gait_driver import GaitDriver
    from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
    from mt_sim_bridge.sim.world import World
    robot = load_robot(n)
    wall_rates, cpu_rates = [], []
    with World(robot, Terrain.generate(TerrainSpec(rugosity=rugosity))) as world:
        driver = GaitDriver(world, Gait(robot, GaitParams()))
        for _ in range(round(sim_time / RAW_CHUNK)):
            steps = world.step_count
            timing, _ = timed(driver.run, RAW_CHUNK)
            steps = world.step_count - steps
            wall_rates.append(steps / timing.wall)
            cpu_rates.append(steps / timing.cpu)
    return _median_after_first(wall_rates), _median_after_first(cpu_rates)


def _median_after_first(values: list[float]) -> float:
    """The median without the first chunk (the world settling), when others remain."""
    return median(values[1:] if len(values) > 2 else values)


_RUN = itertools.count()


def bridge_rate(n: int, rugosity: float, sim_time: float,
                pacing: str) -> tuple[float, float]:
    """Physics steps per wall second and per CPU second of the bridge process in one trial
    driven by gait_node, from the bridge's trial summary (sim time over the wall time and
    over the CPU time from the first command) x 240."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from mt_robot.ros.qos import LATCHED
    from mt_robot.tools.bringup import node_command, stop_process
    node = rclpy.create_node(f"bench_sim_observer_{next(_RUN)}")
    settings: list = []
    node.create_subscription(String, "sim_settings", settings.append, LATCHED)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    common = ["--ros-args", "-p", "use_sim_time:=true", "-p", f"n_modules:={n}"]
    log = tempfile.TemporaryFile()
    # The bridge first: it holds its clock until the first command (wait_for_commander).
    bridge = subprocess.Popen(
        node_command("sim_bridge_node") + common +
        ["-p", f"pacing:={pacing}", "-p", f"rugosity:={rugosity}",
         "-p", f"max_sim_time:={sim_time}"],
        stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    gait = None
    try:
        wait_for(lambda: settings or bridge.poll() is not None, STARTUP_TIMEOUT,
                 "sim_bridge_node to start")
        gait = subprocess.Popen(node_command("gait_node") + common, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)
        wait_for(lambda: bridge.poll() is not None, STARTUP_TIMEOUT + 20 * sim_time,
                 "the end of the trial")
    finally:
        for process in (bridge, gait):
            if process is not None and process.poll() is None:
                stop_process(process)
        executor.shutdown(timeout_sec=1.0)
        # joined before the process exits: a spin thread still alive at exit aborts it
        # ("terminate called without an active exception", as bench can did)
        spinner.join(timeout=5.0)
        node.destroy_node()
    log.seek(0)
    output = log.read().decode(errors="replace")
    found = re.search(r"real-time factor ([\d.]+) \(([\d.]+) sim s per CPU s\)", output)
    if bridge.returncode != 0 or not found:
        tail = " | ".join(output.strip().splitlines()[-2:])
        raise BenchError(f"sim_bridge_node ended with code {bridge.returncode}: {tail}")
    return float(found.group(1)) * STEPS_PER_SECOND, float(found.group(2)) * STEPS_PER_SECOND


def print_row(n, raw, bridge, lockstep) -> None:
    """One line per N: wall-clock figures, then per CPU second of the simulating process."""
    lock = "" if lockstep is None else f" | lockstep {lockstep / STEPS_PER_SECOND:5.2f}x"
    print(f"N = {n}: raw {raw[0]:5.0f} steps/s = {raw[0] / STEPS_PER_SECOND:5.2f}x real "
          f"time ({raw[1] / STEPS_PER_SECOND:5.2f}x per CPU s) | bridge {bridge[0]:5.0f} "
          f"steps/s = {bridge[0] / STEPS_PER_SECOND:5.2f}x ({bridge[1] / STEPS_PER_SECOND:5.2f}x "
          f"per CPU s) | bridge/raw {bridge[0] / raw[0]:4.2f} (per CPU s "
          f"{bridge[1] / raw[1]:4.2f}){lock}", flush=True)


def print_verdict(rows) -> None:
    """The medians of bridge / raw over the sizes, then each size's ratio and N = 8's
    real-time factor beside their targets."""
    ratios = [(n, bridge[0] / raw[0], bridge[1] / raw[1]) for n, raw, bridge, _ in rows]
    print(f"bridge/raw: median {median(r for _, r, _ in ratios):.2f} (per CPU s "
          f"{median(c for *_, c in ratios):.2f}) over N = {', '.join(str(n) for n, *_ in rows)}")
    for n, ratio, cpu_ratio in ratios:
        print(against_target(f"N = {n} bridge/raw", ratio, TARGET_RATIO,
                             note=f"per CPU s {cpu_ratio:.2f}"))
    for n, _, bridge, _ in rows:
        if n == 8:
            print(against_target("N = 8 real-time factor", bridge[0] / STEPS_PER_SECOND,
                                 TARGET_RTF_N8))
