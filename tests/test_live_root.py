"""Root motion on the live path: the VMC root message a real OSC receiver gets, in Unity's
frame, against the animation's hips path converted with hand-written axes."""

from __future__ import annotations

import threading
import time

import numpy as np
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from imurig.animation import Animation
from imurig.live.sinks import VmcSink
from imurig.rigs import builtin_rig

from .conftest import AXES_BY_HAND, seed


class RootReceiver:
    """A python-osc server keeping, per /VMC/Ext/T, the root and the hips messages."""

    def __init__(self):
        self.frames: dict[float, dict] = {}
        self.current: dict = {}
        self.types_ok = True
        d = Dispatcher()
        d.map("/VMC/Ext/Root/Pos", self.root)
        d.map("/VMC/Ext/Bone/Pos", self.bone)
        d.map("/VMC/Ext/T", self.time)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = self.server.server_address[1]
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def root(self, addr, name, *vals):
        self.types_ok &= name == "root" and len(vals) == 7 and all(
            isinstance(v, float) for v in vals)
        self.current["root"] = vals

    def bone(self, addr, name, *vals):
        self.current[name] = vals

    def time(self, addr, t):
        self.frames[round(t, 6)] = dict(self.current)
        self.current = {}

    def wait(self, n: int, seconds: float = 10.0) -> None:
        deadline = time.monotonic() + seconds
        while len(self.frames) < n and time.monotonic() < deadline:
            time.sleep(0.01)

    def close(self):
        self.server.shutdown()


def _basis(to: str, frm: str) -> np.ndarray:
    """C_to,frm from the hand-written axes (rows: the frame's axes in a common reference)."""
    return np.array(AXES_BY_HAND[to], float) @ np.array(AXES_BY_HAND[frm], float).T


def walking_root(n: int = 90, rate: float = 30.0):
    """Rig ``a`` in the glTF frame walking a quarter circle of 2 m radius, its hips bobbing
    3 cm and dipping 20 cm in the middle (a squat), with random local rotations."""
    rig = builtin_rig("a")
    rng = np.random.default_rng(seed("vmc-root"))
    t = np.arange(n) / rate
    u = np.linspace(0, np.pi / 2, n)
    hips = rig.offsets[0]
    root = hips + np.stack([2.0 * np.sin(u), 0.03 * np.sin(8 * u) - 0.2 * np.sin(2 * u) ** 8,
                            2.0 * (1 - np.cos(u))], axis=1)
    local = np.tile(rig.rest_local, (n, 1, 1))
    local[:, 0] = rng.normal(size=(n, 4))
    local[:, 0] /= np.linalg.norm(local[:, 0], axis=1, keepdims=True)
    return Animation(skeleton=rig, times=t, local=local, root_translation=root)


def test_vmc_root_pos_carries_the_hips_path_in_unitys_frame():
    anim = walking_root()
    assert anim.skeleton.frame == "gltf"
    want = anim.positions()[:, 0] @ _basis("unity", "gltf").T  # the hips, Unity axes
    u = anim.in_frame("unity")
    rx = RootReceiver()
    sink = VmcSink("127.0.0.1", rx.port, skeleton=u.skeleton)
    try:
        for i in range(anim.n_frames):
            sink.send(float(anim.times[i]), u.local[i], u.root_translation[i])
            time.sleep(0.002)  # UDP on loopback drops a burst's tail; pace like a stream
        rx.wait(anim.n_frames)
    finally:
        sink.close()
        rx.close()
    assert len(rx.frames) == anim.n_frames and rx.types_ok
    times = sorted(rx.frames)
    root = np.array([rx.frames[k]["root"] for k in times])
    hips = np.array([rx.frames[k]["Hips"] for k in times])
    np.testing.assert_allclose(root[:, 3:], [[0, 0, 0, 1]] * len(times))  # no root turn
    # the hips keep their rest offset; the root moves by their displacement
    np.testing.assert_allclose(hips[:, :3], np.tile(hips[0, :3], (len(times), 1)), atol=1e-7)
    got = root[:, :3] + hips[:, :3]
    np.testing.assert_allclose(got, want, atol=1e-5)  # float32 on the wire
    # the walk: 2 m along both horizontal axes (Unity's y is up), back at standing height
    np.testing.assert_allclose(np.abs(got[-1] - got[0]), [2.0, 0.0, 2.0], atol=1e-5)
    # the squat lowers the root by 20 cm
    assert got[:, 1].min() < want[0, 1] - 0.19


def test_vmc_without_root_motion_sends_the_rest_position_and_a_nan_root_is_no_step():
    rig = builtin_rig("a").in_frame("unity")
    sink = VmcSink("127.0.0.1", 9, skeleton=rig)
    try:
        rest = sink.root_position(None)
        np.testing.assert_allclose(rest, rig.root_parent_position)
        np.testing.assert_allclose(sink.root_position(rig.offsets[0]), rest)
        moved = sink.root_position(rig.offsets[0] + [0.5, -0.1, 0.25])
        np.testing.assert_allclose(moved - rest, [0.5, -0.1, 0.25])
        a = sink.bundle(1.0, rig.rest_local, np.array([np.nan, 0.0, 0.0]))
        b = sink.bundle(1.0, rig.rest_local, None)
        assert a == b
    finally:
        sink.close()
