"""A live session survives any datagram: hostile packets through a real UDP source on
127.0.0.1, and afterwards the session still emits the frames the offline retarget gives for
the good packets, with every dropped packet counted in the status."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.live import sources
from imurig.live.recorder import read_live_samples
from imurig.live.session import MAX_EXTRA_IDS, Session
from imurig.live.sinks import normalised_humanoid
from imurig.live.sources import UdpSource, parse_json
from imurig.mapping import retarget
from imurig.synth import arm_circles, virtual_recording

from ..test_live import VmcReceiver
from .harness import isolated

HEADING = 35.0
DEADLINE = 30.0  # seconds: generous for a loaded 2-core machine


@pytest.fixture(scope="module")
def scene():
    t, truth = arm_circles(rate=120.0, hold=0.3)
    rec = virtual_recording(t[:240], {b: q[:240] for b, q in truth.items()}, frame="enu",
                            heading_deg=HEADING, seed=21)
    return rec, retarget(rec, normalised_humanoid(), heading=HEADING)


class Live:
    """A session on a UDP source, running in a thread; frames recorded to ``record``."""

    def __init__(self, rec, record, *, parser=parse_json, **kw):
        self.src = UdpSource("127.0.0.1", 0, parser)
        kw.setdefault("heading", HEADING)
        self.session = Session(self.src, dict(rec.bones), rec.frame, tpose_first=True,
                               record=record, **kw)
        self.record = record
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rec = rec
        self.done = threading.Event()
        self.failure: list[BaseException] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        try:
            self.session.run(out=None, stop=self.done.is_set)
        except BaseException as e:  # noqa: BLE001 - the test reports it
            self.failure.append(e)

    def send(self, data: bytes):
        self.sock.sendto(data, self.src.address)
        time.sleep(0.001)  # paced: the kernel buffer never overflows

    def row(self, i, t=None, sensors=None):
        rec = self.rec
        t = float(rec.times[i]) if t is None else t
        self.send(json.dumps({"t": t, "sensors": sensors or {
            s: rec.q_GS[i, k].tolist() for k, s in enumerate(rec.sensors)}}).encode())

    def wait(self, until):
        deadline = time.monotonic() + DEADLINE
        while not until() and self.thread.is_alive() and time.monotonic() < deadline:
            time.sleep(0.01)

    def stop(self):
        self.done.set()
        self.thread.join(DEADLINE)
        self.sock.close()
        assert not self.failure, repr(self.failure)

    def frames(self):
        """(times, local q_PJ (N, J, 4)) of the recorded frames."""
        f = np.loadtxt(str(self.record) + ".frames.csv", delimiter=",", skiprows=1, ndmin=2)
        return f[:, 0], f[:, 4:].reshape(len(f), -1, 4)


def assert_frames_match(local, off, rows):
    """The emitted frames are the offline retarget's frames of ``rows``, in order."""
    assert len(local) == len(rows)
    err = (Rotation.from_quat(local.reshape(-1, 4), scalar_first=True).inv() * Rotation.from_quat(
        off.local[rows].reshape(-1, 4), scalar_first=True)).magnitude()
    assert np.rad2deg(err.max()) < 1e-6  # the 9 digits the frames file keeps


def test_absurd_and_jumping_time_stamps(scene, tmp_path):
    """1e300 used to end a --vmc session (float32 overflow) and freeze it without; a stamp
    far ahead (1e9) and the return to the real clock are re-based, not frozen."""
    rec, off = scene
    vmc = VmcReceiver()
    live = Live(rec, tmp_path / "take.csv", vmc=("127.0.0.1", vmc.port),
                rig=normalised_humanoid())
    try:
        for i in range(40):
            live.row(i)
        live.row(40, t=1e300)  # malformed
        live.row(41, t=1e9)   # a jump ahead: re-based
        for i in range(42, 120):
            live.row(i)
        live.wait(lambda: live.session.frames >= 119)
        status = live.session.status()
    finally:
        live.stop()
        vmc.close()
    rows = [i for i in range(120) if i != 40]
    times, local = live.frames()
    assert_frames_match(local, off, rows)
    assert np.all(np.diff(times) > 0)
    np.testing.assert_allclose(times[:40], rec.times[:40], atol=1e-9)
    assert live.src.malformed == 1
    n = len(rec.sensors)
    assert live.session.clocks.rebased == 2 * n  # ahead, and back, per sensor
    assert f"clock resets {2 * n}" in status and "late 0" in status
    assert live.session.vmc.sent == 119 and live.session.vmc.failed == 0
    assert len(vmc.frames) == 119  # received: no /VMC/Ext/T overflowed


