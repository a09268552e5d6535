"""Fuzzing the live packet parsers (JSON, OSC, serial lines; orientation, raw and request
packets): each case runs in a forked child under a memory cap and a deadline, and a parser
may only return well-formed samples or raise its own PacketError (which the receive thread
counts). A quick budget runs by default; ``pytest -m fuzz`` runs 10,000 cases per parser."""

from __future__ import annotations

import json
import math
import os
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from imurig.live.sources import (
    MAX_TIME,
    REQUEST_IDS,
    REQUESTS,
    PacketError,
    RawSample,
    parse_json,
    parse_line,
    parse_osc,
    valid_id,
)

from .harness import Tally, isolated

QUICK = 150
LONG = 10_000
NOW = 12.5
MEMORY = 512 << 20  # beyond what this process maps: a packet is at most 64 KiB
TIMEOUT = 10.0

SETTINGS = dict(deadline=None, database=None, derandomize=True,
                suppress_health_check=list(HealthCheck))


class Parsed:
    """What a case returned, checked in the child: a violation is an AssertionError there,
    so the harness counts it as a crash."""

    def __init__(self, samples):
        assert isinstance(samples, list)
        for s in samples:
            check_sample(s)
        self.__hostile_check__ = f"{len(samples)} samples"


def check_sample(s) -> None:
    t, sid, payload, arrival = s
    assert arrival == NOW
    assert isinstance(t, float) and math.isfinite(t) and abs(t) <= MAX_TIME, t
    if sid in REQUEST_IDS:
        assert payload is None and t == NOW
        return
    assert valid_id(sid), repr(sid)
    assert "," not in sid and "\n" not in sid and len(sid) <= 64
    if isinstance(payload, RawSample):
        values = payload.acc + payload.gyr + (payload.mag or ())
        assert len(payload.acc) == len(payload.gyr) == 3
        assert payload.mag is None or len(payload.mag) == 3
        assert all(isinstance(v, float) and math.isfinite(v) for v in values)
        return
    assert len(payload) == 4 and all(isinstance(v, float) for v in payload)
    assert abs(math.sqrt(sum(v * v for v in payload)) - 1) < 1e-9  # normalised


def parse_case(parser, data):
    """The child's work: PacketError is an ImuRigError, counted as ``error``."""
    return Parsed(parser(data, NOW))


