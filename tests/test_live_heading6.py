"""Live two-pose heading procedure (``imurig live --squat``): 6-axis orientations, each sensor
with its own heading zero (the generators of tests/test_heading6.py), through a live session
with T-pose and squat captures, against the truth and against the offline
``heading6.retarget`` of the same samples."""

import json
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import heading6
from imurig import quat as Q
from imurig.animation import Animation
from imurig.live.control import ControlServer
from imurig.live.session import Session
from imurig.live.sinks import normalised_humanoid
from imurig.live.sources import (
    RESET,
    SQUAT,
    TPOSE,
    Source,
    UdpSource,
    parse_json,
    parse_line,
    parse_osc,
)
from imurig.rigs import builtin_rig

from .test_heading6 import BONES, N_SQ, N_T, RATE, motion_error_deg, six_axis
from .test_live import free_port

WINDOW = 0.9  # s before each capture; 1 s windows of 50 Hz would touch the other pose
T_LAST, SQ_LAST = N_T - 1, N_T + N_SQ - 1  # last T-pose and last squat frame of six_axis
MOVE = np.arange(N_T + N_SQ, N_T + N_SQ + 120)


class Feed(Source):
    """A source the test fills by hand (never started); its arrival times are the sample
    times, so nothing is dropped for its age."""

    def __init__(self):
        super().__init__(max_age=None)

    def _run(self):  # pragma: no cover - not started
        pass


@pytest.fixture(scope="module")
def scenario():
    D, rec, psi, h = six_axis(21)
    return D, rec


def session_for(rec, **kw):
    src = Feed()
    kw.setdefault("rig", builtin_rig("a"))
    kw.setdefault("heading", 0.0)
    kw.setdefault("heading_window", WINDOW)
    return src, Session(src, dict(rec.bones), rec.frame, **kw)


def push(session, src, rec, frames, times=None, q=None, after=None):
    """Feed ``frames`` of ``rec`` (or the rows ``q`` at ``times``) one packet at a time; a
    pseudo sample ``after[n]`` (TPOSE, SQUAT, RESET) follows the n-th packet. Returns the rig
    mapper's local rotations after each packet (NaN before the T-pose)."""
    out = []
    for n, i in enumerate(frames):
        t = float(rec.times[i] if times is None else times[n])
        qs = rec.q_GS[i] if q is None else q[n]
        src.queue.extend((t, s, tuple(qs[k]), t) for k, s in enumerate(rec.sensors))
        if after and n in after:
            src.queue.append((t, after[n], None, t))
        session.step()
        loc = session.rig_mapper.local()
        out.append(np.full((session.rig_mapper.rig.n_joints, 4), np.nan) if loc is None
                   else loc)
    return np.array(out)


def calibrate(session, src, rec):
    """T-pose captured at the last T-pose frame, squat at the last squat frame."""
    return push(session, src, rec, range(SQ_LAST + 1), after={T_LAST: TPOSE, SQ_LAST: SQUAT})


def offline(rec, rig):
    """The offline procedure on the same samples and windows as the live session takes."""
    tw = (rec.times[T_LAST] - WINDOW + 1e-9, rec.times[T_LAST])
    sw = (rec.times[SQ_LAST] - WINDOW + 1e-9, rec.times[SQ_LAST])
    off = heading6.estimate_offsets(rec, tw, sw)
    return off, heading6.retarget(rec, rig, off, tpose=tw)


def angle_deg(a, b):
    return np.rad2deg(Q.angle_between(a, b))