def test_sender_clock_restarting_at_zero_is_rebased(scene, tmp_path):
    rec, off = scene
    live = Live(rec, tmp_path / "take.csv")
    try:
        for i in range(60):
            live.row(i)
        for i in range(60, 120):  # the sender rebooted: its clock starts again at 0
            live.row(i, t=float(rec.times[i] - rec.times[60]))
        live.wait(lambda: live.session.frames >= 120)
    finally:
        live.stop()
    times, local = live.frames()
    assert_frames_match(local, off, list(range(120)))
    assert np.all(np.diff(times) > 0)
    # after the reset the times go on from the old clock, at the sender's own pace
    np.testing.assert_allclose(np.diff(times[60:]), np.diff(rec.times[60:120]), atol=1e-8)
    assert live.session.clocks.rebased == len(rec.sensors)
    assert live.session.rig_mapper.out_of_order == 0
    take = read_live_samples(tmp_path / "take.csv")  # the take keeps the continued times
    np.testing.assert_allclose(take.times, times, atol=2e-6)


def test_deeply_nested_and_oversized_json_are_dropped(scene, tmp_path):
    """One datagram of nested JSON used to kill the receive thread (RecursionError) while
    the status still said 'calibrated'."""
    rec, off = scene
    live = Live(rec, tmp_path / "take.csv")
    bad = [b"[" * 60_000, b'{"t": 1, "sensors": ' * 2500 + b"1" + b"}" * 2500,
           b'{"t": 0.5, "sensors": {"hips": [1, 0, 0, 0]}, "x": ' + b"[" * 20_000 + b"]" * 20_000
           + b"}", b'{"t": ' + b"9" * 6000 + b', "sensors": {"hips": [1, 0, 0, 0]}}']
    try:
        for i in range(30):
            live.row(i)
        for b in bad:
            live.send(b)
        for i in range(30, 60):
            live.row(i)
        live.wait(lambda: live.session.frames >= 60)
    finally:
        live.stop()
    assert_frames_match(live.frames()[1], off, list(range(60)))
    assert live.src.malformed == len(bad) and live.src.errors == 0


def test_an_exception_in_the_parser_is_counted_and_the_thread_goes_on(scene, tmp_path):
    rec, off = scene

    def parser(data, now):
        if data == b"boom":
            raise RuntimeError("a bug in a parser")
        return parse_json(data, now)

    live = Live(rec, tmp_path / "take.csv", parser=parser)
    try:
        for i in range(20):
            live.row(i)
        live.send(b"boom")
        live.send(b"boom")
        for i in range(20, 40):
            live.row(i)
        live.wait(lambda: live.session.frames >= 40)
        status = live.session.status()
    finally:
        live.stop()
    assert_frames_match(live.frames()[1], off, list(range(40)))
    assert live.src.errors == 2 and "RuntimeError" in live.src.last_error
    assert "errors 2" in status


def test_raw_packet_without_rate_is_dropped_counted_and_said_once(scene, tmp_path):
    """It used to end the session ("sample rate is not known")."""
    rec, off = scene
    live = Live(rec, tmp_path / "take.csv")
    s0 = rec.sensors[0]
    raw = {"acc": [0.0, 0.0, 9.81], "gyr": [0.0, 0.0, 0.0]}
    try:
        for i in range(30):
            live.row(i)
        for k in range(3):
            live.row(0, t=float(rec.times[29]) + 0.001 * (k + 1), sensors={s0: raw})
        for i in range(30, 60):
            live.row(i)
        live.wait(lambda: live.session.frames >= 60)
        status = live.session.status()
    finally:
        live.stop()
    assert_frames_match(live.frames()[1], off, list(range(60)))
    assert live.session.raw.unfused == 3 and "unfused 3" in status
    said = [m for m in live.session.messages if "--rate" in m]
    assert len(said) == 1 and "sample rate is not known" in said[0]


BAD_IDS = ["hips,x", "a\nb", "", "x" * 65, " lead", 'q"uote', "\u2028", "\x00", "\ud800",
           "tab\there", "trail "]


