"""Fuzzing the device protocols of imurig live: SlimeVR tracker datagrams (the parser, and the
server's state fed a long stream of them) and NGIMU OSC bundles. Each parser case runs in a
forked child under a memory cap and a deadline (tests/hostile/test_live_packets.py's harness);
a quick budget runs by default, ``pytest -m fuzz`` 10,000 cases per target.
Sensor Logger's HTTP push bodies are fuzzed the same way."""

from __future__ import annotations

import json
import random
import struct

import pytest
from hypothesis import strategies as st
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from imurig.live.ngimu import parse_ngimu
from imurig.live.phone import parse_push
from imurig.live.slimevr import SlimeVRProtocol, SlimeVRSource

from .test_live_packets import LONG, QUICK, fuzz, mutated

MAC = b"\xaa\xbb\xcc\x5e\x1f\x0d"
ADDR = ("10.0.0.5", 6969)
HANDSHAKE = struct.pack(">IQ", 3, 0) + struct.pack(">iiiiiii", 3, 5, 2, 0, 0, 0, 19) + \
    b"\x050.5.0" + MAC
F = st.one_of(st.floats(width=32), st.floats(-1.5, 1.5, width=32))
U8 = st.integers(0, 255)
NUMBER = st.integers(0, 2 ** 64 - 1)


def _pkt(kind, number, body):
    return struct.pack(">IQ", kind, number) + body


@st.composite
def slimevr_packet(draw) -> bytes:
    kind = draw(st.sampled_from([0, 1, 3, 4, 10, 12, 14, 15, 16, 17, 19, 20, 21, 22, 23, 100,
                                 101, 105, 200, 7, 2 ** 31]))
    number = draw(NUMBER)
    if kind == 3:
        return HANDSHAKE if draw(st.booleans()) else _pkt(3, 0, draw(st.binary(max_size=80)))
    if kind in (17, 1, 16):
        return _pkt(kind, number, bytes([draw(U8), draw(U8)] if kind == 17 else [])
                    + struct.pack(">4f", *(draw(F) for _ in range(4))) + bytes([draw(U8)]))
    if kind == 23:
        return _pkt(23, number, struct.pack(">B7h", draw(U8), *(
            draw(st.integers(-32768, 32767)) for _ in range(7))))
    if kind in (100, 101):
        items = b""
        for _ in range(draw(st.integers(0, 80))):
            inner = draw(slimevr_packet())[(0 if kind == 100 else 3):]
            inner = inner[:4] + inner[12:] if kind == 100 else inner[:1] + inner[9:]
            size = draw(st.one_of(st.just(len(inner)), st.integers(0, 70_000)))
            items += (struct.pack(">H", size % 65536) if kind == 100 else
                      bytes([size % 256])) + inner
        return _pkt(kind, number, items)
    if kind in (12, 20):
        return _pkt(kind, number, bytes([draw(U8)]) * (kind == 20)
                    + struct.pack(">ff", draw(F), draw(F)))
    return _pkt(kind, number, draw(st.binary(max_size=24)))


SLIMEVR_DATA = st.one_of(mutated(slimevr_packet()), st.binary(max_size=64))


def slimevr_parser(data: bytes, now: float) -> list[tuple]:
    """A handshaken device's server state receiving one datagram: its samples as a live
    source queues them (the arrival time as the time)."""
    p = SlimeVRProtocol()
    p.receive(HANDSHAKE, ADDR, now)
    samples, replies = p.receive(data, ADDR, now)
    for reply, to in replies:
        assert isinstance(reply, bytes) and to == ADDR and len(reply) <= 64
    return [(now, sid, q, now) for sid, q in samples]


@st.composite
def ngimu_packet(draw) -> bytes:
    tag = draw(st.one_of(st.just(1), st.floats(-1e12, 1e12)))
    contents = []
    for _ in range(draw(st.integers(0, 4))):
        address = draw(st.sampled_from(["/quaternion", "/sensors", "/battery", "/x", "/"]))
        args = [draw(st.one_of(st.floats(width=32), st.integers(-5, 5), st.text(max_size=3)))
                for _ in range(draw(st.integers(0, 11)))]
        contents.append((address, args))
    try:
        b = OscBundleBuilder(tag)
        for address, args in contents:
            m = OscMessageBuilder(address)
            for v in args:
                m.add_arg(v)
            b.add_content(m.build())
        return b.build().dgram
    except Exception:  # noqa: BLE001 - what python-osc cannot encode: send junk instead
        return b"#bundle\0" + draw(st.binary(max_size=40))