def test_squat_capture_makes_the_live_output_right(scenario):
    D, rec = scenario
    rig = builtin_rig("a")
    src, s = session_for(rec, squat=True)
    calibrate(s, src, rec)
    assert "heading offsets" in s.messages[-1] and "rotation" in s.messages[-1]
    assert s.status().startswith("calibrated (T-pose + squat)")
    live = push(s, src, rec, MOVE)
    off, anim = offline(rec, rig)
    # the same offsets as offline, and the same local rotations, frame for frame
    np.testing.assert_allclose(s.heading6.yaw, off.yaw[0], atol=1e-12)
    assert angle_deg(live, anim.local[MOVE]).max() < 1e-6
    err = motion_error_deg(Animation(rig, rec.times[MOVE], live), D[MOVE], np.arange(len(MOVE)))
    assert err.max() < 0.5
    # without the squat the same session keeps each sensor's heading zero: far off
    src, s0 = session_for(rec, squat=True)
    push(s0, src, rec, range(SQ_LAST + 1), after={T_LAST: TPOSE})
    assert s0.status().startswith("waiting for squat")
    raw = push(s0, src, rec, MOVE)
    err0 = motion_error_deg(Animation(rig, rec.times[MOVE], raw), D[MOVE], np.arange(len(MOVE)))
    assert np.median(err0) > 10.0


def test_udp_packets_trigger_the_captures_for_vmc_and_the_rig(scenario):
    """Real UDP, JSON packets {"tpose": true} and {"squat": true} in the stream, two mappers
    (VMC's humanoid and the viewer's rig) corrected alike."""
    D, rec = scenario
    src = UdpSource("127.0.0.1", 0, parse_json)
    vmc_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vmc_sock.bind(("127.0.0.1", 0))
    s = Session(src, dict(rec.bones), rec.frame, rig=builtin_rig("a"), heading=0.0,
                vmc=vmc_sock.getsockname(), squat=True, heading_window=WINDOW)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    src.start()
    try:
        for i in range(rec.n_frames):
            sock.sendto(json.dumps({"t": float(rec.times[i]), "sensors": {
                b: rec.q_GS[i, k].tolist() for k, b in enumerate(rec.sensors)}}).encode(),
                src.address)
            for word, at in (("tpose", T_LAST), ("squat", SQ_LAST)):
                if i == at:
                    sock.sendto(json.dumps({word: True}).encode(), src.address)
            time.sleep(0.001)  # keep the datagrams in order on the loopback
        deadline = time.monotonic() + 5
        while s.rig_mapper.counts.min() < rec.n_frames and time.monotonic() < deadline:
            if not s.step():
                time.sleep(0.001)
    finally:
        s.close()
        vmc_sock.close()
    assert s.rig_mapper.counts.min() == rec.n_frames
    assert s.heading6.offsets is not None, list(s.messages)
    # every sample after the T-pose request went out, and no frame for the request itself
    assert s.frames == rec.n_frames - 1 - T_LAST
    last = rec.n_frames - 1
    for m, rig in ((s.rig_mapper, builtin_rig("a")), (s.vmc_mapper, normalised_humanoid())):
        _, anim = offline(rec, rig)
        assert angle_deg(m.local(), anim.local[last]).max() < 1e-6


def test_packet_forms_of_the_requests():
    from pythonosc.osc_message_builder import OscMessageBuilder

    assert parse_json(b'{"squat": true}', 4.0) == [(4.0, SQUAT, None, 4.0)]
    assert parse_json(b'{"reset": 1}', 4.0) == [(4.0, RESET, None, 4.0)]
    assert parse_json(b'{"tpose": true}', 4.0)[0][1] == TPOSE
    for word, sid in (("squat", SQUAT), ("reset", RESET), ("tpose", TPOSE)):
        assert parse_osc(OscMessageBuilder(f"/imurig/{word}").build().dgram, 1.0) == \
            [(1.0, sid, None, 1.0)]
        assert parse_line(word + "\n", 2.0) == [(2.0, sid, None, 2.0)]


