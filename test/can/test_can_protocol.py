"""MIT-mode codec: published and hand-computed vectors, truncation, clamping, replies,
malformed frames, and property-based round trips."""
import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mt_robot.can.protocol import (EXIT_MOTOR_MODE, MAX_POSITION_CODE, PROTOCOLS, Command,
                                   Feedback, MalformedFrame, MitCodec, codec_for,
                                   float_to_uint, special_frame, uint_to_float)
from mt_robot.contract.motors import MotorModel, load_motor_table
from mt_robot.contract.paramfile import ConfigError

MOTORS = load_motor_table()
AK60 = MOTORS["AK60-6"]   # p 12.5, v 45, kp 500, kd 5, t 15
CODEC = MitCodec(AK60)


def reply(data: bytes, arbitration_id: int = 0, **flags) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data, **flags)


@pytest.mark.parametrize("model", sorted(MOTORS))
def test_neutral_command_is_the_published_vector(model):
    frame = MitCodec(MOTORS[model]).command(7, Command(0.0, 0.0, 0.0, 0.0, 0.0))
    assert bytes(frame.data) == bytes.fromhex("7F FF 7F F0 00 00 07 FF")
    assert frame.arbitration_id == 7 and not frame.is_extended_id and frame.dlc == 8


def test_hand_computed_command_vector():
    # p: 13.5*65535/25 = 35388.9 -> 0x8A3C; v: 47*4095/90 = 2138.5 -> 0x85A;
    # kp: 10*4095/500 = 81.9 -> 0x051; kd: 4095/5 = 819 -> 0x333; t: 16.5*4095/30 -> 0x8CC
    assert CODEC.pack(Command(1.0, 2.0, 10.0, 1.0, 1.5)) == bytes.fromhex("8A3C85A0513338CC")


def test_extremes_and_clamping():
    assert CODEC.pack(Command(-12.5, -45.0, 0.0, 0.0, -15.0)) == bytes(8)
    top = bytes.fromhex("FFFEFFFFFFFFFFFF")   # position code clamped to 0xFFFE
    assert CODEC.pack(Command(12.5, 45.0, 500.0, 5.0, 15.0)) == top
    assert CODEC.pack(Command(1e9, float("inf"), 1e6, 99.0, 1e3)) == top
    assert CODEC.pack(Command(-1e9, float("-inf"), -5.0, -1.0, -1e3)) == bytes(8)


def test_no_command_can_be_a_special_frame():
    # Every field at its maximum but the torque codes FFC..FFE would spell FC/FD/FE.
    for torque_code in (0xFFC, 0xFFD, 0xFFE):
        torque = uint_to_float(torque_code, -15.0, 15.0, 12)
        data = CODEC.pack(Command(12.5, 45.0, 500.0, 5.0, torque))
        assert special_frame(data) is None
        assert data[:2] == MAX_POSITION_CODE.to_bytes(2, "big")


def test_special_frames():
    assert bytes(CODEC.enable(3).data) == bytes.fromhex("FFFFFFFFFFFFFFFC")
    assert bytes(CODEC.disable(3).data) == bytes.fromhex("FFFFFFFFFFFFFFFD")
    assert bytes(CODEC.set_zero(3).data) == bytes.fromhex("FFFFFFFFFFFFFFFE")
    assert bytes(CODEC.probe(3).data) == EXIT_MOTOR_MODE
    assert [special_frame(CODEC.enable(1).data), special_frame(CODEC.disable(1).data),
            special_frame(CODEC.set_zero(1).data)] == ["enter", "exit", "zero"]
    assert CODEC.enable(3).arbitration_id == 3


def test_mapping_truncates_like_the_firmware():
    step = 25.0 / 65535
    for code in (0, 1, 1000, 32767, 65533):
        # 0.75 steps above a code: the firmware's (int) cast gives the code, rounding would not
        assert float_to_uint(-12.5 + (code + 0.75) * step, -12.5, 12.5, 16) == code
    assert float_to_uint(0.75 * 5.0 / 4095, 0.0, 5.0, 12) == 0
    assert float_to_uint(0.0, -12.5, 12.5, 16) == 32767   # 32767.5 truncated
    assert uint_to_float(32767, -12.5, 12.5, 16) == pytest.approx(-12.5 / 65535)
    with pytest.raises(ValueError, match="NaN"):
        CODEC.pack(Command(float("nan"), 0.0, 0.0, 0.0, 0.0))


