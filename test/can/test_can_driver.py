"""The driver core against the actuator emulator on python-can ``virtual`` buses, on
simulated time: frames byte-exact, replies to joint states, limits, watchdog, E-stop, every
fault survived and reported, recovery after bus-off and failing sends."""
import math
import re
import uuid
from dataclasses import replace
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus
import pytest

from mt_robot.can.bus import BusConfig, BusOpenError, open_bus
from mt_robot.can.diagnostics import Level
from mt_robot.can.driver import (Driver, DriverSettings, EstopLatched, EstopReport,
                                 EstopReset, JointMode)
from mt_sim_bridge.standins.emulator import RobotEmulator
from mt_robot.can.link import BusLink, LinkState
from mt_robot.can.protocol import PROTOCOLS, Command, MitCodec, special_frame
from mt_robot.contract.description import load_robot
from mt_robot.contract.paramfile import ConfigError
from mt_robot.contract.paths import config_file
from test_support.simtime import SimTime

NEUTRAL = bytes.fromhex("7FFF7FF0000007FF")
EXIT = bytes.fromhex("FFFFFFFFFFFFFFFD")
ENTER = bytes.fromhex("FFFFFFFFFFFFFFFC")


class Rig:
    """Driver + emulated robot + one observer bus per channel, on simulated time."""

    def __init__(self, n_modules=2, robot_config=None, settings=DriverSettings(),
                 opener=open_bus, positions=None, stopping=lambda: False,
                 **emulator_options):
        self.robot = load_robot(n_modules, robot_config)
        self.names = self.robot.joint_names
        self.time = SimTime()
        buses = sorted({joint.actuator.bus for joint in self.robot.joints})
        self.configs = {bus: BusConfig(bus, "virtual", f"drv-{uuid.uuid4().hex}")
                        for bus in buses}
        self._emulator_buses = [can.Bus(interface="virtual", channel=c.channel)
                                for c in self.configs.values()]
        self.emulator = RobotEmulator(self.robot.joints, dict(zip(buses, self._emulator_buses)),
                                      positions=positions, clock=self.time,
                                      **emulator_options)
        self.observers = {bus: can.Bus(interface="virtual", channel=config.channel)
                          for bus, config in self.configs.items()}
        self.time.pollers.append(self.emulator.poll)
        self.driver = Driver(self.robot.joints, self.configs, settings, opener=opener,
                             clock=self.time, sleep=self.time.sleep, stopping=stopping)
        self.codecs = {joint.name: MitCodec(joint.actuator.motor) for joint in self.robot.joints}

    @property
    def ids(self) -> list[int]:
        """The motor ids in joint order (one bus)."""
        return [joint.actuator.motor_id for joint in self.robot.joints]

    def index(self, name: str) -> int:
        return self.names.index(name)

    @property
    def period(self) -> float:
        return 1.0 / self.driver.settings.rate_hz

    def start(self) -> "Rig":
        self.driver.open()
        assert self.driver.probe(0.1) == []
        assert self.driver.enable(0.1) == []
        self.sent()
        return self

    def command(self, position: float | dict, names=None) -> None:
        if isinstance(position, dict):
            names, positions = list(position), list(position.values())
        else:
            names = names or self.names
            positions = [position] * len(names)
        result = self.driver.set_commands(names, positions)
        assert not result.rejected and not result.error

    def cycle(self, count: int = 1, position=None) -> None:
        for _ in range(count):
            if position is not None:
                self.command(position)
            self.time.now += self.period
            self.driver.cycle()
            self.emulator.poll()

    def sent(self, bus: str = "can0") -> list[can.Message]:
        """Frames the driver sent on ``bus`` since the last call (replies filtered out)."""
        frames = []
        while (msg := self.observers[bus].recv(timeout=0.0)) is not None:
            if not msg.is_error_frame and msg.arbitration_id != 0:
                frames.append(msg)
        return frames

    def commands(self, joint: str, frames) -> list[Command]:
        motor_id = self.robot.joint(joint).actuator.motor_id
        return [self.codecs[joint].unpack(bytes(f.data)) for f in frames
                if f.arbitration_id == motor_id and special_frame(f.data) is None]

    def status(self, name: str):
        return next(s for s in self.driver.diagnostics() if s.name == f"can_driver: {name}")

    def close(self) -> None:
        self.driver.close()
        for bus in [*self._emulator_buses, *self.observers.values()]:
            bus.shutdown()


@pytest.fixture
def rig():
    made = []

    def make(**kwargs) -> Rig:
        made.append(Rig(**kwargs))
        return made[-1]

    yield make
    for r in made:
        r.close()


def values(status) -> dict:
    return dict(status.values)


def test_one_byte_exact_frame_per_actuator_per_cycle(rig):
    r = rig().start()
    r.cycle(position={"leg_0_left_lift": 0.05})
    frames = r.sent()
    assert [f.arbitration_id for f in frames] == r.ids
    # p 0.05 -> 0x8082, v 0 -> 0x7FF, kp 20 -> 0x0A3, kd 0.5 -> 0x199, t 0 -> 0x7FF
    assert bytes(frames[0].data) == bytes.fromhex("80827FF0A31997FF")
    r.cycle(3)
    assert [f.arbitration_id for f in r.sent()] == r.ids * 3


def test_probe_and_replies_become_joint_states(rig):
    start = {"leg_0_left_lift": 0.3, "body_0_yaw": -0.2}
    r = rig(positions=start)
    r.driver.open()
    assert r.driver.probe(0.1) == []
    positions, _, _ = r.driver.joint_states()
    assert positions[r.index("leg_0_left_lift")] == pytest.approx(0.3, abs=1e-3)
    assert positions[r.index("body_0_yaw")] == pytest.approx(-0.2, abs=1e-3)
    assert r.driver.enable(0.1) == []
    r.cycle(150, position=0.2)
    positions, velocities, efforts = r.driver.joint_states()
    n = len(r.names)
    assert positions == pytest.approx([0.2] * n, abs=2e-3)
    assert velocities == pytest.approx([0.0] * n, abs=0.05)
    assert efforts == pytest.approx([0.0] * n, abs=0.1)


