"""`imurig live --view`: the browser viewer follows the live stream."""

import json
import re
import signal
import socket
import subprocess
import sys
import urllib.request

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.io.csv import write_recording_csv
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .test_viewer import need_browser, probe

HEADING = 20.0


def free_tcp_ports(n: int) -> list[int]:
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def test_live_view_shows_the_streamed_pose(tmp_path):
    need_browser()
    t, truth = arm_circles(rate=60.0, hold=0.2)
    n = 150
    rec = virtual_recording(t[:n], {b: q[:n] for b, q in truth.items()}, frame="enu",
                            heading_deg=HEADING, seed=4)
    src = write_recording_csv(rec, tmp_path / "rec.csv")
    page_port, ws_port = free_tcp_ports(2)  # both settable: the page's and the stream's
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"replay:{src}", "--view",
         str(page_port), "--ws-port", str(ws_port), "--tpose", "first", "--heading",
         str(HEADING), "--duration", "120"],
        stderr=subprocess.PIPE, text=True)
    try:
        url = re.search(r"viewer (http://[^\s;]+)", proc.stderr.readline()).group(1)
        assert url == f"http://127.0.0.1:{page_port}/"
        cfg = json.loads(urllib.request.urlopen(url + "config.json", timeout=30).read())
        assert cfg["live"]["ws"] == f"ws://127.0.0.1:{ws_port}"
        out = probe(url, [
            {"eval": "new Promise((r) => { const w = () => (window.imurigViewer.live && "
                     f"window.imurigViewer.live.t >= {float(rec.times[-1] - 1e-6)!r}) ? r(1) "
                     ": setTimeout(w, 100); w(); })"},
            {"eval": "window.imurigViewer.live"},
            {"eval": "window.imurigViewer.boneWorldQuaternions(0)"},
            # the clip's controls (play, timeline, clock, speed, their keys' hint): not drawn
            {"eval": "[...document.querySelectorAll('[data-needs=\"clip\"]')].map((e) => "
                     "[e.id || e.className || e.tagName, e.getClientRects().length === 0])"},
            {"eval": "document.getElementById('hud').getClientRects().length > 0"},
        ], tmp_path)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
    live, world = out["results"][1], out["results"][2]
    clip = out["results"][3]
    assert len(clip) == 3 and all(hidden for _, hidden in clip), clip
    assert out["results"][4]  # the rest of the panel is there
    assert live["frames"] >= 1 and abs(live["t"] - rec.times[-1]) < 1e-6
    rig = load_rig("a")  # what imurig live --view shows, as imurig retarget --rig a loads it
    off = retarget(rec, rig, heading=HEADING).world()[-1]
    err = [(Rotation.from_quat(world[name]).inv() *
            Rotation.from_quat(off[j], scalar_first=True)).magnitude()
           for j, name in enumerate(rig.names)]
    assert np.rad2deg(max(err)) < 0.5
