"""``matter-transport bench experiment``: in-process trial rate beside raw stepping, 1 and 2
jobs, same run.

On a fixed small sweep (:data:`BENCH_TRIALS` trials of N = 3 on R_g = 0.17, seeds 0..7,
the stack's default gait, :data:`PERIODS` gait periods after the start ramp, no early
arrival) it measures, with medians over ``--runs``:

* **trial against raw**: one in-process trial as a sweep runs it (simulation with the
  lock-step order of the nodes, its bag, the analysis of the bag, the row), and the world
  stepped through the same command sequence with nothing else: no bag, no session, no
  monitor, no analysis. Both build their world from scratch; the raw loop's final head
  position is checked against the trial's odometry (the same trajectory). The simulation
  alone (without the analysis) is shown too. Target: raw / trial >= 0.9.
* **jobs**: the sweep's trials on the local executor with 1 and with 2 worker processes;
  trials per minute with the machine's cores, and the speed-up of 2 jobs over 1.
  Target: >= 1.7.

Figures are printed beside their targets; nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

BENCH_TRIALS = 8
PERIODS = 4
V_OPEN = 0.1    # m per cycle: any reference will do, the figures are timings
TARGET_RAW_RATIO, TARGET_SPEEDUP = 0.9, 1.7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=int, default=3,
                        help="repetitions of each measurement (median; default 3, 1..20)")


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.runs <= 20:
        print(f"bench experiment: --runs {args.runs} is not allowed; expected an integer "
              "from 1 to 20", file=sys.stderr)
        return 2
    trials = bench_trials()
    with tempfile.TemporaryDirectory(prefix="bench_experiment_") as tmp:
        single = [trial_against_raw(trials[0], os.path.join(tmp, f"single{k}"))
                  for k in range(args.runs)]
        job, simulation, raw = (statistics.median(s[k] for s in single) for k in range(3))
        same = all(s[3] for s in single)
        print(f"one trial (N = 3, R_g = 0.17, {PERIODS} periods): job {job:.3f} s "
              f"(simulation and bag {simulation:.3f} s, analysis and row "
              f"{job - simulation:.3f} s) | raw stepping {raw:.3f} s | same trajectory: "
              f"{'yes' if same else 'NO'}", flush=True)
        print(f"raw / trial: {raw / job:.2f} (simulation alone {raw / simulation:.2f}; target "
              f">= {TARGET_RAW_RATIO}): {_verdict(raw / job >= TARGET_RAW_RATIO)}", flush=True)
        walls = {}
        for jobs in sorted({1, 2, os.cpu_count() or 1}):
            walls[jobs] = statistics.median(
                sweep_wall(trials, jobs, os.path.join(tmp, f"jobs{jobs}-{k}"))
                for k in range(args.runs))
            print(f"{jobs} job(s): {len(trials)} trials in {walls[jobs]:.2f} s = "
                  f"{60 * len(trials) / walls[jobs]:.1f} trials per minute", flush=True)
        speedup = walls[1] / walls[2]
        print(f"speed-up of 2 jobs over 1: {speedup:.2f} (target >= {TARGET_SPEEDUP}): "
              f"{_verdict(speedup >= TARGET_SPEEDUP)}", flush=True)
    return 0


def bench_trials():
    from mt_sim_bridge.experiment.trial import TrialSpec
    # 4 m is out of reach in PERIODS periods: every trial steps to the period cap
    return [TrialSpec("default", (), 3, 0.17, seed, "uniform", (4.0,), PERIODS)
            for seed in range(BENCH_TRIALS)]


def trial_against_raw(trial, out: str) -> tuple[float, float, float, bool]:
    """Wall seconds of the whole job, of its simulation alone, and of raw stepping of the
    same trial; and whether the raw loop ended where the trial's odometry did."""
    from mt_robot.analysis.run import load_run
    from mt_sim_bridge.experiment.measure import run_job
    from mt_sim_bridge.experiment.trial import build_stack, simulate
    stack = build_stack(trial)
    start = time.perf_counter()
    row = run_job(trial, out, V_OPEN)
    job = time.perf_counter() - start
    start = time.perf_counter()
    result = simulate(trial, stack, os.path.join(out, "simulation_only"))
    simulation = time.perf_counter() - start
    start = time.perf_counter()
    x = raw_stepping(stack, result.end_ns)
    raw = time.perf_counter() - start
    odom = load_run(os.path.join(out, row["bag"])).odom
    return job, simulation, raw, x == float(odom.x[-1])


def raw_stepping(stack, end_ns: int) -> float:
    """Step a fresh world through the trial's commands up to sim time ``end_ns``: every
    joint at 0 until the first tick of the gait's grid after 0, then the gait sampled at
    each control step where a tick falls due, as lock-step orders it. Returns the head's
    final x."""
    import numpy as np
    from mt_gait.gait import GaitRunner
    from mt_sim_bridge.commands import LockstepSchedule
    from mt_sim_bridge.world import World
    robot, config = stack.robot, stack.config
    schedule, runner = LockstepSchedule(stack.rate_hz), GaitRunner(robot, stack.gait)
    per_control, time_step = config.steps_per_control, config.world.time_step
    with World(robot, config.load_terrain(), config.world) as world:
        zeros = np.zeros(len(robot.joint_names))
        world.command(zeros, zeros)
        steps, previous = 0, None
        while (now := round(steps * time_step * 1e9)) < end_ns:
            if previous is not None and schedule.due(previous, now):
                if not runner.running:
                    runner.start(now * 1e-9)
                sample = runner.sample(now * 1e-9)
                world.command(sample.positions, sample.velocities)
            world.step(per_control)
            steps, previous = steps + per_control, now
        return world.base_xy()[0]


def sweep_wall(trials, jobs: int, out: str) -> float:
    """Wall seconds for ``trials`` on the local executor with ``jobs`` workers."""
    from mt_sim_bridge.experiment.executors import LocalExecutor
    start = time.perf_counter()
    executor = LocalExecutor(jobs)
    try:
        for trial, _, error in executor.run((t, out, V_OPEN) for t in trials):
            if error is not None:
                raise RuntimeError(f"trial {trial.trial_id} failed: {error}")
    finally:
        executor.close()
    return time.perf_counter() - start


def _verdict(met: bool) -> str:
    return "met" if met else "NOT met"
