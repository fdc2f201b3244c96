"""Bus configuration and opening, error frames, and the bus link's counters, load and
back-off recovery."""
import uuid

import can
import pytest

from mt_robot.can.bus import (ERR_BUS_OFF, ERR_NO_ACK, ERR_RESTARTED, BusConfig,
                              BusOpenError, describe_error_frame, error_frame, frame_bits,
                              is_bus_off, open_bus, parse_options)
from mt_robot.can.link import BusLink, LinkState
from mt_robot.contract.paramfile import ConfigError


def virtual(name: str = "can0", **options) -> BusConfig:
    return BusConfig(name, "virtual", f"test-{uuid.uuid4().hex}", 1_000_000, options)


def frame(arbitration_id: int = 1, data: bytes = bytes(8)) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)


@pytest.mark.parametrize("kwargs, message", [
    (dict(interface="vcan"), r"buses.can0.interface = 'vcan' is not allowed; expected one of "
                             r"\[.*'socketcan'.*\] \(python-can's interfaces\)"),
    (dict(channel=""), "buses.can0.channel: empty"),
    (dict(bitrate=5), r"buses.can0.bitrate = 5 is not allowed; expected an integer from 10000 "
                      r"to 8000000 \(bit/s\)"),
    (dict(bitrate=True), "buses.can0.bitrate = True is not allowed"),
    (dict(options={"channel": "x"}), "'channel' is not allowed here"),
    (dict(options={"not a name": 1}), "key 'not a name' is not a keyword argument name"),
])
def test_bus_config_errors_name_the_key_and_rule(kwargs, message):
    fields = dict(interface="socketcan", channel="can0", bitrate=1_000_000, options={})
    fields.update(kwargs)
    with pytest.raises(ConfigError, match=message):
        BusConfig("can0", **fields)


def test_parse_options():
    assert parse_options("", "x") == {}
    assert parse_options("{fd: true, data_bitrate: 2000000}", "x") == {
        "fd": True, "data_bitrate": 2_000_000}
    with pytest.raises(ConfigError, match="x = '\\[1, 2\\]' is not allowed; expected a YAML"):
        parse_options("[1, 2]", "x")
    with pytest.raises(ConfigError, match="is not a YAML mapping"):
        parse_options("{a: [}", "x")


def test_open_bus_passes_options_through():
    config = virtual(receive_own_messages=True)
    assert config.kwargs()["receive_own_messages"] is True
    bus = open_bus(config)
    try:
        bus.send(frame(5))
        assert bus.recv(timeout=1.0).arbitration_id == 5   # own message echoed
    finally:
        bus.shutdown()


def test_open_bus_failure_names_the_bus():
    with pytest.raises(BusOpenError, match="bus can7: cannot open socketcan channel "
                                           "'no-such-can9'"):
        open_bus(BusConfig("can7", "socketcan", "no-such-can9"))


@pytest.mark.parametrize("error", [NameError("name 'canGetNumberOfChannels' is not "
                                              "defined"),
                                    RuntimeError("msgpack not installed")])
def test_any_error_of_an_interface_is_a_bus_open_error(monkeypatch, error):
    """kvaser without canlib raises a NameError, udp_multicast without msgpack a
    RuntimeError: escaping open_bus, they failed configure without a word."""
    def failing_bus(**_kwargs):
        raise error
    monkeypatch.setattr(can, "Bus", failing_bus)
    with pytest.raises(BusOpenError) as info:
        open_bus(BusConfig("can0", "kvaser", "0"))
    assert str(info.value) == (f"bus can0: cannot open kvaser channel '0': "
                               f"{type(error).__name__}: {error}")


def test_frame_bits_and_error_frames():
    assert frame_bits(frame()) == 111                     # ~9,000 frames/s at 1 Mbit/s
    assert frame_bits(frame(data=bytes(6))) == 95
    assert frame_bits(can.Message(arbitration_id=1, is_extended_id=True, data=bytes(8))) == 131
    assert is_bus_off(error_frame(ERR_BUS_OFF)) and not is_bus_off(error_frame(ERR_RESTARTED))
    assert not is_bus_off(frame(ERR_BUS_OFF))             # a data frame with that id
    assert describe_error_frame(error_frame(ERR_BUS_OFF | ERR_NO_ACK)) == "no ack, bus-off"
    assert describe_error_frame(error_frame(0x400)) == "error class 0x400"


