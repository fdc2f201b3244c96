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
from mt_sim_bridge.sim import bridge_loop
from mt_sim_bridge.sim.bridge_loop import BridgeLoop
from mt_sim_bridge.sim.config import config_from_values, defaults
from mt_sim_bridge.sim.pacing import CLOCK_REPEAT, COMMANDER_GRACE
from mt_sim_bridge.sim.session import SimSession
from mt_sim_bridge.sim.terrain import Terrain, TerrainSpec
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

    def wait_for_recording(self) -> None:
        self.recording_waited = not self.clocks   # before anything is published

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
    assert ports.recording_waited   # asked before anything was published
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


def test_lockstep_does_not_run_free_on_commands_stamped_on_the_wall_clock(loops):
    """A commander with use_sim_time off answers every wait with a command stamped on the
    wall clock (1.8e9 s): lock-step took it as current at every step, and sim time ran
    ahead of the commands. Now each is rejected (counted, latched, warned about with its
    likely cause), and the clock stands at the first tick, waiting for a command of its
    own."""
    ports = Ports()
    loop = bridge(ports, pacing="lockstep", max_sim_time=0.05)
    loops.append(loop)
    wall_stamp = 1_798_171_990 * 1_000_000_000

    def answer():
        ports.commands.append(command(loop, wall_stamp))
        if len(ports.waits) > 400:   # a commander that never gets it right: stop the loop
            ports.alive = False
    ports.on_wait = answer
    loop.run()
    assert ports.clocks[-1] == 12_500_000   # the first tick waits on for its own command
    assert loop.filter.rejected > 0
    assert "after the sim clock (t = 0.000 s): is its commander on use_sim_time?" in \
        ports.warnings[0]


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
    # a rule between two settings names the change that broke it, not only the other one
    assert loop.refusal({"contact_off_force": 0.5}) == (
        "refused: contact_off_force = 0.5: contact_on_force = 0.3 is not allowed; expected a "
        "finite number > contact_off_force (0.5) N")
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


def test_a_reset_rebuilds_the_world_in_the_loop_and_a_bad_terrain_is_refused_first(loops):
    """The loop thread handles the request, paused too (the one-module robot would soon
    roll over and end the trial if it ran). A terrain_file that cannot be read is refused
    when it is set (it used to be accepted, and every later reset refused), so the reset
    after it still succeeds, with the settings in force."""
    with paused_in_its_thread(loops) as (loop, ports):
        loop.apply({"rugosity": 0.32, "terrain_seed": 5})
        ok, message = loop.reset()
        assert ok and message.startswith("world reset at t = ") and "R_g = 0.32" in message
        assert ports.settings[-1]["terrain"]["rugosity"] == 0.32
        assert ports.summaries[-1]["sim_time"] == 0.0          # a new trial
        assert loop.refusal({"terrain_file": "/nonexistent/terrain.json"}) == (
            "refused: terrain_file: cannot read /nonexistent/terrain.json: "
            "No such file or directory")
        ok, message = loop.reset()
        assert ok and "R_g = 0.32, seed 5" in message, message
        assert ports.settings[-1]["terrain_file"] == ""


def bad_terrain_files(folder) -> dict:
    """A terrain_file of each kind Terrain.load refuses, by kind."""
    binary, malformed, other = (folder / name for name in ("t.png", "t.json", "o.json"))
    binary.write_bytes(b"\x89PNG\r\n\x1a\n")
    malformed.write_text("{not json")
    other.write_text(json.dumps({"format": "something else"}))
    return {"missing": folder / "missing.json", "binary": binary, "malformed": malformed,
            "not a terrain": other}


@pytest.mark.parametrize("kind, reason", [
    ("missing", "terrain_file: cannot read {path}: No such file or directory"),
    ("binary", "terrain_file: {path} is not UTF-8 text (byte 0x89 at offset 0)"),
    ("malformed", "terrain_file {path}: not valid JSON: "),
    ("not a terrain", "terrain_file {path}: not a matter_transport.terrain version 1 file"),
], ids=["missing", "binary", "malformed", "not-a-terrain"])
def test_a_live_terrain_file_that_is_not_a_terrain_is_refused_and_the_old_one_stays(
        loops, tmp_path, kind, reason):
    """The live change is refused with the start-up message (after "refused: "), and the
    settings in force, terrain_file among them, stay as they were."""
    path = bad_terrain_files(tmp_path)[kind]
    with paused_in_its_thread(loops) as (loop, ports):
        refusal = loop.refusal({"terrain_file": str(path)})
        assert refusal is not None and refusal.startswith(
            "refused: " + reason.format(path=path)), refusal
        assert loop.refusal({"friction": 0.5}) is None   # the old values are still in force
        loop.apply({"friction": 0.5})
        ok, message = loop.reset()
        assert ok, message
        assert ports.settings[-1]["terrain_file"] == ""
        assert ports.settings[-1]["world"]["friction"] == 0.5


