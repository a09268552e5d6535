"""Sensor Logger's HTTP Push into imurig live (sensorlogger://): two emulated phones POST the
documented JSON schema; the live frames equal offline retarget; the receiver's Host, Origin
and size limits."""

from __future__ import annotations

import http.client
import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from imurig.live.phone import MAX_BODY, ip_host_ok, parse_push
from imurig.live.recorder import read_live_samples
from imurig.live.sources import PacketError, open_source
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli, stop_live
from .test_slimevr import angle_deg, free_port, read_frames, write_map

T0_NS = 1_700_000_000_000_000_000
HEADING = 25.0
PHONES = ["3f2a9c1e-5b7d-4e21-9a0c-6d8e1f2a3b4c", "a1b2c3d4-e5f6-4a1b-8c2d-9e0f1a2b3c4d"]


def push_body(device: str, readings, message_id: int = 0) -> bytes:
    """A push as Sensor Logger sends it: ``readings`` [(time ns, (w, x, y, z))]."""
    return json.dumps({"messageId": message_id, "sessionId": "s-1", "deviceId": device,
                       "payload": [{"name": "orientation", "time": int(t), "values": {
                           "qx": q[1], "qy": q[2], "qz": q[3], "qw": q[0], "roll": 0.0,
                           "pitch": 0.0, "yaw": 0.0}} for t, q in readings]
                       + [{"name": "battery", "time": int(readings[0][0]),
                           "values": {"batteryLevel": 0.8}}]}).encode()


def post(port: int, body: bytes, headers=None) -> tuple[int, str]:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        c.request("POST", "/data", body, {"Content-Type": "application/json",
                                           **(headers or {})})
        r = c.getresponse()
        return r.status, r.read().decode()
    finally:
        c.close()


def test_two_phones_push_live_equals_offline(tmp_path):
    t, truth = arm_circles(rate=50.0, hold=0.5)
    truth = {b: truth[b][:150] for b in ("hips", "rightUpperArm")}
    rec = virtual_recording(t[:150], truth, frame="xsens-nwu", heading_deg=HEADING, seed=6)
    port = free_port()
    take = tmp_path / "take.csv"
    cmd = [sys.executable, "-m", "imurig", "live", "--source",
           f"sensorlogger://127.0.0.1:{port}", "--map",
           str(write_map(tmp_path / "phones.toml", PHONES, list(rec.sensors))),
           "--rig", "a", "--tpose", "first", "--heading", str(HEADING), "--record", str(take),
           "--duration", "60"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert re.search(r"listening on 127\.0\.0\.1", line), line
        t_ns = T0_NS + np.round(rec.times * 1e9).astype(np.int64)
        for i in range(rec.n_frames):  # each phone pushes its reading of this instant
            for k, dev in enumerate(PHONES):
                code, _ = post(port, push_body(dev, [(t_ns[i], rec.q_GS[i, k])], i))
                assert code == 200
        time.sleep(0.5)
    finally:
        err = stop_live(proc)
    assert proc.returncode == 0, err
    got = read_live_samples(take)
    assert got.n_frames == rec.n_frames and got.valid.all()
    assert np.allclose(got.times, rec.times - rec.times[0], atol=1e-6)  # from the first
    off = retarget(rec, load_rig("a"), heading=HEADING)
    lt, _, local = read_frames(str(take) + ".frames.csv")
    last = np.r_[lt[1:] != lt[:-1], True]  # the frame after both phones of an instant
    assert last.sum() == rec.n_frames
    assert angle_deg(local[last], off.local).max() < 1e-4
    out = tmp_path / "offline.csv"
    r = imurig_cli("retarget", take, "--rig", "a", "--heading", HEADING,
                   "-o", out)
    assert r.returncode == 0, r.stderr
    assert angle_deg(read_frames(out)[2], local[last]).max() < 1e-4


def test_the_receiver_refuses_pages_names_and_floods():
    src = open_source("sensorlogger://127.0.0.1:0").start()
    try:
        port = src.address[1]
        good = push_body(PHONES[0], [(T0_NS, (1.0, 0.0, 0.0, 0.0))])
        assert post(port, good)[0] == 200
        # a web page (any Origin), a DNS-rebinding name, a body too large
        assert post(port, good, {"Origin": "http://evil.example"})[0] == 403
        assert post(port, good, {"Host": f"evil.example:{port}"})[0] == 403
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        c.putrequest("POST", "/")
        c.putheader("Content-Length", str(MAX_BODY + 1))
        c.endheaders()
        assert c.getresponse().status == 413
        c.close()
        assert post(port, b"{not json")[0] == 200  # counted malformed, the session goes on
        deadline = time.monotonic() + 5
        while src.malformed < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        samples = src.drain()
        assert [s[1] for s in samples] == [PHONES[0]] and src.malformed == 1
        assert src.refused == 3 and "push refused 3" in src.status_text()
    finally:
        src.stop()


def test_push_parsing_and_network_hosts():
    (t, sid, q, now), = parse_push(push_body("phone-1", [(T0_NS + 5e8, (0, 0, 0, 1.2))]), 3.0)
    assert sid == "phone-1" and now == 3.0 and abs(t - (T0_NS * 1e-9 + 0.5)) < 1e-6
    assert np.allclose(q, (0, 0, 0, 1))  # normalised, w first
    for bad in (b"[]", b'{"payload": 3}', json.dumps({"deviceId": "a,b", "payload": []}).encode(),
                json.dumps({"payload": [{"name": "orientation", "values": {"qw": 1}}]}).encode()):
        with pytest.raises(PacketError):
            parse_push(bad, 0.0)
    assert ip_host_ok(["192.168.1.20:8000"], 8000) and ip_host_ok(["[fe80::1]:8000"], 8000)
    assert not ip_host_ok(["laptop.local:8000"], 8000)   # a name: DNS rebinding's way in
    assert not ip_host_ok(["192.168.1.20:8001"], 8000)
    assert not ip_host_ok(["192.168.1.20:8000", "x:8000"], 8000)