def test_bad_sensor_ids_never_reach_the_take(scene, tmp_path):
    """An id with a comma or a newline used to be written into the take, which then could
    not be read back."""
    rec, off = scene
    live = Live(rec, tmp_path / "take.csv")
    q = [1.0, 0.0, 0.0, 0.0]
    try:
        for i in range(30):
            live.row(i)
            if i < len(BAD_IDS):  # alone, and beside a good sensor: the packet is dropped
                live.row(i, t=float(rec.times[i]) + 1e-4, sensors={BAD_IDS[i]: q})
                live.row(i, t=float(rec.times[i]) + 2e-4,
                         sensors={rec.sensors[0]: q, BAD_IDS[i]: q})
        live.wait(lambda: live.src.packets >= 30 + 2 * len(BAD_IDS)
                  and live.session.frames >= 30)
    finally:
        live.stop()
    assert live.src.malformed == 2 * len(BAD_IDS)
    take = read_live_samples(tmp_path / "take.csv")
    assert take.sensors == rec.sensors
    np.testing.assert_allclose(take.times, rec.times[:30], atol=1e-6)
    np.testing.assert_allclose(take.q_GS, rec.q_GS[:30], atol=1e-8)
    assert_frames_match(live.frames()[1], off, list(range(30)))


def test_thousands_of_unknown_ids_are_counted_and_not_recorded(scene, tmp_path):
    rec, off = scene
    live = Live(rec, tmp_path / "take.csv")
    n_unknown = 3000
    q = [1.0, 0.0, 0.0, 0.0]
    try:
        for i in range(30):
            live.row(i)
        for k in range(n_unknown):  # each at its own time: the worst case for the pivot
            live.sock.sendto(json.dumps({"t": 1.0 + k * 1e-3, "sensors": {f"u{k}": q}})
                             .encode(), live.src.address)
            if k % 50 == 0:
                time.sleep(0.005)
        for i in range(30, 60):
            live.row(i)
        live.wait(lambda: live.src.packets >= 60 + n_unknown and live.session.frames >= 60)
        status = live.session.status()
    finally:
        live.stop()
    got = live.src.packets - 60  # the kernel may drop some of a burst; none here is lost
    assert got == n_unknown and live.session.rig_mapper.unknown == n_unknown
    assert f"unknown {n_unknown}" in status
    out = isolated(read_live_samples, tmp_path / "take.csv", memory=1 << 30)
    assert out.kind == "ok", out.detail
    take = read_live_samples(tmp_path / "take.csv")
    extra = [s for s in take.sensors if s not in rec.sensors]
    assert extra == [f"u{k}" for k in range(MAX_EXTRA_IDS)]
    assert_frames_match(live.frames()[1], off, list(range(60)))