NGIMU_DATA = st.one_of(mutated(ngimu_packet()), st.binary(max_size=64))


def ngimu_quaternion(data, now):
    return parse_ngimu(data, now, "8001")


def ngimu_sensors(data, now):
    return parse_ngimu(data, now, "8001", use="sensors")


NUM = st.one_of(st.floats(), st.integers(-2, 2), st.just(1.7e18), st.booleans(), st.none(),
                st.text(max_size=3))
READING = st.fixed_dictionaries(
    {"name": st.sampled_from(["orientation", "gyroscope", "", "orientation"])},
    optional={"time": NUM, "values": st.one_of(
        st.dictionaries(st.sampled_from(["qw", "qx", "qy", "qz", "yaw"]), NUM, max_size=5),
        NUM), "qw": NUM})
PUSH = st.fixed_dictionaries({}, optional={
    "deviceId": st.one_of(st.text(max_size=70), NUM), "messageId": NUM,
    "payload": st.one_of(st.lists(READING, max_size=6), NUM)})
VALID_PUSH = json.dumps({"deviceId": "phone-1", "payload": [
    {"name": "orientation", "time": 1.7e18 + k * 1e7,
     "values": {"qw": 0.9, "qx": 0.1, "qy": 0.3, "qz": -0.3}} for k in range(3)]}).encode()
PUSH_DATA = st.one_of(mutated(PUSH.map(lambda o: json.dumps(o).encode())),
                      mutated(st.just(VALID_PUSH)), st.binary(max_size=64))

TARGETS = {"slimevr": (slimevr_parser, SLIMEVR_DATA),
           "sensorlogger-push": (parse_push, PUSH_DATA),
           "ngimu": (ngimu_quaternion, NGIMU_DATA),
           "ngimu-sensors": (ngimu_sensors, NGIMU_DATA)}


@pytest.mark.parametrize("name", list(TARGETS))
def test_device_packets_quick(name):
    parser, data = TARGETS[name]
    tally = fuzz(parser, data, QUICK, f"live {name} (quick)")
    assert tally.counts["error"]  # malformed packets were refused, as PacketError


@pytest.mark.fuzz
@pytest.mark.parametrize("name", list(TARGETS))
def test_device_packets_long(name):
    parser, data = TARGETS[name]
    tally = fuzz(parser, data, LONG, f"live {name}")
    assert tally.counts["ok"] and tally.counts["error"]


def _stream(n: int, rng: random.Random) -> tuple[SlimeVRSource, int]:
    """``n`` datagrams into one SlimeVR source's state, from five addresses (handshakes,
    valid rotations and mutated junk mixed); returns the source and the datagrams fed."""
    src = SlimeVRSource("127.0.0.1", 0)
    src.sock.close()  # the receive thread is not run: datagrams are handed in
    src._send = lambda data, to: None
    addrs = [(f"10.0.0.{k}", 6969) for k in range(5)]
    strat = SLIMEVR_DATA
    for i in range(n):
        a = rng.choice(addrs)
        r = rng.random()
        if r < 0.05:
            data = HANDSHAKE[:-1] + bytes([rng.randrange(256)])
        elif r < 0.5:
            data = _pkt(17, i + 1, bytes([rng.randrange(3), 1]) +
                        struct.pack(">4f", 0.0, 0.0, 0.0, 1.0) + b"\0")
        else:
            data = strat.example() if i % 50 == 0 else bytes(
                rng.randrange(256) for _ in range(rng.randrange(64)))
        src._packet(lambda d, now, a=a: src.handle(d, a, now) or [], data)
    return src, n


@pytest.mark.parametrize("n", [pytest.param(2_000, id="quick"),
                               pytest.param(10_000, id="long", marks=pytest.mark.fuzz)])
def test_a_stream_of_fuzzed_datagrams_is_counted_and_never_stops_the_source(n):
    import warnings

    from hypothesis.errors import NonInteractiveExampleWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NonInteractiveExampleWarning)
        src, fed = _stream(n, random.Random(17))
    p = src.protocol
    assert src.packets == fed and src.errors == 0, src.last_error  # 0 crashes
    assert src.malformed > 0 and src.pushed > 0  # junk refused, rotations queued
    assert len(p.devices) <= 64
    print(f"slimevr stream: {fed} datagrams, {src.malformed} malformed, {src.pushed} samples, "
          f"{p.unknown} unknown, {p.late} late, {p.handshakes} handshakes, "
          f"{len(p.devices)} devices, 0 errors")