def headroom(extra: int) -> int:
    """An address-space cap ``extra`` bytes above what this process maps already (the forked
    child inherits it; hypothesis grows it over a long run)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE") + extra


def run_case(tally: Tally, parser, data) -> None:
    out = isolated(parse_case, parser, data, memory=headroom(MEMORY), timeout=TIMEOUT)
    tally.add(out, repr(data[:200]))
    assert not out.failed, tally.failures[-1]


# -- strategies ------------------------------------------------------------------------------
HUGE = st.sampled_from([1e300, -1e300, 1e10 + 1, 3.5e38, 1e-320, 10 ** 30, 2 ** 63, -2 ** 64])
NUMBER = st.one_of(st.floats(), st.integers(-5, 5), HUGE, st.floats(-1.5, 1.5))
IDS = st.one_of(st.sampled_from(["hips", "00B4", "rightHand", "a,b", "a\nb", "", " ", "x" * 65,
                                 "\u2028", "\x00", "q\"", "__tpose__", "lh"]),
                st.text(max_size=70))
JUNK = st.recursive(st.one_of(st.none(), st.booleans(), NUMBER, st.text(max_size=8)),
                    lambda c: st.one_of(st.lists(c, max_size=5),
                                        st.dictionaries(st.text(max_size=5), c, max_size=4)),
                    max_leaves=20)
QUAT = st.lists(NUMBER, min_size=3, max_size=5)
RAW = st.dictionaries(st.sampled_from(["acc", "gyr", "mag", "q"]),
                      st.one_of(st.lists(NUMBER, min_size=2, max_size=4), JUNK), max_size=4)
SENSOR = st.one_of(QUAT, RAW, st.just([1.0, 0.0, 0.0, 0.0]), JUNK)
PACKET = st.fixed_dictionaries(
    {}, optional={"t": st.one_of(NUMBER, JUNK),
                  "sensors": st.one_of(st.dictionaries(IDS, SENSOR, max_size=6), JUNK),
                  **{w: st.one_of(st.booleans(), JUNK) for w in REQUESTS}, "x": JUNK})


def _nested(depth: int, inner: bytes = b"1") -> bytes:
    return b"[" * depth + inner + b"]" * depth


@st.composite
def mutated(draw, base: st.SearchStrategy) -> bytes:
    """A valid-looking packet, then perhaps cut, flipped, grown or wrapped in nesting."""
    data = draw(base)
    how = draw(st.sampled_from(["as is", "cut", "flip", "insert", "nest", "repeat"]))
    if how == "cut" and data:
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif how == "flip" and data:
        b = bytearray(data)
        for _ in range(draw(st.integers(1, 4))):
            b[draw(st.integers(0, len(b) - 1))] = draw(st.integers(0, 255))
        data = bytes(b)
    elif how == "insert":
        k = draw(st.integers(0, len(data)))
        data = data[:k] + draw(st.binary(max_size=16)) + data[k:]
    elif how == "nest":
        data = _nested(draw(st.integers(1, 30_000)), data)
    elif how == "repeat":
        data = data * draw(st.integers(2, 3000))
    return data


def _json_bytes(obj) -> bytes:
    try:
        return json.dumps(obj, allow_nan=True).encode("utf-8", "surrogatepass")
    except (TypeError, ValueError, OverflowError):
        return b"{}"


JSON_DATA = st.one_of(mutated(PACKET.map(_json_bytes)), st.binary(max_size=300),
                      st.integers(1, 60_000).map(_nested))

OSC_ARG = st.one_of(st.floats(width=32), st.integers(-2 ** 31, 2 ** 31 - 1), IDS.filter(
    lambda s: "\x00" not in s), st.binary(max_size=8), st.booleans(), st.none(),
    st.floats(), st.integers(-2 ** 63, 2 ** 63 - 1))
OSC_ADDRESS = st.one_of(st.sampled_from(["/imurig/sensor", "/imurig/raw"]
                                        + [f"/imurig/{w}" for w in REQUESTS]),
                        st.text(min_size=1, max_size=12).map(lambda s: "/" + s.replace(
                            "\x00", "")))


@st.composite
def osc_message(draw) -> bytes:
    b = OscMessageBuilder(draw(OSC_ADDRESS))
    addr = b.address
    if addr in ("/imurig/sensor", "/imurig/raw") and draw(st.booleans()):
        b.add_arg(draw(IDS.filter(lambda s: "\x00" not in s)))  # a plausible start
    for a in draw(st.lists(OSC_ARG, max_size=12)):
        if isinstance(a, float) and not (math.isfinite(a) and abs(a) < 3e38):
            b.add_arg(a, OscMessageBuilder.ARG_TYPE_DOUBLE)
        elif isinstance(a, int) and not isinstance(a, bool) and abs(a) >= 2 ** 31:
            b.add_arg(a, OscMessageBuilder.ARG_TYPE_INT64)
        else:
            b.add_arg(a)
    try:
        return b.build().dgram
    except Exception:  # noqa: BLE001 - a combination the builder refuses: a bare address
        return OscMessageBuilder(addr).build().dgram


@st.composite
def osc_packet(draw) -> bytes:
    if not draw(st.booleans()):
        return draw(osc_message())
    depth = draw(st.integers(1, 3))

    def bundle(level):
        bb = OscBundleBuilder(IMMEDIATELY)
        for _ in range(draw(st.integers(0, 4))):
            if level < depth and draw(st.booleans()):
                bb.add_content(bundle(level + 1))
            else:
                bb.add_content(OscMessage(draw(osc_message())))
        return bb.build()

    return bundle(1).dgram


def _bundle_bomb(depth: int) -> bytes:
    """OSC bundles nested ``depth`` deep, each one's only element the next."""
    inner = b"#bundle\0" + b"\0" * 8
    for _ in range(depth - 1):
        inner = b"#bundle\0" + b"\0" * 8 + struct.pack(">i", len(inner)) + inner
    return inner


OSC_DATA = st.one_of(mutated(osc_packet()), st.binary(max_size=300),
                     st.integers(1, 3200).map(_bundle_bomb))


CELL = st.one_of(NUMBER.map(repr), IDS, st.sampled_from(["nan", "inf", "-inf", "1e400", "",
                                                          "9" * 5000, " 1 ", "0x10", "1_0"]))
GOOD_LINE = st.tuples(IDS, st.lists(st.floats(-1, 1), min_size=4, max_size=4),
                      st.lists(st.floats(-20, 20), min_size=6, max_size=9),
                      st.one_of(st.none(), st.floats(-20, 20)), st.booleans()).map(
    lambda c: ",".join([c[0], *map(repr, c[1] if c[4] else c[2])]
                       + ([] if c[3] is None else [repr(c[3])])))
LINE = st.one_of(
    GOOD_LINE,
    st.lists(CELL, min_size=0, max_size=12).map(",".join),
    st.sampled_from(list(REQUESTS) + ["tpose,1", "TPOSE"]),
    st.text(max_size=200),
    st.integers(1, 70_000).map(lambda n: "hips," + "1," * n),
)