def test_joint_states_are_nan_before_any_reply(rig):
    r = rig()
    positions, velocities, efforts = r.driver.joint_states()
    assert all(math.isnan(x) for x in positions + velocities + efforts)


def test_rate_limit_moves_the_setpoint_smoothly(rig):
    r = rig(settings=DriverSettings(rate_limit=50.0)).start()   # joint limits are lower
    r.cycle(30, position={"leg_0_left_lift": 0.9, "body_0_yaw": 0.7})
    frames = r.sent()
    for joint, limit, target in (("leg_0_left_lift", 10.0, 0.9), ("body_0_yaw", 8.0, 0.7)):
        commands = r.commands(joint, frames)
        setpoints = [c.position for c in commands]
        steps = [b - a for a, b in zip(setpoints, setpoints[1:])]
        assert max(steps) <= limit / 150.0 + 1e-3
        assert setpoints[-1] == pytest.approx(target, abs=1e-3)
        assert commands[0].velocity == pytest.approx(limit, abs=0.03)   # slewing
        assert commands[-1].velocity == pytest.approx(0.0, abs=0.03)    # arrived
        # the velocity sent is the setpoint's next move: never more than the distance left
        # per cycle (full rate before a last, partial step overshot for a cycle)
        for command in commands:
            assert abs(command.velocity) <= abs(target - command.position) * 150.0 + 0.03


def test_a_followed_command_is_carried_along_its_velocity_from_its_stamp(rig):
    joint = "body_0_yaw"   # limits -0.8..0.8 rad
    r = rig().start()
    r.cycle(40, position={joint: 0.1})
    r.sent()
    # stamped 20 ms before it arrives: at each cycle the target is 0.5 rad/s further along
    # from the stamp, up to max_extrapolation (0.05 s) past it
    r.driver.set_commands([joint], [0.1], [0.5], age=0.02)
    r.cycle(12)
    setpoints = [c.position for c in r.commands(joint, r.sent())]
    assert setpoints == pytest.approx(
        [0.1 + 0.5 * min(0.02 + k * r.period, 0.05) for k in range(1, 13)], abs=1e-3)
    for _ in range(20):   # never past the joint's limit
        r.driver.set_commands([joint], [0.79], [0.5], age=0.02)
        r.cycle()
    assert r.commands(joint, r.sent())[-1].position == pytest.approx(0.8, abs=1e-3)
    r.cycle(20, position={joint: 0.1})
    r.sent()
    r.driver.set_commands([joint], [0.1], [0.5], age=-1.0)    # a stamp from the future
    r.cycle(12)
    setpoints = [c.position for c in r.commands(joint, r.sent())]
    assert setpoints[-1] == pytest.approx(0.1 + 0.5 * 0.05, abs=1e-3)   # from its arrival
    assert setpoints[3] == pytest.approx(0.1 + 0.5 * 4 * r.period, abs=1e-3)


def test_the_velocity_sent_is_that_of_the_target(rig):
    """The commanded velocity goes out only while the target moves along it: the motor adds
    kd * velocity, which pushed a joint at its limit past it (to 1.0 rad for a command of
    0.8 rad at 8 rad/s against the 0.8 rad limit) and a joint past a target that had
    stopped, until command_timeout."""
    joint = "body_0_yaw"   # limits -0.8..0.8 rad
    r = rig().start()
    r.cycle(40, position={joint: 0.79})
    r.sent()
    for _ in range(10):   # at the upper limit, moving outwards: no push
        r.driver.set_commands([joint], [0.8], [2.0])
        r.cycle()
    assert [c.velocity for c in r.commands(joint, r.sent())[-5:]] == \
        pytest.approx([0.0] * 5, abs=0.03)
    for _ in range(10):   # at the limit, moving back inwards: the commanded velocity
        r.driver.set_commands([joint], [0.8], [-2.0])
        r.cycle()
    assert r.commands(joint, r.sent())[-1].velocity == pytest.approx(-2.0, abs=0.03)
    r.cycle(40, position={joint: 0.1})
    r.sent()
    r.driver.set_commands([joint], [0.1], [0.5])   # one command, then none (timeout 0.1 s)
    r.cycle(13)
    commands = r.commands(joint, r.sent())
    assert [c.velocity for c in commands[:7]] == pytest.approx([0.5] * 7, abs=0.03)
    # the target stops 0.05 s (7.5 cycles) after the stamp: so does its velocity
    assert [c.velocity for c in commands[8:]] == pytest.approx([0.0] * 5, abs=0.03)
    assert r.driver.channels[r.index(joint)].mode == JointMode.FOLLOW


def test_no_feed_forward_torque_pushes_a_joint_past_its_limit(rig):
    """A torque pointing past the limit the setpoint is at was sent as given: 25 N*m at the
    yaw's 0.8 rad limit held the emulated joint at 0.8 + t / kp = 2.06 rad. It is dropped
    there; pointing back inwards, or away from any limit, it goes out as commanded."""
    joint = "body_0_yaw"   # limits -0.8..0.8 rad, effort 25 N*m
    r = rig().start()
    r.cycle(60, position={joint: 0.8})
    r.sent()
    for torque in (25.0, -5.0):
        for _ in range(5):
            r.driver.set_commands([joint], [0.8], [], [torque])
            r.cycle()
        assert r.commands(joint, r.sent())[-1].torque == pytest.approx(
            0.0 if torque > 0 else torque, abs=0.02)
    r.cycle(100, position={joint: 0.8})
    for _ in range(200):
        r.driver.set_commands([joint], [0.8], [], [25.0])
        r.cycle()
    assert r.driver.channels[r.index(joint)].feedback.position <= 0.8 + 1e-3
    r.cycle(60, position={joint: 0.2})
    r.sent()
    r.driver.set_commands([joint], [0.2], [], [3.0])
    r.cycle()
    assert r.commands(joint, r.sent())[-1].torque == pytest.approx(3.0, abs=0.02)