def test_six_byte_reply():
    # id 3; p 0x7FFF, v 0x7FF, t 0x7FF: each just below zero by half a step
    feedback = CODEC.decode(reply(bytes.fromhex("037FFF7FF7FF")))
    assert feedback.motor_id == 3
    assert feedback.position == pytest.approx(-12.5 / 65535)
    assert feedback.velocity == pytest.approx(-45.0 / 4095)
    assert feedback.torque == pytest.approx(-15.0 / 4095)
    assert feedback.temperature is None and feedback.error is None


def test_eight_byte_reply_with_temperature_and_error():
    feedback = CODEC.decode(reply(bytes.fromhex("05FFFF000FFFF602")))
    assert feedback.motor_id == 5
    assert feedback.position == pytest.approx(12.5)
    assert feedback.velocity == pytest.approx(-45.0)
    assert feedback.torque == pytest.approx(15.0)
    assert feedback.temperature == -10.0 and feedback.error == 2
    assert CODEC.error_name(2) == "over-current"
    assert CODEC.error_name(0) == "no fault" and CODEC.error_name(99) == "unknown error 99"


def test_reply_source_and_malformed_frames():
    assert CODEC.reply_source(reply(bytes.fromhex("037FFF7FF7FF"))) == 3
    assert CODEC.reply_source(reply(bytes(6), arbitration_id=0x123)) is None
    assert CODEC.reply_source(can.Message(arbitration_id=0, is_extended_id=True,
                                          data=bytes(6))) is None
    assert MitCodec(AK60, reply_id=0x10).reply_source(reply(b"\x02" + bytes(5), 0x10)) == 2
    with pytest.raises(MalformedFrame):
        CODEC.reply_source(reply(b""))
    with pytest.raises(MalformedFrame):
        CODEC.reply_source(reply(b"", is_remote_frame=True))
    for length in (1, 2, 3, 4, 5, 7):
        with pytest.raises(MalformedFrame, match=f"{length} bytes"):
            CODEC.decode(reply(bytes([1] * length)))
    with pytest.raises(MalformedFrame):
        CODEC.unpack(bytes(7))
    with pytest.raises(ValueError):
        MitCodec(AK60, reply_id=0x800)


def test_codec_registry_and_motor_table_protocol_column(tmp_path):
    assert isinstance(codec_for(AK60), MitCodec) and PROTOCOLS["mit"] is MitCodec
    assert all(motor.protocol == "mit" for motor in MOTORS.values())
    table = tmp_path / "motors.yaml"
    table.write_text("/**:\n  ros__parameters:\n    motors:\n      X1: {p_max: 1.0, v_max: 1.0, "
                     "kp_max: 1.0, kd_max: 1.0, t_max: 1.0, protocol: odrive}\n")
    odrive = load_motor_table(table)["X1"]
    assert odrive.protocol == "odrive"
    with pytest.raises(ConfigError, match=r"motor X1: protocol = 'odrive' is not allowed; "
                                          r"expected one of \['mit'"):
        codec_for(odrive)


def test_a_family_with_the_interfaces_constructor_plugs_into_the_registry(monkeypatch):
    """A second family written to ActuatorCodec's interface (its __init__ untouched) could
    not be registered: codec_for passes the reply id, which only MitCodec took."""
    from mt_robot.can.protocol import ActuatorCodec

    class Silent(ActuatorCodec):
        family = "silent"
        enable = disable = probe = command = lambda self, motor_id, *args: None
        reply_source = decode = error_name = lambda self, *args: None

    monkeypatch.setitem(PROTOCOLS, "silent", Silent)
    codec = codec_for(MotorModel("S1", 1.0, 1.0, 1.0, 1.0, 1.0, protocol="silent"), 0x12)
    assert isinstance(codec, Silent) and codec.reply_id == 0x12


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=300, deadline=None)
@given(model=st.sampled_from(sorted(MOTORS)), fractions=st.tuples(*[st.floats(0.0, 1.0)] * 5))
def test_command_round_trip_within_one_step_below(model, fractions):
    motor = MOTORS[model]
    codec = MitCodec(motor)
    lows = (-motor.p_max, -motor.v_max, 0.0, 0.0, -motor.t_max)
    highs = (motor.p_max, motor.v_max, motor.kp_max, motor.kd_max, motor.t_max)
    values = Command(*(low + f * (high - low) for low, high, f in zip(lows, highs, fractions)))
    decoded = codec.unpack(codec.pack(values))
    for field, value, back in zip(Command._fields, values, decoded):
        step = codec.step(field) * (2 if field == "position" else 1)   # 0xFFFE clamp
        assert value - step - 1e-9 <= back <= value + 1e-9, field


