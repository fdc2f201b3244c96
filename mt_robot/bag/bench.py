"""``matter-transport bench record``: recorder throughput beside a bare MCAP writer.

Two comparisons in one run, on the same serialized bytes (a 12-leg ``JointState``):

1. **Writer alone** (in this process, no ROS): messages per second into mcap's bare
   ``Writer`` and into :class:`~mt_robot.bag.writer.BagWriter` (schemas, QoS and hash
   metadata, counts, metadata.yaml); median of ``--runs`` runs each (default 5).
2. **End to end over DDS**: ``recorder_node`` (a separate process, as deployed) and a bare
   receiver process (raw subscriptions that take every waiting message and hand the bytes
   to mcap's ``Writer``: the least a Python recorder can do) run side by side. This process
   publishes bursts of :data:`BURST_SECONDS` at increasing rates, one topic per burst,
   :data:`BURSTS` bursts per rate and receiver, alternating between the receivers so both
   see the same load. For each rate: the median over its bursts of received / published
   and of the receive rate. Figures: the highest rate whose median burst arrived without a
   drop (a stall of the shared machine can drop one burst) and the capacity (the best
   median receive rate), each beside the bare receiver's, with their ratios. Target: the
   recorder sustains >= 0.8 x the bare receiver's rate without drops.

No timing is asserted anywhere; the figures are printed beside their targets.
"""
from __future__ import annotations

import argparse
import multiprocessing
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mt_robot.common.argtypes import integer, number_list, positive_number
from mt_robot.common.benchmark import (add_runs, against_target, keep_ros_local, median,
                                       median_rate, reference_lines, timed, wait_for)

WRITER_RUNS = 5
WRITER_MESSAGES = 50_000
RATES = (5_000, 10_000, 12_500, 15_000, 17_500, 20_000, 22_500, 25_000, 30_000)
BURST_SECONDS = 1.5
BURSTS = 3
PAUSE = 0.3  # s after each burst
DEADLINE = 60.0
TARGET_RATIO = 0.8


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rates", type=_rates, default=RATES, metavar="R1,R2,...",
                        help=f"publish rates in messages/s (default: "
                             f"{','.join(map(str, RATES))})")
    parser.add_argument("--seconds", type=positive_number, default=BURST_SECONDS,
                        help=f"length of each burst (default {BURST_SECONDS} s)")
    parser.add_argument("--messages", type=integer(1), default=WRITER_MESSAGES,
                        help=f"messages per run of the writer comparison (default "
                             f"{WRITER_MESSAGES})")
    add_runs(parser, WRITER_RUNS, "runs of each writer in the writer comparison")


#: An argparse type: one or more comma-separated rates, each an integer >= 1.
_rates = number_list(integer(1))