def _big_take(path, n):
    lines = ["# imurig live samples", "# frame: enu", "time,sensor,w,x,y,z"]
    lines += [f"{k * 1e-3:.6f},s{k},1,0,0,0" for k in range(n)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_reading_a_take_with_many_ids_is_bounded(tmp_path):
    """20,000 ids at 20,000 times used to be pivoted into a 12.8 GB array."""
    out = isolated(read_live_samples, _big_take(tmp_path / "many.csv", 20_000),
                   memory=1 << 30)
    assert out.kind == "error" and "sensor ids" in out.detail, out
    # a take just inside the bounds still reads
    out = isolated(read_live_samples, _big_take(tmp_path / "ok.csv", 200), memory=1 << 30)
    assert out.kind == "ok", out.detail


@pytest.mark.parametrize("row", ["nan,hips,1,0,0,0", "0.1,hips,1,0,0,abc", "0.1,hips,1,0,0"])
def test_a_damaged_take_names_the_line(tmp_path, row):
    p = tmp_path / "take.csv"
    p.write_text("# imurig live samples\n# frame: enu\ntime,sensor,w,x,y,z\n"
                 f"0.0,hips,1,0,0,0\n{row}\n0.2,hips,1,0,0,0\n")
    out = isolated(read_live_samples, p)
    assert out.kind == "error" and "take.csv:5" in out.detail, out


def test_flood_backlog_is_dropped_and_latency_recovers(scene, tmp_path):
    """200,000 packets as fast as a second process can send them, then the stream at 120 Hz:
    the queue never holds more than its bound, what it dropped is counted, and frames
    emitted from a second after the flood on leave within 50 ms of their packet's arrival
    (the session's own measure) and match the offline retarget."""
    import subprocess
    import sys

    rec, off = scene
    live = Live(rec, tmp_path / "take.csv")
    src = live.src
    backlog = []
    watching = threading.Event()

    def watch():  # the structural bound, sampled through the flood
        while not watching.is_set():
            backlog.append(len(src.queue))
            time.sleep(0.002)

    pkt = {"t": 0.0, "sensors": {s: rec.q_GS[59, k].tolist() for k, s in enumerate(rec.sensors)}}
    flood = f"""
import json, socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
pkt = {pkt!r}
t0, step = {float(rec.times[59])!r}, {float(rec.times[60] - rec.times[59]) / 250_000!r}
for k in range(200_000):  # newer than row 59, older than row 60
    pkt["t"] = t0 + (k + 1) * step
    try:
        s.sendto(json.dumps(pkt).encode(), ("127.0.0.1", {src.address[1]}))
    except OSError:
        pass
"""
    watcher = threading.Thread(target=watch, daemon=True)
    try:
        for i in range(60):
            live.row(i)
        live.wait(lambda: live.session.frames >= 60)
        watcher.start()
        subprocess.run([sys.executable, "-c", flood], timeout=120, check=True)
        flood_end = time.monotonic()
        start = time.monotonic()
        for i in range(60, 240):  # 1.5 s at 120 Hz
            while time.monotonic() < start + (i - 60) / 120:
                time.sleep(0.0005)
            live.row(i)
        live.wait(lambda: live.session.rig_mapper.last_t.min() >= rec.times[239])
    finally:
        watching.set()
        live.stop()
    sent_at = np.array(live.session.sent_at)
    latency = np.array(live.session.latency)
    pushed, overflow, queued = src.pushed, src.overflow, len(src.queue)
    emitted = live.session.frames
    # structure: bounded backlog, every queued sample delivered, dropped or still queued
    assert max(backlog) <= sources.MAX_QUEUE
    delivered = live.session.rig_mapper.counts.sum() + live.session.rig_mapper.out_of_order
    assert pushed == delivered + overflow + queued
    assert overflow > 0 and f"overflow {overflow}" in live.session.status()
    assert src.packets > 200_000 // 10  # the flood did arrive (the kernel drops the rest)
    # latency, in the session's own terms: frames after the first second past the flood
    late = latency[sent_at >= flood_end + 1.0]
    print(f"flood: {src.packets} packets received, {overflow} samples dropped, backlog at most "
          f"{max(backlog)}, {emitted} frames; latency from 1 s after: p50 "
          f"{np.median(late) * 1e3:.2f} ms, max {late.max() * 1e3:.2f} ms over {late.size}")
    assert late.size >= 30
    assert np.median(late) < 0.050 and np.mean(late < 0.050) > 0.9, np.sort(late)[-10:]
    # and the frames are right: the last rows each made their frame, as offline
    times, local = live.frames()
    tail = times >= rec.times[200] - 1e-6
    rows = np.abs(times[tail, None] - rec.times[None]).argmin(axis=1)  # %.9g in the file
    assert len(rows) >= 30 and np.all(np.diff(rows) == 1)
    assert_frames_match(local[tail], off, rows)
    assert emitted < 60 + src.packets  # not every flood packet became a frame


def test_an_id_with_a_space_inside_is_recorded_with_its_bone(tmp_path):
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"pelvis imu": "hips"}, "enu", tpose_first=True,
                      record=tmp_path / "take.csv")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    session.source.start()
    try:
        for k in range(5):
            sock.sendto(json.dumps({"t": 0.01 * k, "sensors": {"pelvis imu": [1, 0, 0, 0]}})
                        .encode(), src.address)
        deadline = time.monotonic() + DEADLINE
        while session.frames < 5 and time.monotonic() < deadline:
            if not session.step():
                time.sleep(0.005)
    finally:
        session.close()
        sock.close()
    take = read_live_samples(tmp_path / "take.csv")
    assert list(take.sensors) == ["pelvis imu"] and take.bones == {"pelvis imu": "hips"}
    assert take.n_frames == 5


@pytest.mark.parametrize("sid", ["a,b", "a\nb", " hips", "x" * 65])
def test_a_map_id_that_would_break_the_take_is_refused(sid, tmp_path):
    from imurig.errors import ImuRigError

    src = UdpSource("127.0.0.1", 0, parse_json)
    try:
        with pytest.raises(ImuRigError, match="cannot be streamed or recorded") as e:
            Session(src, {sid: "hips"}, "enu", record=tmp_path / "take.csv")
        assert e.value.fix
    finally:
        src.sock.close()
    assert not (tmp_path / "take.csv").exists()