@settings(max_examples=300, deadline=None)
@given(model=st.sampled_from(sorted(MOTORS)), fractions=st.tuples(*[st.floats(0.0, 1.0)] * 5))
def test_packing_is_the_reference_mapping(model, fractions):
    motor = MOTORS[model]
    ranges = ((-motor.p_max, motor.p_max, 16), (-motor.v_max, motor.v_max, 12),
              (0.0, motor.kp_max, 12), (0.0, motor.kd_max, 12), (-motor.t_max, motor.t_max, 12))
    values = [low + f * (high - low) for (low, high, _), f in zip(ranges, fractions)]
    p, v, kp, kd, t = (float_to_uint(x, *r) for x, r in zip(values, ranges))
    expected = ((min(p, MAX_POSITION_CODE) << 48) | (v << 36) | (kp << 24) | (kd << 12) | t)
    assert MitCodec(motor).pack(Command(*values)) == expected.to_bytes(8, "big")


@settings(max_examples=300, deadline=None)
@given(values=st.tuples(*[st.floats(allow_nan=False, width=64)] * 5))
def test_any_command_encodes_to_a_plain_command_frame(values):
    data = CODEC.pack(Command(*values))
    assert len(data) == 8 and special_frame(data) is None


@settings(max_examples=300, deadline=None)
@given(codes=st.tuples(st.integers(0, MAX_POSITION_CODE), *[st.integers(0, 0xFFF)] * 4))
def test_codes_survive_decode_and_reencode_within_one_code(codes):
    p, v, kp, kd, t = codes
    data = ((p << 48) | (v << 36) | (kp << 24) | (kd << 12) | t).to_bytes(8, "big")
    again = CODEC.pack(CODEC.unpack(data))
    raw = int.from_bytes(again, "big")
    back = (raw >> 48, (raw >> 36) & 0xFFF, (raw >> 24) & 0xFFF, (raw >> 12) & 0xFFF,
            raw & 0xFFF)
    # truncation in floating point may lose one code, never gain one
    assert all(code - 1 <= code_back <= code for code, code_back in zip(codes, back))


@settings(max_examples=300, deadline=None)
@given(motor_id=st.integers(1, 127), position=st.floats(-12.5, 12.5),
       velocity=st.floats(-45.0, 45.0), torque=st.floats(-15.0, 15.0),
       temperature=st.integers(-128, 127), error=st.integers(0, 255))
def test_reply_round_trip(motor_id, position, velocity, torque, temperature, error):
    sent = Feedback(motor_id, position, velocity, torque, float(temperature), error)
    got = CODEC.decode(reply(CODEC.pack_reply(sent)))
    assert (got.motor_id, got.temperature, got.error) == (motor_id, temperature, error)
    for value, back, step in ((position, got.position, 25.0 / 65535),
                              (velocity, got.velocity, 90.0 / 4095),
                              (torque, got.torque, 30.0 / 4095)):
        assert value - step - 1e-9 <= back <= value + 1e-9
    short = CODEC.decode(reply(CODEC.pack_reply(sent._replace(temperature=None))))
    assert short.error is None and short.position == got.position


def test_ranges_come_from_the_motor_model():
    small = MitCodec(MotorModel("small", 1.0, 2.0, 10.0, 1.0, 3.0))
    assert small.pack(Command(1.0, 2.0, 10.0, 1.0, 3.0)) == bytes.fromhex("FFFEFFFFFFFFFFFF")
    assert small.pack(Command(0.5, 0.0, 5.0, 0.5, 1.5))[:2] == (49151).to_bytes(2, "big")
    assert small.step("kp") == pytest.approx(10.0 / 4095)