def test_an_actuator_back_from_silence_is_put_in_motor_mode_again(rig):
    """Silent for stale_cycles, then replying again: it may have rebooted into rest mode
    (an MIT reply does not say). It was never sent enter motor mode again: it followed
    nothing, at diagnostics level OK. Now it is, and the move commanded after is made."""
    joint = "body_0_yaw"
    r = rig(settings=DriverSettings(stale_cycles=3)).start()
    r.cycle(20, position={joint: 0.3})
    actuator = r.emulator.actuator(joint)
    actuator.faults.silent = True
    r.cycle(10, position={joint: 0.3})
    actuator.motor_mode, actuator.command = False, None   # power back: firmware in rest mode
    actuator.faults.silent = False
    r.sent()
    r.cycle(150, position={joint: 0.6})
    motor_id = r.robot.joint(joint).actuator.motor_id
    enters = [f for f in r.sent() if f.arbitration_id == motor_id
              and special_frame(f.data) == "enter"]
    assert len(enters) == 1 and actuator.motor_mode
    channel = r.driver.channels[r.index(joint)]
    assert channel.feedback.position == pytest.approx(0.6, abs=0.02)
    assert r.status(joint).level is Level.OK


def test_no_extrapolation_holds_the_commanded_position(rig):
    joint = "body_0_yaw"
    r = rig(settings=DriverSettings(max_extrapolation=0.0)).start()
    r.cycle(40, position={joint: 0.1})
    r.driver.set_commands([joint], [0.1], [0.5], age=0.02)
    r.cycle(12)
    commands = r.commands(joint, r.sent())[-12:]
    assert [c.position for c in commands] == pytest.approx([0.1] * 12, abs=1e-3)
    assert [c.velocity for c in commands] == pytest.approx([0.5] * 12, abs=0.03)   # 12 bits


def test_bad_commands_are_rejected_per_joint_and_counted(rig):
    r = rig().start()
    r.cycle(position=0.1)
    result = r.driver.set_commands(
        ["leg_0_left_lift", "leg_0_right_lift", "body_0_yaw", "leg_1_left_lift", "nope"],
        [math.nan, 0.5, 2.0, 0.4, 0.0], [0.0, math.inf, 0.0, 0.0, 0.0])
    assert result.accepted == 1 and result.unknown == ("nope",)
    assert result.rejected == {"leg_0_left_lift": "not finite",
                               "leg_0_right_lift": "not finite",
                               "body_0_yaw": "position 2 outside [-0.8, 0.8]"}
    too_fast = r.driver.set_commands(["leg_1_right_lift"], [0.1], [11.0], [99.0])
    assert too_fast.rejected == {"leg_1_right_lift": "velocity 11 beyond 10.0"}
    strong = r.driver.set_commands(["leg_1_right_lift"], [0.1], [0.0], [99.0])
    assert strong.rejected == {"leg_1_right_lift": "effort 99 beyond 15.0"}
    lengths = r.driver.set_commands(["leg_0_left_lift", "body_0_yaw"], [0.1])
    assert "2 names but 1 positions" in lengths.error
    assert r.driver.bad_messages == 1 and r.driver.unknown_joints == 1
    r.sent()
    r.cycle(20)
    frames = r.sent()
    assert r.commands("leg_0_left_lift", frames)[-1].position == pytest.approx(0.1, abs=1e-3)
    assert r.commands("leg_1_left_lift", frames)[-1].position == pytest.approx(0.4, abs=1e-3)
    status = values(r.status("leg_0_left_lift"))
    assert status["rejected_commands"] == "1" and status["last_rejection"] == "not finite"
    assert values(r.status("leg_1_right_lift"))["rejected_commands"] == "2"


def test_watchdog_holds_with_damping_then_goes_limp_without_jumping(rig):
    settings = DriverSettings(command_timeout=0.1, limp_timeout=0.5, limp_kd=0.2)
    r = rig(settings=settings).start()
    r.cycle(60, position=0.3)
    last_command = r.driver.channels[0].command_time
    r.sent()
    timeline = []
    for _ in range(100):
        r.cycle()
        frame = r.commands("leg_0_left_lift", r.sent())[0]
        timeline.append((r.time.now - last_command, r.driver.channels[0].mode, frame))
    for age, mode, frame in timeline:
        if age <= 0.1:
            assert mode is JointMode.FOLLOW and frame.kp == pytest.approx(20.0, abs=0.2)
        elif age <= 0.5:
            assert mode is JointMode.HOLD and frame.kp == pytest.approx(20.0, abs=0.2)
            assert frame.velocity == pytest.approx(0.0, abs=0.02)
            assert frame.kd == pytest.approx(0.5, abs=0.01)
        else:
            assert mode is JointMode.LIMP and frame.kp == 0.0
            assert frame.kd == pytest.approx(0.2, abs=0.01)
        assert frame.position == pytest.approx(0.3, abs=5e-3)
    setpoints = [frame.position for _, _, frame in timeline]
    assert max(abs(b - a) for a, b in zip(setpoints, setpoints[1:])) < 1e-3   # never jumps
    assert {mode for _, mode, _ in timeline} == {JointMode.FOLLOW, JointMode.HOLD,
                                                 JointMode.LIMP}
    assert r.status("leg_0_left_lift").level is Level.WARN
    r.cycle(position=0.0)
    resumed = r.commands("leg_0_left_lift", r.sent())[0]
    # from the measured position the limp frames carried, at the rate limit
    assert resumed.position == pytest.approx(setpoints[-1] - 10.0 / 150.0, abs=1e-3)


