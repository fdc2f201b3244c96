"""mt_sim_bridge.sim.bridge_loop: the bridge's physics loop on ports of the test's own (no
rclpy): lock-step waits at the command ticks, trial ends, rejected commands, pause,
live changes and reset."""
from __future__ import annotations

import json
import math
import contextlib
import threading
from collections import deque

import pytest

from mt_robot.contract.description import load_robot
from mt_robot.ros.wire import ClockFrame, JointStateFrames
from mt_sim_bridge.sim.bridge_loop import BridgeLoop
from mt_sim_bridge.sim.config import config_from_values, defaults
from mt_sim_bridge.sim.pacing import CLOCK_REPEAT, COMMANDER_GRACE
from mt_sim_bridge.sim.session import SimSession
from test_support.ros import wait_until


class Ports:
    """Ports that record what the loop publishes and logs; ``commands`` is the queue of
    serialized joint commands the loop takes; a wait for a command moves the wall clock
    ``wall`` on by its timeout and calls ``on_wait``."""

    def __init__(self, commanders: int = 1):
        self.clocks: list[int] = []
        self.states = 0
        self.summaries: list[dict] = []
        self.settings: list[dict] = []
        self.infos: list[str] = []
        self.warnings: list[str] = []
        self.commands: deque[bytes] = deque()
        self.waits: list[tuple[int, float]] = []   # (sim time of the last /clock, timeout)
        self.on_wait = lambda: None
        self.commanders = commanders
        self.wall = 0.0
        self.alive = True
        self.flushed = False

    def publish_clock(self, data: bytes) -> None:
        self.clocks.append(ClockFrame.unpack(data))

    def publish_state(self, joints: bytes, contacts: bytes, odom: bytes) -> None:
        self.states += 1

    def publish_summary(self, text: str) -> None:
        self.summaries.append(json.loads(text))

    def publish_settings(self, text: str) -> None:
        self.settings.append(json.loads(text))

    def info(self, text: str) -> None:
        self.infos.append(text)

    def warning(self, text: str) -> None:
        self.warnings.append(text)

    def take_command(self) -> bytes | None:
        return self.commands.popleft() if self.commands else None

    def wait_for_command(self, timeout: float) -> None:
        self.waits.append((self.clocks[-1], timeout))
        self.wall += timeout
        self.on_wait()

    def wake_command_wait(self) -> None:
        pass

    def commander_count(self) -> int:
        return self.commanders

    def ok(self) -> bool:
        return self.alive

    def flush(self) -> None:
        self.flushed = True


def bridge(ports: Ports, fake_clock: bool = True, **settings) -> BridgeLoop:
    """The loop of a one-module robot on flat ground with ``settings``, on ``ports`` and
    their wall clock (or the real one)."""
    values = {**defaults(), **settings}
    config = config_from_values(values)
    session = SimSession(load_robot(1), config, config.load_terrain())
    if fake_clock:
        return BridgeLoop(session, values, ports, clock=lambda: ports.wall)
    return BridgeLoop(session, values, ports)


def command(loop: BridgeLoop, stamp_ns: int, position: float = 0.0) -> bytes:
    names = loop.session.robot.joint_names
    frames = JointStateFrames(names, ("position", "velocity"))
    return frames.pack(stamp_ns, [position] * len(names), [0.0] * len(names))


@pytest.fixture
def loops():
    """Close every loop's session after the test."""
    made: list[BridgeLoop] = []
    yield made
    for loop in made:
        loop.session.close()


def test_lockstep_waits_at_each_command_tick_for_its_command(loops):
    """A commander answering every wait with the command stamped for the standing clock:
    the clock leaves 0 after the commander grace, then waits exactly at the control steps
    where a 100 Hz tick falls due (240 Hz control), and the trial ends at max_sim_time."""
    ports = Ports()
    loop = bridge(ports, pacing="lockstep", max_sim_time=0.05)
    loops.append(loop)
    ports.on_wait = lambda: ports.commands.append(command(loop, ports.clocks[-1]))
    loop.run()
    at_zero = [timeout for at, timeout in ports.waits if at == 0]
    # waits of CLOCK_REPEAT each, until the wall clock (their float sum) reached the grace
    assert COMMANDER_GRACE <= sum(at_zero) < COMMANDER_GRACE + CLOCK_REPEAT
    ticks = [at for at, _ in ports.waits if at > 0]
    assert ticks == [12_500_000, 20_833_333, 33_333_333, 41_666_667]
    # the step published the tick's clock; the wait did not repeat it at once
    assert all(ports.clocks.count(at) == 1 for at in ticks)
    assert ports.clocks == sorted(ports.clocks) and ports.clocks[-1] == 50_000_000
    assert ports.summaries[0]["outcome"] == "running"
    assert ports.summaries[-1]["outcome"] == "completed"
    assert ports.infos[-1].startswith("trial completed: 0.050 s sim") and ports.flushed
    assert ports.warnings == []


