"""Live raw input: accelerometer/gyroscope(/magnetometer) packets fused in the session, against
offline fusion + retarget of the same samples and against the orientations they came from."""

import json
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imurig import quat as Q
from imurig.fusion import OnlineFusion, earth_to, fuse
from imurig.live.recorder import read_live_samples
from imurig.live.session import Session
from imurig.live.sinks import normalised_humanoid
from imurig.live.sources import (
    PacketError,
    RawSample,
    UdpSource,
    open_source,
    parse_json,
    parse_line,
    parse_osc,
)
from imurig.mapping import retarget
from imurig.raw import G0, RawRecording
from imurig.recording import Recording
from imurig.synth import arm_circles, virtual_recording

from .test_fusion import raw_from
from .test_live import free_port

RATE = 100.0
HEADING = 35.0
FRAME = "xsens-nwu"  # the session's earth frame; the synthetic truth is made in ENU
QUAT_SENSOR = "hips"  # sends quaternions; the others send raw signals


def angle_deg(a, b):
    """Angle (degrees) between rotations ``a`` and ``b`` (..., 4), sign-blind."""
    return np.rad2deg(Q.angle_between(np.asarray(a), np.asarray(b)))


@pytest.fixture(scope="module")
def stream():
    """Four virtual sensors on arm circles (2 s still, then moving) for 5 s at 100 Hz: the
    truth ``q_GS`` in ENU and in the session frame, and noisy, biased raw signals in g and
    deg/s (what a real sensor sends) made from it."""
    t, truth = arm_circles(rate=RATE, hold=2.0)
    n = int(5 * RATE)
    truth = {b: q[:n] for b, q in truth.items()}
    rec = virtual_recording(t[:n], truth, frame="enu", heading_deg=HEADING, seed=5)
    N, S = rec.q_GS.shape[:2]
    ideal = raw_from(rec.times, Rotation.from_quat(rec.q_GS.reshape(-1, 4), scalar_first=True),
                     S)
    rng = np.random.default_rng(11)
    gyr = ideal.gyr + rng.normal(scale=np.deg2rad(0.3), size=ideal.gyr.shape) \
        + np.deg2rad([0.2, -0.3, 0.1])
    acc = ideal.acc + rng.normal(scale=0.03, size=ideal.acc.shape)
    mag = ideal.mag + rng.normal(scale=0.3, size=ideal.mag.shape)
    raw = RawRecording(rec.times, rec.sensors, acc / G0, np.rad2deg(gyr), mag,
                       units={"acc": "g", "gyr": "deg/s", "mag": "uT"},
                       bones=dict(rec.bones))
    q_true = earth_to(rec.q_GS, FRAME)
    return rec, raw, q_true


def packet(raw, q_true, i, raw_sensors):
    """JSON datagram of frame ``i``: quaternions for QUAT_SENSOR, raw signals for the rest."""
    sensors = {}
    for k, s in enumerate(raw.sensors):
        if s in raw_sensors:
            sensors[s] = {"acc": raw.acc[i, k].tolist(), "gyr": raw.gyr[i, k].tolist(),
                          "mag": raw.mag[i, k].tolist()}
        else:
            sensors[s] = q_true[i, k].tolist()
    return json.dumps({"t": float(raw.times[i]), "sensors": sensors}).encode()


def pump(session, until, timeout=10.0):
    """Step the session until ``until()`` or the timeout."""
    deadline = time.monotonic() + timeout
    while not until() and time.monotonic() < deadline:
        if not session.step():
            time.sleep(0.001)
    assert until(), session.status()