def test_a_nine_axis_sensor_may_leave_out_the_magnetometer(tmp_path):
    """A raw packet without "mag" from a sensor that sent one before used to end the session
    (no 9D quaternion in the filter's batch result)."""
    from imurig.fusion import OnlineFusion

    rng = np.random.default_rng(7)
    n = 60
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(scale=0.05, size=(n, 3))
    gyr = rng.normal(scale=0.02, size=(n, 3))
    mag = np.array([20.0, 0.0, -40.0]) + rng.normal(scale=0.3, size=(n, 3))
    without = {20, 21, 40}  # packets that leave the magnetometer out
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, {"hips": "hips"}, "enu", rate=100.0, tpose_first=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    src.start()
    try:
        for i in range(n):
            raw = {"acc": acc[i].tolist(), "gyr": gyr[i].tolist()}
            if i not in without:
                raw["mag"] = mag[i].tolist()
            sock.sendto(json.dumps({"t": i / 100, "sensors": {"hips": raw}}).encode(),
                        src.address)
            time.sleep(0.001)
        deadline = time.monotonic() + DEADLINE
        while session.raw.fused < n and time.monotonic() < deadline:
            if not session.step():
                time.sleep(0.005)
    finally:
        session.close()
        sock.close()
    assert session.raw.fused == n and session.frames == n
    expect = OnlineFusion(100.0, frame="enu")
    for i in range(n):  # the filter fed sample by sample, each with what its packet held
        q = expect.update_batch("hips", gyr[i:i + 1], acc[i:i + 1],
                                None if i in without else mag[i:i + 1])
    err = (Rotation.from_quat(session.rig_mapper.q[0], scalar_first=True).inv()
           * Rotation.from_quat(q[0], scalar_first=True)).magnitude()
    assert np.rad2deg(err) < 1e-9


def test_a_tpose_the_mapping_refuses_is_said_and_the_session_goes_on(scene, tmp_path):
    """A T-pose capture the mapping refuses (a hips sensor pointing up cannot give the
    facing) used to end the session; now it is said once and the next capture is tried."""
    rec, _ = scene
    live = Live(rec, tmp_path / "take.csv", heading="pelvis:+x")  # the facing from the hips
    off = retarget(rec, normalised_humanoid(), heading="pelvis:+x")
    tilted = {s: rec.q_GS[0, k].tolist() for k, s in enumerate(rec.sensors)}
    # the hips sensor's forward (+x) axis straight up
    tilted["hips"] = Rotation.from_euler("y", -90, degrees=True).as_quat(
        scalar_first=True).tolist()
    try:
        for k in range(10):
            live.row(0, t=-1.0 + 0.01 * k, sensors=tilted)
        live.wait(lambda: any("T-pose not taken" in m for m in live.session.messages))
        for i in range(60):
            live.row(i)
        live.wait(lambda: live.session.frames >= 60)
    finally:
        live.stop()
    said = [m for m in live.session.messages if "T-pose not taken" in m]
    assert len(said) == 1 and "facing" in said[0]
    assert_frames_match(live.frames()[1], off, list(range(60)))


def test_a_replay_as_fast_as_possible_drops_nothing(tmp_path):
    """A replayed file is not a flood: when the session falls behind, the replay waits."""
    from imurig.io.csv import write_recording_csv
    from imurig.live.sources import ReplaySource

    t, truth = arm_circles(rate=200.0, hold=1.0)
    n = 15_000  # 60,000 samples: several times the queue
    idx = np.arange(n) % len(t)
    rec = virtual_recording(np.arange(n) / 200.0, {b: q[idx] for b, q in truth.items()},
                            frame="enu", heading_deg=HEADING, seed=4)
    src = ReplaySource(write_recording_csv(rec, tmp_path / "in.csv"), speed=0)
    assert n * len(rec.sensors) > 2 * sources.MAX_QUEUE
    session = Session(src, dict(rec.bones), "enu", heading=HEADING, tpose_first=True)
    session.run(out=None)  # ends with the file
    assert src.overflow == 0 and src.errors == 0
    assert session.frames == n and session.rig_mapper.counts.tolist() == [n] * len(rec.sensors)
    off = retarget(rec, normalised_humanoid(), heading=HEADING)
    err = (Rotation.from_quat(session.rig_mapper.local(), scalar_first=True).inv()
           * Rotation.from_quat(off.local[-1], scalar_first=True)).magnitude()
    assert np.rad2deg(err.max()) < 1e-6  # the last frame is the file's last (CSV digits)


def test_a_vmc_receiver_that_cannot_be_reached_is_counted(scene, tmp_path):
    """A send error (a broadcast address without permission, port 0) used to end the session."""
    rec, off = scene
    live = Live(rec, tmp_path / "take.csv", vmc=("255.255.255.255", 39539),
                rig=normalised_humanoid())
    try:
        for i in range(30):
            live.row(i)
        live.wait(lambda: live.session.frames >= 30)
        status = live.session.status()
    finally:
        live.stop()
    assert live.session.vmc.failed == 30 and live.session.vmc.sent == 0
    assert "vmc-failed 30" in status
    assert_frames_match(live.frames()[1], off, list(range(30)))