def sample_bytes() -> bytes:
    """The CDR bytes of a 12-leg JointState as DDS delivers them (rosbags: exact CDR)."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    t = store.types
    msg = t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=1, nanosec=2), frame_id=""),
        name=[f"leg_{i // 2}_{('left', 'right')[i % 2]}" for i in range(12)],
        position=np.ones(12), velocity=np.array([]), effort=np.full(12, 2.0))
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def writer_rates(data: bytes, folder: Path, messages: int, runs: int) -> tuple[float, float]:
    """Median messages/s of mcap's Writer and of BagWriter over ``runs`` runs of
    ``messages`` of the same bytes each."""
    from mcap.writer import CompressionType, Writer

    from mt_robot.bag.topic import installed_topic
    from mt_robot.bag.writer import BagWriter

    def bare(k: int):
        with open(folder / f"bare{k}.mcap", "wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library="bench")
            schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
            channel = writer.register_channel("/bench", "cdr", schema)

            def write_all() -> None:
                for i in range(messages):
                    writer.add_message(channel, i, data, i)
                writer.finish()
            return timed(write_all)[0]

    def ours(k: int):
        writer = BagWriter(folder / f"ours{k}")
        channel = writer.add_topic(installed_topic("/bench", "sensor_msgs/msg/JointState"))

        def write_all() -> None:
            for i in range(messages):
                writer.write(channel, data, i, i, i)
            writer.close()
        return timed(write_all)[0]

    # interleaved, so both see the same machine load
    timings = [(bare(k), ours(k)) for k in range(runs)]
    return (median_rate(messages, (b for b, _ in timings)),
            median_rate(messages, (o for _, o in timings)))


def bare_receiver(path: str, topics: list[str], ready, stop) -> None:
    """Child process: raw subscriptions taking every waiting message into mcap's Writer."""
    import rclpy
    from mcap.writer import CompressionType, Writer
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("bare_receiver")
    stream = open(path, "wb")
    writer = Writer(stream, compression=CompressionType.ZSTD)
    writer.start(profile="ros2", library="bench")
    schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

    def subscribe(topic: str) -> None:
        channel = writer.register_channel(topic, "cdr", schema)
        holder = []

        def on_message(data: bytes, info: dict) -> None:
            writer.add_message(channel, info["received_timestamp"], data,
                               info["source_timestamp"])
            sub = holder[0]
            while (taken := sub.handle.take_message(sub.msg_type, True)) is not None:
                writer.add_message(channel, taken[1]["received_timestamp"], taken[0],
                                   taken[1]["source_timestamp"])
        holder.append(node.create_subscription(JointState, topic, on_message, qos, raw=True))

    for topic in topics:
        subscribe(topic)
    done = Future()
    node.create_timer(0.1, lambda: stop.is_set() and done.set_result(True))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    ready.set()
    executor.spin_until_future_complete(done)  # the same executor loop as spin()
    writer.finish()
    stream.close()
    node.destroy_node()
    rclpy.shutdown()


RECEIVERS = ("recorder_node", "bare")


def burst_topic(receiver: str, rate: int, burst: int) -> str:
    return f"/{'rec' if receiver == 'recorder_node' else 'bare'}_{rate}_{burst}"


def count_messages(path: Path) -> dict[str, tuple[int, float]]:
    """Per topic: messages and receive rate (messages over their log-time span)."""
    from mt_robot.bag.reader import BagReader
    times: dict[str, list[int]] = {}
    with BagReader(path) as reader:
        for message in reader.messages():
            times.setdefault(message.topic.name, []).append(message.log_time)
    result = {}
    for topic, stamps in times.items():
        span = (max(stamps) - min(stamps)) / 1e9
        result[topic] = (len(stamps), (len(stamps) - 1) / span if span > 0 else 0.0)
    return result


def publish_burst(publisher, data: bytes, rate: int, seconds: float) -> int:
    """Publish ``rate * seconds`` messages paced by a busy clock; wait for their acks."""
    from rclpy.duration import Duration
    count = int(rate * seconds)
    start = time.perf_counter()
    for i in range(count):
        target = start + i / rate
        while time.perf_counter() < target:
            pass
        publisher.publish(data)
    publisher.wait_for_all_acked(Duration(seconds=10))
    time.sleep(PAUSE)  # let the receiver drain before the next burst
    return count


