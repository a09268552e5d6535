"""Live path: packets in, VMC out, faults survived, recordings kept."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.io.csv import write_recording_csv
from imurig.live.online import OnlineMapper
from imurig.live.recorder import read_live_samples
from imurig.live.sinks import normalised_humanoid
from imurig.live.sources import PacketError, UdpSource, parse_json, parse_line, parse_osc
from imurig.mapping import retarget
from imurig.synth import arm_circles, expected_world_delta, virtual_recording

HEADING = 35.0
# Unity HumanBodyBones parents, written out independently of imurig
HBB_PARENT = {
    "Hips": None, "Spine": "Hips", "Chest": "Spine", "UpperChest": "Chest", "Neck": "UpperChest",
    "Head": "Neck", "LeftShoulder": "UpperChest", "LeftUpperArm": "LeftShoulder",
    "LeftLowerArm": "LeftUpperArm", "LeftHand": "LeftLowerArm", "RightShoulder": "UpperChest",
    "RightUpperArm": "RightShoulder", "RightLowerArm": "RightUpperArm",
    "RightHand": "RightLowerArm", "LeftUpperLeg": "Hips", "LeftLowerLeg": "LeftUpperLeg",
    "LeftFoot": "LeftLowerLeg", "LeftToes": "LeftFoot", "RightUpperLeg": "Hips",
    "RightLowerLeg": "RightUpperLeg", "RightFoot": "RightLowerLeg", "RightToes": "RightFoot",
}


@pytest.fixture(scope="module")
def scene():
    t, truth = arm_circles(rate=120.0, hold=0.5)
    n = 240  # two seconds at 120 Hz
    truth = {b: q[:n] for b, q in truth.items()}
    rec = virtual_recording(t[:n], truth, frame="enu", heading_deg=HEADING, seed=5)
    return rec, truth


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class VmcReceiver:
    """A real python-osc server collecting VMC frames keyed by /VMC/Ext/T."""

    def __init__(self):
        self.frames, self.current = {}, {}
        d = Dispatcher()
        d.map("/VMC/Ext/Bone/Pos", self.bone)
        d.map("/VMC/Ext/T", self.time)
        d.map("/VMC/Ext/Bone/Pos", self.types, needs_reply_address=False)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        self.float_only = True
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def bone(self, addr, name, *vals):
        self.current[name] = vals

    def types(self, addr, name, *vals):
        self.float_only &= all(isinstance(v, float) for v in vals)

    def time(self, addr, t):
        self.frames[round(t, 6)] = dict(self.current)
        self.current = {}

    def close(self):
        self.server.shutdown()


def send_json(sock, port, t, sensors, q):
    sock.sendto(json.dumps({"t": float(t), "sensors": {
        s: list(map(float, v)) for s, v in zip(sensors, q, strict=True)}}).encode(),
        ("127.0.0.1", port))


def udp_to_vmc(rec, port: int, vmc, *, tpose: str, duration: float) -> subprocess.Popen:
    """`imurig live` from UDP on ``port`` to the VMC receiver, stderr piped (text)."""
    return subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"udp://127.0.0.1:{port}",
         "--sensors", ",".join(rec.sensors), "--frame", "enu", "--heading", str(HEADING),
         "--tpose", tpose, "--vmc", f"127.0.0.1:{vmc.port}", "--duration", str(duration)],
        stderr=subprocess.PIPE, text=True)


def test_udp_to_vmc_matches_offline_and_truth_with_no_frame_missing(scene, tmp_path):
    rec, truth = scene
    port = free_port()
    vmc = VmcReceiver()
    proc = udp_to_vmc(rec, port, vmc, tpose="first", duration=8)
    try:
        line = proc.stderr.readline()
        assert "listening" in line, line
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        start = time.monotonic()
        for i in range(rec.n_frames):  # paced at 120 Hz
            while time.monotonic() < start + i / 120.0:
                time.sleep(0.0002)
            send_json(sock, port, rec.times[i], rec.sensors, rec.q_GS[i])
        deadline = time.monotonic() + 3
        while len(vmc.frames) < rec.n_frames and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        vmc.close()
    assert len(vmc.frames) == rec.n_frames  # none missing at 120 Hz
    assert vmc.float_only
    times = sorted(vmc.frames)
    np.testing.assert_allclose(times, rec.times, atol=1e-5)
    # offline retarget onto the normalised humanoid, same T-pose and heading
    hum = normalised_humanoid()
    off = retarget(rec, hum, heading=HEADING)
    bone_of = hum.bone_of_joint()
    joints = sorted(bone_of)
    names = [bone_of[j][0].upper() + bone_of[j][1:] for j in joints]
    got = np.array([[vmc.frames[t][n][3:] for n in names] for t in times])  # x, y, z, w
    err = (Rotation.from_quat(got.reshape(-1, 4)).inv() * Rotation.from_quat(
        off.local[:, joints].reshape(-1, 4), scalar_first=True)).magnitude()
    assert np.rad2deg(err.max()) < 1e-4
    # receiver side: compose the received locals from an identity T-pose, compare with truth
    for i in (0, 60, 120, 239):
        got = vmc.frames[times[i]]
        world = {}
        for name in HBB_PARENT:
            x, y, z, w = got[name][3:]
            loc = Rotation.from_quat([x, y, z, w])
            p = HBB_PARENT[name]
            world[name] = loc if p is None else world[p] * loc
        for b in truth:
            exp = expected_world_delta(truth[b][i], "unity", hum.facing())
            name = b[0].upper() + b[1:]
            err = (Rotation.from_quat(exp, scalar_first=True).inv() * world[name]).magnitude()
            assert np.rad2deg(err) < 1e-4


def mapper_for(rec):
    return OnlineMapper(normalised_humanoid(), dict(rec.bones), rec.frame, heading=HEADING,
                        stale_after=0.5)


def samples_at(rec, i, now, skip=()):
    return [(float(rec.times[i]), s, tuple(rec.q_GS[i, k]), now)
            for k, s in enumerate(rec.sensors) if s not in skip]


def test_silent_sensor_for_two_seconds():
    t, truth = arm_circles(rate=60.0)
    rec = virtual_recording(t, truth, frame="enu", heading_deg=HEADING, seed=2)
    m = mapper_for(rec)
    m.update(samples_at(rec, 0, 0.0), 0.0)
    m.capture_tpose(0.0)
    off = retarget(rec, normalised_humanoid(), heading=HEADING)
    hand = m.rig.humanoid["rightHand"]
    quiet = range(100, 100 + 120)  # two seconds at 60 Hz
    mapper = m.mapper
    for i in range(1, 400):
        now = i / 60.0
        m.update(samples_at(rec, i, now, skip=("rightHand",) if i in quiet else ()), now)
        if i in quiet and i > 100 + 40:
            assert m.silent(now) == ["rightHand"]
            # the hand keeps its world rotation from its last sample
            w = m.world()[hand]
            last = m.mapper.world(rec.q_GS[99])[hand]
            assert abs(np.dot(w, last)) > 1 - 1e-12
        if i >= 100 + 120:  # back: same calibration, same pose as offline
            assert m.silent(now) == [] and m.mapper is mapper
            np.testing.assert_allclose(np.abs(np.sum(m.local() * off.local[i], -1)), 1,
                                       atol=1e-12)


def test_out_of_order_packets_are_dropped_and_counted(scene):
    rec, _ = scene
    m = mapper_for(rec)
    m.update(samples_at(rec, 0, 0.0), 0.0)
    m.capture_tpose()
    m.update(samples_at(rec, 10, 0.1), 0.1)
    before = m.local().copy()
    used = m.update(samples_at(rec, 5, 0.2), 0.2)  # older than what we have
    assert used == 0 and m.out_of_order == len(rec.sensors)
    np.testing.assert_array_equal(m.local(), before)


def test_malformed_packets_are_counted_and_the_rest_served(scene):
    rec, _ = scene
    src = UdpSource("127.0.0.1", 0, parse_json).start()
    m = mapper_for(rec)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rng = np.random.default_rng(0)
    bad = 0
    for i in range(200):
        if rng.random() < 0.1:
            sock.sendto(rng.bytes(int(rng.integers(1, 80))), src.address)
            bad += 1
        else:
            send_json(sock, src.address[1], rec.times[i], rec.sensors, rec.q_GS[i])
    time.sleep(0.3)
    src.stop()
    samples = src.drain()
    assert src.malformed == bad
    assert len(samples) == (200 - bad) * len(rec.sensors)
    m.update(samples, 0.0)
    assert m.complete


def test_flood_keeps_memory_bounded_and_serving(scene):
    rec, _ = scene
    src = UdpSource("127.0.0.1", 0, parse_json, maxlen=5000).start()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pkt = json.dumps({"t": 1.0, "sensors": {"hips": [1, 0, 0, 0]}}).encode()
    for _ in range(100_000):
        sock.sendto(pkt, src.address)
    time.sleep(0.3)
    assert len(src.queue) <= 5000
    src.drain()
    send_json(sock, src.address[1], 2.0, ["hips"], [[1.0, 0, 0, 0]])
    time.sleep(0.3)
    got = src.drain()
    src.stop()
    assert got and got[-1][0] == 2.0  # still serving after the flood


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_parsers_raise_only_packet_errors(data):
    for parse in (parse_json, parse_osc):
        try:
            parse(data, 0.0)
        except PacketError:
            pass
    try:
        parse_line(data.decode("utf-8", "replace"), 0.0)
    except PacketError:
        pass


def test_packet_forms():
    from pythonosc.osc_message_builder import OscMessageBuilder

    b = OscMessageBuilder("/imurig/sensor")
    for a in ("hips", 1.0, 0.0, 0.0, 0.0, 2.5):
        b.add_arg(a)
    assert parse_osc(b.build().dgram, 9.0) == [(2.5, "hips", (1.0, 0.0, 0.0, 0.0), 9.0)]
    assert parse_osc(OscMessageBuilder("/imurig/tpose").build().dgram, 1.0)[0][1] == "__tpose__"
    with pytest.raises(PacketError):
        parse_json(b'{"t": 1, "sensors": {"hips": [0, 0, 0, 0]}}', 0.0)
    assert parse_line("hips,0,0,0,1.2,3", 0.0) == [(3.0, "hips", (0.0, 0.0, 0.0, 1.0), 0.0)]


def test_recorder_survives_sigkill(tmp_path):
    t, truth = arm_circles(rate=100.0)
    rec = virtual_recording(t, truth, frame="enu", heading_deg=HEADING, seed=3)
    src = write_recording_csv(rec, tmp_path / "in.csv")
    out = tmp_path / "session.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"replay:{src}", "--rig", "a",
         "--heading", str(HEADING), "--tpose", "first", "--record", str(out)],
        stderr=subprocess.PIPE, text=True)
    assert "recording to" in proc.stderr.readline()
    # wait (on the file, not the clock: a loaded machine replays slower) until 2 s are on disk
    seen, deadline = 0.0, time.monotonic() + 120
    while seen < 2.0 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
        try:
            part = read_live_samples(out)
        except FormatError:  # nothing flushed yet
            continue
        seen = part.times[-1] - part.times[0]
    assert seen >= 2.0, "the recorder flushed nothing for 2 s of stream"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(5)
    back = read_live_samples(out)
    assert back.sensors == rec.sensors and back.frame == "enu"
    span = back.times[-1] - back.times[0]
    assert span >= seen  # what was flushed before the kill survives it
    k = int(round((back.times[-1] - rec.times[0]) * 100))
    np.testing.assert_allclose(back.q_GS[: k + 1], rec.q_GS[: k + 1], atol=1e-8)
    frames = np.loadtxt(str(out) + ".frames.csv", delimiter=",", skiprows=1, ndmin=2)
    assert len(frames) >= span * 100 - 100


def test_http_post_captures_the_tpose(scene):
    import urllib.request

    rec, _ = scene
    port = free_port()
    vmc = VmcReceiver()
    proc = udp_to_vmc(rec, port, vmc, tpose="manual", duration=20)
    try:
        line = proc.stderr.readline()
        control = re.search(r"control (http://\S+)", line).group(1)
        token = re.search(r"token (\S+)\)", line).group(1)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(20):  # no T-pose yet: nothing goes out
            send_json(sock, port, rec.times[i], rec.sensors, rec.q_GS[i])
            time.sleep(0.005)
        time.sleep(0.3)
        assert not vmc.frames
        req = urllib.request.Request(control + "/tpose", method="POST",
                                     headers={"X-Imurig-Token": token})
        assert urllib.request.urlopen(req, timeout=5).status == 202
        for i in range(20, 40):
            send_json(sock, port, rec.times[i], rec.sensors, rec.q_GS[i])
            time.sleep(0.005)
        deadline = time.monotonic() + 3
        while len(vmc.frames) < 20 and time.monotonic() < deadline:
            time.sleep(0.05)
        status = urllib.request.urlopen(control + "/status", timeout=5).read().decode()
        assert "calibrated" in status
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
        vmc.close()
    assert len(vmc.frames) == 20  # every sample after the request, with the T-pose at t[20]
    hips = vmc.frames[round(float(rec.times[20]), 6)]["Hips"][3:]
    assert abs(hips[3]) > 1 - 1e-6  # the T-pose frame itself: identity


def test_automatic_tpose_after_standing_still():
    t, truth = arm_circles(rate=50.0, hold=3.0)  # three still seconds, then motion
    rec = virtual_recording(t, truth, frame="enu", heading_deg=HEADING, seed=8)
    m = OnlineMapper(normalised_humanoid(), dict(rec.bones), rec.frame, heading=HEADING,
                     still_seconds=2.0)
    for i in range(rec.n_frames):
        now = float(rec.times[i])
        m.update(samples_at(rec, i, now), now)
        if now < 1.9:
            assert m.mapper is None
    assert m.mapper is not None and 1.9 <= m.tpose_time <= 2.2
    # calibrated on a still T-pose sample: the same as the offline mapping
    off = retarget(rec, normalised_humanoid(), heading=HEADING)
    np.testing.assert_allclose(np.abs(np.sum(m.local() * off.local[-1], -1)), 1, atol=1e-9)


def test_only_loopback_unless_asked():
    from imurig.errors import ImuRigError
    from imurig.live.sources import open_source

    with pytest.raises(ImuRigError, match="only loopback"):
        open_source("udp://0.0.0.0:9000")
    src = open_source("udp://127.0.0.1:0")
    assert src.address[0] == "127.0.0.1"
    src.sock.close()
