"""x-IMU3 live through x-io's ximu3 package: an emulated device (a TCP server on loopback
sending the manual's ASCII quaternion messages, ``Q,<timestamp us>,w,x,y,z``) decoded by the
package's own Connection, through imurig live, against offline retarget."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from imurig.errors import ImuRigError
from imurig.live.recorder import read_live_samples
from imurig.live.sources import open_source
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli, needs, stop_live
from .test_slimevr import angle_deg, read_frames

pytestmark = needs("ximu3")
RATE = 50.0


class Device:
    """An x-IMU3's TCP server: each client gets the quaternion messages as ASCII lines."""

    def __init__(self, q, times):
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.q, self.times = q, times
        self.connected = threading.Event()
        self.go = threading.Event()  # set by the test: start sending
        self.sent = 0
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        conn, _ = self.server.accept()
        self.connected.set()
        self.go.wait(20)
        start = time.monotonic()
        with conn:
            for i, (t, (w, x, y, z)) in enumerate(zip(self.times, self.q, strict=True)):
                while time.monotonic() < start + i / RATE:
                    time.sleep(0.0005)
                conn.sendall(f"Q,{int(round(t * 1e6))},{w:.4f},{x:.4f},{y:.4f},{z:.4f}\r\n"
                             .encode())
                self.sent += 1
            time.sleep(0.5)


def test_tcp_device_through_the_ximu3_package(tmp_path):
    t, truth = arm_circles(rate=RATE, hold=0.5)
    truth = {"hips": truth["hips"][:150]}
    rec = virtual_recording(t[:150], truth, frame="xsens-nwu", heading_deg=10.0, seed=2)
    dev = Device(rec.q_GS[:, 0], rec.times + 5.0)
    take = tmp_path / "take.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source",
         f"ximu3://127.0.0.1:{dev.port}?id=hips", "--sensors", "hips", "--tpose", "first",
         "--heading", "10", "--rig", "a", "--record", str(take), "--duration", "60"],
        stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        assert re.search(r"ximu3://", line) and "error" not in line, line
        assert dev.connected.wait(20)
        dev.go.set()
        deadline = time.monotonic() + 30
        while dev.sent < rec.n_frames and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
    finally:
        err = stop_live(proc)
    assert proc.returncode == 0, err
    got = read_live_samples(take)
    assert got.n_frames == rec.n_frames  # every message decoded and recorded
    assert np.allclose(got.times, rec.times - rec.times[0], atol=1e-6)  # device clock
    assert angle_deg(got.q_GS[:, 0], rec.q_GS[:, 0]).max() < 0.02  # 4 decimals in ASCII
    lt, _, local = read_frames(str(take) + ".frames.csv")
    out = tmp_path / "offline.csv"
    r = imurig_cli("retarget", take, "--rig", "a", "--heading", "10",
                   "-o", out)
    assert r.returncode == 0, r.stderr
    assert angle_deg(read_frames(out)[2], local).max() < 1e-4
    off = retarget(rec, load_rig("a"), heading=10.0)
    assert angle_deg(local, off.local).max() < 0.05


def test_udp_needs_host_and_tcp_refusals_name_the_fix():
    with pytest.raises(ImuRigError, match="--host"):
        open_source("ximu3udp://127.0.0.1:9000?receive=8000")
    with pytest.raises(ImuRigError, match="receive"):
        open_source("ximu3udp://127.0.0.1:9000", host_allowed=True)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    r = imurig_cli("live", "--source", f"ximu3://127.0.0.1:{port}", "--sensors", "hips",
                   "--duration", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
