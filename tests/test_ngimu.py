"""x-io NGIMU: its OSC messages over UDP (an emulator built with python-osc, from the NGIMU
user manual's message tables) through imurig live, against offline retarget."""

from __future__ import annotations

import math
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from scipy.spatial.transform import Rotation

from imurig.live.ngimu import NgimuSource, parse_ngimu
from imurig.live.recorder import read_live_samples
from imurig.live.sources import PacketError, RawSample, open_source
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli, stop_live
from .test_slimevr import angle_deg, free_port, read_frames, write_map

HEADING = -20.0
RATE = 50.0
N = 200
EPOCH = 3_900_000_000.0  # seconds since 1900 (the NTP era of 2023)


def bundle(t: float, messages) -> bytes:
    """An NGIMU-style bundle: an NTP time tag (python-osc takes seconds since 1970)."""
    b = OscBundleBuilder(t - 2_208_988_800.0)
    for address, args in messages:
        m = OscMessageBuilder(address)
        for a in args:
            m.add_arg(float(a), "f")
        b.add_content(m.build())
    return b.build().dgram


def test_quaternion_and_sensors_messages():
    q = Rotation.from_rotvec([0.2, -0.4, 0.9]).as_quat(scalar_first=True)
    data = bundle(EPOCH + 12.5, [("/quaternion", q), ("/battery", [87.0, 60.0, 3.9, 0.1]),
                                 ("/sensors", [90, 0, -45, 0, 0, 1, 20, 0, -40, 1013])])
    (t, sid, got, now), = parse_ngimu(data, 7.0, "8001")
    assert sid == "8001" and now == 7.0
    assert abs(t - (EPOCH + 12.5)) < 1e-6  # the device's time tag, not the arrival
    assert np.allclose(got, q, atol=1e-6)  # w first, as the NGIMU sends it
    (_, _, raw, _), = parse_ngimu(data, 7.0, "8001", use="sensors")
    assert isinstance(raw, RawSample)
    assert np.allclose(raw.gyr, [math.pi / 2, 0, -math.pi / 4])  # deg/s -> rad/s
    assert np.allclose(raw.acc, [0, 0, 9.80665])                  # g -> m/s2
    assert np.allclose(raw.mag, [20, 0, -40])                     # uT
    with pytest.raises(PacketError):
        parse_ngimu(bundle(EPOCH, [("/quaternion", [1, 0, 0])]), 0.0, "8001")
    with pytest.raises(PacketError):
        parse_ngimu(b"#bundle\0" + b"\0" * 8 + b"\xff\xff\xff\xf0", 0.0, "8001")


def test_several_ngimus_on_one_port_by_sender():
    src = open_source("ngimu://127.0.0.1:0?id=sender").start()
    try:
        port = src.ports[0]
        for host in ("127.0.0.1", "127.0.0.2"):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            s.sendto(bundle(EPOCH, [("/quaternion", [1, 0, 0, 0])]), ("127.0.0.1", port))
            s.close()
        deadline = time.monotonic() + 5
        got = []
        while len(got) < 2 and time.monotonic() < deadline:
            got += src.drain()
            time.sleep(0.01)
        assert sorted(s[1] for s in got) == ["127.0.0.1", "127.0.0.2"]
    finally:
        src.stop()
    assert isinstance(src, NgimuSource) and src.frame == "xsens-nwu"


def test_ngimu_round_trip_live_equals_offline(tmp_path):
    t, truth = arm_circles(rate=RATE, hold=0.5)
    truth = {b: q[:N] for b, q in truth.items()}
    rec = virtual_recording(t[:N], truth, frame="xsens-nwu", heading_deg=HEADING, seed=11)
    ports = [free_port() for _ in rec.sensors]
    ids = [str(p) for p in ports]
    take = tmp_path / "take.csv"
    cmd = [sys.executable, "-m", "imurig", "live", "--source",
           "ngimu://127.0.0.1:" + ",".join(ids), "--map",
           str(write_map(tmp_path / "ngimu.toml", ids, rec.sensors)), "--rig", "a",
           "--tpose", "first", "--heading", str(HEADING), "--record", str(take),
           "--duration", "60"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert re.search(r"listening on 127\.0\.0\.1", line), line
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in ports]
        start = time.monotonic()
        for i in range(N):
            while time.monotonic() < start + i / RATE:
                time.sleep(0.0005)
            for k, (s, p) in enumerate(zip(socks, ports, strict=True)):
                s.sendto(bundle(EPOCH + rec.times[i], [("/quaternion", rec.q_GS[i, k]),
                                                       ("/sensors", [0] * 10)]),
                         ("127.0.0.1", p))
        time.sleep(0.5)
    finally:
        err = stop_live(proc)
    assert proc.returncode == 0, err
    got = read_live_samples(take)
    assert got.n_frames == N and got.valid.all()  # one row per time tag, all four sensors
    assert np.allclose(got.times, rec.times - rec.times[0], atol=1e-5)  # from the first tag
    rig = load_rig("a")
    off = retarget(rec, rig, heading=HEADING)
    lt, names, local = read_frames(str(take) + ".frames.csv")
    assert names == list(rig.names)
    # every live frame after the last sensor of a time tag arrived shows that sample
    i = np.searchsorted(rec.times - rec.times[0], lt - 1e-5)
    complete = np.r_[lt[1:] != lt[:-1], True]  # the last frame of each time
    assert complete.sum() == N
    err = angle_deg(local[complete], off.local[i[complete]])
    assert err.max() < 1e-4, err.max()
    out = tmp_path / "offline.csv"
    r = imurig_cli("retarget", take, "--rig", "a", "--heading", HEADING,
                   "-o", out)
    assert r.returncode == 0, r.stderr
    ot, _, olocal = read_frames(out)
    assert angle_deg(olocal, local[complete]).max() < 1e-4


def test_ngimu_sensors_fused_live(tmp_path):
    """``?use=sensors``: the /sensors message (deg/s, g, uT) fused by the session's causal VQF;
    an NGIMU lying still, tilted 30 degrees about x, ends with its z axis 30 degrees off up."""
    from scipy.spatial.transform import Rotation

    port = free_port()
    take = tmp_path / "take.csv"
    tilt = Rotation.from_rotvec([np.deg2rad(30), 0, 0])
    g_S = tilt.inv().apply([0, 0, 1.0])  # the specific force in the sensor's axes, in g
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source",
         f"ngimu://127.0.0.1:{port}?use=sensors", "--map",
         str(write_map(tmp_path / "m.toml", [str(port)], ["hips"])), "--frame", "xsens-nwu",
         "--rate", "50", "--no-mag", "--tpose", "first", "--record", str(take),
         "--duration", "60"], stderr=subprocess.PIPE, text=True)
    try:
        assert "listening" in proc.stderr.readline()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        start = time.monotonic()
        for i in range(150):
            while time.monotonic() < start + i / 50.0:
                time.sleep(0.0005)
            s.sendto(bundle(EPOCH + i / 50.0, [("/sensors", [0, 0, 0, *g_S, 20, 0, -40,
                                                             1013])]), ("127.0.0.1", port))
        time.sleep(0.5)
    finally:
        err = stop_live(proc)
    assert proc.returncode == 0, err
    assert "fused 1 raw at 50 Hz" in err
    got = read_live_samples(take)
    z = Rotation.from_quat(got.q_GS[-1, 0], scalar_first=True).apply([0, 0, 1])
    assert abs(np.rad2deg(np.arccos(np.clip(z[2], -1, 1))) - 30.0) < 1.0