def fuzz(parser, data_strategy, n: int, name: str) -> Tally:
    tally = Tally(name)

    @settings(max_examples=n, **SETTINGS)
    @given(data_strategy)
    def case(data):
        run_case(tally, parser, data)

    case()
    tally.assert_clean()
    print(tally.line())
    return tally


TARGETS = {"json": (parse_json, JSON_DATA), "osc": (parse_osc, OSC_DATA),
           "serial": (parse_line, LINE)}


@pytest.mark.parametrize("name", list(TARGETS))
def test_packet_parser_quick(name):
    parser, data = TARGETS[name]
    tally = fuzz(parser, data, QUICK, f"live {name} (quick)")
    assert tally.counts["ok"] and tally.counts["error"]  # both outcomes were reached


@pytest.mark.fuzz
@pytest.mark.parametrize("name", list(TARGETS))
def test_packet_parser_long(name):
    parser, data = TARGETS[name]
    tally = fuzz(parser, data, LONG, f"live {name}")
    assert tally.counts["ok"] and tally.counts["error"]


# -- the cases that used to escape, named --------------------------------------------------
@pytest.mark.parametrize("data", [
    _nested(50_000),  # RecursionError in json
    b'{"t": ' + b"9" * 5000 + b', "sensors": {"hips": [1, 0, 0, 0]}}',  # int digits limit
    b'{"t": 1, "sensors": {"hips": [' + b"9" * 400 + b', 0, 0, 0]}}',  # float() overflow
    b'{"t": 1e300, "sensors": {"hips": [1, 0, 0, 0]}}',  # finite but no clock
    b'{"t": 1, "sensors": {"a,b": [1, 0, 0, 0]}}',  # a comma in the take
    b'{"t": 1, "sensors": {"a\\nb": [1, 0, 0, 0]}}',  # a newline in the take
    b'{"t": 1, "sensors": {"\\ud800": [1, 0, 0, 0]}}',  # not encodable
    b'{"t": 1, "sensors": {"__squat__": [1, 0, 0, 0]}}',  # a sample posing as a request
    b'{"t": 1, "sensors": {"hips": {"acc": [1e999, 0, 0], "gyr": [0, 0, 0]}}}',
])
def test_json_packets_that_used_to_escape(data):
    with pytest.raises(PacketError):
        parse_json(data, NOW)


@pytest.mark.parametrize("line", [
    "a,b,1,0,0,0", "hips,1,0,0,0,1e300", "hips,1,0,0,0," + "9" * 5000, "x" * 65 + ",1,0,0,0",
    "__tpose__,1,0,0,0", "hips,1,0,0,0" + ",1" * 40_000])
def test_serial_lines_that_used_to_escape(line):
    with pytest.raises(PacketError):
        parse_line(line, NOW)


def test_osc_bundle_bomb_and_huge_times():
    with pytest.raises(PacketError):
        parse_osc(_bundle_bomb(3000), NOW)
    b = OscMessageBuilder("/imurig/sensor")
    for a in ("hips", 1.0, 0.0, 0.0, 0.0):
        b.add_arg(a)
    b.add_arg(1e300, OscMessageBuilder.ARG_TYPE_DOUBLE)
    with pytest.raises(PacketError, match="sample time"):
        parse_osc(b.build().dgram, NOW)
    b = OscMessageBuilder("/imurig/sensor")
    for a in ("a,b", 1.0, 0.0, 0.0, 0.0):
        b.add_arg(a)
    with pytest.raises(PacketError, match="sensor id"):
        parse_osc(b.build().dgram, NOW)


def test_requests_are_samples_in_stream_order():
    """Control packets in every form still parse (the limits leave them alone)."""
    for word, sid in REQUESTS.items():
        assert parse_json(json.dumps({word: True}).encode(), NOW) == [(NOW, sid, None, NOW)]
        assert parse_osc(OscMessageBuilder(f"/imurig/{word}").build().dgram, NOW) == [
            (NOW, sid, None, NOW)]
        assert parse_line(word + "\n", NOW) == [(NOW, sid, None, NOW)]


@pytest.mark.parametrize("size", [-4, -16, 3, 0, 1 << 30])
def test_osc_bundle_element_sizes_are_checked(size):
    """A negative element size made python-osc's bundle parser loop for ever."""
    data = b"#bundle\0" + b"\0" * 8 + struct.pack(">i", size) + b"\0" * 16
    out = isolated(parse_osc, data, NOW, memory=headroom(MEMORY), timeout=TIMEOUT)
    assert out.kind == "error" and "OSC bundle element" in out.detail, out