def test_estop_within_one_cycle_and_latched(rig):
    r = rig().start()
    r.cycle(20, position=0.2)
    r.sent()
    r.driver.estop()
    frames = r.sent()
    n = len(r.names)
    assert [bytes(f.data) for f in frames] == [NEUTRAL] * n + [EXIT] * n
    assert [f.arbitration_id for f in frames] == r.ids * 2
    r.emulator.poll()
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)
    r.cycle(10, position=0.5)
    frames = r.sent()
    assert {bytes(f.data) for f in frames} == {EXIT} and len(frames) == 10 * n
    assert r.driver.channels[0].mode is JointMode.ESTOP
    assert r.driver.diagnostics()[0].message.startswith("E-stop latched")
    with pytest.raises(EstopLatched):
        r.driver.enable(0.1)
    assert r.driver.reset_estop(0.1).released
    assert [bytes(f.data) for f in r.sent()] == [ENTER] * n
    r.cycle()
    hold = r.commands("leg_0_left_lift", r.sent())[0]
    assert hold.position == pytest.approx(0.2, abs=2e-3) and hold.kp > 19.0
    assert all(r.emulator.actuator(name).motor_mode for name in r.names)
    assert r.driver.reset_estop(0.1).was_latched is False


def test_estop_while_disabled_latches_until_reset(rig):
    r = rig()
    r.driver.open()
    r.driver.estop()
    with pytest.raises(EstopLatched):
        r.driver.enable(0.1)
    assert r.driver.reset_estop(0.1).released
    assert r.driver.channels[0].mode is JointMode.DISABLED
    assert r.driver.enable(0.1) == []


def test_silent_actuator_goes_stale_limp_and_resyncs(rig):
    r = rig(settings=DriverSettings(stale_cycles=3)).start()
    r.cycle(30, position=0.2)
    yaw = r.emulator.actuator("body_0_yaw")
    yaw.faults.silent = True
    r.cycle(3, position=0.2)        # the first of them still reads the last reply
    channel = r.driver.channels[r.index("body_0_yaw")]
    assert not channel.stale
    r.cycle(1, position=0.2)
    assert channel.stale and channel.mode is JointMode.LIMP and channel.stale_events == 1
    status = r.status("body_0_yaw")
    assert status.level is Level.ERROR and status.message == "stale: no reply for 3 cycles"
    r.sent()
    r.cycle(5, position=0.4)
    frames = r.sent()
    assert all(c.kp == 0.0 for c in r.commands("body_0_yaw", frames))   # not pushed
    assert r.commands("leg_0_left_lift", frames)[-1].position == pytest.approx(0.4, abs=1e-3)
    yaw.faults.silent = False
    r.cycle(2, position=0.4)
    assert not channel.stale and channel.mode is JointMode.FOLLOW
    limp, first = r.commands("body_0_yaw", r.sent())   # still stale, then fresh
    assert limp.kp == 0.0
    assert first.position == pytest.approx(limp.position + 8.0 / 150.0, abs=1e-3)
    assert r.status("body_0_yaw").level is Level.OK


def test_missing_actuator_is_named_at_probe_and_enable(rig):
    r = rig()
    r.emulator.actuator("body_0_yaw").faults.silent = True
    r.driver.open()
    assert r.driver.probe(0.05) == [label(r, "body_0_yaw")]
    assert r.driver.enable(0.05) == [label(r, "body_0_yaw")]
    assert not r.driver.enabled
    r.emulator.poll()
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)
    n = len(r.names)
    assert [bytes(f.data) for f in r.sent()][-n:] == [EXIT] * n
    r.cycle(3)
    assert r.sent() == []


def test_error_code_and_temperature_by_name(rig):
    r = rig().start()
    r.emulator.actuator("leg_1_left_lift").faults.error_code = 2
    r.emulator.actuator("leg_1_left_lift").temperature = 64.0
    r.cycle(3, position=0.1)
    status = r.status("leg_1_left_lift")
    assert status.level is Level.ERROR and status.message == "error 2: over-current"
    assert values(status)["error"] == "over-current"
    assert values(status)["temperature_c"] == "64.0000"
    assert values(r.status("leg_0_left_lift"))["error"] == "no fault"


def test_short_replies_report_no_temperature(rig):
    r = rig(reply_length=6).start()
    r.cycle(3, position=0.1)
    status = values(r.status("leg_0_left_lift"))
    assert status["error"] == "not reported" and status["temperature_c"] == ""


def test_dropped_and_delayed_replies_are_survived_and_reported(rig):
    r = rig(settings=DriverSettings(stale_cycles=8)).start()
    r.emulator.actuator("leg_0_left_lift").faults.drop_rate = 0.2
    r.emulator.actuator("leg_0_right_lift").faults.reply_delay = 0.02   # 3 cycles
    replies = [channel.replies for channel in (r.driver.channels[r.index("leg_0_left_lift")],
                                               r.driver.channels[r.index("leg_0_right_lift")])]
    r.cycle(300, position=0.25)
    assert len(r.sent()) == 300 * len(r.names)          # one frame each, every cycle
    dropped = r.driver.channels[r.index("leg_0_left_lift")]
    delayed = r.driver.channels[r.index("leg_0_right_lift")]
    assert 180 < dropped.replies - replies[0] < 280
    assert 300 - 5 <= delayed.replies - replies[1] <= 300 - 2   # 3 cycles in flight
    for channel in (dropped, delayed):
        assert channel.feedback.position == pytest.approx(0.25, abs=3e-3)
    assert not delayed.stale and r.status("leg_0_right_lift").level is Level.OK


def test_corrupt_and_garbage_frames_are_counted_and_dropped(rig):
    r = rig().start()
    corrupt = r.emulator.actuator("leg_1_right_lift")
    corrupt.faults.corrupt_rate = 1.0
    r.cycle(30, position=0.15)
    counters = r.driver.links["can0"].counters
    # every corrupted reply but the last one (still in flight) has been read and counted
    assert counters.malformed + counters.unexpected == corrupt.replies - 2 - 1
    assert counters.malformed > 0 and counters.unexpected > 0
    assert r.driver.channels[r.index("leg_1_right_lift")].stale
    r.emulator.emulators["can0"].send_garbage(200)
    r.cycle(5, position=0.15)
    assert counters.malformed + counters.unexpected == corrupt.replies - 3 + 200
    positions, _, _ = r.driver.joint_states()
    others = [p for name, p in zip(r.names, positions) if name != "leg_1_right_lift"]
    assert others == pytest.approx([0.15] * len(others), abs=3e-3)
    bus = values(r.status("bus can0"))
    assert int(bus["malformed_frames"]) + int(bus["unexpected_frames"]) == \
        counters.malformed + counters.unexpected