def test_the_reset_builds_the_terrain_file_as_read_when_it_was_set(loops, tmp_path):
    """The file is read once, when terrain_file is set: a reset builds that terrain even if
    the file was rewritten (or removed) since; setting terrain_file again reads it again."""
    path = tmp_path / "terrain.json"
    Terrain.generate(TerrainSpec(rugosity=0.2, seed=4)).save(path)
    with paused_in_its_thread(loops) as (loop, ports):
        changes = {"terrain_file": str(path)}
        assert loop.refusal(changes) is None
        loop.apply(changes)
        Terrain.generate(TerrainSpec(rugosity=0.1, seed=7)).save(path)   # rewritten
        assert loop.refusal({"friction": 0.5}) is None
        loop.apply({"friction": 0.5})              # another change keeps the terrain read
        ok, message = loop.reset()
        assert ok and "R_g = 0.2, seed 4, friction 0.5" in message, message
        path.unlink()
        ok, message = loop.reset()                 # the same terrain again, file or not
        assert ok and "R_g = 0.2, seed 4" in message, message
        Terrain.generate(TerrainSpec(rugosity=0.1, seed=7)).save(path)
        assert loop.refusal(changes) is None       # set again, to the same path: read again
        loop.apply(changes)
        ok, message = loop.reset()
        assert ok and "R_g = 0.1, seed 7" in message, message
        assert ports.settings[-1]["terrain_file"] == str(path)


def test_a_paused_loop_stands_still_and_repeats_the_clock(loops):
    with paused_in_its_thread(loops) as (loop, ports):
        wait_until(lambda: len(ports.clocks) > 3, 10, "repeated /clock messages")
        assert set(ports.clocks) == {0} and loop.session.control_steps == 0
        loop.resume()
        wait_until(lambda: loop.session.control_steps > 0, 10, "steps after resume")


def test_a_reset_the_loop_does_not_take_in_time_is_withdrawn_and_never_carried_out(
        loops, monkeypatch):
    """reset() used to reply "the simulation is not running" after RESET_TIMEOUT and leave
    the request queued, so the loop carried it out later. Here the loop has not started
    when the (zero) wait ends: the request is withdrawn, and the loop, once it runs, never
    resets the world."""
    monkeypatch.setattr(bridge_loop, "RESET_TIMEOUT", 0.0)
    ports = Ports(commanders=0)
    loop = bridge(ports, pacing="fast", wait_for_commander=False, max_sim_time=0.02)
    loops.append(loop)
    assert loop.reset() == (False, "reset withdrawn, world unchanged: the physics loop "
                                   "did not take the request within 0 s")
    loop.run()
    assert len(ports.settings) == 1                       # the start's, no reset's
    assert not any(line.startswith("world reset") for line in ports.infos), ports.infos
    assert ports.summaries[-1]["outcome"] == "completed"


def test_a_reset_still_building_when_the_wait_ends_says_so_and_completes(loops,
                                                                          monkeypatch):
    """The loop has taken the request and is building the world (held here until the
    reply is given) when the wait ends: the reply says the reset is in progress, a success,
    not "not running"; the build then completes, once."""
    with paused_in_its_thread(loops) as (loop, ports):
        building, release = threading.Event(), threading.Event()
        build = loop.session.reset

        def slow_build(config, terrain):
            building.set()
            release.wait(10)
            build(config, terrain)

        monkeypatch.setattr(loop.session, "reset", slow_build)
        request = loop.request_reset()
        assert building.wait(10), "the loop did not take the request"
        assert request.reply(0) == (True, "reset in progress: the new world is still being "
                                          "built after 0 s; sim_settings is republished "
                                          "when the new trial starts")
        release.set()
        ok, message = request.reply(10)
        assert ok and message.startswith("world reset at t = "), message
        assert len(ports.settings) == 2
        assert [line for line in ports.infos if line.startswith("world reset")] == [message]


def test_only_a_loop_that_has_ended_is_not_running(loops):
    """A request still queued when the loop ends, and one made after, are answered "not
    running" at once (not after RESET_TIMEOUT), and never carried out."""
    ports = Ports(commanders=0)
    loop = bridge(ports, pacing="fast", wait_for_commander=False)
    loops.append(loop)
    queued = loop.request_reset()
    ports.alive = False                   # shut down before the loop took the request
    loop.run()
    not_running = (False, "the simulation is not running (its physics loop has ended)")
    assert queued.reply(0) == not_running
    assert loop.reset() == not_running
    assert len(ports.settings) == 1
