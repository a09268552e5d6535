"""Fuzzing a whole live session with streams of samples as the parsers can deliver them:
times anywhere in the parsers' bounds (jumps, resets, repeats), known, unknown and request
ids, unit quaternions and raw signals of any finite size, with and without ``--rate``, with
the two-pose heading procedure or not. Each case runs in a forked child under a memory cap
and a deadline: stepping the session never raises, every frame it keeps is finite, and the
take it recorded reads back. A quick budget runs by default; ``pytest -m fuzz`` runs more."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imurig.errors import FormatError
from imurig.live.recorder import read_live_samples
from imurig.live.session import MAX_EXTRA_IDS, Session
from imurig.live.sources import MAX_TIME, REQUEST_IDS, RawSample, Source

from .harness import Tally, isolated
from .test_live_packets import headroom

QUICK = 60
LONG = 1_000
BONES = {"hips": "hips", "chest": "chest", "rightUpperArm": "rightUpperArm",
         "rightLowerArm": "rightLowerArm"}
IDS = list(BONES) + ["stranger", "u1"] + sorted(REQUEST_IDS)

FINITE = st.floats(-1e300, 1e300, allow_nan=False)
TIME = st.one_of(st.floats(-MAX_TIME, MAX_TIME), st.floats(-2.0, 10.0),
                 st.sampled_from([0.0, 1e9, -1e9, MAX_TIME]))
UNIT = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda v: 0.5 < math.sqrt(sum(c * c for c in v)) < 1.5).map(
    lambda v: tuple(c / math.sqrt(sum(x * x for x in v)) for c in v))
VEC = st.one_of(st.tuples(FINITE, FINITE, FINITE),
                st.tuples(*[st.floats(-20, 20)] * 3))
RAW = st.builds(RawSample, VEC, VEC, st.one_of(st.none(), VEC))


@st.composite
def stream(draw):
    n = draw(st.integers(1, 120))
    smooth = draw(st.booleans())  # half the cases: a plausible clock with a few jumps
    t = 0.0
    out = []
    for _ in range(n):
        sid = draw(st.sampled_from(IDS))
        if sid in REQUEST_IDS:
            out.append((None, sid, None))
            continue
        t = t + 0.01 if smooth and draw(st.integers(0, 9)) else draw(TIME)
        out.append((t, sid, draw(st.one_of(UNIT, RAW))))
    opts = draw(st.fixed_dictionaries({"rate": st.sampled_from([None, 100.0]),
                                       "squat": st.booleans(),
                                       "batches": st.integers(1, 4)}))
    return out, opts


class Stepped:
    def __init__(self, session: Session, take: Path):
        for m in session.mappers:
            if m.mapper is not None:
                assert np.all(np.isfinite(m.local()))
        assert isinstance(session.status(), str)
        try:
            back = read_live_samples(take)
        except FormatError as e:
            assert "no samples recorded" in str(e), str(e)
        else:
            extra = [s for s in back.sensors if s not in BONES]
            assert len(extra) <= MAX_EXTRA_IDS
            assert np.all(np.isfinite(back.times))
        self.__hostile_check__ = f"{session.frames} frames"


def run_stream(samples, opts) -> Stepped:
    with tempfile.TemporaryDirectory() as d:
        take = Path(d) / "take.csv"
        src = Source()
        session = Session(src, BONES, "enu", tpose_first=True, record=take,
                          rate=opts["rate"], squat=opts["squat"])
        k = max(1, len(samples) // opts["batches"])
        for start in range(0, len(samples), k):
            now = time.monotonic()
            src._push([(now if t is None else t, sid, p, now)
                       for t, sid, p in samples[start:start + k]])
            while src.queue:
                session.step()
            session.request_squat()
        session.close()
        return Stepped(session, take)


def fuzz(n: int, name: str) -> Tally:
    tally = Tally(name)

    @settings(max_examples=n, deadline=None, database=None, derandomize=True,
              suppress_health_check=list(HealthCheck))
    @given(stream())
    def case(case):
        samples, opts = case
        out = isolated(run_stream, samples, opts, memory=headroom(1 << 30), timeout=60)
        tally.add(out, repr(case)[:300])
        assert not out.failed, tally.failures[-1]

    case()
    tally.assert_clean()
    print(tally.line())
    return tally


def test_session_stream_quick():
    assert fuzz(QUICK, "live session streams (quick)").counts["ok"] == QUICK


@pytest.mark.fuzz
def test_session_stream_long():
    assert fuzz(LONG, "live session streams").counts["ok"] == LONG
