"""The MIT-mode actuator emulator: firmware behaviour, servo dynamics, the plant hook and
every injectable fault, pumped by hand on simulated time."""
import uuid

import can
import pytest

from mt_robot.can.bus import ERR_BUS_OFF, ERR_RESTARTED
from mt_sim_bridge.standins.emulator import GARBAGE_IDS, ActuatorEmulator, EmulatedActuator
from mt_sim_bridge.standins.plant import MotorSample, ServoPlant, mit_torque
from mt_robot.can.protocol import Command, Feedback, MalformedFrame, MitCodec
from mt_robot.contract.motors import load_motor_table

AK60 = load_motor_table()["AK60-6"]
CODEC = MitCodec(AK60)


class Clock:
    def __init__(self):
        self.now = 50.0

    def __call__(self):
        return self.now


class Bench:
    """A master bus and an emulator of motors 1 and 2 on one virtual channel."""

    def __init__(self, **options):
        channel = f"emu-{uuid.uuid4().hex}"
        self.clock = Clock()
        self.master = can.Bus(interface="virtual", channel=channel)
        self.emulator = ActuatorEmulator(
            can.Bus(interface="virtual", channel=channel),
            [EmulatedActuator("a", 1, AK60), EmulatedActuator("b", 2, AK60)],
            clock=self.clock, **options)

    def exchange(self, msg: can.Message | None = None) -> list[can.Message]:
        if msg is not None:
            self.master.send(msg)
        self.emulator.poll()
        frames = []
        while (got := self.master.recv(timeout=0.0)) is not None:
            frames.append(got)
        return frames

    def command(self, position, kp=20.0, kd=0.5, torque=0.0, motor_id=1):
        return self.exchange(CODEC.command(motor_id, Command(position, 0.0, kp, kd, torque)))

    def run(self, seconds, position, period=0.005, **gains):
        replies = []
        for _ in range(round(seconds / period)):
            self.clock.now += period
            replies = self.command(position, **gains)
        return CODEC.decode(replies[-1])

    def close(self):
        self.master.shutdown()
        self.emulator.bus.shutdown()


@pytest.fixture
def bench():
    rig = Bench()
    yield rig
    rig.close()


def test_special_frames_switch_motor_mode_and_are_answered(bench):
    actuator = bench.emulator.actuator(1)
    replies = bench.exchange(CODEC.enable(1))
    assert len(replies) == 1 and replies[0].arbitration_id == 0 and replies[0].data[0] == 1
    assert actuator.motor_mode and actuator.command is None
    assert len(bench.exchange(CODEC.disable(1))) == 1 and not actuator.motor_mode
    assert bench.exchange(CODEC.enable(9)) == [] and bench.emulator.frames_ignored == 1
    feedback = CODEC.decode(bench.exchange(CODEC.probe(2))[0])
    assert feedback.motor_id == 2 and feedback.temperature == 30.0 and feedback.error == 0


def test_commands_are_ignored_outside_motor_mode(bench):
    bench.command(0.5)
    assert bench.emulator.actuator(1).command is None


def test_servo_converges_and_respects_the_torque_limit(bench):
    bench.exchange(CODEC.enable(1))
    bench.clock.now += 0.001
    first = CODEC.decode(bench.command(0.8, kp=500.0, kd=0.0)[0])
    assert first.torque == pytest.approx(AK60.t_max, abs=0.01)
    settled = bench.run(1.0, 0.5)
    assert settled.position == pytest.approx(0.5, abs=2e-3)
    assert abs(settled.velocity) < 0.05 and abs(settled.torque) < 0.1
    assert bench.emulator.actuator(1).frames > 100


def test_can_timeout_goes_limp(bench):
    bench.exchange(CODEC.enable(1))
    bench.run(0.2, 0.3)
    actuator = bench.emulator.actuator(1)
    bench.clock.now += 0.02
    bench.exchange()
    assert actuator.command is not None                  # 20 ms < 25 ms
    bench.clock.now += 0.01
    bench.exchange()
    assert actuator.command is None and actuator.timeouts == 1 and actuator.motor_mode
    bench.clock.now += 0.01
    assert CODEC.decode(bench.command(0.3)[0]).position == pytest.approx(0.3, abs=2e-3)
    assert bench.emulator.actuator(1).command is not None  # the next command resumes


def test_set_zero_moves_the_reported_zero(bench):
    bench.exchange(CODEC.enable(1))
    bench.run(0.5, 0.4)
    zeroed = CODEC.decode(bench.exchange(CODEC.set_zero(1))[0])
    assert zeroed.position == pytest.approx(0.0, abs=1e-3)
    assert bench.run(0.5, 0.1).position == pytest.approx(0.1, abs=2e-3)