def test_bus_off_is_reported_and_recovered_without_restart(rig):
    r = rig(settings=DriverSettings(stale_cycles=3)).start()
    r.cycle(20, position=0.1)
    r.emulator.emulators["can0"].bus_off(0.2)
    r.cycle()
    link = r.driver.links["can0"]
    assert link.state is LinkState.BACKOFF and link.counters.bus_off == 1
    status = r.status("bus can0")
    assert status.level is Level.ERROR and "bus-off" in status.message
    r.sent()
    r.cycle(2, position=0.1)
    assert r.sent() == []                                # nothing sent while backing off
    r.cycle(10, position=0.1)
    assert link.state is LinkState.RECOVERING
    assert r.status("bus can0").level is Level.WARN
    assert all(channel.stale for channel in r.driver.channels)
    r.cycle(60, position=0.3)
    assert link.state is LinkState.UP and link.counters.recoveries == 1
    assert not any(channel.stale for channel in r.driver.channels)
    assert r.driver.joint_states()[0] == pytest.approx([0.3] * len(r.names), abs=3e-3)


class FlakyVirtualBus(VirtualBus):
    """A virtual bus whose sends fail while ``failing`` is set."""

    failing = False

    def send(self, msg, timeout=None):
        if FlakyVirtualBus.failing:
            raise can.CanOperationError("No buffer space available")
        super().send(msg, timeout)


def test_failing_sends_back_off_doubling_and_recover(rig):
    opened = []

    def opener(config):
        opened.append(FlakyVirtualBus(channel=config.channel))
        return opened[-1]

    r = rig(opener=opener, settings=DriverSettings(backoff_initial=0.02)).start()
    link = r.driver.links["can0"]
    FlakyVirtualBus.failing = True
    try:
        r.cycle(position=0.1)
        assert link.state is LinkState.BACKOFF and link.counters.send_errors == 1
        delays = []
        for _ in range(60):
            retry_at = link.retry_at
            r.cycle(position=0.1)
            if link.retry_at != retry_at:
                delays.append(round(link.retry_at - r.time.now, 3))
        assert delays[:3] == [0.04, 0.08, 0.16]
        assert "No buffer space available" in values(r.status("bus can0"))["last_error"]
    finally:
        FlakyVirtualBus.failing = False
    r.cycle(60, position=0.1)
    assert link.state is LinkState.UP and link.counters.recoveries == 1
    assert len(opened) == 1 + link.counters.send_errors
    assert r.driver.joint_states()[0] == pytest.approx([0.1] * len(r.names), abs=3e-3)


class OSErrorBus(VirtualBus):
    """A virtual bus whose interface raises OSError itself, as a plugin may (python-can's
    own wrap it in CanOperationError)."""

    failing = False

    def send(self, msg, timeout=None):
        if OSErrorBus.failing:
            raise OSError(105, "No buffer space available")
        super().send(msg, timeout)

    def _recv_internal(self, timeout):
        if OSErrorBus.failing:
            raise OSError(100, "Network is down")
        return super()._recv_internal(timeout)


def test_an_interface_error_that_is_not_a_can_error_takes_the_bus_down(rig):
    """An OSError from send or recv escaped the cycle every cycle (the link still up) and
    the E-stop after latching; it is a bus failure like any other."""
    r = rig(opener=lambda config: OSErrorBus(channel=config.channel)).start()
    link = r.driver.links["can0"]
    OSErrorBus.failing = True
    try:
        r.cycle(position=0.1)
        assert link.state is LinkState.BACKOFF
        assert link.counters.receive_errors == 1 and "Network is down" in link.last_error
        report = r.driver.estop()
        assert r.driver.estopped and report.unsent
    finally:
        OSErrorBus.failing = False


def test_unopenable_bus_fails_open_and_retries_in_back_off(rig):
    calls = []

    def opener(config):
        calls.append(config.name)
        if len(calls) > 1:
            raise BusOpenError(f"bus {config.name}: cannot open virtual channel: unplugged")
        return open_bus(config)

    r = rig(opener=opener).start()
    link = r.driver.links["can0"]
    r.emulator.emulators["can0"].bus_off(0.05)
    r.cycle(10, position=0.1)
    assert link.state is LinkState.BACKOFF and "unplugged" in link.last_error
    assert len(calls) > 2
    with pytest.raises(BusOpenError, match="unplugged"):
        Driver(r.robot.joints, r.configs, opener=opener).open()


def test_disable_leaves_every_actuator_at_rest(rig):
    r = rig(settings=DriverSettings(limp_kd=0.3)).start()
    r.cycle(10, position=0.2)
    r.sent()
    r.driver.disable()
    frames = r.sent()
    n = len(r.names)
    assert [bytes(f.data) for f in frames[n:]] == [EXIT] * n
    assert all(c.kp == 0.0 and c.kd == pytest.approx(0.3, abs=0.01)
               for c in r.commands("leg_0_left_lift", frames[:n]))
    r.emulator.poll()
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)
    r.cycle(3)
    assert r.sent() == [] and r.driver.channels[0].mode is JointMode.DISABLED


def three_bus_robot(tmp_path: Path) -> Path:
    text = config_file("robot.yaml").read_text()
    text = text.replace("buses: [can0]", "buses: [can0, can1, can2]")
    text = re.sub(r"joints_per_bus: \d+", "joints_per_bus: 2", text)
    path = tmp_path / "robot.yaml"
    path.write_text(text)
    return path


