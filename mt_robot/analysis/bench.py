"""``matter-transport bench analyze``: analysis throughput beside raw read + rclpy decode,
and the analysis time with mcap's reader beside the hand-made one.

One synthetic bag of a simulated run (N modules, every topic at the sample rate, with
``joint_commands`` and ``/clock``; bacs placed at random with losses) is analysed
(:func:`~mt_robot.analysis.run.load_run` + :func:`~mt_robot.analysis.report.analyze`:
reading, decoding the topics it needs, bacs, cycles, statistics; no file output). The
analysis runs twice: once with the hand-made reader (:mod:`mt_robot.bag.reader`, the
product's) and once with mcap's reader behind the thinnest layer that yields the same
messages (:mod:`mt_robot.analysis.bench_mcap_reader`, the yardstick). The same bag is also
read with mcap's reader and every message deserialized by rclpy. Within each of the
``--runs`` runs the three measurements follow each other, so a slow spell of the shared
machine falls on all three; the figures are medians over the runs, in one process.

Targets: the analysis >= 0.7 x the raw read, in messages per second. Issue 14 keeps the
hand-made reader only while mcap's reader makes the analysis more than 10 % slower: the
ratio mcap / hand-made of the analysis CPU time (the median of the runs' ratios, each run
timing both back to back) is held against 1.1, and the line says which reader that
verdict keeps. The two readers must give the same messages (topic, times,
sequence number, bytes), chunk count and damage offset, for the bag and for a copy cut
inside a chunk (the product reader's other job); otherwise the bench exits with code 1.
"""
from __future__ import annotations

import argparse
import shutil
import tempfile
from functools import partial
from pathlib import Path

from mt_robot.analysis import run as run_module
from mt_robot.analysis.bench_mcap_reader import McapLayerReader
from mt_robot.bag.msgdefs import message_class
from mt_robot.bag.reader import BagReader
from mt_robot.common.argtypes import integer
from mt_robot.common.benchmark import (Timing, add_runs, against_target, keep_ros_local,
                                       median, median_rate, median_ratio, reference_lines,
                                       timed)

TARGET_RATIO = 0.7
#: Issue 14: mcap's reader replaces the hand-made one unless it costs more than 10 %.
READER_TARGET = 1.1
#: Where the copy of the bag is cut, as a fraction of its size: inside a chunk.
CUT_AT = 0.6


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modules", type=integer(1, 16), default=6,
                        help="leg pairs N, 1..16 (default 6)")
    parser.add_argument("--cycles", type=integer(1, 100_000), default=40,
                        help="gait cycles of 1 s at 100 Hz, the size of the bag (default 40)")
    add_runs(parser, 3, "runs of the analysis with each reader and of the raw read")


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
                cls = classes[schema.name] = message_class(schema.name)
            deserialize_message(message.data, cls)
            count += 1
    return count


def analysis(bag: Path, reader_class=BagReader) -> int:
    """The analysis of the bag, as ``analyze`` runs it without writing files, reading it
    with ``reader_class``; the message count."""
    from mt_robot.analysis.report import analyze
    run = run_module.load_run(bag, reader_class=reader_class)
    report = analyze(run)
    assert report.bacs and not report.missing, report.missing
    return run.message_count


#: What one run measures, in this order: name and function of the bag.
MEASUREMENTS = (("hand-made", analysis),
                ("mcap", partial(analysis, reader_class=McapLayerReader)),
                ("raw", baseline))


def measure(bag: Path, runs: int) -> tuple[dict[str, list[Timing]], int]:
    """The timings of each of :data:`MEASUREMENTS` over ``runs`` runs, and the bag's
    message count (which every measurement must have seen)."""
    timings: dict[str, list[Timing]] = {name: [] for name, _ in MEASUREMENTS}
    counts = set()
    for _, function in MEASUREMENTS:   # untimed: the first analysis imports and warms up
        function(bag)                  # (1.0 s against 0.44 s for the next, in one run)
    for _ in range(runs):
        for name, function in MEASUREMENTS:
            timing, count = timed(function, bag)
            timings[name].append(timing)
            counts.add(count)
    assert len(counts) == 1, f"the measurements saw different message counts: {counts}"
    return timings, counts.pop()


def read_all(reader_class, bag: Path) -> tuple[list, int, int | None]:
    """Every message ``reader_class`` yields for the bag, its chunk count and the offset of
    the damage (None: the data section is intact)."""
    with reader_class(bag) as reader:
        messages = list(reader.messages())
        return messages, reader.chunks, reader.damage and reader.damage.offset


def same_messages(bags: dict[str, Path]) -> tuple[bool, str]:
    """Whether both readers give the same messages, chunks and damage offset for every bag
    of ``bags`` (label: path), and what each gave."""
    same, facts = True, []
    for label, bag in bags.items():
        ours = read_all(BagReader, bag)
        same = same and ours == read_all(McapLayerReader, bag)
        damage = "intact" if ours[2] is None else f"damage at byte {ours[2]}"
        facts.append(f"{label}: {len(ours[0])} messages, {ours[1]} chunks, {damage}")
    return same, "; ".join(facts)


def cut_copy(bag: Path, folder: Path) -> Path:
    """A folder holding the bag's MCAP file cut at :data:`CUT_AT` of its size, as a killed
    writer leaves it (no metadata.yaml)."""
    data = next(bag.glob("*.mcap")).read_bytes()
    folder.mkdir()
    (folder / "cut_0.mcap").write_bytes(data[:int(len(data) * CUT_AT)])
    return folder


def reader_line(ratio: float, hand_made: float, mcap: float, same: bool) -> str:
    """The target line of the reader decision: the ratio of the analysis CPU times beside
    1.1, and which reader the verdict keeps."""
    line = against_target("mcap reader / hand-made reader analysis CPU time", ratio,
                          READER_TARGET, at_most=True,
                          note=f"median {mcap * 1000:.0f} against {hand_made * 1000:.0f} ms")
    if not same:
        return f"{line}, but the readers gave different messages: no verdict"
    if ratio <= READER_TARGET:
        return f"{line}, so mcap's reader should replace the hand-made one"
    return f"{line}, so the hand-made reader is justified (mcap's costs over 10 % more)"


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
        same, facts = same_messages({"bag": bag, f"cut at {CUT_AT * 100:.0f} %":
                                     cut_copy(bag, folder / "cut")})
        timings, count = measure(bag, args.runs)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"{count} messages, median of {args.runs}:")
    for line in reference_lines(("raw read + rclpy deserialize",
                                 median_rate(count, timings["raw"])),
                                ("analysis (load + analyze)",
                                 median_rate(count, timings["hand-made"])), "msg/s"):
        print(line)
    print(against_target("analysis / raw read", median_rate(count, timings["hand-made"]) /
                         median_rate(count, timings["raw"]), TARGET_RATIO))
    print(f"same messages from mcap's reader and the hand-made reader: "
          f"{'yes' if same else 'NO'} ({facts})")
    # CPU times, timed back to back in each run: a spell of load from other work on this
    # shared machine hits both (wall-time ratios of the same runs swung from 1.05 to 1.24)
    print(reader_line(median_ratio((t.cpu for t in timings["mcap"]),
                                   (t.cpu for t in timings["hand-made"])),
                      median(t.cpu for t in timings["hand-made"]),
                      median(t.cpu for t in timings["mcap"]), same))
    return 0 if same else 1
