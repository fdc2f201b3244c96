"""``matter-transport bench analyze``: analysis throughput beside raw read + rclpy decode.

One synthetic bag of a simulated run (N modules, every topic at the sample rate, with
``joint_commands`` and ``/clock``; bacs placed at random with losses) is analysed
(:func:`~mt_robot.analysis.run.load_run` + :func:`~mt_robot.analysis.report.analyze`:
reading, decoding the topics it needs, bacs, cycles, statistics; no file output), and the
same bag is read with mcap's reader and every message deserialized by rclpy. Both figures
are messages of the bag per second, medians of :data:`REPEATS` runs, in one process.
"""
from __future__ import annotations

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import argparse  # noqa: E402
import importlib  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from mt_robot.common.argtypes import integer  # noqa: E402

REPEATS = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modules", type=integer(1, 16), default=6,
                        help="leg pairs N, 1..16 (default 6)")
    parser.add_argument("--cycles", type=integer(1, 100_000), default=40,
                        help="gait cycles of 1 s at 100 Hz, the size of the bag (default 40)")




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


def timed(function, bag: Path) -> tuple[float, int]:
    """Median messages/s over :data:`REPEATS` calls, and the message count."""
    rates, count = [], 0
    for _ in range(REPEATS):
        start = time.perf_counter()
        count = function(bag)
        rates.append(count / (time.perf_counter() - start))
    return statistics.median(rates), count


def run(args: argparse.Namespace) -> int:
    from mt_robot.analysis.synthetic import SyntheticRun, random_placements, write_synthetic_bag

    folder = Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    try:
        spec = SyntheticRun(n_modules=args.modules, cycles=args.cycles, realistic=True)
        spec = SyntheticRun(n_modules=args.modules, cycles=args.cycles, realistic=True,
                            placements=random_placements(spec, loss=0.2))
        start = time.perf_counter()
        bag = write_synthetic_bag(folder / "bag", spec)
        size = sum(p.stat().st_size for p in bag.iterdir())
        print(f"synthetic bag: N = {args.modules}, {args.cycles} cycles, {size / 2**20:.1f} "
              f"MiB, written in {time.perf_counter() - start:.1f} s")
        ours, count = timed(analysis, bag)
        raw, raw_count = timed(baseline, bag)
        assert raw_count == count
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"{count} messages, median of {REPEATS}:")
    print(f"  raw read + rclpy deserialize  {raw:10.0f} msg/s")
    print(f"  analysis (load + analyze)     {ours:10.0f} msg/s   ratio {ours / raw:.2f}")
    return 0
