"""``matter-transport bench experiment``: in-process trial rate beside raw stepping, 1 and 2
jobs, same run.

On a fixed small sweep (:data:`BENCH_TRIALS` trials of N = 3 on R_g = 0.17, seeds 0..7,
the stack's default gait, :data:`PERIODS` gait periods after the start ramp, no early
arrival) it measures, over ``--runs`` runs (each ratio the median of the runs' own ratios,
:func:`~mt_robot.common.benchmark.median_ratio`: the VM's speed changes between runs, by
1.8-fold within one bench here):

* **trial against raw**, for N = 3 and 8: one in-process trial as a sweep runs it
  (simulation in the lock-step order of the nodes, its bag, the analysis, the row), and
  the world stepped through the same command sequence with nothing else: no bag, no
  session, no monitor, no analysis. Both build their world from scratch; the raw loop's
  final head position is checked against the trial's odometry (the same trajectory). The
  simulation alone (without the analysis) is shown too. Wall and CPU seconds of this
  process. Target: raw / trial >= 0.9.
* **jobs**: the sweep's trials on the local executor with 1 and with 2 worker processes,
  one after the other in each run, each first in turn; trials per minute with the machine's
  cores, and the speed-up of 2 jobs over 1.
  Target: >= 1.7. The workers fork from a fork server, started before the first sweep,
  that every sweep finds running (:func:`~mt_sim_bridge.experiment.executors.worker_context`),
  so what a sweep costs beyond its trials is mostly the workers' forks and their first
  trial's warm-up. Beside it, what this machine gives two processes at that moment: the
  same number of tasks of a fixed pure-Python loop (:func:`busy_loop`) on the local
  executor with 1 and 2 workers, timed once the workers are up, and the trials' share of
  that ceiling.
  Two vCPUs of a shared VM are not two cores (a busy loop sped up 1.5 on one VM here,
  2.0 on another), so the ceiling says whether a missed target is the sweep's or the
  machine's.

Figures are printed beside their targets; nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import tempfile
from dataclasses import replace

from mt_robot.common.benchmark import (add_runs, against_target, median, median_ratio,
                                       median_timing, timed)

BENCH_TRIALS = 8
SIZES = (3, 8)   # the single trial against raw stepping: fig4's lightest and heaviest robot
PERIODS = 4
V_OPEN = 0.1    # m per cycle: any reference will do, the figures are timings
#: Iterations of one ceiling task: 0.15 to 0.4 s on the VMs here, a bench trial's order
#: (at 5 million, 0.07 s, 1 worker's 8 tasks took too little time to time steadily).
BUSY_LOOP_ITERATIONS = 10_000_000
TARGET_RAW_RATIO, TARGET_SPEEDUP = 0.9, 1.7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_runs(parser, 3, "repetitions of each measurement")


def run(args: argparse.Namespace) -> int:
    trials = bench_trials()
    with tempfile.TemporaryDirectory(prefix="bench_experiment_") as tmp:
        for n in SIZES:
            trial = replace(trials[0], n_modules=n)
            single = [trial_against_raw(trial, os.path.join(tmp, f"N{n}-{k}"))
                      for k in range(args.runs)]
            print_single(n, single)
        walls = {jobs: [] for jobs in sorted({1, 2, os.cpu_count() or 1})}
        start_fork_server()
        for k in range(args.runs):
            # each first in turn: the second finds the machine as the first left it
            for jobs in sorted(walls, reverse=k % 2 == 1):
                folder = os.path.join(tmp, f"jobs{jobs}-{k}")
                walls[jobs].append(sweep_wall(trials, jobs, folder))
        for jobs, runs in walls.items():
            wall = median(runs)
            print(f"{jobs} job(s): {len(trials)} trials in {wall:.2f} s = "
                  f"{60 * len(trials) / wall:.1f} trials per minute", flush=True)
        speedup = median_ratio(walls[1], walls[2])
        print(against_target("speed-up of 2 jobs over 1", speedup, TARGET_SPEEDUP), flush=True)
    ceiling = median(parallel_wall(1) / parallel_wall(2) for _ in range(args.runs))
    print(f"this machine's ceiling, a busy loop on 2 workers over 1: {ceiling:.2f} (the "
          f"trials reach {100 * speedup / ceiling:.0f} % of it)", flush=True)
    return 0


def print_single(n: int, runs) -> None:
    """The medians of the trial and of raw stepping, and the median of the runs' raw / trial
    beside its target."""
    job, simulation, raw = (median_timing(r[k] for r in runs) for k in range(3))
    same = all(r[3] for r in runs)
    print(f"N = {n}, R_g = 0.17, {PERIODS} periods: trial {job.wall:.3f} s ({job.cpu:.3f} CPU "
          f"s; simulation and bag alone {simulation.wall:.3f} s) | raw stepping {raw.wall:.3f} "
          f"s ({raw.cpu:.3f} CPU s) | same trajectory: {'yes' if same else 'NO'}", flush=True)
    wall = median_ratio((r[2].wall for r in runs), (r[0].wall for r in runs))
    cpu = median_ratio((r[2].cpu for r in runs), (r[0].cpu for r in runs))
    print(against_target(f"N = {n} raw / trial", wall, TARGET_RAW_RATIO,
                         note=f"per CPU s {cpu:.2f}"), flush=True)


def bench_trials():
    from mt_sim_bridge.experiment.trial import TrialSpec
    # 4 m is out of reach in PERIODS periods: every trial steps to the period cap
    return [TrialSpec("default", (), 3, 0.17, seed, "uniform", (4.0,), PERIODS)
            for seed in range(BENCH_TRIALS)]


def trial_against_raw(trial, out: str):
    """The :class:`~mt_robot.common.benchmark.Timing` of the whole job, of its simulation
    alone (with its bag) and of raw stepping of ``trial``, in the order job, simulation,
    raw; and whether the raw loop ended where the trial's odometry did."""
    from mt_sim_bridge.experiment.measure import run_job
    from mt_sim_bridge.experiment.trial import build_stack, simulate
    stack = build_stack(trial)
    end_ns = stack.max_sim_time_ns   # the bench's trials all run to the period cap
    raw, x = timed(raw_stepping, stack, end_ns)
    simulation, result = timed(simulate, trial, stack, os.path.join(out, "simulation_only"))
    job, _ = timed(run_job, trial, out, V_OPEN)
    return job, simulation, raw, result.end_ns == end_ns and x == float(result.run.odom.x[-1])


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

    def sweep() -> None:
        executor = LocalExecutor(jobs)
        try:
            for trial, _, error in executor.run((t, out, V_OPEN) for t in trials):
                if error is not None:
                    raise RuntimeError(f"trial {trial.trial_id} failed: {error}")
        finally:
            executor.close()
    return timed(sweep)[0].wall


def start_fork_server() -> None:
    """Start the workers' fork server now (the first worker of this process starts it), so
    that no timed sweep pays for it."""
    from mt_sim_bridge.experiment.executors import LocalExecutor
    executor = LocalExecutor(1, task=busy_loop)
    try:
        list(executor.run([(0,)]))
    finally:
        executor.close()


def parallel_wall(jobs: int) -> float:
    """Wall seconds for :data:`BENCH_TRIALS` :func:`busy_loop` tasks on the local executor
    with ``jobs`` workers, the sweep's own, timed once every worker has answered (it hands
    each worker one of the warm-up tasks, and a worker starts in about a second)."""
    from mt_sim_bridge.experiment.executors import LocalExecutor
    executor = LocalExecutor(jobs, task=busy_loop)
    try:
        list(executor.run([(0,)] * jobs))
        return timed(list, executor.run([(BUSY_LOOP_ITERATIONS,)] * BENCH_TRIALS))[0].wall
    finally:
        executor.close()


def busy_loop(iterations: int) -> int:
    """Pure-Python work that shares nothing: ``iterations`` additions."""
    total = 0
    for i in range(iterations):
        total += i
    return total