def test_raw_udp_stream_matches_offline_fusion_and_retarget(stream, tmp_path):
    rec, raw, q_true = stream
    N = rec.n_frames
    raw_sensors = [s for s in rec.sensors if s != QUAT_SENSOR]
    out = tmp_path / "session.csv"
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, dict(rec.bones), FRAME, heading=HEADING, record=out, rate=RATE,
                      units={"acc": "g", "gyr": "deg/s"})
    m = session.rig_mapper
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tpose_i = 150  # request the T-pose after 1.5 s of standing still
    src.start()
    try:
        for i in range(tpose_i):
            sock.sendto(packet(raw, q_true, i, raw_sensors), src.address)
        pump(session, lambda: m.counts.min() >= tpose_i)
        session.request_tpose()
        for i in range(tpose_i, N):
            sock.sendto(packet(raw, q_true, i, raw_sensors), src.address)
        pump(session, lambda: m.counts.min() >= N)
        status = session.status()
    finally:
        session.close()
    assert src.malformed == 0 and src.overflow == 0 and session.raw.late == 0
    assert "fused 3 raw at 100 Hz" in status
    assert session.raw.sensors == {s: "9D" for s in raw_sensors}
    assert session.frames == N - tpose_i  # every sample from the T-pose on, none missing

    # 1. the recording holds the fused orientations: the causal filter run offline on the
    # same samples (imurig.fusion.fuse, offline=False) gives the same, to the 9 digits written
    live = read_live_samples(out)
    assert live.frame == FRAME and live.sensors == rec.sensors and live.n_frames == N
    causal = fuse(raw.select(raw_sensors), offline=False, rest_bias=False, frame=FRAME)
    cols = [live.sensors.index(s) for s in raw_sensors]
    dev_causal = angle_deg(live.q_GS[:, cols], causal.q_GS).max()
    assert dev_causal < 1e-5
    hips = live.sensors.index(QUAT_SENSOR)
    assert angle_deg(live.q_GS[:, hips], q_true[:, hips]).max() < 1e-5
    # the same filter fed sample by sample, directly
    of = OnlineFusion(RATE, units=raw.units, frame=FRAME)
    k = raw.sensors.index(raw_sensors[0])
    direct = np.stack([of.update("x", raw.gyr[i, k], raw.acc[i, k], raw.mag[i, k])
                       for i in range(N)])
    assert angle_deg(live.q_GS[:, k], direct).max() < 1e-5

    # 2. the live frames are offline fusion + offline retarget, T-pose at the same sample
    frames = np.loadtxt(str(out) + ".frames.csv", delimiter=",", skiprows=1, ndmin=2)
    t_tpose = frames[0, 0]
    assert abs(t_tpose - rec.times[tpose_i]) < 1e-6
    hum = normalised_humanoid()
    q_off = q_true.copy()
    q_off[:, [raw.sensors.index(s) for s in raw_sensors]] = causal.q_GS
    offline = Recording(times=rec.times, sensors=rec.sensors, q_GS=q_off, frame=FRAME,
                        bones=dict(rec.bones))
    anim = retarget(offline, hum, heading=HEADING, tpose=t_tpose)
    got = frames[:, 4:].reshape(len(frames), -1, 4)
    dev_retarget = angle_deg(got, anim.local[tpose_i:]).max()
    assert dev_retarget < 1e-5
    # the recording itself retargets offline to the live frames
    again = retarget(live, hum, heading=HEADING, tpose=t_tpose)
    assert angle_deg(got, again.local[tpose_i:]).max() < 1e-5

    # 3. against the truth the signals were made from: the fused orientations within a
    # degree after the first 0.2 s, the mapped pose within two; the acausal offline filter
    # agrees as closely
    err_truth = angle_deg(live.q_GS[20:, cols], q_true[20:, cols]).max()
    assert err_truth < 1.0
    truth_anim = retarget(Recording(times=rec.times, sensors=rec.sensors, q_GS=q_true,
                                    frame=FRAME, bones=dict(rec.bones)),
                          hum, heading=HEADING, tpose=t_tpose)
    err_pose = angle_deg(got, truth_anim.local[tpose_i:]).max()
    assert err_pose < 2.0
    acausal = fuse(raw.select(raw_sensors), rest_bias=False, frame=FRAME)
    dev_acausal = angle_deg(live.q_GS[20:, cols], acausal.q_GS[20:]).max()
    assert dev_acausal < 1.0
    print(f"\nlive vs offline causal fuse {dev_causal:.2e} deg, vs offline fuse+retarget "
          f"{dev_retarget:.2e} deg, vs truth q_GS {err_truth:.3f} deg, pose {err_pose:.3f} "
          f"deg, vs offlineVQF {dev_acausal:.3f} deg")