def test_short_replies():
    rig = Bench(reply_length=6)
    try:
        replies = rig.exchange(CODEC.probe(1))
        assert len(replies[0].data) == 6
        assert CODEC.decode(replies[0]).error is None
    finally:
        rig.close()
    with pytest.raises(ValueError, match=r"reply_length = 7 is not allowed; expected one of \[6, 8\]"):
        ActuatorEmulator(None, [], reply_length=7)


def test_silent_drop_and_error_code_faults(bench):
    faults = bench.emulator.actuator(1).faults
    faults.silent = True
    assert bench.exchange(CODEC.probe(1)) == []
    faults.silent, faults.drop_rate = False, 1.0
    assert bench.exchange(CODEC.probe(1)) == []
    faults.drop_rate, faults.error_code = 0.0, 3
    assert CODEC.decode(bench.exchange(CODEC.probe(1))[0]).error == 3
    bench.emulator.actuator(1).temperature = 71.0
    assert CODEC.decode(bench.exchange(CODEC.probe(1))[0]).temperature == 71.0
    assert len(bench.exchange(CODEC.probe(2))) == 1       # the other motor is fine


def drop_pattern(seed: int, probes: int = 200) -> list[bool]:
    """Which of ``probes`` probes to motor 1 are answered at a drop rate of 0.5."""
    rig = Bench(seed=seed)
    try:
        rig.emulator.actuator(1).faults.drop_rate = 0.5
        return [bool(rig.exchange(CODEC.probe(1))) for _ in range(probes)]
    finally:
        rig.close()


def test_partial_drop_rate_is_seeded():
    pattern = drop_pattern(seed=7)
    assert 60 < sum(pattern) < 140                       # about half are lost
    assert drop_pattern(seed=7) == pattern               # the same seed: the same frames
    assert drop_pattern(seed=8) != pattern               # another seed: other frames


def test_reply_delay(bench):
    bench.emulator.actuator(1).faults.reply_delay = 0.01
    assert bench.exchange(CODEC.probe(1)) == []
    bench.clock.now += 0.005
    assert bench.exchange() == []
    bench.clock.now += 0.006
    assert len(bench.exchange()) == 1


def reply_kind(msg: can.Message) -> str:
    try:
        source = CODEC.reply_source(msg)
        if source is None:
            return "foreign id"
        CODEC.decode(msg)
        return f"motor {source}"
    except MalformedFrame:
        return "malformed"


def test_corrupt_replies_are_malformed_or_foreign(bench):
    bench.emulator.actuator(1).faults.corrupt_rate = 1.0
    kinds = {reply_kind(bench.exchange(CODEC.probe(1))[0]) for _ in range(40)}
    assert kinds == {"foreign id", "motor 0", "malformed"}


def test_bus_off_reports_goes_silent_and_restarts(bench):
    bench.emulator.bus_off(0.1)
    error = bench.exchange()
    assert len(error) == 1 and error[0].is_error_frame
    assert error[0].arbitration_id & ERR_BUS_OFF and bench.emulator.is_bus_off
    assert bench.exchange(CODEC.probe(1)) == []
    bench.clock.now += 0.1
    restarted = bench.exchange()
    assert [msg.arbitration_id for msg in restarted] == [ERR_RESTARTED]
    assert not bench.emulator.is_bus_off and len(bench.exchange(CODEC.probe(1))) == 1


def test_garbage(bench):
    bench.emulator.send_garbage(50)
    frames = bench.exchange()
    assert len(frames) == 50
    assert all(msg.arbitration_id in GARBAGE_IDS and len(msg.data) <= 8 for msg in frames)


def as_replied(motor_id: int, sample: MotorSample) -> Feedback:
    """What the master decodes from an 8-byte reply reporting ``sample``."""
    feedback = Feedback(motor_id, *sample, 30.0, 0)
    return CODEC.decode(can.Message(arbitration_id=0, is_extended_id=False,
                                    data=CODEC.pack_reply(feedback)))


class EchoPlant:
    """A stand-in plant that records every command and whose joints report a state made
    from their last command and the time asked for, so a reply shows which joint, which
    command and which time the emulator sampled."""

    def __init__(self):
        self.commands = []
        self.last = {}

    def command(self, name, command, now):
        self.commands.append((name, command, now))
        self.last[name] = command

    def sample(self, name, now):
        command = self.last.get(name)
        position = 0.0 if command is None else command.position
        return MotorSample(position + 0.01 * (name == "b"), 0.1 * (now - 50.0),
                           0.0 if command is None else command.kp / 10.0)