def end_to_end(data: bytes, rates: tuple[int, ...], seconds: float, folder: Path):
    """Per receiver: (published, received) counts by topic.

    Both receivers run side by side; the bursts alternate between them (rate by rate,
    burst by burst), so both see the same machine load.
    """
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node("bench_record_publisher")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    keys = [(rate, burst, receiver) for rate in rates for burst in range(BURSTS)
            for receiver in RECEIVERS]
    publishers = {key: node.create_publisher(JointState, burst_topic(key[2], *key[:2]), qos)
                  for key in keys}
    bag, bare_file = folder / "recorded", folder / "bare.mcap"
    recorder = subprocess.Popen(
        [str(Path(sys.executable).parent / "recorder_node"), "--ros-args",
         "-p", f"output:={bag}", "-p", "include:=/rec_.*"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = multiprocessing.get_context("spawn")
    ready, stop = context.Event(), context.Event()
    bare = context.Process(target=bare_receiver, args=(
        str(bare_file), [burst_topic("bare", r, b) for r, b, x in keys if x == "bare"],
        ready, stop))
    bare.start()
    published: dict[str, dict[str, int]] = {receiver: {} for receiver in RECEIVERS}
    try:
        wait_for(lambda: all(p.get_subscription_count() for p in publishers.values()),
                 DEADLINE, "the receivers to subscribe")
        for key in keys:
            publisher = publishers[key]
            published[key[2]][publisher.topic_name] = publish_burst(publisher, data, key[0],
                                                                   seconds)
    finally:
        recorder.send_signal(signal.SIGINT)
        recorder.wait(timeout=DEADLINE)
        stop.set()
        bare.join(timeout=DEADLINE)
        node.destroy_node()
        rclpy.shutdown()
    return {"recorder_node": (published["recorder_node"], count_messages(bag)),
            "bare": (published["bare"], count_messages(bare_file))}


def per_rate(published: dict[str, int],
             received: dict[str, tuple[int, float]]) -> dict[int, tuple[float, float]]:
    """Per rate: median over its bursts of received / published and of the receive rate."""
    rates: dict[int, list[tuple[float, float]]] = {}
    for topic, count in published.items():
        rate = int(topic.split("_")[1])
        got, speed = received.get(topic, (0, 0.0))
        rates.setdefault(rate, []).append((got / count, speed))
    return {rate: (median(f for f, _ in values), median(v for _, v in values))
            for rate, values in sorted(rates.items())}


def sustained(rates: dict[int, tuple[float, float]]) -> int:
    """The highest rate up to which the median burst arrived complete (0 if none)."""
    best = 0
    for rate, (fraction, _) in rates.items():
        if fraction < 1.0:
            break
        best = rate
    return best


def run(args: argparse.Namespace) -> int:
    keep_ros_local()
    data = sample_bytes()
    folder = Path(tempfile.mkdtemp(prefix="bench_record_"))
    try:
        bare_rate, our_rate = writer_rates(data, folder, args.messages, args.runs)
        print(f"writer alone, {len(data)}-byte messages, median of {args.runs} x "
              f"{args.messages}:")
        for line in reference_lines(("mcap Writer (bare)", bare_rate), ("BagWriter", our_rate),
                                    "msg/s"):
            print(line)
        results = end_to_end(data, args.rates, args.seconds, folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print(f"end to end over DDS, {BURSTS} bursts of {args.seconds:g} s per rate and receiver, "
          "alternating (median received fraction, median receive rate):")
    print(f"  {'rate':>8}  {'recorder_node':>20}  {'bare receiver':>20}")
    tables = {receiver: per_rate(*results[receiver]) for receiver in RECEIVERS}
    for rate in tables["recorder_node"]:
        cells = [f"{tables[r][rate][0]:7.4f} {tables[r][rate][1]:8.0f}/s" for r in RECEIVERS]
        print(f"  {rate:>8}  {cells[0]:>20}  {cells[1]:>20}")
    recorder, bare = (sustained(tables[r]) for r in RECEIVERS)
    print(f"sustained without drops: recorder_node {recorder} msg/s, bare {bare} msg/s")
    print(against_target("recorder_node / bare, sustained without drops", recorder / bare,
                         TARGET_RATIO) if bare else
          "recorder_node / bare, sustained without drops: not measured (the bare receiver "
          "dropped at every rate)")
    recorder, bare = (max(speed for _, speed in tables[r].values()) for r in RECEIVERS)
    print(f"capacity (best median receive rate): recorder_node {recorder:.0f} msg/s, bare "
          f"{bare:.0f} msg/s, ratio {recorder / bare:.2f}")
    return 0
