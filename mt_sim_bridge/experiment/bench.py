"""``matter-transport bench experiment``: in-process trial rate beside raw stepping, 1 and 2
jobs, same run.

On a fixed small sweep (:data:`BENCH_TRIALS` trials of N = 3 on R_g = 0.17, seeds 0..7,
the stack's default gait, :data:`PERIODS` gait periods after the start ramp, no early
arrival) it measures, with medians over ``--runs``:

* **trial against raw**, for N = 3 and 8: one in-process trial as a sweep runs it
  (simulation in the lock-step order of the nodes, its bag, the analysis, the row), and
  the world stepped through the same command sequence with nothing else: no bag, no
  session, no monitor, no analysis. Both build their world from scratch; the raw loop's
  final head position is checked against the trial's odometry (the same trajectory). The
  simulation alone (without the analysis) is shown too. Wall and CPU seconds of this
  process. Target: raw / trial >= 0.9.
* **jobs**: the sweep's trials on the local executor with 1 and with 2 worker processes;
  trials per minute with the machine's cores, and the speed-up of 2 jobs over 1.
  Target: >= 1.7.

Figures are printed beside their targets; nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from dataclasses import replace

from mt_robot.common.argtypes import integer

BENCH_TRIALS = 8
SIZES = (3, 8)   # the single trial against raw stepping: fig4's lightest and heaviest robot
PERIODS = 4
V_OPEN = 0.1    # m per cycle: any reference will do, the figures are timings
TARGET_RAW_RATIO, TARGET_SPEEDUP = 0.9, 1.7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--runs", type=integer(1, 20), default=3, metavar="K",
                        help="repetitions of each measurement (median; default 3, 1..20)")


def run(args: argparse.Namespace) -> int:
    trials = bench_trials()
    with tempfile.TemporaryDirectory(prefix="bench_experiment_") as tmp:
        for n in SIZES:
            trial = replace(trials[0], n_modules=n)
            single = [trial_against_raw(trial, os.path.join(tmp, f"N{n}-{k}"))
                      for k in range(args.runs)]
            print_single(n, single)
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


def print_single(n: int, runs) -> None:
    """The medians of one trial against raw stepping, and the ratio beside its target."""
    (job, job_cpu), (simulation, _), (raw, raw_cpu) = (
        (statistics.median(r[k][0] for r in runs), statistics.median(r[k][1] for r in runs))
        for k in range(3))
    same = all(r[3] for r in runs)
    print(f"N = {n}, R_g = 0.17, {PERIODS} periods: trial {job:.3f} s ({job_cpu:.3f} CPU s; "
          f"simulation and bag alone {simulation:.3f} s) | raw stepping {raw:.3f} s "
          f"({raw_cpu:.3f} CPU s) | same trajectory: {'yes' if same else 'NO'} | raw / trial "
          f"{raw / job:.2f} (per CPU s {raw_cpu / job_cpu:.2f}; target >= "
          f"{TARGET_RAW_RATIO}): {_verdict(raw / job >= TARGET_RAW_RATIO)}", flush=True)


def bench_trials():
    from mt_sim_bridge.experiment.trial import TrialSpec
    # 4 m is out of reach in PERIODS periods: every trial steps to the period cap
    return [TrialSpec("default", (), 3, 0.17, seed, "uniform", (4.0,), PERIODS)
            for seed in range(BENCH_TRIALS)]


def trial_against_raw(trial, out: str):
    """``(wall, CPU)`` seconds of raw stepping of ``trial``, of its simulation alone (with
    its bag) and of the whole job, in the order raw, simulation, job; and whether the raw
    loop ended where the trial's odometry did."""
    from mt_sim_bridge.experiment.measure import run_job
    from mt_sim_bridge.experiment.trial import build_stack, simulate
    stack = build_stack(trial)
    end_ns = stack.max_sim_time_ns   # the bench's trials all run to the period cap
    raw, x = _timed(raw_stepping, stack, end_ns)
    simulation, result = _timed(simulate, trial, stack, os.path.join(out, "simulation_only"))
    job, _ = _timed(run_job, trial, out, V_OPEN)
    return job, simulation, raw, result.end_ns == end_ns and x == float(result.run.odom.x[-1])


def _timed(function, *args):
    """``((wall s, CPU s), result)`` of ``function(*args)`` in this process."""
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args)
    return (time.perf_counter() - wall, time.process_time() - cpu), result


def raw_stepping(stack, end_ns: int) -> float:
    """Step a fresh world through the trial's commands up to sim time ``end_ns``: every
    joint at 0 until the first tick of the gait's grid after 0, then the gait sampled at
    each control step where a tick falls due, as lock-step orders it. Returns the head's
    final x."""
    import numpy as np
    from mt_gait.gait import GaitRunner
    from mt_sim_bridge.sim.commands import LockstepSchedule
    from mt_sim_bridge.sim.world import World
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
