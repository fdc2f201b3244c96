"""``matter-transport model``: simulate the transport model, plan a robot, draw Figure 3.

Sub-commands::

    model simulate --n N --t T --b B [--trials M] [--seed S] [--json]
    model plan --distance D --tolerance E --p0 P --b B [--trials M] [--seed S] [--max-legs K]
    model fig3 --out DIR [--trials M] [--seed S] [--b B]

Each takes the model options: the thrust profile from ``--calibration FILE`` (the
simulator's calibration YAML, which also sets gamma and v_open), ``--thrust-csv FILE``, or
the default raised parabola with ``--ripple A``; ``--gamma``, ``--v-open`` and ``--tau``
override the constants. Invalid values are rejected with exit code 2 and one line naming
the option, the value and what is allowed; so are sizes past the limits of
:mod:`mt_robot.model.limits` (docs/model.md, "Limits"), and dimensional values outside its
scale. Runs of more than
``PROGRESS_MIN_CONTACTS`` contacts show a progress bar on stderr.
"""
from __future__ import annotations

import argparse
import json
import sys

from mt_robot.common import checks
from mt_robot.common.argtypes import folder, from_rule
from mt_robot.model import limits
from mt_robot.model.calibration import ProfileFileError, load_calibration, load_thrust_csv
from mt_robot.model.profiles import RaisedParabola
from mt_robot.model.transport import TransportModel


#: Runs simulating more contacts (N x T x trials) than this show a progress bar (~10 s).
PROGRESS_MIN_CONTACTS = 10**9

positive_int = from_rule(checks.POSITIVE_INT, int)
seed_int = from_rule(checks.SEED, int)
noise = from_rule(checks.NOISE)
probability = from_rule(checks.PROBABILITY)
ripple = from_rule(checks.UNIT_INTERVAL)
drag = from_rule(limits.DRAG)
duration = from_rule(limits.DURATION)
speed = from_rule(limits.SPEED)
length = from_rule(limits.LENGTH)


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """The options that define the model: thrust profile, gamma, v_open, tau."""
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--calibration", metavar="FILE",
                        help="simulator calibration YAML (thrust profile, gamma, v_open)")
    source.add_argument("--thrust-csv", metavar="FILE",
                        help="thrust profile CSV with columns t/tau (or phase) and f (N)")
    source.add_argument("--ripple", type=ripple, default=None,
                        help="ripple a of the default raised-parabola thrust, in [0, 1] "
                             "(default 0.5; 0 = constant thrust)")
    parser.add_argument("--gamma", type=drag, default=None,
                        help="drag coefficient, N s/m (default 1, or the calibration's)")
    parser.add_argument("--v-open", type=speed, default=None,
                        help="nominal speed, m/s (default C_s = mean f / gamma, "
                             "or the calibration's)")
    parser.add_argument("--tau", type=duration, default=1.0,
                        help="bac duration, s (default 1; on the stack's robot half the gait "
                             "period)")


def add_run_options(parser: argparse.ArgumentParser, trials: int) -> None:
    parser.add_argument("--trials", type=positive_int, default=trials,
                        help=f"Monte Carlo trials (default {trials})")
    parser.add_argument("--seed", type=seed_int, default=0, help="random seed (default 0)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the simulate, plan and fig3 sub-commands to ``parser``."""
    sub = parser.add_subparsers(dest="model_command", required=True, metavar="COMMAND")
    simulate = sub.add_parser("simulate", help="statistics of v-hat^[N]_T and D-hat")
    simulate.add_argument("--n", type=positive_int, required=True, help="leg pairs N")
    simulate.add_argument("--t", type=positive_int, required=True, help="bacs T")
    simulate.add_argument("--b", type=noise, required=True, help="terrain noise b in [0, 1)")
    simulate.add_argument("--json", action="store_true", help="print JSON")
    add_run_options(simulate, 100_000)
    plan = sub.add_parser("plan", help="minimal leg pairs for a transport, and the bound")
    plan.add_argument("--distance", type=length, required=True, help="D, m")
    plan.add_argument("--tolerance", type=length, required=True, help="epsilon, m")
    plan.add_argument("--p0", type=probability, required=True,
                      help="required probability of success, in (0, 1)")
    plan.add_argument("--b", type=noise, required=True, help="terrain noise b in [0, 1)")
    plan.add_argument("--max-legs", type=positive_int, default=256,
                      help="largest N searched (default 256)")
    plan.add_argument("--json", action="store_true", help="print JSON")
    add_run_options(plan, 20_000)
    fig3 = sub.add_parser("fig3", help="Figure 3E-H panels (PNG) and data (CSV)")
    fig3.add_argument("--out", type=folder, required=True, metavar="DIR",
                      help="output directory")
    fig3.add_argument("--b", type=noise, default=0.5, help="b of panels E-G (default 0.5)")
    add_run_options(fig3, 20_000)
    for command in (simulate, plan, fig3):
        add_model_options(command)


def build_model(args: argparse.Namespace) -> TransportModel:
    """The model the options describe (raises ProfileFileError for unusable files)."""
    gamma, v_open = 1.0, None
    if args.calibration:
        profile, gamma, v_open = load_calibration(args.calibration)
    elif args.thrust_csv:
        profile = load_thrust_csv(args.thrust_csv)
    else:
        profile = RaisedParabola(ripple=0.5 if args.ripple is None else args.ripple)
    gamma = args.gamma if args.gamma is not None else gamma
    v_open = args.v_open if args.v_open is not None else v_open
    return TransportModel(profile, gamma=gamma, tau=args.tau, v_open=v_open)


def run(args: argparse.Namespace) -> int:
    """Run the chosen sub-command; 2 when an input file cannot be used."""
    try:
        model = build_model(args)
    except ProfileFileError as error:
        option = "--calibration" if args.calibration else "--thrust-csv"
        print(f"matter-transport model: {option}: {error}", file=sys.stderr)
        return 2
    return COMMANDS[args.model_command](model, args)


def _refuse(command: str, error: limits.SizeError) -> int:
    print(f"matter-transport model {command}: {error}", file=sys.stderr)
    return 2


def progress_bar(total: int, contacts: int, what: str):
    """A tqdm bar over ``total`` trials on stderr for a run of ``contacts`` contacts, or
    None for a short run."""
    if contacts < PROGRESS_MIN_CONTACTS:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="trial", unit_scale=True, desc=what, file=sys.stderr,
                leave=False)


