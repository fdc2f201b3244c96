"""``matter-transport bench can``: the CAN layer's throughput and timing, each beside the
floor it cannot beat, measured in the same run on the same machine.

* codec: MIT command frames packed and replies decoded per second (target >= 200,000,
  over 20 times one 1 Mbit/s bus's capacity of about 9,000 frames per second);
* python-can ``virtual``: the raw cost of sending and receiving one frame, and what a cycle
  of that many actuators costs in python-can alone;
* a bare fixed-rate loop (the same cycle runner doing nothing): how punctual this machine
  is at all;
* the driver core cycling the actuators on one bus and on three buses against the
  emulator, with a commander thread at 100 Hz: achieved cycle rate, cycles on time (target
  >= 95 % at 150 Hz on one bus), CPU time per cycle, bus load, and command-to-frame latency
  (from ``set_commands`` to the end of the cycle that sent the command's frames, as the
  driver measures it);
* the same through ``can_driver_node``, ``joint_commands`` published by another node over
  DDS (the latency counts from the node's subscription callback).

Figures are medians unless marked p99. Timing is never asserted; the targets are printed.
"""
from __future__ import annotations

import argparse
import threading
import time
import timeit
import uuid
from dataclasses import replace

import can

from mt_robot.common import checks
from mt_robot.common.argtypes import from_rule, integer
from mt_robot.common.benchmark import (BenchError, against_target, keep_ros_local, median,
                                       wait_for)
from mt_robot.can.bus import BusConfig, bus_names
from mt_robot.can.diagnostics import percentile
from mt_robot.can.driver import Driver, DriverSettings
from mt_sim_bridge.standins.emulator import RobotEmulator
from mt_robot.can.protocol import Command, Feedback, MitCodec
from mt_robot.can.runner import CycleRunner
from mt_robot.contract.description import Joint, load_robot

CODEC_TARGET = 200_000
ON_TIME_TARGET = 95.0
COMMAND_RATE = 100.0
SUBSCRIBE_TIMEOUT = 20.0  # s for the node's joint_commands subscription to match


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=from_rule(checks.number(0, 15, open_low=True)),
                        default=4.0, help="seconds per timed run (default 4, at most 15)")
    parser.add_argument("--rate", type=from_rule(checks.number(0, 1000, open_low=True)),
                        default=150.0, help="driver cycle rate in Hz (default 150, at most 1000)")
    parser.add_argument("--actuators", type=integer(3, 48), default=24,
                        metavar="N", help="actuators driven (default 24, 3 to 48)")
    parser.add_argument("--no-node", action="store_true",
                        help="skip the run through can_driver_node and DDS")


def run(args: argparse.Namespace) -> int:
    duration = args.duration
    print(f"bench can: {args.actuators} actuators at {args.rate:g} Hz, {duration:g} s runs")
    codec = bench_codec(max(1_000, int(25_000 * duration)))
    _report("codec", codec, against_target("codec pack rate", codec["pack_frames_per_s"],
                                           CODEC_TARGET, unit="frames/s", spec=",.0f"))
    raw = bench_raw_virtual(args.actuators)
    _report("python-can virtual, raw", raw)
    _report("bare loop", bench_loop(args.rate, duration))
    for buses in (1, 3):
        figures = bench_driver(args.actuators, buses, args.rate, duration)
        verdict = against_target("cycles on time", figures["on_time_percent"],
                                 ON_TIME_TARGET, unit="%", spec=".1f") if buses == 1 else ""
        _report(f"driver core, {buses} bus{'es' if buses > 1 else ''}", figures, verdict)
    if not args.no_node:
        try:
            _report("can_driver_node over DDS, 1 bus", bench_node(args.rate, duration))
        except BenchError as err:
            print(f"\ncan_driver_node over DDS not measured: {err}")
            return 1
    return 0


def bench_codec(count: int) -> dict:
    """Command frames packed, messages built and replies decoded per second (median of
    five runs of ``count`` calls)."""
    motor = load_robot(1).joints[0].actuator.motor
    codec = MitCodec(motor)
    command = Command(0.3, 1.0, 20.0, 0.5, 0.1)
    reply = can.Message(arbitration_id=0, is_extended_id=False,
                        data=codec.pack_reply(Feedback(1, 0.3, 1.0, 0.1, 30.0, 0)))

    def per_second(call) -> float:
        return count / median(timeit.repeat(call, number=count, repeat=5))

    return {"pack_frames_per_s": per_second(lambda: codec.pack(command)),
            "command_messages_per_s": per_second(lambda: codec.command(1, command)),
            "decode_replies_per_s": per_second(lambda: codec.decode(reply))}


def bench_raw_virtual(actuators: int, count: int = 20_000) -> dict:
    """python-can's own cost per frame on ``virtual``: send to one peer, then receive."""
    channel = f"bench-{uuid.uuid4().hex}"
    sender = can.Bus(interface="virtual", channel=channel)
    receiver = can.Bus(interface="virtual", channel=channel)
    msg = can.Message(arbitration_id=1, is_extended_id=False, data=bytes(8))
    try:
        start = time.perf_counter()
        for _ in range(count):
            sender.send(msg)
        sent = time.perf_counter()
        while receiver.recv(timeout=0.0) is not None:
            pass
        received = time.perf_counter()
    finally:
        sender.shutdown()
        receiver.shutdown()
    send_us = 1e6 * (sent - start) / count
    recv_us = 1e6 * (received - sent) / count
    return {"send_us": send_us, "recv_us": recv_us,
            "cycle_floor_ms": actuators * (send_us + recv_us) / 1000.0}