def test_several_buses(rig, tmp_path):
    r = rig(robot_config=three_bus_robot(tmp_path)).start()
    r.cycle(60, position=0.2)
    ids = {bus: sorted({f.arbitration_id for f in r.sent(bus)}) for bus in r.configs}
    assert ids == {bus: sorted(j.actuator.motor_id for j in r.robot.joints
                               if j.actuator.bus == bus) for bus in ("can0", "can1", "can2")}
    assert ids["can0"] == ids["can1"] == [1, 2]           # ids count from 1 on every bus
    assert r.driver.joint_states()[0] == pytest.approx([0.2] * len(r.names), abs=3e-3)
    statuses = r.driver.diagnostics()
    names = [s.name for s in statuses]
    assert names[:4] == ["can_driver", "can_driver: bus can0", "can_driver: bus can1",
                         "can_driver: bus can2"]
    assert len(names) == 4 + len(r.names)
    bus = values(statuses[2])
    sent, received = int(bus["frames_sent"]), int(bus["frames_received"])
    assert sent > 100 and sent - 2 <= received <= sent    # the last replies in flight
    assert float(bus["load_percent"]) > 0.0


def test_live_settings_and_their_checks(rig):
    r = rig().start()
    r.driver.update(replace(r.driver.settings, kp=5.0, backoff_max=2.0))
    r.cycle(position=0.1)
    assert r.commands("leg_0_left_lift", r.sent())[0].kp == pytest.approx(5.0, abs=0.15)
    assert r.driver.links["can0"].backoff_max == 2.0
    for bad, message in ((dict(limp_timeout=0.1), "limp_timeout 0.1 must be greater than "
                          "command_timeout 0.1"),
                         (dict(command_timeout=0.001), "shorter than one cycle"),
                         (dict(backoff_initial=3.0), "backoff_max 1.0 must be at least")):
        with pytest.raises(ValueError, match=message):
            r.driver.update(replace(DriverSettings(), **bad))
    assert r.driver.settings.kp == 5.0


def test_configuration_errors(rig, monkeypatch):
    r = rig()
    with pytest.raises(ConfigError, match="bus 'can0' has no configuration"):
        Driver(r.robot.joints, {})

    class OtherFamily(MitCodec):
        family = "other"

    monkeypatch.setitem(PROTOCOLS, "other", OtherFamily)
    joints = list(r.robot.joints)
    motor = replace(joints[0].actuator.motor, protocol="other")
    joints[0] = replace(joints[0], actuator=replace(joints[0].actuator, motor=motor))
    with pytest.raises(ConfigError, match=r"several protocols \['mit', 'other'\]"):
        Driver(joints, r.configs)
    single = Driver(joints[:1], r.configs)          # a new family needs no driver change
    assert isinstance(single.channels[0].codec, OtherFamily)



@pytest.mark.parametrize("reply_id", [1, 6, 0x800, -1, 2.0, True])
def test_a_reply_id_an_actuator_listens_on_or_not_11_bit_is_refused(rig, reply_id):
    """Replies on an actuator's own id would reach it as commands."""
    r = rig()
    with pytest.raises(ConfigError, match=re.escape(
            f"reply_id = {reply_id!r} is not allowed; expected an 11-bit CAN id (0 to 2047) "
            "that is no actuator's motor id (in use: 1-6)")):
        Driver(r.robot.joints, r.configs, reply_id=reply_id)
    assert Driver(r.robot.joints, r.configs, reply_id=7).channels[0].codec.reply_id == 7

def test_command_to_frame_latency_is_measured(rig):
    r = rig().start()
    r.cycle(3, position=0.1)                       # each command waits one cycle
    assert list(r.driver.latencies) == pytest.approx([r.period] * 3)
    r.cycle(2)                                     # no new command: no sample
    assert len(r.driver.latencies) == 3
    status = values(r.driver.diagnostics()[0])
    assert float(status["command_to_frame_p50_ms"]) == pytest.approx(1000 * r.period, abs=1e-3)


def handshake_frames(r: Rig, kind: bytes, bus: str = "can0") -> dict[int, int]:
    """How many ``kind`` frames (enter/exit motor mode) each motor id was sent."""
    counts: dict[int, int] = {}
    for frame in r.sent(bus):
        if bytes(frame.data) == kind:
            counts[frame.arbitration_id] = counts.get(frame.arbitration_id, 0) + 1
    return counts


def label(r: Rig, name: str) -> str:
    """How the driver names joint ``name``'s actuator."""
    actuator = r.robot.joint(name).actuator
    return f"{name} (bus {actuator.bus}, id {actuator.motor_id})"


def lossy(r: Rig, rate: float) -> None:
    """Frames to every emulated actuator are lost at ``rate`` (seeded: the same each run)."""
    for name in r.names:
        r.emulator.actuator(name).faults.drop_rate = rate


def test_handshakes_are_sent_once_to_actuators_that_answer(rig):
    r = rig()
    r.driver.open()
    assert r.driver.probe(0.5) == []
    ids = [joint.actuator.motor_id for joint in r.robot.joints]
    assert handshake_frames(r, EXIT) == {motor_id: 1 for motor_id in ids}
    assert r.driver.enable(0.5) == []
    assert handshake_frames(r, ENTER) == {motor_id: 1 for motor_id in ids}


def test_handshakes_are_retried_within_the_probe_timeout(rig):
    r = rig()
    lossy(r, 0.5)
    r.driver.open()
    assert r.driver.probe(0.5) == []
    assert r.driver.enable(0.5) == []
    assert all(r.emulator.actuator(name).motor_mode for name in r.names)
    retried = handshake_frames(r, ENTER)
    assert max(retried.values()) > 1                    # lost frames were sent again


def test_a_silent_actuator_is_retried_until_the_timeout_then_named(rig):
    r = rig()
    r.emulator.actuator("body_0_yaw").faults.silent = True
    r.driver.open()
    start = r.time.now
    assert r.driver.probe(0.2) == [label(r, "body_0_yaw")]
    assert r.time.now - start == pytest.approx(0.2, abs=0.01)
    counts = handshake_frames(r, EXIT)
    assert counts.pop(r.robot.joint("body_0_yaw").actuator.motor_id) > 2 and set(counts.values()) == {1}   # only the silent one again


