"""``matter-transport bench analyze``: analysis throughput beside raw read + rclpy decode.

One synthetic bag of a simulated run (N modules, every topic at the sample rate, with
``joint_commands`` and ``/clock``; bacs placed at random with losses) is analysed
(:func:`~mt_robot.analysis.run.load_run` + :func:`~mt_robot.analysis.report.analyze`:
reading, decoding the topics it needs, bacs, cycles, statistics; no file output), and the
same bag is read with mcap's reader and every message deserialized by rclpy. Both figures
are messages of the bag per second, medians of ``--runs`` runs, in one process. Target:
analysis >= 0.7 x the raw read.
"""
from __future__ import annotations

import argparse
import importlib
import shutil
import tempfile
from pathlib import Path

from mt_robot.common.argtypes import integer
from mt_robot.common.benchmark import (add_runs, against_target, keep_ros_local, median_rate,
                                       reference_lines, timed, timed_runs)

TARGET_RATIO = 0.7


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modules", type=integer(1, 16), default=6,
                        help="leg pairs N, 1..16 (default 6)")
    parser.add_argument("--cycles", type=integer(1, 100_000), default=40,
                        help="gait cycles of 1 s at 100 Hz, the size of the bag (default 40)")
    add_runs(parser, 3, "runs of the analysis and of the raw read")


def baseline(bag: Path) -> int:
    """Read every message with mcap's reader and deserialize it with rclpy; the count."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message

    classes = {}
    count = 0
    with open(next(bag.glob("*.mcap")), "rb") as stream:
        for schema, _, message in make_reader(stream).iter_messages(log_time_order=False):
            cls = classes.get(schema.name)
            if cls is None:
                package, namespace, name = schema.name.split("/")
                cls = classes[schema.name] = getattr(
                    importlib.import_module(f"{package}.{namespace}"), name)
            deserialize_message(message.data, cls)
            count += 1
    return count


def analysis(bag: Path) -> int:
    """The analysis of the bag, as ``analyze`` runs it without writing files; the count."""
    from mt_robot.analysis.report import analyze
    from mt_robot.analysis.run import load_run
    run = load_run(bag)
    report = analyze(run)
    assert report.bacs and not report.missing, report.missing
    return run.message_count


def message_rate(function, bag: Path, runs: int) -> tuple[float, int]:
    """Median messages/s of ``function(bag)`` over ``runs`` calls, and the message count."""
    calls = timed_runs(runs, lambda _: function(bag))
    count = calls[-1][1]
    return median_rate(count, (timing for timing, _ in calls)), count


def run(args: argparse.Namespace) -> int:
    keep_ros_local()
    from mt_robot.analysis.synthetic import SyntheticRun, random_placements, write_synthetic_bag

    folder = Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    try:
        spec = SyntheticRun(n_modules=args.modules, cycles=args.cycles, realistic=True)
        spec = SyntheticRun(n_modules=args.modules, cycles=args.cycles, realistic=True,
                            placements=random_placements(spec, loss=0.2))
        writing, bag = timed(write_synthetic_bag, folder / "bag", spec)
        size = sum(p.stat().st_size for p in bag.iterdir())
        print(f"synthetic bag: N = {args.modules}, {args.cycles} cycles, {size / 2**20:.1f} "
              f"MiB, written in {writing.wall:.1f} s")
        ours, count = message_rate(analysis, bag, args.runs)
        raw, raw_count = message_rate(baseline, bag, args.runs)
        assert raw_count == count
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"{count} messages, median of {args.runs}:")
    for line in reference_lines(("raw read + rclpy deserialize", raw),
                                ("analysis (load + analyze)", ours), "msg/s"):
        print(line)
    print(against_target("analysis / raw read", ours / raw, TARGET_RATIO))
    return 0