def test_cli_flags_reach_the_fusion(stream, tmp_path):
    """``imurig live --rate --acc-unit --gyr-unit --mag``: the recorded orientations are the
    offline causal fusion of the same samples (units, rate, frame and mode all taken)."""
    rec, raw, q_true = stream
    raw_sensors = [s for s in rec.sensors if s != QUAT_SENSOR]
    n = 200
    port = free_port()
    out = tmp_path / "take.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"udp://127.0.0.1:{port}",
         "--sensors", ",".join(rec.sensors), "--frame", FRAME, "--heading", str(HEADING),
         "--tpose", "first", "--rate", "100", "--acc-unit", "g", "--gyr-unit", "deg/s",
         "--mag", "--record", str(out), "--duration", "20"],
        stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        control = re.search(r"control (http://\S+)", line).group(1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(n):
            sock.sendto(packet(raw, q_true, i, raw_sensors), ("127.0.0.1", port))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and f"frames {n} " not in urllib.request.urlopen(
                control + "/status", timeout=5).read().decode():
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=10)[1]
    assert proc.returncode == 0, err
    assert "fused 3 raw at 100 Hz" in err
    live = read_live_samples(out)
    assert live.n_frames == n and live.frame == FRAME
    sel = raw.select(raw_sensors)
    first = RawRecording(sel.times[:n], raw_sensors, sel.acc[:n], sel.gyr[:n], sel.mag[:n],
                         units=sel.units)
    causal = fuse(first, mag=True, offline=False, rest_bias=False, frame=FRAME)
    cols = [live.sensors.index(s) for s in raw_sensors]
    assert angle_deg(live.q_GS[:, cols], causal.q_GS).max() < 1e-5


def test_six_axis_and_late_samples():
    """--no-mag fuses 6D (the magnetometer values are ignored); a raw sample not newer than
    the sensor's last is dropped before the filter, so the result equals the filter fed
    without it."""
    t = np.arange(0, 1.0, 1 / RATE)
    R = Rotation.from_rotvec(np.outer(t, [0.3, -0.2, 0.5]))
    raw = raw_from(t, R, 1)
    src = UdpSource("127.0.0.1", 0, parse_json)  # drained directly: never started
    session = Session(src, {"hips": "hips"}, "enu", rate=RATE, mag=False, tpose_first=True)
    order = list(range(50)) + [30] + list(range(50, t.size))
    for i in order:
        src.queue.append((float(t[i]), "hips", RawSample(tuple(raw.acc[i, 0]),
                                                         tuple(raw.gyr[i, 0]),
                                                         tuple(raw.mag[i, 0])),
                          time.monotonic()))
    assert session.step() == t.size
    src.sock.close()
    assert session.raw.late == 1 and session.raw.sensors == {"hips": "6D"}
    expect = OnlineFusion(RATE, frame="enu").update_batch("hips", raw.gyr[:, 0], raw.acc[:, 0])
    np.testing.assert_allclose(np.abs(np.sum(session.rig_mapper.q[0] * expect[-1])), 1,
                               atol=1e-12)
    assert "late 1" in session.status()


def send_all(sock, address, packets):
    for p in packets:
        sock.sendto(p, address)