def test_reset_estop_confirms_every_actuator_through_frame_loss(rig):
    r = rig().start()
    r.cycle(20, position=0.2)
    r.driver.estop()
    r.cycle(3)
    lossy(r, 0.5)
    reset = r.driver.reset_estop(0.5)
    assert reset.was_latched and reset.missing == () and not r.driver.estopped
    assert all(r.emulator.actuator(name).motor_mode for name in r.names)
    lossy(r, 0.0)
    r.cycle()
    hold = r.commands("leg_0_left_lift", r.sent())[-1]
    assert hold.position == pytest.approx(0.2, abs=2e-3) and hold.kp > 19.0


def test_reset_estop_keeps_it_latched_and_names_an_actuator_that_never_confirms(rig):
    r = rig().start()
    r.cycle(20, position=0.2)
    r.driver.estop()
    r.emulator.poll()                                    # every actuator out of motor mode
    r.emulator.actuator("body_0_yaw").faults.silent = True
    reset = r.driver.reset_estop(0.1)
    assert reset.was_latched and reset.missing == (label(r, "body_0_yaw"),)
    assert r.driver.estopped
    r.emulator.poll()
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)
    r.sent()
    r.cycle(3, position=0.5)
    assert {bytes(f.data) for f in r.sent()} == {EXIT}    # nobody got a stiff command
    status = r.driver.diagnostics()[0]
    assert status.level is Level.ERROR
    assert f"no reply to enter motor mode from {label(r, 'body_0_yaw')}" in status.message
    r.emulator.actuator("body_0_yaw").faults.silent = False
    assert r.driver.reset_estop(0.1).missing == () and not r.driver.estopped
    assert r.driver.diagnostics()[0].level is Level.OK


def test_reset_estop_while_disabled_sends_nothing(rig):
    r = rig()
    r.driver.open()
    r.driver.estop()
    r.sent()
    reset = r.driver.reset_estop(0.1)
    assert reset.was_latched and reset.missing == () and r.sent() == []
    assert r.driver.reset_estop(0.1).was_latched is False


def test_estop_reports_what_reached_each_bus(rig, tmp_path):
    r = rig(robot_config=three_bus_robot(tmp_path))
    on_bus = {bus: [j.name for j in r.robot.joints if j.actuator.bus == bus]
              for bus in r.configs}
    closed = r.driver.estop()                            # nothing is open yet
    assert closed.sent == {bus: 0 for bus in r.configs}
    assert closed.unsent == on_bus
    assert closed.message() == ("E-stop latched, but zero gains and exit motor mode reached "
                                "no actuator: "
                                + "; ".join(f"bus {bus}: none of {len(names)} (closed)"
                                            for bus, names in on_bus.items()))
    r.driver.reset_estop(0.1)
    r.driver.open()
    r.driver.links["can1"].close()
    report = r.driver.estop()
    assert report.sent == {"can0": len(on_bus["can0"]), "can1": 0,
                           "can2": len(on_bus["can2"])}
    assert report.unsent == {"can1": on_bus["can1"]}
    assert report.message() == (
        f"E-stop latched, but zero gains and exit motor mode reached "
        f"{len(on_bus['can0']) + len(on_bus['can2'])} of {len(r.names)} actuators: "
        f"bus can0: all {len(on_bus['can0'])}; bus can1: none of {len(on_bus['can1'])} "
        f"(closed); bus can2: all {len(on_bus['can2'])}")
    assert int(values(r.status("bus can0"))["frames_sent"]) == 2 * len(on_bus["can0"])


def test_estop_that_reached_every_actuator_says_so(rig):
    r = rig().start()
    report = r.driver.estop()
    assert report.unsent == {}
    assert report.message() == (f"E-stop latched: zero gains and exit motor mode sent to "
                                f"all {len(r.names)} actuators (bus can0: all {len(r.names)})")


def estop_during_the_drain(r: Rig) -> None:
    """The E-stop is pressed at the handshake's first wait: in its drain, before its first
    frame (as the node's E-stop thread may)."""
    def press():
        r.time.pollers.remove(press)
        r.driver.estop()
    r.time.pollers.append(press)


def estop_once_entering(r: Rig) -> None:
    """The E-stop is pressed at the first wait after an actuator entered motor mode: the
    handshake's first frames are out, and it waits for the replies."""
    def press():
        if any(r.emulator.actuator(name).motor_mode for name in r.names):
            r.time.pollers.remove(press)
            r.driver.estop()
    r.time.pollers.append(press)   # after the emulator's own poll: it has seen the frames


def test_an_estop_during_the_reset_keeps_it_latched(rig):
    r = rig().start()
    r.driver.estop()
    r.cycle(2)
    r.sent()
    estop_once_entering(r)
    reset = r.driver.reset_estop(0.5)
    assert reset.was_latched and not reset.released and reset.missing == ()
    assert reset.message(0.5) == "E-stop still latched: a new E-stop came during the reset"
    assert r.driver.estopped
    r.emulator.poll()
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)
    assert max(handshake_frames(r, ENTER).values()) == 1   # no enter frame after the E-stop


def test_an_estop_during_enable_refuses_it(rig):
    r = rig()
    r.driver.open()
    estop_once_entering(r)
    with pytest.raises(EstopLatched, match="while entering motor mode"):
        r.driver.enable(0.5)
    r.emulator.poll()
    assert not r.driver.enabled
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)


@pytest.mark.parametrize("handshake", ["enable", "reset"])
def test_an_estop_before_the_handshakes_first_frame_sends_no_enter_frame(rig, handshake):
    """The E-stop's thread may press while enable or reset_estop drains old replies: no
    enter motor mode may follow the E-stop's exit frames (they did, 6 ms of motor mode)."""
    r = rig()
    r.driver.open()
    if handshake == "reset":
        r.driver.enable(0.1)
        r.driver.estop()
        r.cycle(2)
    r.sent()
    estop_during_the_drain(r)
    if handshake == "enable":
        with pytest.raises(EstopLatched, match="while entering motor mode"):
            r.driver.enable(0.5)
    else:
        assert not r.driver.reset_estop(0.5).released
    r.emulator.poll()
    assert handshake_frames(r, ENTER) == {} and r.driver.estopped
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)