def test_external_plant_gets_commands_and_supplies_replies():
    plant = EchoPlant()
    rig = Bench(plant=plant)
    try:
        rig.command(0.5)                                  # outside motor mode: not applied
        assert plant.commands == []
        rig.exchange(CODEC.enable(1))
        rig.exchange(CODEC.enable(2))
        assert plant.commands == [("a", None, 50.0), ("b", None, 50.0)]
        rig.clock.now = 50.5
        reply = CODEC.decode(rig.command(0.3, kp=40.0, kd=1.0, torque=0.5, motor_id=2)[0])
        name, command, now = plant.commands[-1]
        assert (name, now) == ("b", 50.5)
        sent = CODEC.command(2, Command(0.3, 0.0, 40.0, 1.0, 0.5))
        assert command == CODEC.unpack(bytes(sent.data))  # what the firmware decodes
        b_at_50_5 = MotorSample(command.position + 0.01, 0.05, command.kp / 10.0)
        assert reply == as_replied(2, b_at_50_5)
        rig.clock.now = 51.0
        zero = b_at_50_5.position
        rig.exchange(CODEC.set_zero(2))                   # b's position becomes its zero
        reply = CODEC.decode(rig.command(0.2, motor_id=2)[0])
        command = plant.commands[-1][1]
        assert command.position == pytest.approx(0.2 + zero, abs=1e-3)   # plant frame
        assert reply == as_replied(2, MotorSample(command.position + 0.01 - zero, 0.1,
                                                  command.kp / 10.0))     # motor frame
        rig.exchange(CODEC.disable(2))
        assert plant.commands[-1] == ("b", None, 51.0)
    finally:
        rig.close()


def test_background_thread_answers():
    channel = f"emu-{uuid.uuid4().hex}"
    master = can.Bus(interface="virtual", channel=channel)
    emulator = ActuatorEmulator(can.Bus(interface="virtual", channel=channel),
                                [EmulatedActuator("a", 1, AK60)])
    try:
        with emulator:
            master.send(CODEC.probe(1))
            assert master.recv(timeout=2.0).data[0] == 1
    finally:
        master.shutdown()
        emulator.bus.shutdown()


def test_mit_torque_law():
    command = Command(1.0, 0.5, 10.0, 2.0, 0.3)
    assert mit_torque(command, 0.8, 0.1, 100.0) == pytest.approx(10 * 0.2 + 2 * 0.4 + 0.3)
    assert mit_torque(command, -5.0, 0.0, 15.0) == 15.0
    assert mit_torque(command, 9.0, 0.0, 15.0) == -15.0


def test_servo_plant_is_stable_at_the_largest_gains():
    plant = ServoPlant({"x": AK60}, positions={"x": -1.0})
    plant.command("x", Command(1.0, 0.0, AK60.kp_max, AK60.kd_max, 0.0), 0.0)
    for k in range(1, 400):
        sample = plant.sample("x", k * 0.005)
        assert abs(sample.torque) <= AK60.t_max + 1e-9
    assert sample.position == pytest.approx(1.0, abs=1e-3)
    plant.command("x", None, 2.0)
    assert plant.sample("x", 100.0).torque == 0.0        # one long gap: still finite
    with pytest.raises(ValueError):
        ServoPlant({"x": AK60}, inertia=0.0)


@pytest.mark.parametrize("section, message", [
    ("sim_bridge_node:\n  ros__parameters:\n    rugosity: 2.5\n", "rugosity"),
    ("can_driver_node:\n  ros__parameters:\n    buses:\n      can0: {interface: nonesuch}\n",
     "nonesuch"),
    ("can_driver_node:\n  ros__parameters:\n    reply_id: 3\n",
     "reply_id = 3 is not allowed; expected an 11-bit CAN id (0 to 2047) that is no "
     "actuator's motor id (in use: 1-6)"),
    ("can_driver_node:\n  ros__parameters:\n    reply_id: 4096\n", "reply_id = 4096")])
def test_emulator_cli_names_a_bad_setting_and_exits_2(tmp_path, capsys, section, message):
    from mt_sim_bridge.standins import emulator_cli
    params = tmp_path / "params.yaml"
    params.write_text("/**:\n  ros__parameters:\n    n_modules: 2\n" + section)
    assert emulator_cli.main(["--params", str(params), "--plant", "world"]) == 2
    error = capsys.readouterr().err
    assert error.startswith("actuator_emulator: ") and message in error


def test_emulator_cli_refuses_a_module_count_it_cannot_build(capsys):
    """--n-modules 0 was taken as "not given" and the file's count used."""
    from mt_sim_bridge.standins import emulator_cli
    with pytest.raises(SystemExit) as exit_info:
        emulator_cli.main(["--n-modules", "0"])
    assert exit_info.value.code == 2
    assert ("argument --n-modules: '0' is not allowed; expected an integer from 1 to 16"
            in capsys.readouterr().err)