class FlakyBus(can.BusABC):
    """A bus whose sends fail while ``failing`` is set."""

    failing = False

    def __init__(self, channel=None, **kwargs):
        super().__init__(channel=channel, **kwargs)
        self.sent = []

    def send(self, msg, timeout=None):
        if FlakyBus.failing:
            raise can.CanOperationError("Transmit buffer full")
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        return None, False


def test_link_backs_off_doubling_and_recovers():
    opened = []

    def opener(config):
        opened.append(FlakyBus())
        return opened[-1]

    link = BusLink(virtual(), opener, backoff_initial=0.02, backoff_max=0.05)
    link.open(0.0)
    assert link.send(frame(), 0.0) and link.counters.frames_sent == 1
    FlakyBus.failing = True
    try:
        assert not link.send(frame(), 1.0)
        assert link.state is LinkState.BACKOFF and link.retry_at == pytest.approx(1.02)
        assert "Transmit buffer full" in link.last_error
        assert not link.send(frame(), 1.01)               # down: nothing is tried
        link.service(1.01)
        assert len(opened) == 1                           # too early to retry
        retries = []
        for _ in range(4):
            now = link.retry_at + 0.001
            link.service(now)
            assert link.state is LinkState.RECOVERING
            link.send(frame(), now)
            retries.append(round(link.retry_at - now, 6))
        assert retries == [0.04, 0.05, 0.05, 0.05]        # doubled, then capped
        assert len(opened) == 5 and link.counters.send_errors == 5
    finally:
        FlakyBus.failing = False
    link.service(link.retry_at + 0.001)
    assert link.send(frame(), 1.3) and link.state is LinkState.RECOVERING
    link.confirm()
    assert link.state is LinkState.UP and link.counters.recoveries == 1
    assert link.send(frame(), 2.0)
    FlakyBus.failing = True
    try:
        link.send(frame(), 3.0)
        assert link.retry_at == pytest.approx(3.02)       # back-off was reset by recovery
    finally:
        FlakyBus.failing = False


@pytest.fixture
def linked():
    """A BusLink on a private virtual channel and a peer bus on the same channel."""
    config = virtual()
    peer = can.Bus(interface="virtual", channel=config.channel)
    link = BusLink(config)
    yield link, peer
    link.close()
    peer.shutdown()


def test_link_reports_bus_off_and_counts_received_bits(linked):
    link, peer = linked
    link.open(0.0)
    peer.send(frame(0, bytes(6)))
    peer.send(error_frame(ERR_NO_ACK))
    received = link.receive(0.0, limit=10)
    assert len(received) == 1 and link.counters.error_frames == 1
    assert link.state is LinkState.UP and link.last_error == "error frame: no ack"
    assert link.counters.bits == 95
    peer.send(error_frame(ERR_BUS_OFF))
    assert link.receive(0.5, limit=10) == []
    assert link.state is LinkState.BACKOFF and link.counters.bus_off == 1
    assert link.bus is None and link.counters.errors == 2
    link.service(0.6)
    assert link.state is LinkState.RECOVERING and link.bus is not None


def test_link_load_is_percent_of_bitrate(linked):
    link, _ = linked
    link.open(10.0)
    for _ in range(900):
        link.send(frame(), 10.0)
    assert link.load(10.1) == pytest.approx(100.0 * 900 * 111 / 100_000)
    assert link.load(10.2) == 0.0


def test_receive_takes_at_most_limit_frames(linked):
    link, peer = linked
    link.open(0.0)
    for _ in range(30):
        peer.send(frame(0))
    assert len(link.receive(0.0, limit=8)) == 8
    assert len(link.receive(0.0, limit=100)) == 22