def test_an_enable_interrupted_mid_handshake_sends_every_actuator_exit(rig):
    """Ctrl-C (KeyboardInterrupt) while enable waits for replies: the actuators that took
    the enter frame are sent exit motor mode before it propagates (they stayed in it: the
    driver was not enabled yet, so disable() at shutdown did nothing)."""
    r = rig()
    r.driver.open()
    r.emulator.actuator(r.names[0]).faults.silent = True   # the handshake keeps waiting
    def interrupt():
        if any(r.emulator.actuator(name).motor_mode for name in r.names):
            r.time.pollers.remove(interrupt)
            raise KeyboardInterrupt
    r.time.pollers.append(interrupt)
    with pytest.raises(KeyboardInterrupt):
        r.driver.enable(0.5)
    r.emulator.poll()
    assert not r.driver.enabled
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)


def test_reset_replies_name_the_outcome():
    assert EstopReset(False).message(0.5) == "E-stop was not latched"
    assert EstopReset(True, released=True).message(0.5) == "E-stop released"
    assert EstopReset(True, missing=("a (bus can0, id 1)", "b (bus can1, id 2)")).message(
        0.25) == ("E-stop still latched: no reply to enter motor mode within 0.25 s from "
                  "a (bus can0, id 1), b (bus can1, id 2); every actuator was sent exit "
                  "motor mode")


def test_estop_report_names_the_joints_a_bus_missed():
    report = EstopReport({"can0": 3, "can1": 1}, {"can1": ["leg_2_left_lift"]},
                         {"can1": "down: send failed: No buffer space available"})
    assert report.message() == (
        "E-stop latched, but zero gains and exit motor mode reached 4 of 5 actuators: "
        "bus can0: all 3; bus can1: 1 of 2, not leg_2_left_lift (down: send failed: No "
        "buffer space available)")


def test_replies_still_on_the_way_do_not_confirm_a_handshake(rig):
    """Replies to the E-stop's frames, 3 ms late, arrive once the reset has begun; they
    must not count as confirming its enter motor mode, which one actuator never got."""
    r = rig().start()
    r.cycle(5)
    for name in r.names:
        r.emulator.actuator(name).faults.reply_delay = 0.003
    r.driver.estop()
    r.cycle(5)   # E-stop cycles: their replies in flight
    deaf = r.names[0]
    r.emulator.actuator(deaf).faults.drop_rate = 1.0
    reset = r.driver.reset_estop(0.5)
    assert not reset.released and reset.missing == (label(r, deaf),)
    assert r.driver.estopped and not r.emulator.actuator(deaf).motor_mode


def test_a_bus_down_while_disabled_is_reopened_by_the_next_enable(rig):
    r = rig()
    r.driver.open()
    assert r.driver.probe(0.1) == []
    r.emulator.emulators["can0"].bus_off(0.05)   # just before enable, over in 50 ms
    assert r.driver.enable(0.5) == []
    assert r.driver.links["can0"].state is LinkState.UP


def test_a_reopened_bus_backs_off_from_the_start_again():
    """After six failed sends, cleanup and configure: the next failure waits
    backoff_initial again, not the sixth doubling."""
    link = BusLink(BusConfig("can0", "virtual", f"vcan-{uuid.uuid4().hex}"),
                   lambda config: FlakyVirtualBus(channel=config.channel), 0.02, 5.0)
    message = can.Message(arbitration_id=1, data=bytes(8), is_extended_id=False)
    FlakyVirtualBus.failing = True
    try:
        link.open(0.0)
        for k in range(6):
            link.service(100.0 * k)
            link.send(message, 100.0 * k)
        link.close()
        link.open(1000.0)
        link.send(message, 1000.0)
        assert link.state is LinkState.BACKOFF
        assert link.retry_at == pytest.approx(1000.02)
    finally:
        FlakyVirtualBus.failing = False
        link.close()


def test_a_handshake_ends_at_once_when_the_process_stops(rig):
    """SIGTERM (the driver's ``stopping``) while enable waits for a deaf actuator: it ends
    within a few ms, not at its 5 s timeout, and every actuator is sent exit motor mode."""
    stopping = []
    r = rig(stopping=lambda: bool(stopping))
    r.driver.open()
    r.emulator.actuator(r.names[0]).faults.silent = True
    def stop():
        if any(r.emulator.actuator(name).motor_mode for name in r.names):
            r.time.pollers.remove(stop)
            stopping.append(r.time.now)
    r.time.pollers.append(stop)
    start = r.time.now
    assert r.driver.enable(5.0) == [label(r, r.names[0])]
    assert r.time.now - stopping[0] < 0.01 and r.time.now - start < 0.1
    r.emulator.poll()
    assert not r.driver.enabled
    assert not any(r.emulator.actuator(name).motor_mode for name in r.names)


def test_a_failed_cycle_is_an_error_while_recent_and_counted_after():
    """One failure kept the cycle status at ERROR for the rest of the activation."""
    from mt_robot.can.diagnostics import cycle_status
    from mt_robot.can.runner import WINDOW, CycleRunner

    def step(now):
        if now == 1.0:
            raise RuntimeError("one bad cycle")
    runner = CycleRunner(step, 100.0)
    for k in range(WINDOW + 1):
        now = float(k)
        runner._step(now)
        runner.stats.record(now, 0.0, 0.001, 0.001, True)
        status = cycle_status(runner.stats)
        if k == 1:
            assert status.level is Level.ERROR and "1 failed cycles, last: RuntimeError: " \
                "one bad cycle" in status.message
    assert status.level is Level.OK and "1 failed cycles" in status.message