def test_fast_without_a_commander_runs_through_and_measures_from_the_gait_ramp(loops):
    ports = Ports(commanders=0)
    loop = bridge(ports, pacing="fast", wait_for_commander=False, max_sim_time=0.1)
    loops.append(loop)
    loop.set_gait(json.dumps({"period": 2.0, "start_time": 0.05, "ramp_time": 0.0}))
    loop.set_gait("not a JSON object")                    # ignored
    loop.run()
    assert ports.waits == []
    summary = ports.summaries[-1]
    assert summary["outcome"] == "completed" and summary["sim_time"] == pytest.approx(0.1)
    assert summary["steady_from"] == pytest.approx(0.05, abs=0.005)
    assert summary["bl_per_cycle"] is not None                  # the period is known
    assert ports.states == round(0.1 * 60) + 2     # at 60 Hz, at the start and at the end


def test_bad_commands_are_counted_warned_about_once_and_latched(loops):
    ports = Ports(commanders=0)
    loop = bridge(ports, pacing="fast", wait_for_commander=False, max_sim_time=0.05)
    loops.append(loop)
    names = JointStateFrames(["nope"], ("position",))
    ports.commands.extend([names.pack(0, [0.0]), command(loop, 0, math.nan),
                           command(loop, 0, 0.25)])
    loop.run()
    assert len(ports.warnings) == 1 and "rejected joint command (1 so far)" in \
        ports.warnings[0]
    assert ports.summaries[-1]["rejected_commands"] == 2
    assert "nan" in ports.summaries[-1]["last_rejection"]
    assert loop.filter.command.positions.tolist() == [0.25] * 2   # the good one applies


def test_pause_and_resume_say_whether_they_changed_anything(loops):
    loop = bridge(Ports())
    loops.append(loop)
    assert loop.pause() == (True, "paused at t = 0.000000 s")
    assert loop.pause() == (False, "already paused")
    assert loop.resume() == (True, "resumed")
    assert loop.resume() == (False, "not paused")


def test_live_changes_apply_at_once_or_at_the_next_reset(loops):
    loop = bridge(Ports())
    loops.append(loop)
    refusal = loop.refusal({"friction": -1.0})
    assert refusal.startswith("refused: ") and "friction" in refusal
    assert loop.refusal({"use_sim_time": True, "max_sim_time": 2.0}) is None
    loop.apply({"max_sim_time": 2.0, "rugosity": 0.5})
    assert loop.session.config.max_sim_time == 2.0
    assert loop.session.config.terrain.rugosity == 0.0        # until the next reset


@contextlib.contextmanager
def paused_in_its_thread(loops):
    """A fast, real-clock loop without a commander, paused, running in a thread of its own
    until the block ends: (loop, ports)."""
    ports = Ports(commanders=0)
    loop = bridge(ports, fake_clock=False, pacing="fast", wait_for_commander=False)
    loops.append(loop)
    loop.pause()
    thread = threading.Thread(target=loop.run, daemon=True)
    thread.start()
    try:
        yield loop, ports
    finally:
        ports.alive = False
        loop.resume()                          # wakes a paused loop
        thread.join(timeout=10)
        assert not thread.is_alive()


def test_a_reset_rebuilds_the_world_in_the_loop_or_refuses_a_bad_terrain(loops):
    """The loop thread handles the request, paused too (the one-module robot would soon
    roll over and end the trial if it ran)."""
    with paused_in_its_thread(loops) as (loop, ports):
        loop.apply({"rugosity": 0.32, "terrain_seed": 5})
        ok, message = loop.reset()
        assert ok and message.startswith("world reset at t = ") and "R_g = 0.32" in message
        assert ports.settings[-1]["terrain"]["rugosity"] == 0.32
        assert ports.summaries[-1]["sim_time"] == 0.0          # a new trial
        loop.apply({"terrain_file": "/nonexistent/terrain.json"})
        ok, message = loop.reset()
        assert not ok and message.startswith("reset refused, world unchanged: terrain_file")


def test_a_paused_loop_stands_still_and_repeats_the_clock(loops):
    with paused_in_its_thread(loops) as (loop, ports):
        wait_until(lambda: len(ports.clocks) > 3, 10, "repeated /clock messages")
        assert set(ports.clocks) == {0} and loop.session.control_steps == 0
        loop.resume()
        wait_until(lambda: loop.session.control_steps > 0, 10, "steps after resume")
