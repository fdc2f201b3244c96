"""``matter-transport analyze BAG --out DIR``: the bac report of a recorded run.

Exit codes: 0 full report; 1 partial report (a topic is missing, the gait never started,
odometry begins after the gait's start, one file of a split bag read alone, or the bag was
not closed or is damaged; each reason is printed); 2 bad input (not a
rosbag2 MCAP bag, nothing in it to analyse, a --namespace without robot topics, an --out
that cannot be made or a report file in it that cannot be written), with one line on
stderr. A report that cannot be written whole leaves --out as it was.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mt_robot.common.argtypes import folder, number_list, positive_number
from mt_robot.common.checks import not_allowed

#: Files smaller than this are read without a progress bar.
PROGRESS_MIN_BYTES = 8 * 1024 * 1024


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mt_robot.analysis.report import CONTACT_SOURCES, DEFAULT_DISTANCES
    from mt_robot.analysis.stretch import GAIT_START, MEASURE_FROM
    parser.add_argument("bag", type=Path, help="bag folder or .mcap file")
    parser.add_argument("--out", type=folder, required=True,
                        help="folder for the tables, plots and summary.json (created)")
    parser.add_argument("--contacts", choices=CONTACT_SOURCES, default="auto",
                        help="actual contact from contacts/measured, from the lift joints' "
                             "effort in joint_states, or auto: measured when recorded "
                             "(default)")
    parser.add_argument("--effort-threshold", type=positive_number, metavar="NM",
                        help="lift-joint torque [N*m] above which a leg counts as in contact "
                             "(default: twice the unloaded leg's gravity torque, from the "
                             "bag's robot_description)")
    parser.add_argument("--v-open", type=positive_number, metavar="M_PER_S",
                        help="open-loop velocity [m/s] (default: from the bag, else the "
                             "median velocity of the clean cycles, else the 90%% quantile "
                             "of all cycles' velocities)")
    parser.add_argument("--distances", type=number_list(positive_number), metavar="D1,D2,...",
                        default=DEFAULT_DISTANCES,
                        help="distances [m] for the transport times T_[D] (default: "
                             f"{','.join(f'{d:g}' for d in DEFAULT_DISTANCES)})")
    parser.add_argument("--measure-from", choices=MEASURE_FROM, default=GAIT_START,
                        help="where the transport times, bacs and cycles count from: the "
                             "gait's start (default), or pad_exit: once the head is the feet's "
                             "reach past the simulator's flat start pad (sim_settings), so no "
                             "foot can be on it (an experiment's protocol)")
    parser.add_argument("--namespace", default=None,
                        help="namespace of the robot to analyse (default: found from the "
                             "topic names)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from mt_robot.analysis import output
    from mt_robot.analysis.report import Options, analyze
    from mt_robot.analysis.run import load_run
    from mt_robot.bag.reader import BagError, bag_file_paths

    try:
        size = sum(path.stat().st_size for path in bag_file_paths(args.bag) if path.is_file())
        with _progress(size, enabled=not args.no_progress) as bar:
            data = load_run(args.bag, args.namespace,
                            progress=bar.update if bar is not None else None)
    except (BagError, ValueError) as err:
        print(f"analyze: {err}", file=sys.stderr)
        return 2
    report = analyze(data, Options(args.contacts, args.effort_threshold, args.v_open,
                                   args.distances, measure_from=args.measure_from))
    if not report.bacs and report.transport is None:
        state = output.bag_state(data)   # a cut or corrupt file may be why nothing is left
        print(f"analyze: nothing to analyse in {args.bag}: "   # no report holds problems
              + "; ".join(report.missing + data.problems + ([state] if state else [])),
              file=sys.stderr)
        return 2
    created = not args.out.exists()
    try:
        make_out_dir(args.out)
    except ValueError as err:
        print(f"analyze: {err}", file=sys.stderr)
        return 2
    try:
        output.write_report(report, args.out, made_for_it=created)
    except OSError as err:
        print(f"analyze: --out: {err.filename or args.out}: cannot be written "
              f"({err.strerror or err})", file=sys.stderr)
        return 2
    print(output.summary_text(report))
    print(f"report in {args.out}")
    return 1 if report.partial else 0


def make_out_dir(out: Path) -> None:
    """Create the report folder; ValueError naming --out if it cannot be made (a file is
    in the way, no such parent, no permission)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        reason = "a file of that name exists" if isinstance(err, FileExistsError) \
            else err.strerror
        raise ValueError(not_allowed("--out", str(out),
                                     f"a folder that can be created ({reason})")) from None


class _progress:
    """A tqdm bar over the file's bytes for long bags (None otherwise), as a context."""

    def __init__(self, size: int, enabled: bool):
        self.bar = None
        if enabled and size >= PROGRESS_MIN_BYTES:
            from tqdm import tqdm
            self.bar = tqdm(total=size, unit="B", unit_scale=True, desc="reading",
                            file=sys.stderr, leave=False)

    def __enter__(self):
        return self.bar

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.close()