def bench_loop(rate: float, duration: float) -> dict:
    """The cycle runner with an empty step: this machine's punctuality."""
    runner = CycleRunner(lambda now: None, rate)
    runner.start()
    time.sleep(duration)
    runner.stop()
    return _timing(runner.stats.summary())


def bench_driver(actuators: int, buses: int, rate: float, duration: float) -> dict:
    """The driver core against the emulated actuators with a 100 Hz commander thread."""
    joints = bench_joints(actuators, buses)
    configs = {name: BusConfig(name, "virtual", f"bench-{uuid.uuid4().hex}")
               for name in bus_names(joints)}
    emulator_buses = {name: can.Bus(interface="virtual", channel=config.channel)
                      for name, config in configs.items()}
    emulator = RobotEmulator(joints, emulator_buses).start()
    driver = Driver(joints, configs, DriverSettings(rate_hz=rate))
    names = [joint.name for joint in joints]
    try:
        driver.open()
        driver.probe(1.0)
        driver.enable(1.0)
        runner = CycleRunner(driver.cycle, rate)
        runner.start()
        _command_stream(lambda p: driver.set_commands(names, [p] * len(names)), duration)
        runner.stop()
        load = [link.load(time.monotonic()) for link in driver.links.values()]
        driver.disable()
    finally:
        driver.close()
        emulator.stop()
        for bus in emulator_buses.values():
            bus.shutdown()
    figures = _timing(runner.stats.summary())
    figures.update(_latency(driver.latencies))
    figures["bus_load_percent"] = median(load)
    return figures


def bench_node(rate: float, duration: float) -> dict:
    """``can_driver_node`` (30 actuators: 8 modules) composed with the emulator; another
    node publishes ``joint_commands`` at 100 Hz. The latency is counted from the node's
    subscription callback (DDS transport is not included)."""
    keep_ros_local()
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from mt_robot.can.driver_node import CanDriverNode

    robot = load_robot(8)
    channel = f"bench-{uuid.uuid4().hex}"
    emulator_bus = can.Bus(interface="virtual", channel=channel)
    emulator = RobotEmulator(robot.joints, {"can0": emulator_bus}).start()
    contexts, executors, spinners = [Context(), Context()], [], []
    for context in contexts:
        rclpy.init(context=context)
    node = CanDriverNode(context=contexts[0], parameter_overrides=[
        Parameter("n_modules", value=8), Parameter("rate_hz", value=rate),
        Parameter("buses.can0.interface", value="virtual"),
        Parameter("buses.can0.channel", value=channel)])
    commander = rclpy.create_node("bench_commander", context=contexts[1])
    publisher = commander.create_publisher(JointState, "joint_commands", 10)
    for context, ros_node in zip(contexts, (node, commander)):
        executors.append(SingleThreadedExecutor(context=context))
        executors[-1].add_node(ros_node)
        spinners.append(threading.Thread(target=executors[-1].spin, daemon=True))
        spinners[-1].start()
    try:
        node.trigger_configure()
        node.trigger_activate()
        wait_for(publisher.get_subscription_count, SUBSCRIBE_TIMEOUT,
                 "can_driver_node to subscribe to joint_commands")
        names = robot.joint_names
        _command_stream(lambda p: publisher.publish(
            JointState(name=names, position=[p] * len(names))), duration)
        stats = node.runner.stats.summary()
        node.trigger_deactivate()
    finally:
        for executor in executors:
            executor.shutdown(timeout_sec=2.0)
        # a spin thread still inside rcl at exit aborts the interpreter ("terminate called
        # without an active exception", about one run in eight)
        for spinner in spinners:
            spinner.join(timeout=2.0)
        node.destroy_node()
        commander.destroy_node()
        for context in contexts:
            rclpy.shutdown(context=context)
        emulator.stop()
        emulator_bus.shutdown()
    figures = _timing(stats)
    figures.update(_latency(node.driver.latencies))
    figures["actuators"] = len(robot.joints)
    return figures


def bench_joints(actuators: int, buses: int) -> list[Joint]:
    """``actuators`` joints of the robot description, dealt over ``buses`` buses in
    contiguous blocks with motor ids from 1."""
    joints = load_robot(16).joints[:actuators]
    per_bus = -(-actuators // buses)
    return [replace(joint, actuator=replace(joint.actuator, bus=f"can{i // per_bus}",
                                            motor_id=i % per_bus + 1))
            for i, joint in enumerate(joints)]


def _command_stream(send, duration: float) -> None:
    """Call ``send(position)`` every 1/COMMAND_RATE s for ``duration`` s, the position
    creeping up 0.5 mrad per command."""
    period = 1.0 / COMMAND_RATE
    start = time.monotonic()
    for k in range(int(duration * COMMAND_RATE)):
        delay = start + k * period - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        send(0.1 + 0.0005 * k)


def _latency(latencies) -> dict:
    return {"latency_p50_ms": percentile(latencies, 50),
            "latency_p99_ms": percentile(latencies, 99)}


def _timing(summary: dict) -> dict:
    return {"rate_hz": summary["rate_hz"], "on_time_percent": summary["on_time_percent"],
            "late_p99_ms": summary["late_p99_ms"], "cycle_p50_ms": summary["duration_p50_ms"],
            "cycle_p99_ms": summary["duration_p99_ms"], "cpu_p50_ms": summary["cpu_p50_ms"],
            "skipped": summary["skipped"]}


def _report(title: str, figures: dict, verdict: str = "") -> None:
    """A block: the title, a line per figure, then the verdict line if there is one."""
    print(f"\n{title}")
    for key, value in figures.items():
        text = f"{value:,.1f}" if isinstance(value, float) and abs(value) >= 100 else \
            f"{value:.3f}" if isinstance(value, float) else f"{value}"
        print(f"  {key:<24} {text}")
    if verdict:
        print(f"  -> {verdict}")

