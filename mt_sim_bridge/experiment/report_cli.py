"""``matter-transport experiment report DIR``: the figures and tables of a sweep.

Writes into ``--out`` (default ``DIR/report``) Fig. 4B, 4C, 4D, 4E and S5 as PNG with a CSV
beside each, the tables as CSV (``transport_times.csv``, ``b_hat.csv``,
``model_comparison.csv``, ``calibration.csv``) and ``summary.md``; calibrations of the
model are cached in ``DIR/calibration/``. docs/experiments.md says what each shows. Bad
input: one line naming the option or file, the value and what is allowed, exit code 2.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from mt_robot.common import checks
from mt_robot.common.argtypes import from_rule, integer
from mt_sim_bridge.experiment import report

#: Bags analysed per (gait, R_g, N) for Fig. 4B unless --bags-per-cell says otherwise.
DEFAULT_BAGS_PER_CELL = 3
#: --distance: a finite distance > 0, m.
DISTANCE = from_rule(checks.number(0, open_low=True, unit="m"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mt_sim_bridge.experiment.prediction import DEFAULT_TRIALS
    parser.add_argument("folder", metavar="DIR", type=Path,
                        help="results folder of `matter-transport experiment run`")
    parser.add_argument("--out", type=Path, default=None, metavar="OUT",
                        help="folder for the figures and tables (default DIR/report)")
    parser.add_argument("--distance", type=DISTANCE, default=None, metavar="D",
                        help="D of the T_[D] tables and Fig. 4E, m; one of the spec's "
                             f"distances (default {report.HEADLINE_DISTANCE:g}, the paper's, "
                             "where the sweep measured it, else its largest)")
    parser.add_argument("--no-model", action="store_true",
                        help="leave the model out (no calibration, no comparison)")
    parser.add_argument("--model-trials", type=integer(1), default=DEFAULT_TRIALS,
                        metavar="M",
                        help=f"Monte Carlo trials per (gait, R_g, N) (default {DEFAULT_TRIALS})")
    parser.add_argument("--seed", type=integer(0), default=0, metavar="S",
                        help="Monte Carlo seed (default 0)")
    parser.add_argument("--calibration-periods", type=integer(1, 20), default=2, metavar="K",
                        help="gait periods averaged per calibration measurement (default 2)")
    parser.add_argument("--bags-per-cell", type=integer(0), default=DEFAULT_BAGS_PER_CELL,
                        metavar="K",
                        help="bags analysed per (gait, R_g, N) for Fig. 4B, 0 for none "
                             f"(default {DEFAULT_BAGS_PER_CELL})")


def _fail(message: str) -> int:
    print(f"matter-transport experiment report: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    try:
        results = report.load_results(args.folder)
    except report.ResultsError as error:
        return _fail(str(error))
    if args.distance is None and results.distances:
        args.distance = report.HEADLINE_DISTANCE \
            if report.HEADLINE_DISTANCE in results.distances else max(results.distances)
    if args.distance not in results.distances:
        shown = ", ".join(f"{d:g}" for d in results.distances) or "none"
        return _fail(checks.not_allowed("--distance", args.distance,
                                        f"a distance the sweep measured T_[D] for: {shown} m"))
    out = args.out if args.out is not None else args.folder / "report"
    from mt_robot.contract.paramfile import ConfigError
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        return _fail(f"--out {out}: cannot be made ({error.strerror or error})")
    try:
        made = make_report(results, out, args)
    except ConfigError as error:   # the stack the sweep ran with, for the calibration
        return _fail(str(error))
    except OSError as error:
        return _fail(f"--out {out}: cannot be written ({error.strerror or error}: "
                     f"{error.filename})")
    for path in made.files:
        print(path)
    for note in made.notes:
        print(f"note: {note}", file=sys.stderr)
    return 0


@dataclass
class Made:
    """What a report wrote, and what it could not do."""

    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def make_report(results: report.Results, out: Path, args: argparse.Namespace) -> Made:
    """Compute everything and write the files; returns their paths."""
    from mt_sim_bridge.experiment import figures, prediction
    made = Made()
    distance = args.distance
    losses = report.losses(results, {gait: prediction.contact_resolution(
        results.spec, gait, min(results.sizes)) for gait in results.gaits})
    predictions, calibrations = {name: {} for name in prediction.MODELS}, []
    if not args.no_model:
        predictions, calibrations, notes = prediction.predict_sweep(
            results, losses, args.calibration_periods, args.model_trials,
            args.seed, progress=_progress)
        made.notes += notes
    points, bag_notes = _cycle_points(results, args.bags_per_cell)
    made.notes += bag_notes
    made.files += figures.fig4b(points, results, out)
    drawn = predictions[prediction.CALIBRATED]   # the figures draw the calibrated model
    made.files += figures.fig4c(results, drawn, out)
    made.files += figures.fig4d(results, out)
    made.files += figures.fig4e(results, distance, drawn, out)
    made.files += figures.figS5(results, losses, out)
    made.files += figures.speed(results, out)
    feedback = report.feedback_cells(results)
    if feedback:
        made.files.append(report.write_rows(out / "feedback_amplitude.csv",
                                            report.FEEDBACK_COLUMNS,
                                            report.feedback_rows(feedback)))
    made.files.append(report.write_rows(out / "transport_times.csv", report.TIME_COLUMNS,
                                        report.time_rows(results, distance)))
    made.files.append(report.write_rows(out / "b_hat.csv", report.LOSS_COLUMNS,
                                        report.loss_rows(losses)))
    pair_losses = report.pair_loss_rows(results)
    if pair_losses:
        made.files.append(report.write_rows(out / "b_hat_per_pair.csv",
                                            report.PAIR_LOSS_COLUMNS, pair_losses))
    limits = report.limit_rows(results)
    if limits:
        made.files.append(report.write_rows(out / "joint_limits.csv", report.LIMIT_COLUMNS,
                                            limits))
    load_speed = report.load_speed_rows(results)
    if load_speed:
        made.files.append(report.write_rows(out / "load_speed.csv",
                                            report.LOAD_SPEED_COLUMNS, load_speed))
    comparisons = [prediction.compare(key, name, report.trial_times(trials, distance),
                                      predictions[name][key], distance)
                   for name in prediction.MODELS
                   for key, trials in results.groups().items() if key in predictions[name]]
    if not args.no_model:
        made.files.append(report.write_rows(out / "calibration.csv",
                                            prediction.CALIBRATION_COLUMNS,
                                            [r.row() for r in calibrations]))
        made.files.append(report.write_rows(out / "model_comparison.csv",
                                            prediction.COMPARISON_COLUMNS,
                                            [c.row() for c in comparisons]))
    sections = _sections(results, distance, losses, calibrations, comparisons, feedback,
                         limits, load_speed, pair_losses, args.no_model, made.notes,
                         made.files)
    made.files.append(report.write_summary(out / "summary.md",
                                           f"Sweep report: "
                                           f"{results.spec.get('name', results.folder.name)}",
                                           sections))
    return made


def _sections(results, distance, losses, calibrations, comparisons, feedback, limits,
              load_speed, pair_losses, no_model, notes, files) -> list[tuple[str, str]]:
    """The sections of summary.md."""
    from mt_sim_bridge.experiment import prediction
    label = f"{distance * 100:g} cm"
    sections = [
        ("Sweep", report.overview(results)),
        (f"Transport time T_[D = {label}] per gait, R_g and N (gait periods)",
         report.censoring_note(results.spec) + "\n\n" + report.time_table(results, distance)),
        ("Loss rate b-hat per gait and R_g (pooled over N and seeds)",
         report.loss_table(losses)),
    ]
    if pair_losses:
        sections.append(("Loss rate b-hat per gait, R_g, N and leg pair",
                         report.pair_loss_table(pair_losses)))
    sections += [
        ("Open-loop speed v_open (flat ground, v_open.json)", report.v_open_table(results)),
        ("Speed per gait, R_g and N", report.speed_note(results.spec) + "\n\n" + report.speed_table(results)),
    ]
    if limits:
        sections.append(("Joints past their limits and load off the feet per gait, R_g and N",
                         report.limit_table(limits)))
    if load_speed:
        sections.append(("Speed against the load off the feet per gait and R_g",
                         report.load_speed_table(load_speed)))
    if feedback:
        sections.append(("A_v of the feedback gaits (feedback/state in the bags)",
                         report.feedback_table(feedback)))
    if no_model:
        sections.append(("Model against simulation", "Left out (`--no-model`)."))
    else:
        sections.append(("Calibration of the model per gait and N (DIR/calibration/)",
                         prediction.calibration_table(calibrations)))
        sections.append((f"Model against simulation: T_[D = {label}] (gait periods)",
                         prediction.COMPARISON_NOTE + "\n\n"
                         + prediction.comparison_table(
                             [c for c in comparisons if c.model == prediction.CALIBRATED])))
        sections.append((f"Speed-matched model against simulation: T_[D = {label}] "
                         "(gait periods)", prediction.SPEED_MATCHED_NOTE + "\n\n"
                         + prediction.comparison_table(
                             [c for c in comparisons if c.model == prediction.SPEED_MATCHED])))
    sections.append(("Files", "\n".join(f"- `{path.name}`" for path in files)))
    if notes:
        sections.append(("Notes", "\n".join(f"- {note}" for note in notes)))
    return sections


def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _cycle_points(results: report.Results, per_cell: int
                  ) -> tuple[list[report.CyclePoint], list[str]]:
    """Cycles of up to ``per_cell`` bags per (gait, R_g, N), for Fig. 4B."""
    from mt_robot.bag.reader import BagError
    points, notes, missing, started = [], [], 0, time.monotonic()
    for trials in results.groups().values():
        taken = 0
        for trial in trials:
            if taken == per_cell:
                break
            bag = report.bag_path(results, trial)
            if bag is None:
                missing += 1
                continue
            try:
                points += report.cycle_points(bag, trial)
            except (BagError, ValueError) as error:
                notes.append(f"Fig. 4B: bag {bag} left out: {error}")
                continue
            taken += 1
    if missing:
        notes.append(f"Fig. 4B: {missing} trial(s) without a complete bag were skipped")
    if points:
        _progress(f"Fig. 4B: {len(points)} cycles from the bags in "
                  f"{time.monotonic() - started:.1f} s")
    return points, notes
