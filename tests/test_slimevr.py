"""SlimeVR trackers: imurig live as the SlimeVR server for an emulated set of firmware trackers
(tests/trackers/slimevr_emulator.py, written from the firmware's packet layouts)."""

from __future__ import annotations

import re
import struct
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import frames
from imurig.live.recorder import read_live_samples
from imurig.live.slimevr import (
    HANDSHAKE_REPLY,
    SlimeVRProtocol,
    parse_slimevr,
)
from imurig.live.sources import RESET, TPOSE, PacketError, open_source
from imurig.mapping import retarget
from imurig.recording import Recording
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli, seed, stop_live
from .test_live import free_port
from .trackers.slimevr_emulator import Tracker

HEADING = 35.0
RATE = 50.0
N = 250  # five seconds
MACS = [bytes([0xAA, 0xBB, 0xCC, 0x5E, 0x1F, k]) for k in (0x0D, 0x0E, 0x0F)]
IDS = [f"aa:bb:cc:5e:1f:{m[-1]:02x}/{s}" for m in MACS for s in (0, 1)]
BONES = ["hips", "rightUpperArm", "rightLowerArm", "rightHand", "leftUpperArm", "head"]
VANISH = (100, 170)  # frames during which the third tracker is gone (1.4 s), then reboots


def scene():
    t, truth = arm_circles(rate=RATE, hold=0.5)
    t = t[:N]
    truth = {b: q[:N] for b, q in truth.items()}
    s = t - t[0]
    left = Rotation.from_rotvec(np.outer(np.sin(2 * np.pi * s / 3.0), [0.9, 0.2, 0.3]))
    nod = Rotation.from_rotvec(np.outer(0.4 * np.sin(2 * np.pi * s / 2.0), [0.0, 1.0, 0.2]))
    hips = Rotation.from_quat(truth["hips"], scalar_first=True)
    truth["leftUpperArm"] = (hips * left).as_quat(scalar_first=True)
    truth["head"] = (hips * nod).as_quat(scalar_first=True)
    rec = virtual_recording(t, truth, frame="enu", heading_deg=HEADING,
                            seed=seed("slimevr") % 1000)
    return rec


def write_map(path, ids=IDS, bones=BONES):
    path.write_text("[sensors]\n" + "".join(f'"{i}" = "{b}"\n' for i, b in
                                            zip(ids, bones, strict=True)))
    return path


def read_frames(path):
    """(times, joint names, local (F, J, 4)) of an animation CSV / live frames file."""
    lines = [ln for ln in open(path).read().splitlines() if ln and not ln.startswith("#")]
    header = lines[0].split(",")
    data = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]])
    names = [c[:-2] for c in header[4::4]]
    return data[:, 0], names, data[:, 4:].reshape(len(data), -1, 4)


def angle_deg(a, b):
    return np.rad2deg((Rotation.from_quat(a.reshape(-1, 4), scalar_first=True).inv()
                       * Rotation.from_quat(b.reshape(-1, 4), scalar_first=True)).magnitude())


def get_status(url):
    with urllib.request.urlopen(url + "/status", timeout=5) as r:
        return r.read().decode()