def test_malformed_raw_packets_are_dropped_and_counted():
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"hips": "hips"}, "enu", rate=RATE, tpose_first=True, mag=True)
    good = {"acc": [0.0, 0.0, G0], "gyr": [0.0, 0.0, 0.0], "mag": [0.0, 18.0, -42.0]}
    bad = [
        {"acc": [0.0, G0], "gyr": [0, 0, 0]},                     # short
        {"acc": [0.0, 0.0, G0, 1.0], "gyr": [0, 0, 0]},           # long
        {"acc": [0.0, 0.0, G0], "gyr": [0, 0, 0], "mag": [1, 2]},  # short magnetometer
        {"acc": [float("nan"), 0.0, G0], "gyr": [0, 0, 0]},       # NaN (JSON NaN literal)
        {"acc": [0.0, 0.0, float("inf")], "gyr": [0, 0, 0]},      # Infinity
        {"acc": ["0", "0", "9.8"], "gyr": [0, 0, 0]},             # strings
        {"acc": [True, 0, 1], "gyr": [0, 0, 0]},                  # a boolean
        {"acc": [0.0, 0.0, G0]},                                  # no gyroscope
        {"acc": [0.0, 0.0, G0], "gyro": [0, 0, 0]},               # misspelt key
        {"acc": [[0.0], 0.0, G0], "gyr": [0, 0, 0]},              # nested
        {"acc": "0,0,9.8", "gyr": [0, 0, 0]},                     # a string
    ]
    packets, n_good = [], 0
    for i in range(60):
        t = i / RATE
        if i % 5 == 4:
            sensors = {"hips": bad[(i // 5) % len(bad)]}
        else:
            sensors, n_good = {"hips": good}, n_good + 1
        packets.append(json.dumps({"t": t, "sensors": sensors}).encode())
    packets.append(json.dumps({"t": float("nan"), "sensors": {"hips": good}}).encode())
    # 9-axis asked (--mag): a well-formed sample without a magnetometer is dropped, counted
    packets.append(json.dumps({"t": 1.0, "sensors": {"hips": {
        "acc": [0.0, 0.0, G0], "gyr": [0.0, 0.0, 0.0]}}}).encode())
    src.start()
    try:
        send_all(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), src.address, packets)
        pump(session, lambda: src.packets == len(packets) and not src.queue)
        frames = session.frames
        # and the session goes on serving
        send_all(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), src.address,
                 [json.dumps({"t": 2.0, "sensors": {"hips": good}}).encode()])
        pump(session, lambda: session.frames == frames + 1)
    finally:
        session.close()
    assert src.malformed == 12 + 1  # every fifth of 60, and the NaN time
    assert frames == n_good
    assert session.raw.no_mag == 1 and "no-mag 1" in session.status()
    assert session.rig_mapper.counts[0] == n_good + 1


def test_raw_packet_forms():
    from pythonosc.osc_message_builder import OscMessageBuilder

    def osc(*args, address="/imurig/raw"):
        b = OscMessageBuilder(address)
        for a in args:
            b.add_arg(a)
        return b.build().dgram

    acc, gyr, mag = (0.5, 0.25, 9.75), (1.0, 2.0, 3.0), (20.0, 0.0, -40.0)  # float32-exact
    assert parse_osc(osc("lh", *acc, *gyr), 5.0) == [(5.0, "lh", RawSample(acc, gyr), 5.0)]
    assert parse_osc(osc("lh", *acc, *gyr, 1.5), 5.0)[0][0] == 1.5
    assert parse_osc(osc("lh", *acc, *gyr, *mag), 5.0)[0][2] == RawSample(acc, gyr, mag)
    assert parse_osc(osc("lh", *acc, *gyr, *mag, 2.5), 5.0)[0][:3] == (2.5, "lh",
                                                                        RawSample(acc, gyr, mag))
    for args in [("lh", *acc), ("lh", *acc, *gyr, 1.0, 2.0), ("lh", *acc[:2], "x", *gyr),
                 (*acc, *gyr, 1.0), ("lh", *acc, *gyr, float("nan"))]:
        with pytest.raises(PacketError):
            parse_osc(osc(*args), 0.0)
    assert parse_line("lh,0.5,0.25,9.75,1,2,3", 4.0) == [(4.0, "lh", RawSample(acc, gyr), 4.0)]
    assert parse_line("lh,0.5,0.25,9.75,1,2,3,20,0,-40,7", 4.0)[0][:3] == (
        7.0, "lh", RawSample(acc, gyr, mag))
    for line in ("lh,0.1,0.2,9.8,1,2,x", "lh,0.1,0.2,9.8,1,2,3,4,5", "lh,nan,0,1,0,0,0"):
        with pytest.raises(PacketError):
            parse_line(line, 0.0)
    # quaternions and raw signals in one JSON packet
    got = parse_json(json.dumps({"t": 1.0, "sensors": {"hips": [1, 0, 0, 0], "lh": {
        "acc": list(acc), "gyr": list(gyr)}}}).encode(), 3.0)
    assert got == [(1.0, "hips", (1.0, 0.0, 0.0, 0.0), 3.0), (1.0, "lh", RawSample(acc, gyr),
                                                              3.0)]


NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10),
                   st.booleans(), st.text(max_size=3), st.none())


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["acc", "gyr", "mag", "q"]),
                       st.one_of(st.lists(NUMBER, max_size=5), NUMBER), max_size=4))
def test_raw_json_parser_raises_only_packet_errors(sensor):
    try:
        data = json.dumps({"t": 0.5, "sensors": {"hips": sensor}}).encode()
    except (TypeError, ValueError):
        return
    try:
        (s,) = parse_json(data, 0.0)
    except PacketError:
        return
    r = s[2]
    assert isinstance(r, RawSample) and len(r.acc) == len(r.gyr) == 3
    assert np.all(np.isfinite(r.acc + r.gyr + (r.mag or ())))