def test_http_squat_and_reset_and_refusals(scenario):
    D, rec = scenario
    src, s = session_for(rec, squat=True)
    control = ControlServer(s)

    def post(path):
        try:
            r = urllib.request.urlopen(urllib.request.Request(
                control.url + path, method="POST", headers={"X-Imurig-Token": control.token}),
                timeout=5)
            return r.status, r.read().decode()
        except urllib.error.HTTPError as e:
            return e.code, e.read().decode()

    try:
        push(s, src, rec, range(10))
        # before the T-pose: refused with the reason, the session goes on
        code, text = post("/squat")
        assert code == 409 and "before the T-pose" in text
        assert "before the T-pose" in s.messages[-1]
        assert post("/reset")[0] == 409
        push(s, src, rec, range(10, N_T), after={T_LAST - 10: TPOSE})
        assert s.status().startswith("waiting for squat")
        push(s, src, rec, range(N_T, SQ_LAST + 1))
        assert post("/squat")[0] == 202
        push(s, src, rec, [SQ_LAST], times=[rec.times[SQ_LAST] + 0.5 / RATE])  # still squatting
        assert s.heading6.offsets is not None and s.status().startswith("calibrated")
        assert post("/reset")[0] == 202
        assert post("/nothing")[0] == 404
    finally:
        control.close()
    # a session without --squat says so
    src, plain = session_for(rec)
    assert "--squat" in plain.request_squat()
    src.queue.append((0.0, SQUAT, None, 0.0))
    plain.step()
    assert "--squat" in plain.messages[-1]


def test_squat_packet_before_the_tpose_is_a_message_not_a_crash(scenario):
    D, rec = scenario
    src, s = session_for(rec, squat=True)
    push(s, src, rec, range(5), after={2: SQUAT})
    assert "squat requested before the T-pose" in s.messages[-1]
    assert s.heading6.offsets is None
    # a squat right at the T-pose (nothing after it) and a non-squat are messages too
    push(s, src, rec, range(5, N_T), after={T_LAST - 5: TPOSE})
    src.queue.append((0.0, SQUAT, None, 0.0))
    s.step()
    assert "no samples since the T-pose" in s.messages[-1]
    # still standing in the T-pose at the squat capture: nothing turned
    push(s, src, rec, [0] * 10, times=rec.times[N_T:N_T + 10], q=rec.q_GS[[0] * 10])
    assert s.request_squat() is None
    push(s, src, rec, [0], times=[rec.times[N_T + 10]], q=rec.q_GS[[0]])
    assert "squat not taken" in s.messages[-1] and "no sensor turned enough" in s.messages[-1]
    assert s.status().startswith("waiting for squat")


def test_yaw_reset_after_heading_drift_brings_the_output_back(scenario):
    D, rec = scenario
    rig = builtin_rig("a")
    src, s = session_for(rec, squat=True)
    calibrate(s, src, rec)
    S = len(BONES)
    drift = np.random.default_rng(4).uniform(-40, 40, size=S)     # degrees, per sensor
    up = np.array([0.0, 0.0, 1.0])                               # ENU
    Z = Rotation.from_rotvec(np.deg2rad(drift)[:, None] * up)

    def drifted(frames):
        q = Rotation.from_quat(rec.q_GS[frames].reshape(-1, 4), scalar_first=True)
        return (Rotation.concatenate([Z] * len(frames)) * q).as_quat(
            scalar_first=True).reshape(len(frames), S, 4)

    # after the drift: motion (wrong), a T-pose held 1 s and a reset, motion again (right)
    frames = list(MOVE[:60]) + [0] * 50 + list(MOVE[60:])
    times = rec.times[SQ_LAST] + (1 + np.arange(len(frames))) / RATE
    at = 60 + 49  # the reset at the last frame of the T-pose
    live = push(s, src, rec, frames, times=times, q=drifted(frames), after={at: RESET})
    assert s.heading6.offsets.kinds == ["two-pose", "reset"]
    change = np.angle(np.exp(1j * (s.heading6.offsets.yaw[1] - s.heading6.offsets.yaw[0])))
    np.testing.assert_allclose(np.rad2deg(change), drift, atol=1e-6)
    assert "heading reset" in s.messages[-1] and s.status().startswith(
        "calibrated (T-pose + squat, 1 reset)")
    anim = Animation(rig, times, live)
    before = motion_error_deg(anim, D[frames], np.arange(60))
    after = motion_error_deg(anim, D[frames], np.arange(at + 1, len(frames)))
    assert np.median(before) > 10.0 and after.max() < 0.5
    # a new T-pose starts the procedure over
    push(s, src, rec, [0], times=[times[-1] + 1], q=rec.q_GS[[0]], after={0: TPOSE})
    assert s.heading6.offsets is None and s.rig_mapper.yaw is None
    assert s.status().startswith("waiting for squat")


