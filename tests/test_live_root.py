"""Root motion on the live path: the VMC root message a real OSC receiver gets, in Unity's
frame, against the animation's hips path converted with hand-written axes; a live session
with leg sensors sends and records the root path the offline retarget finds, through bad
packets; the root modes."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer
from scipy.spatial.transform import Rotation

from imurig.animation import Animation
from imurig.errors import ImuRigError
from imurig.footlock import lock_planted_feet
from imurig.live.root import LiveRoot
from imurig.live.session import Session
from imurig.live.sinks import VmcSink, normalised_humanoid
from imurig.live.sources import Source
from imurig.mapping import retarget
from imurig.recording import read_recording
from imurig.rigs import builtin_rig, load_rig
from imurig.rootmotion import root_motion
from imurig.synth import virtual_recording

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
    # UDP: a loaded machine may drop a datagram; every one that arrives must be right
    assert len(rx.frames) >= 0.9 * anim.n_frames and rx.types_ok
    times = sorted(rx.frames)
    idx = np.round(np.array(times) * 30.0).astype(int)
    root = np.array([rx.frames[k]["root"] for k in times])
    hips = np.array([rx.frames[k]["Hips"] for k in times])
    np.testing.assert_allclose(root[:, 3:], [[0, 0, 0, 1]] * len(times))  # no root turn
    # the hips keep their rest offset; the root moves by their displacement
    np.testing.assert_allclose(hips[:, :3], np.tile(hips[0, :3], (len(times), 1)), atol=1e-7)
    got = root[:, :3] + hips[:, :3]
    np.testing.assert_allclose(got, want[idx], atol=1e-5)  # float32 on the wire
    # the path sent: 2 m along both horizontal axes (Unity's y is up), back at standing
    # height, with the squat 20 cm down in the middle
    np.testing.assert_allclose(np.abs(want[-1] - want[0]), [2.0, 0.0, 2.0], atol=1e-5)
    assert want[:, 1].min() < want[0, 1] - 0.19
    assert np.ptp(got[:, 1]) > 0.1 and np.ptp(got[:, 0]) > 1.5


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


# --------------------------------------------------------------------------------------------
# a live session: leg sensors in, the root walks out on VMC and in the recorded frames
# --------------------------------------------------------------------------------------------
class Feed(Source):
    """A source the test fills by hand (never started)."""

    def __init__(self):
        super().__init__(max_age=None)

    def _run(self):  # pragma: no cover - not started
        pass


def walking_truth(rate: float = 60.0, seconds: float = 5.0, period: float = 1.0):
    """Times and the truth ``{bone: D_R (N, 4)}`` of a walk in the reference frame (x
    forward, y left, z up), built with scipy: after 0.5 s standing in the T-pose, thighs
    swing ±22° in anti-phase about the left axis, each knee bends up to 55° while its leg
    swings forward; pelvis still."""
    t = np.arange(int(seconds * rate)) / rate
    s = np.clip(t - 0.5, 0, None)
    ramp = np.clip(s / 0.5, 0, 1)
    truth = {"hips": np.tile([1.0, 0, 0, 0], (len(t), 1))}
    for side, ph in (("left", 0.0), ("right", np.pi)):
        a = 2 * np.pi * s / period + ph
        hip = np.deg2rad(22) * np.sin(a) * ramp
        knee = np.deg2rad(55) * np.clip(np.cos(a), 0, None) ** 2 * ramp
        thigh = Rotation.from_rotvec(np.outer(-hip, [0, 1, 0]))
        shank = thigh * Rotation.from_rotvec(np.outer(knee, [0, 1, 0]))
        truth[side + "UpperLeg"] = thigh.as_quat(scalar_first=True)
        truth[side + "LowerLeg"] = shank.as_quat(scalar_first=True)
    return t, truth


HEADING = 30.0


@pytest.fixture(scope="module")
def walk_rec():
    t, truth = walking_truth()
    return virtual_recording(t, truth, frame="enu", heading_deg=HEADING, seed=seed("walk"))


def test_live_root_motion_reaches_vmc_and_the_recorder_as_offline(walk_rec, tmp_path):
    rec = walk_rec
    off_vmc = retarget(rec, normalised_humanoid(), heading=HEADING, root="legs")
    auto_vmc = retarget(rec, normalised_humanoid(), heading=HEADING, root="auto")
    rig = load_rig("a")
    off_rig = retarget(rec, rig, heading=HEADING, root="legs")
    auto_rig = retarget(rec, rig, heading=HEADING, root="auto")
    assert np.ptp(off_rig.root_translation[:, 2]) > 3.0  # it walks (+z: rig a's forward)
    rx = RootReceiver()
    src = Feed()
    out = tmp_path / "take.csv"
    session = Session(src, dict(rec.bones), rec.frame, rig=rig, heading=HEADING,
                      vmc=("127.0.0.1", rx.port), record=str(out), tpose_first=True,
                      root="legs")
    # samples of an unknown id, a NaN and a zero quaternion: counted, nothing stops
    bad = {100: [(float(rec.times[100]), "nobody", (1.0, 0.0, 0.0, 0.0), 0.0)],
           150: [(float(rec.times[150]), "leftLowerLeg", (0.0,) * 4, 0.0)],
           200: [(float(rec.times[200]), "leftLowerLeg", (np.nan,) * 4, 0.0)]}
    try:
        emitted = 0
        for i in range(rec.n_frames):
            t = float(rec.times[i])
            src.queue.extend((t, s, tuple(rec.q_GS[i, j]), t)
                             for j, s in enumerate(rec.sensors))
            src.queue.extend(bad.get(i, []))
            emitted += session.step()
            time.sleep(0.0005)  # paced, so that loopback UDP keeps every datagram
        rx.wait(emitted)
    finally:
        session.close()
        rx.close()
    # every sample time gives a frame; UDP on a loaded machine may drop a few datagrams:
    # those that arrive are compared
    assert emitted >= rec.n_frames and len(rx.frames) >= 0.9 * emitted
    # VMC: root + hips offset = the offline hips path of the normalised humanoid (Unity)
    times = sorted(rx.frames)
    got = np.array([np.add(rx.frames[k]["root"][:3], rx.frames[k]["Hips"][:3])
                    for k in times])
    idx = np.searchsorted(rec.times, np.array(times) - 1e-6)
    want = off_vmc.positions()[idx, 0]
    assert off_vmc.skeleton.frame == "unity"
    ok = np.abs(np.array(times) - rec.times[idx]) < 1e-5  # the frames of the recording
    np.testing.assert_allclose(got[ok], want[ok], atol=1e-4)
    assert np.ptp(got[:, [0, 2]], axis=0).max() > 3.0
    # the recorded frames carry the rig's root translation
    frames = np.loadtxt(str(out) + ".frames.csv", delimiter=",", skiprows=1)
    fi = np.searchsorted(rec.times, frames[:, 0] - 1e-6)
    keep = np.abs(frames[:, 0] - rec.times[fi]) < 1e-5
    np.testing.assert_allclose(frames[keep, 1:4], off_rig.root_translation[fi[keep]],
                               atol=1e-5)
    # --root legs locks the feet as offline: the thighs and shanks sent on VMC and recorded
    # are the offline legs' (float32 on the wire, 9 digits in the file), not the sensors' alone
    for side in ("left", "right"):
        for bone in ("UpperLeg", "LowerLeg"):
            j = off_vmc.skeleton.humanoid[side + bone]
            got = np.array([rx.frames[k][side.capitalize() + bone][3:] for k in times])[ok]
            _same_rotations(got, off_vmc.local[idx[ok], j][:, [1, 2, 3, 0]], 1e-5)
            auto = auto_vmc.local[idx[ok], j][:, [1, 2, 3, 0]]
            assert _rotation_deg(got, auto).max() > 1.0  # the legs' IK turned this bone
            j = rig.humanoid[side + bone]
            got = frames[keep][:, 4 + 4 * j:8 + 4 * j]
            _same_rotations(got, off_rig.local[fi[keep], j], 1e-6)
            assert _rotation_deg(got, auto_rig.local[fi[keep], j]).max() > 1.0


def _rotation_deg(a, b) -> np.ndarray:
    """The angle (degrees) between unit quaternions ``a`` and ``b`` (n, 4) of the same order."""
    return np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(a * b, -1)), 0, 1)))


def _same_rotations(a, b, atol: float) -> None:
    """``a`` equals ``b`` (n, 4) up to each quaternion's sign."""
    sign = np.where(np.sum(a * b, -1) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(a * sign, b, rtol=0, atol=atol)


def test_live_root_modes(walk_rec):
    rec = walk_rec
    arms = {"hips": "hips", "rightUpperArm": "rightUpperArm"}
    with pytest.raises(ImuRigError, match="thighs and shanks"):
        Session(Feed(), arms, rec.frame, root="legs")
    s = Session(Feed(), arms, rec.frame)  # auto: in place, and says why once
    assert not any(r.moving for r in s.roots)
    assert sum("root fixed" in m for m in s.messages) == 1
    s = Session(Feed(), dict(rec.bones), rec.frame, root="fixed")
    assert not any(r.moving for r in s.roots) and not s.messages
    with pytest.raises(ImuRigError, match="root mode"):
        Session(Feed(), dict(rec.bones), rec.frame, root="walk")


def test_a_frame_root_motion_cannot_use_keeps_the_last_root():
    rig = load_rig("a")
    legs = ["hips", "leftUpperLeg", "leftLowerLeg", "rightUpperLeg", "rightLowerLeg"]
    r = LiveRoot(rig, legs, "legs")
    first = r.step(0.0, rig.rest_local).copy()
    bad = rig.rest_local.copy()
    bad[3] = np.nan
    np.testing.assert_array_equal(r.step(0.1, bad), first)
    assert r.errors == 1
    np.testing.assert_array_equal(r.step(np.inf, rig.rest_local), first)
    assert r.errors == 2
    assert np.all(np.isfinite(r.step(0.2, rig.rest_local)))


def test_the_live_viewer_walks_the_root_and_rings_the_planted_foot(walk_rec, tmp_path):
    """`imurig live --view` of a replayed walk: the page's hips end where the offline
    retarget's do, and the stream's contact flags ring a foot."""
    import re
    import signal
    import subprocess
    import sys
    import urllib.request

    from imurig.io.csv import write_recording_csv

    from .test_live_view import free_tcp_ports
    from .test_viewer import need_browser, probe

    need_browser()
    rec = walk_rec
    src = write_recording_csv(rec, tmp_path / "walk.csv")
    page_port, ws_port = free_tcp_ports(2)
    proc = subprocess.Popen(
        [sys.executable, "-m", "imurig", "live", "--source", f"replay:{src}", "--view",
         str(page_port), "--ws-port", str(ws_port), "--tpose", "first", "--heading",
         str(HEADING), "--root", "legs", "--duration", "120"],
        stderr=subprocess.PIPE, text=True)
    try:
        url = re.search(r"viewer (http://[^\s;]+)", proc.stderr.readline()).group(1)
        urllib.request.urlopen(url + "config.json", timeout=30).read()
        last = float(rec.times[-1] - 1e-6)
        out = probe(url, [
            {"eval": "new Promise((r) => { const w = () => (window.imurigViewer.live && "
                     f"window.imurigViewer.live.t >= {last!r}) ? r(1) : setTimeout(w, 100); "
                     "w(); })"},
            {"eval": "window.imurigViewer.bonePosition(0, 'hips')"},
            {"eval": "window.imurigViewer.contactMarkers(0)"},
            {"eval": "window.imurigViewer.ground()"},
        ], tmp_path)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(10)
    hips, markers, ground = out["results"][1:4]
    rig = load_rig("a")  # what imurig live --view shows without --rig
    off = retarget(rec, rig, heading=HEADING, root="legs")
    want = off.positions()[-1, rig.humanoid["hips"]]
    np.testing.assert_allclose(hips, want, atol=1e-4)
    assert want[2] > 3.0  # it walked
    assert [m["side"] for m in markers] == ["left", "right"]
    assert any(m["visible"] for m in markers)  # a planted foot at the last frame
    for m in markers:
        if m["visible"]:
            assert m["position"][1] == pytest.approx(ground["floor"], abs=0.01)
    # the camera followed: its target is near the hips, not where the walk began; the grid
    # went along (by whole cells). The page smooths the live hips over 0.5 s, so at walking
    # speed its target trails them by about that speed times 0.5 s
    hips_z = off.positions()[:, rig.humanoid["hips"], 2]
    speed = abs(hips_z[-1] - hips_z[-1 - int(round(off.fps))])  # over the last second, m/s
    assert abs(ground["target"][2] - want[2]) < 0.5 * speed + 0.15 < 1.0
    assert abs(ground["grid"][2] - want[2]) < 1.0 and ground["grid"][1] == ground["floor"]


def test_live_free_limbs_are_offlines(walk_rec):
    """Unsensored arms hang in a live session as in imurig retarget (relaxed by default),
    and --free-limbs tpose keeps the T."""
    from imurig.live.online import OnlineMapper

    rec = walk_rec
    rig = load_rig("a")
    arm = rig.humanoid["leftUpperArm"]
    for mode in ("relaxed", "tpose"):
        off = retarget(rec, rig, heading=HEADING, free_limbs=mode)
        m = OnlineMapper(rig, dict(rec.bones), rec.frame, heading=HEADING, free_limbs=mode)
        for i in range(rec.n_frames):
            m.update([(float(rec.times[i]), s, tuple(rec.q_GS[i, k]), 0.0)
                      for k, s in enumerate(rec.sensors)], 0.0)
            if i == 0:
                m.capture_tpose()
        world = Rotation.from_quat(m.world()[arm], scalar_first=True)
        want = Rotation.from_quat(off.world()[-1, arm], scalar_first=True)
        assert np.rad2deg((world.inv() * want).magnitude()) < 1e-6
        # the arm's direction (+x of rig a's left arm at rest) against the vertical
        down = world.apply([1.0, 0, 0])[1]
        assert (down < -0.9) if mode == "relaxed" else (abs(down) < 1e-6)


# --------------------------------------------------------------------------------------------
# foot locking live (--root legs): the offline retarget's, frame by frame or in chunks
# --------------------------------------------------------------------------------------------
SAMPLE = Path(__file__).resolve().parents[1] / "src" / "imurig" / "samples" / "files" / "walking"


@pytest.fixture(scope="module")
def sample_walks():
    """The built-in walking trial on rig a, ``--root auto`` (the mapper's rotations, the root
    from the legs) and ``--root legs`` (the feet locked)."""
    rec = read_recording(SAMPLE / "IMUData", sensor_map=SAMPLE / "myIMUMappings.xml")
    rig = builtin_rig("a")
    auto = retarget(rec, rig, heading="pelvis:+z", root="auto")
    legs = retarget(rec, rig, heading="pelvis:+z", root="legs")
    return list(dict(rec.bones).values()), auto, legs


def _live(r: LiveRoot, times, local, sizes) -> tuple[np.ndarray, np.ndarray]:
    """The roots and rotations ``r`` gives for the frames fed in chunks of ``sizes`` (cycled)."""
    roots, out, a, k = [], [], 0, 0
    while a < len(times):
        b = min(len(times), a + sizes[k % len(sizes)])
        rt, _, q = r.steps(times[a:b], local[a:b])
        roots.append(rt.copy())
        out.append(q.copy())
        a, k = b, k + 1
    return np.concatenate(roots), np.concatenate(out)


def test_live_root_legs_locks_the_feet_as_the_offline_retarget(sample_walks):
    bones, auto, legs = sample_walks
    rig = auto.skeleton
    h = rig.humanoid
    thighs_shanks = [h[s + b] for s in ("left", "right") for b in ("UpperLeg", "LowerLeg")]
    # offline, the legs' IK changed the leg bones on most frames: there is something to match
    moved = np.abs(legs.local[:, thighs_shanks] - auto.local[:, thighs_shanks]).max(axis=(1, 2))
    assert (moved > 1e-4).mean() > 0.5
    for sizes in ([1], [1, 7, 2, 50, 3, 311, 13]):  # frame by frame, and uneven chunks
        r = LiveRoot(rig, bones, "legs")
        roots, local = _live(r, auto.times, auto.local, sizes)
        assert r.errors == 0
        np.testing.assert_allclose(local, legs.local, rtol=0, atol=1e-9)
        np.testing.assert_allclose(roots, legs.root_translation, rtol=0, atol=1e-9)
    # a new T-pose starts the lock again: the take once more gives the same
    r.reset()
    _, again = _live(r, auto.times[:200], auto.local[:200], [5])
    np.testing.assert_allclose(again, legs.local[:200], rtol=0, atol=1e-9)


def test_live_root_auto_leaves_the_mappers_rotations_untouched(sample_walks):
    bones, auto, _ = sample_walks
    r = LiveRoot(auto.skeleton, bones, "auto")
    roots, local = _live(r, auto.times, auto.local, [1, 9, 40])
    assert r.moving and r.lock is None
    np.testing.assert_array_equal(local, auto.local)
    np.testing.assert_allclose(roots, auto.root_translation, rtol=0, atol=1e-9)


def test_a_nan_frame_in_a_locked_walk_is_survived_and_counted(sample_walks):
    bones, auto, legs = sample_walks
    rig = auto.skeleton
    k = auto.n_frames // 2
    assert np.abs(legs.local[k] - auto.local[k]).max() > 1e-4  # the feet locked there
    broken = auto.local.copy()
    broken[k] = np.nan
    # offline over the same frames: both steppers take the NaN frame as no news
    rt, _, steps = root_motion(rig, broken, auto.times)
    want, _ = lock_planted_feet(rig, broken, auto.times, rt, steps)
    for sizes in ([1], [3, 17, 250]):
        r = LiveRoot(rig, bones, "legs")
        roots, local = _live(r, auto.times, broken, sizes)
        assert r.errors == 1
        assert np.all(np.isfinite(local)) and np.all(np.isfinite(roots))
        # the bad frame holds the last good output
        np.testing.assert_array_equal(local[k], local[k - 1])
        np.testing.assert_array_equal(roots[k], roots[k - 1])
        others = np.arange(auto.n_frames) != k
        np.testing.assert_allclose(local[others], want[others], rtol=0, atol=1e-9)
        np.testing.assert_allclose(roots[others], rt[others], rtol=0, atol=1e-9)
        # and the frames before it are the clean take's
        np.testing.assert_allclose(local[:k], legs.local[:k], rtol=0, atol=1e-9)