def test_raw_without_rate_is_dropped_counted_and_said_once():
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"hips": "hips"}, "enu")
    still = RawSample((0.0, 0.0, G0), (0.0, 0.0, 0.0))
    now = time.monotonic()
    src.queue.append((0.0, "stranger", still, now))  # not in the map: counted, never fused
    session.step()
    assert session.rig_mapper.unknown == 1 and session.raw.unfused == 0
    for k in range(5):
        src.queue.append((0.01 * (k + 1), "hips", still, now))
        session.step()
    src.sock.close()
    assert session.raw.fusion is None and session.raw.unfused == 5
    said = [m for m in session.messages if "sample rate is not known" in m]
    assert len(said) == 1 and "--rate" in said[0]
    assert "unfused 5" in session.status()


def test_raw_without_rate_does_not_stop_the_cli():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"udp://127.0.0.1:{port}",
         "--sensors", "hips", "--duration", "3"], stderr=subprocess.PIPE, text=True)
    try:
        assert "listening" in proc.stderr.readline()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        pkt = json.dumps({"t": 0.0, "sensors": {"hips": {"acc": [0, 0, 9.8],
                                                         "gyr": [0, 0, 0]}}}).encode()
        deadline = time.monotonic() + 20
        while proc.poll() is None and time.monotonic() < deadline:
            sock.sendto(pkt, ("127.0.0.1", port))
            time.sleep(0.05)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(5)
    assert proc.returncode == 0, err  # the session ran its duration
    assert err.count("sample rate is not known") == 1 and "--rate" in err
    assert re.search(r"unfused [1-9]", err)


def test_rate_and_units_are_checked_against_the_first_second():
    t = np.arange(0, 2.5, 1 / 50.0)  # a 50 Hz sensor
    raw = raw_from(t, Rotation.identity(t.size), 1)

    def feed(session, acc_scale=1.0, later=0.0):
        src = session.source
        now = time.monotonic()  # arrivals: fresh (not dropped as stale), not the sample times
        for i in range(t.size):
            src.queue.append((float(t[i]) + later, "hips",
                              RawSample(tuple(raw.acc[i, 0] * acc_scale), tuple(raw.gyr[i, 0])),
                              now))
        session.step()

    def refused(session, match):
        """The sensor is refused after its first second, said once; the session goes on."""
        said = [m for m in session.messages if re.search(match, m)]
        assert len(said) == 1 and "no longer fused" in said[0], list(session.messages)
        assert list(session.raw.refused) == ["hips"] and session.raw.unfused == 0
        fused = session.raw.fused
        feed(session, later=t[-1] + 0.02)  # from then on the sensor's samples are dropped
        assert session.raw.fused == fused and session.raw.unfused == t.size

    # --rate 100 for a sensor that time-stamps 50 Hz
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"hips": "hips"}, "enu", rate=100.0)
    feed(session)
    refused(session, r"sends about 50 Hz .* --rate is 100 Hz")
    src.sock.close()
    # the right rate: no complaint, despite 20 % of the packets lost
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"hips": "hips"}, "enu", rate=50.0)
    keep = np.ones(t.size, bool)
    keep[::5] = False
    t_all, t = t, t[keep]
    raw = raw_from(t_all, Rotation.identity(t_all.size), 1)
    raw = RawRecording(t, raw.sensors, raw.acc[keep], raw.gyr[keep])
    feed(session)
    assert session.raw.fused == t.size
    src.sock.close()
    # accelerometer in g stated as m/s2: the fusion's own unit check names the fix
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"hips": "hips"}, "enu", rate=50.0)
    feed(session, acc_scale=1 / G0)
    refused(session, "pass --acc-unit g")
    src.sock.close()


def test_replayed_raw_file_honours_mag_and_units(tmp_path):
    from imurig.io.raw_csv import write_raw_csv

    t = np.arange(0, 1.0, 1 / RATE)
    raw = raw_from(t, Rotation.from_rotvec(np.outer(t, [0.2, 0.1, 0.4])), 1)
    path = write_raw_csv(raw, tmp_path / "raw.csv")
    src = open_source(f"replay:{path}?speed=0", mag=False)
    assert src.recording.report.fusion["mode"] == {"s0": "6D"}
    assert open_source(f"replay:{path}").recording.report.fusion["mode"] == {"s0": "9D"}


def test_live_help_mentions_raw_input():
    out = subprocess.run([sys.executable, "-m", "imurig", "live", "--help"],
                         capture_output=True, text=True, check=True).stdout
    for needle in ("/imurig/raw", '"acc": [ax,ay,az]', "--rate HZ", "--acc-unit",
                   "--no-mag", "not estimated", "id,ax,ay,az,gx,gy,gz"):
        assert needle in out, needle
