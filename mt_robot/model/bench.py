"""``matter-transport bench model``: the vectorized Monte Carlo beside a plain Python loop.

Both simulate the same model (eq. 2 averaged over T bacs) in this process: the vectorized
:func:`mt_robot.model.transport.simulate` on all trials (1,000,000 of N = 16, T = 10 by
default) and :func:`loop_simulate`, one trial, bac and leg at a time in plain Python, on a
subset whose time is scaled to the full count. Each is timed ``--runs`` (alias
``--repeats``) times and the medians are compared. Targets: vectorized <= 2 s, and >= 50 x
the loop. Sizes past the model's limits (:mod:`mt_robot.model.limits`) are refused with
one line and exit code 2 before anything runs.
"""
from __future__ import annotations

import argparse
import random
import statistics
import sys

from mt_robot.common.benchmark import add_runs, against_target, median_timing, timed_runs
from mt_robot.model import limits
from mt_robot.model.cli import noise, positive_int
from mt_robot.model.quantities import theory_mean_speed
from mt_robot.model.transport import TransportModel, block_trials, check_inputs, simulate

TARGET_SECONDS = 2.0
TARGET_SPEEDUP = 50.0


def loop_simulate(model: TransportModel, b: float, n_legs: int, n_periods: int,
                  n_trials: int, seed: int = 0) -> list[float]:
    """v-hat^[N]_T per trial, computed contact by contact in plain Python (reference).

    Draws the same quantities as the vectorized model (a uniform u giving tau_u / tau by
    G's inverse, then c1 / tau uniform) from ``random.Random(seed)``.
    """
    check_inputs(b, n_legs, n_periods, n_trials, seed, kept_per_trial=1)
    draw, impulse = random.Random(seed).random, model.profile.impulse
    scale = 1.0 / (1.0 - b)
    speeds = []
    for _ in range(n_trials):
        total = 0.0
        for _ in range(n_periods):
            sum_duration = sum_impulse = 0.0
            for _ in range(n_legs):
                u = draw()
                duration = (u - b) * scale if u > b else 0.0
                sum_duration += duration
                sum_impulse += impulse(draw(), duration)
            if sum_duration > 0.0:
                total += sum_impulse / sum_duration / model.gamma
        speeds.append(total / n_periods)
    return speeds


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=positive_int, default=1_000_000,
                        help="trials of the vectorized run (default 1000000)")
    parser.add_argument("--loop-trials", type=positive_int, default=2_000,
                        help="trials of the Python loop, scaled up (default 2000)")
    parser.add_argument("--n", type=positive_int, default=16, help="leg pairs (default 16)")
    parser.add_argument("--t", type=positive_int, default=10, help="bacs (default 10)")
    parser.add_argument("--b", type=noise, default=0.5, help="terrain noise (default 0.5)")
    add_runs(parser, 3, "timed runs of each", aliases=("--repeats",))
    parser.add_argument("--workers", type=positive_int, default=1,
                        help="threads of the vectorized run (default 1, like the loop)")


def check_sizes(args: argparse.Namespace) -> None:
    """Raise SizeError, naming the options, if either run would pass a size limit."""
    for name, trials in (("--trials", args.trials), ("--loop-trials", args.loop_trials)):
        limits.check_sizes(("--n", "--t", name), args.n, args.t, trials)


def run(args: argparse.Namespace) -> int:
    try:
        check_sizes(args)
    except limits.SizeError as error:
        print(f"matter-transport bench model: {error}", file=sys.stderr)
        return 2
    model = TransportModel()
    block = block_trials(args.n, args.t)
    print(f"bench model: N = {args.n}, T = {args.t}, b = {args.b:g}; {args.trials} trials "
          f"vectorized ({args.workers} thread(s), blocks of {block} trials = "
          f"{block * args.n * args.t} contacts), {args.loop_trials} in the Python loop")
    simulate(model, args.b, args.n, args.t, min(args.trials, 10 * block), 0, args.workers)
    fast = timed_runs(args.runs, lambda seed: simulate(model, args.b, args.n, args.t,
                                                       args.trials, seed, args.workers))
    slow = timed_runs(args.runs, lambda seed: loop_simulate(model, args.b, args.n, args.t,
                                                            args.loop_trials, seed))
    scale = args.trials / args.loop_trials
    vectorized, loop = median_timing(t for t, _ in fast), median_timing(t for t, _ in slow)
    loop_wall, loop_cpu = loop.wall * scale, loop.cpu * scale
    print(f"vectorized:  median {vectorized.wall:.3f} s wall, {vectorized.cpu:.3f} s CPU  "
          f"(wall runs: {', '.join(f'{t.wall:.3f}' for t, _ in fast)} s)")
    print(f"python loop: median {loop_wall:.1f} s wall, {loop_cpu:.1f} s CPU, scaled to "
          f"{args.trials} trials  (wall runs: {', '.join(f'{t.wall:.3f}' for t, _ in slow)} s "
          f"for {args.loop_trials})")
    print(against_target("vectorized wall time", vectorized.wall, TARGET_SECONDS,
                         at_most=True, unit="s", spec=".3f"))
    print(against_target("speed-up in wall time", loop_wall / vectorized.wall,
                         TARGET_SPEEDUP, unit="x", spec=".0f",
                         note=f"{loop_cpu / vectorized.cpu:.0f} x in CPU time"))
    fast_mean = statistics.fmean(fast[0][1])
    loop_mean = statistics.fmean(slow[0][1])
    print(f"same model: mean v-hat {fast_mean:.5f} (vectorized) vs {loop_mean:.5f} (loop), "
          f"theory (1 - b^N) C_s = {theory_mean_speed(model, args.b, args.n):.5f} m/s")
    return 0