def test_automatic_squat_after_holding_it_still(scenario):
    D, rec = scenario
    rig = builtin_rig("a")
    src, s = session_for(rec, squat_still=0.5)
    half = rec.q_GS[[N_T]].copy()
    half[0, 4:] = rec.q_GS[0, 4:]  # only 4 of 15 sensors in the squat: not taken
    # T-pose (captured), T-pose held still 1 s (tried, not a squat), the half pose 1 s, the
    # squat held 1 s (taken after 0.5 s), then motion
    rows = [rec.q_GS[0]] * 100 + [half[0]] * 50 + [rec.q_GS[N_T]] * 50 \
        + list(rec.q_GS[MOVE])
    truth = [0] * 150 + [N_T] * 50 + list(MOVE)
    times = np.arange(len(rows)) / RATE
    live = push(s, src, rec, range(len(rows)), times=times, q=np.array(rows),
                after={49: TPOSE})
    off = s.heading6.offsets
    assert off is not None and off.kinds == ["two-pose"]
    taken = s.heading6.squat_times
    assert 150 / RATE < taken[0] and taken[-1] <= 200 / RATE
    assert "heading offsets" in s.messages[-1]
    moving = np.arange(200, len(rows))
    err = motion_error_deg(Animation(rig, times, live), D[truth], moving)
    assert err.max() < 0.5


def test_cli_squat_over_http_and_bad_mode(scenario, tmp_path):
    D, rec = scenario
    r = subprocess.run([sys.executable, "-m", "imurig", "live", "--source", "udp://127.0.0.1:0",
                        "--sensors", "hips", "--squat", "sideways"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "not a squat capture mode" in r.stderr
    assert "Traceback" not in r.stderr
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"udp://127.0.0.1:{port}",
         "--sensors", ",".join(rec.sensors), "--frame", "enu", "--heading", "0",
         "--tpose", "manual", "--squat", "--duration", "20"],
        stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert "/squat" in line, line
        control = re.search(r"control (http://\S+?) ", line).group(1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

        def send(i, t=None):
            sock.sendto(json.dumps({"t": float(rec.times[i] if t is None else t), "sensors": {
                b: rec.q_GS[i, k].tolist() for k, b in enumerate(rec.sensors)}}).encode(),
                ("127.0.0.1", port))
            time.sleep(0.002)

        def status():
            return urllib.request.urlopen(control + "/status", timeout=5).read().decode()

        for i in range(T_LAST + 1):
            send(i)
        sock.sendto(b'{"tpose": true}', ("127.0.0.1", port))
        deadline = time.monotonic() + 5
        while "waiting for squat" not in status() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "waiting for squat" in status()
        for i in range(N_T, SQ_LAST + 1):
            send(i)
        time.sleep(0.2)
        req = urllib.request.Request(control + "/squat", method="POST", data=b"{}",
                                     headers={"Content-Type": "application/json"})
        assert urllib.request.urlopen(req, timeout=5).status == 202
        send(SQ_LAST, t=rec.times[SQ_LAST] + 0.5 / RATE)  # still squatting
        while "calibrated" not in status() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "calibrated (T-pose + squat)" in status()
    finally:
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=10)[1]
    assert "heading offsets from the T-pose" in err and "leftUpperLeg" in err
    assert "Traceback" not in err