class SearchProgress:
    """plan's progress: one bar per run of the search (robots of up to N leg pairs)."""

    def __init__(self, periods: int, trials: int):
        self.periods, self.trials = periods, trials
        self.reach, self.bar = 0, None

    def __call__(self, reach: int, done: int) -> None:
        if reach != self.reach:
            self.close()
            self.reach = reach
            self.bar = progress_bar(self.trials, reach * self.periods * self.trials,
                                    f"plan, N <= {reach}")
        if self.bar is not None:
            self.bar.update(done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run_simulate(model: TransportModel, args: argparse.Namespace) -> int:
    from mt_robot.model.quantities import speed_summary
    from mt_robot.model.transport import simulate
    try:
        limits.check_sizes(("--n", "--t", "--trials"), args.n, args.t, args.trials)
    except limits.SizeError as error:
        return _refuse("simulate", error)
    bar = progress_bar(args.trials, args.n * args.t * args.trials, "simulate")
    try:
        speeds = simulate(model, args.b, args.n, args.t, args.trials, args.seed,
                          progress=bar.update if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    summary = speed_summary(speeds, model, args.b, args.n, args.t)
    if args.json:
        print(json.dumps({"n_legs": args.n, "n_periods": args.t, "b": args.b,
                          "trials": args.trials, "seed": args.seed, "model": model.as_dict(),
                          "speed": summary}, indent=2))
        return 0
    q, d = summary["quantiles_over_v_open"], summary["displacement"]
    print(f"model: {model.describe()}")
    print(f"simulate: N = {args.n} leg pairs, T = {args.t} bacs, b = {args.b:g}, "
          f"{args.trials} trials, seed {args.seed}")
    print(f"v-hat^[N]_T: mean {summary['mean']:.6g} +- {summary['standard_error']:.2g} m/s "
          f"(theory (1 - b^N) C_s = {summary['theory_mean']:.6g}), std {summary['std']:.4g}")
    print(f"v / v_open: 5% {q['5%']:.4g}, median {q['50%']:.4g}, 95% {q['95%']:.4g}; "
          f"P(v = 0) = {summary['p_zero']:.4g}")
    print(f"D-hat = T tau v-hat: mean {d['mean']:.6g} m, 90% interval "
          f"[{d['5%']:.4g}, {d['95%']:.4g}] m, nominal {d['nominal']:.6g} m")
    return 0


def run_plan(model: TransportModel, args: argparse.Namespace) -> int:
    from mt_robot.model.quantities import periods_for, plan
    periods = periods_for(model, args.distance)
    try:
        limits.check_legs("--max-legs", args.max_legs)
        limits.check_sizes(("N", f"T (the bacs of --distance {args.distance:g})",
                            "--trials"), 1, periods, args.trials, None)
    except limits.SizeError as error:
        return _refuse("plan", error)
    progress = SearchProgress(periods, args.trials)
    try:
        result = plan(model, args.distance, args.tolerance, args.p0, args.b, args.trials,
                      args.seed, args.max_legs, progress)
    finally:
        progress.close()
    if args.json:
        print(json.dumps({"model": model.as_dict(), "trials": args.trials, "seed": args.seed,
                          **result.as_dict()}, indent=2))
        return 0
    found = result.numerical
    print(f"model: {model.describe()}")
    print(f"plan: D = {args.distance:g} m within {args.tolerance:g} m with p0 = {args.p0:g} "
          f"on b = {args.b:g}; T = {result.periods} bacs (k D = {result.bacs:.4g})")
    if found.legs is None:
        print(f"minimal leg pairs (Monte Carlo, {args.trials} trials): more than "
              f"{found.searched} (p0-hat({found.searched}) = {found.p_hat:.4g})")
    else:
        span = "" if found.high is None else f", {found.low}..{found.high} within 2 SE"
        print(f"minimal leg pairs (Monte Carlo, {args.trials} trials): N = {found.legs} "
              f"(p0-hat = {found.p_hat:.4g} +- {found.standard_error:.2g}{span})")
    print(f"bound: N <= ceil(log(1 - p0^(1/(k D))) / log(b)) = ceil({result.bound:.4g}) = "
          f"{result.bound_legs} leg pairs; "
          f"{'guaranteed' if result.premise.holds else 'not guaranteed'}: "
          f"{result.premise.reason}")
    return 0


def run_fig3(model: TransportModel, args: argparse.Namespace) -> int:
    from mt_robot.model.figures import Fig3Settings, write_fig3
    settings = Fig3Settings(b=args.b, seed=args.seed, trials=args.trials)
    try:
        settings.check_runs("--trials")
    except limits.SizeError as error:
        return _refuse("fig3", error)
    try:
        paths = write_fig3(args.out, model, settings)
    except OSError as error:
        print(f"matter-transport model fig3: --out: {error.filename or args.out}: cannot be "
              f"written ({error.strerror or error})", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0


COMMANDS = {"simulate": run_simulate, "plan": run_plan, "fig3": run_fig3}