def test_three_trackers_two_sensors_live_equals_offline(tmp_path):
    rec = scene()
    q = rec.q_GS  # (N, 6, 4) in the firmware's z-up frame (enu), w first
    port = free_port()
    take = tmp_path / "take.csv"
    cmd = [sys.executable, "-m", "imurig", "live", "--source", f"slimevr://127.0.0.1:{port}",
           "--map", str(write_map(tmp_path / "trackers.toml")), "--rig", "a",
           "--tpose", "first", "--heading", str(HEADING), "--record", str(take),
           "--duration", "60"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    trackers = []
    statuses = {}
    try:
        line = proc.stderr.readline()
        assert "listening on 127.0.0.1" in line, line
        control = re.search(r"control (http://\S+) ", line).group(1)
        server = ("127.0.0.1", port)
        # the first tracker loses the server's first reply: it must handshake again
        trackers = [Tracker(m, server, bundle=k == 1, drop_replies=1 if k == 0 else 0)
                    for k, m in enumerate(MACS)]
        for t in trackers:
            t.handshake()
        assert trackers[0].handshakes_sent >= 2 and trackers[0].replies_seen >= 2
        for k, t in enumerate(trackers):
            t.send_status(battery=0.87 - 0.1 * k, volts=3.9, dbm=-52 - k, celsius=31.0 + k)
        sent = np.zeros((N, 6), bool)
        start = time.monotonic()
        for i in range(N):
            while time.monotonic() < start + i / RATE:
                time.sleep(0.0005)
            if i == VANISH[0]:
                trackers[2].mute = True
            if i == VANISH[1]:  # the tracker comes back: a reboot, a new handshake
                trackers[2].mute = False
                trackers[2].handshake()
                trackers[2].send_status(battery=0.67, volts=3.7, dbm=-54, celsius=33.0)
            if i == VANISH[1] - 5:
                statuses["gone"] = get_status(control)
            for k, t in enumerate(trackers):
                if not t.mute:
                    t.send_rotations({0: q[i, 2 * k], 1: q[i, 2 * k + 1]})
                    sent[i, 2 * k:2 * k + 2] = True
        time.sleep(1.2)  # a heartbeat and a ping more
        statuses["end"] = get_status(control)
    finally:
        err = stop_live(proc)
        for t in trackers:
            t.close()
    assert proc.returncode == 0, err
    assert "waiting for squat" in statuses["end"]  # --squat is the default for SlimeVR
    # battery, signal, temperature and ping of each device, and the vanished one as gone
    for k, tail in enumerate(("1f0d", "1f0e", "1f0f")):
        m = re.search(tail + r"( gone)? (\d+)% (-\d+)dBm (\d+)C (\d+)ms", statuses["end"])
        assert m and not m.group(1), statuses["end"]
        assert int(m.group(3)) == -52 - k
    assert re.search(r"1f0f gone", statuses["gone"]), statuses["gone"]
    # heartbeats and pings kept every tracker connected (the firmware gives up after 3 s)
    for t in trackers:
        assert t.heartbeats >= 8 and t.pings >= 3 and t.acks >= 2 and t.server_features == b"\x01"
    # every sample sent arrived and was recorded, in order
    got = read_live_samples(take)
    assert sorted(got.sensors) == sorted(IDS)
    for k, sid in enumerate(IDS):
        col = got.sensors.index(sid)
        rows = got.q_GS[got.valid[:, col], col]
        assert len(rows) == sent[:, k].sum()
        assert np.abs(rows - q[sent[:, k], k]).max() < 1e-6  # float32 on the wire
    # the live frames against offline retarget of the recording as streamed (the vanished
    # tracker's samples missing: they hold, as live)
    rig = load_rig("a")
    streamed = np.where(sent[..., None], q, np.nan)
    off = retarget(Recording(times=rec.times, sensors=IDS, q_GS=streamed, frame="enu",
                             bones=dict(zip(IDS, BONES, strict=True))), rig, heading=HEADING)
    lt, names, local = read_frames(str(take) + ".frames.csv")
    assert names == list(rig.names)
    # which emulator frame each live frame shows: the latest sample of each sensor by then
    idx_by_sensor = {sid: np.nonzero(sent[:, k])[0] for k, sid in enumerate(IDS)}
    times_by_sensor = {sid: got.times[got.valid[:, got.sensors.index(sid)]] for sid in IDS}
    matched = 0
    errs = []
    for f, t in enumerate(lt):
        # the take's times have 6 decimals, the frames' 9 significant digits
        latest = {sid: idx_by_sensor[sid][np.searchsorted(times_by_sensor[sid], t + 2e-6,
                                                          "right") - 1] for sid in IDS}
        i = max(latest.values())
        if all(latest[sid] == idx_by_sensor[sid][idx_by_sensor[sid] <= i].max()
               for sid in IDS):
            errs.append(angle_deg(local[f], off.local[i]).max())
            matched += 1
    assert matched >= 0.9 * N, (matched, len(lt))
    assert max(errs) < 1e-4, max(errs)
    # imurig retarget of the recording equals the live result, frame for frame
    out = tmp_path / "offline.csv"
    first_complete = np.argmax(np.cumsum(got.valid, axis=0).min(axis=1) > 0)
    tpose = [] if first_complete == 0 else \
        ["--tpose", f"{got.times[0]:.6f}:{got.times[first_complete]:.6f}"]
    r = imurig_cli("retarget", take, "--rig", "a", "--heading", HEADING,
                   "-o", out, *tpose)
    assert r.returncode == 0, r.stderr
    ot, onames, olocal = read_frames(out)
    assert onames == names
    pos = np.searchsorted(ot, lt - 2e-6)  # 6 decimals in the take, 9 digits in frames
    assert np.allclose(ot[pos], lt, atol=2e-6)
    assert angle_deg(olocal[pos], local).max() < 1e-4


# -- the protocol, packet by packet -------------------------------------------------------------
def _handshake(mac=b"\xaa\xbb\xcc\x5e\x1f\x0d"):
    return struct.pack(">IQ", 3, 0) + struct.pack(">iiiiiii", 3, 5, 2, 0, 0, 0, 19) + \
        b"\x050.5.0" + mac


def test_handshake_reply_and_mac_ids():
    p = SlimeVRProtocol()
    samples, replies = p.receive(_handshake(), ("10.0.0.5", 4567), 1.0)
    assert samples == [] and replies == [(HANDSHAKE_REPLY, ("10.0.0.5", 4567))]
    assert HANDSHAKE_REPLY[:13] == b"\x03Hey OVR =D 5" and len(HANDSHAKE_REPLY) == 64
    q = Rotation.from_rotvec([0.3, -0.2, 1.1])
    x, y, z, w = q.as_quat()
    data = struct.pack(">IQBB4fB", 17, 1, 1, 1, x, y, z, w, 0)
    samples, _ = p.receive(data, ("10.0.0.5", 4567), 1.1)
    (sid, got), = samples
    assert sid == "aa:bb:cc:5e:1f:0d/1"
    assert np.allclose(got, q.as_quat(scalar_first=True), atol=1e-6)  # w first
    # an older packet number is dropped, as the server does; a new handshake restarts it
    assert p.receive(data, ("10.0.0.5", 4567), 1.2) == ([], [])
    assert p.late == 1
    # another address without a handshake is ignored (the tracker will handshake)
    assert p.receive(data, ("10.0.0.6", 4567), 1.3) == ([], []) and p.unknown == 1
    # the same MAC from another address (a new DHCP lease) is the same device
    p.receive(_handshake(), ("10.0.0.7", 4000), 2.0)
    assert len(p.devices) == 1
    samples, _ = p.receive(data, ("10.0.0.7", 4000), 2.1)
    assert samples[0][0] == "aa:bb:cc:5e:1f:0d/1"


def test_sensor_info_ping_and_user_actions():
    p = SlimeVRProtocol()
    a = ("127.0.0.1", 5000)
    p.receive(_handshake(), a, 0.0)
    _, replies = p.receive(struct.pack(">IQBBB", 15, 1, 0, 1, 10), a, 0.1)
    assert replies == [(struct.pack(">IBB", 15, 0, 1), a)]  # the ack the firmware reads
    out = p.keepalive(0.5, -1.0)
    kinds = sorted(struct.unpack_from(">I", d)[0] for d, _ in out)
    assert kinds == [1, 10]
    ping = next(d for d, _ in out if d[3] == 10)
    p.receive(ping, a, 0.52)  # the tracker sends it back
    assert abs(p.devices["aa:bb:cc:5e:1f:0d"].rtt - 0.02) < 1e-9
    p.receive(struct.pack(">IQB", 21, 3, 2), a, 0.6)
    p.receive(struct.pack(">IQB", 21, 4, 3), a, 0.7)
    assert p.requests == [TPOSE, RESET]


def test_bundles_and_compact_rotations():
    p = SlimeVRProtocol()
    a = ("127.0.0.1", 5000)
    p.receive(_handshake(), a, 0.0)
    qs = [Rotation.from_rotvec(v) for v in ([0.1, 0.2, 0.3], [-1.0, 0.5, 0.0])]
    items = b""
    for s, r in enumerate(qs):
        x, y, z, w = r.as_quat()
        inner = struct.pack(">IBB4fB", 17, s, 1, x, y, z, w, 0)
        items += struct.pack(">H", len(inner)) + inner
    samples, _ = p.receive(struct.pack(">IQ", 100, 5) + items, a, 0.1)
    assert [s for s, _ in samples] == ["aa:bb:cc:5e:1f:0d/0", "aa:bb:cc:5e:1f:0d/1"]
    for (_, got), r in zip(samples, qs, strict=True):
        assert np.allclose(got, r.as_quat(scalar_first=True), atol=1e-6)
    x, y, z, w = (np.round(qs[1].as_quat() * 32767)).astype(int)
    inner = struct.pack(">BBhhhhhhh", 23, 2, x, y, z, w, 0, 0, 0)
    samples, _ = p.receive(struct.pack(">IQ", 101, 6) + bytes([len(inner)]) + inner, a, 0.2)
    assert samples[0][0].endswith("/2")
    assert angle_deg(np.array(samples[0][1]), qs[1].as_quat(scalar_first=True)) < 0.01


def test_the_firmware_frame_is_z_up():
    """The server turns the firmware's quaternion into its y-up frame by -90 degrees about x
    (AXES_OFFSET): the firmware's z is up and its y forward, imurig's enu."""
    axes = Rotation.from_rotvec([-np.pi / 2, 0, 0]).as_matrix()  # y-up frame <- firmware
    assert np.allclose(axes @ [0, 0, 1], [0, 1, 0])     # firmware z -> server up
    assert np.allclose(axes @ [0, 1, 0], [0, 0, -1])    # firmware y -> OpenGL forward (-z)
    enu = frames.get("enu")
    assert tuple(enu.axes) == ("right", "forward", "up")


@pytest.mark.parametrize("data", [b"", b"\x00" * 11, struct.pack(">IQ", 17, 1) + b"\x01",
                                  struct.pack(">IQBB4fB", 17, 1, 0, 1, 0, 0, 0, 0, 0),
                                  struct.pack(">IQ", 100, 1) + b"\x00\x40" + b"\x00" * 8,
                                  struct.pack(">IQ", 100, 1) + b"\x00\x0c" +
                                  struct.pack(">IQ", 100, 1)])
def test_malformed_packets_are_packet_errors(data):
    with pytest.raises(PacketError):
        parse_slimevr(data)


def test_only_loopback_unless_asked():
    from imurig.errors import ImuRigError

    with pytest.raises(ImuRigError, match="--host"):
        open_source("slimevr://0.0.0.0:0")
    src = open_source("slimevr://127.0.0.1:0")
    try:
        assert src.address[0] == "127.0.0.1" and src.frame == "enu"
    finally:
        src.sock.close()
