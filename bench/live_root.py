"""What root motion and foot locking (``--root legs``) add to the live path: latency in frames
(and ms at the stream's rate) and CPU time per frame of each beside the online mapper's own
per-frame cost, measured in the same run, frame by frame and interleaved (so that a loaded
machine slows all three alike).

The stream is the OpenSense walking trial (8 Xsens sensors, lower body, 100 Hz) when
``../shared`` has it, else a synthetic walk of the same sensors. Added latency is the stance
logic's and the foot locking's look-ahead: the root and the foot-locked rotations they give for
frame ``i`` must not change when the frames after ``i`` do; this is checked by running them
again with every later frame replaced, at several ``i``.

``python -m bench.live_root [--frames N]`` prints the numbers; ``python -m bench`` includes
them in docs/performance.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT.parent / "shared" / "data" / "opensense_walking_xsens8"
CHUNK = 10  # frames a backlog steps at once, for the chunked cost of foot locking


def _synthetic_walk(rate: float = 100.0, seconds: float = 20.0):
    """A recording of pelvis, thighs, shanks and feet walking (scipy rotations; virtual
    sensors strapped on at random)."""
    from scipy.spatial.transform import Rotation

    from imurig.synth import virtual_recording

    t = np.arange(int(rate * seconds)) / rate
    truth = {"hips": np.tile([1.0, 0, 0, 0], (len(t), 1))}
    ramp = np.clip(t - 0.5, 0, 0.5) / 0.5
    for side, ph in (("left", 0.0), ("right", np.pi)):
        a = 2 * np.pi * np.clip(t - 0.5, 0, None) + ph
        thigh = Rotation.from_rotvec(np.outer(-np.deg2rad(22) * np.sin(a) * ramp, [0, 1, 0]))
        knee = np.deg2rad(55) * np.clip(np.cos(a), 0, None) ** 2 * ramp
        shank = thigh * Rotation.from_rotvec(np.outer(knee, [0, 1, 0]))
        truth[side + "UpperLeg"] = thigh.as_quat(scalar_first=True)
        truth[side + "LowerLeg"] = shank.as_quat(scalar_first=True)
        truth[side + "Foot"] = truth[side + "LowerLeg"]
    return virtual_recording(t, truth, frame="enu", heading_deg=0.0, seed=3), "synthetic walk"


def stream():
    """The recording streamed, its name and the heading spec to map it with."""
    if (WALK / "IMUData").is_dir():
        from imurig.recording import read_recording

        rec = read_recording(WALK / "IMUData", sensor_map=WALK / "myIMUMappings.xml")
        return rec, "OpenSense walking trial", "pelvis:+z"
    rec, name = _synthetic_walk()
    return rec, name, "0"


def measure(frames: int | None = None) -> dict:
    """Per-frame times (ms) of the online mapper, of root motion on its output and of foot
    locking after it, the stream's rate, and the look-ahead found (frames)."""
    from imurig.footlock import FootLock
    from imurig.live.online import OnlineMapper
    from imurig.live.root import LiveRoot
    from imurig.rigs import load_rig
    from imurig.rootmotion import LATENCY_FRAMES, RootMotion

    rec, name, heading = stream()
    n = rec.n_frames if frames is None else min(frames, rec.n_frames)
    rig = load_rig("a")
    m = OnlineMapper(rig, dict(rec.bones), rec.frame, heading=heading)
    root = LiveRoot(rig, m.bones, "legs")  # its two steppers, timed one after the other
    motion, lock = root.motion, root.lock
    valid = rec.valid
    t_map, t_root, t_lock = np.empty(n - 1), np.empty(n - 1), np.empty(n - 1)
    local = np.empty((n, rig.n_joints, 4))
    acted = 0

    def samples(i):
        return [(float(rec.times[i]), s, tuple(rec.q_GS[i, k]), 0.0)
                for k, s in enumerate(rec.sensors) if valid[i, k]]

    m.update(samples(0), 0.0)
    m.capture_tpose()
    local[0] = m.local()
    r = motion.step(local[0], float(rec.times[0]))
    lock.step(local[0], float(rec.times[0]), r, r.root_translation)
    for i in range(1, n):  # one frame at a time, as a session runs
        s = samples(i)
        t = float(rec.times[i])
        a = time.perf_counter()
        m.update(s, 0.0)
        local[i] = m.local()
        b = time.perf_counter()
        r = motion.step(local[i], t)
        c = time.perf_counter()
        _, corr = lock.step(local[i], t, r, r.root_translation)
        d = time.perf_counter()
        t_map[i - 1], t_root[i - 1], t_lock[i - 1] = b - a, c - b, d - c
        acted += bool(np.any(corr))
    # look-ahead: frame i's root and foot-locked rotations are the same whatever follows it
    times = rec.times[:n]

    def run(frames):
        rm, fl = RootMotion(rig), FootLock(rig)
        st = rm.step(frames, times)
        return st.root_translation, fl.step(frames, times, st, st.root_translation)[0]

    base = run(local)
    # after a backlog a session steps its frames as one chunk: the per-frame cost there
    rm, fl = RootMotion(rig), FootLock(rig)
    t_chunk = []
    for a in range(0, n - CHUNK + 1, CHUNK):
        st = rm.step(local[a:a + CHUNK], times[a:a + CHUNK])
        b = time.perf_counter()
        fl.step(local[a:a + CHUNK], times[a:a + CHUNK], st, st.root_translation)
        t_chunk.append((time.perf_counter() - b) / CHUNK)
    lookahead = 0
    rng = np.random.default_rng(0)
    for i in np.linspace(n // 10, n - 2, 8).astype(int):
        other = local.copy()
        noise = rng.normal(size=other[i + 1:].shape)
        other[i + 1:] = noise / np.linalg.norm(noise, axis=-1, keepdims=True)
        alt = run(other)
        for k in range(i, max(i - 50, -1), -1):  # the latest frame that still agrees
            if all(np.allclose(x[k], y[k], atol=1e-12) for x, y in zip(alt, base, strict=True)):
                lookahead = max(lookahead, i - k)
                break
    rate = (n - 1) / float(times[-1] - times[0])
    p = lambda x, q: float(np.percentile(x, q) * 1e3)  # noqa: E731
    return {"stream": name, "frames": n, "rate_hz": rate, "sensors": len(m.sensors),
            "bones": rig.n_joints, "declared_latency_frames": LATENCY_FRAMES,
            "lookahead_frames": lookahead, "lookahead_ms": lookahead * 1e3 / rate,
            "mapper_p50_ms": p(t_map, 50), "mapper_p99_ms": p(t_map, 99),
            "root_p50_ms": p(t_root, 50), "root_p99_ms": p(t_root, 99),
            "ratio_p50": float(np.median(t_root) / np.median(t_map)),
            "root_share_of_frame": float(np.median(t_root) * rate),
            "lock_p50_ms": p(t_lock, 50), "lock_p99_ms": p(t_lock, 99),
            "lock_mean_ms": float(np.mean(t_lock) * 1e3),
            "lock_frames": acted / (n - 1),
            "lock_to_root_p50": float(np.median(t_lock) / np.median(t_root)),
            "lock_to_mapper_p50": float(np.median(t_lock) / np.median(t_map)),
            "lock_share_of_frame": float(np.median(t_lock) * rate),
            "lock_chunk_p50_ms": p(t_chunk, 50)}


def lines(r: dict) -> list[str]:
    """The docs/performance.md paragraph."""
    return [
        f"Root motion on the live path ({r['stream']}, {r['sensors']} sensors, "
        f"{r['rate_hz']:.0f} Hz, {r['frames']:,} frames onto rig a): added latency "
        f"**{r['lookahead_frames']} frames ({r['lookahead_ms']:.0f} ms)**: the stance logic "
        "looks at no later frame (the root of frame i is unchanged when every later frame is "
        "replaced, checked at 8 frames). CPU time per frame: root motion p50 "
        f"{r['root_p50_ms']:.3f} ms, p99 {r['root_p99_ms']:.3f} ms, beside the online mapper's "
        f"own p50 {r['mapper_p50_ms']:.3f} ms, p99 {r['mapper_p99_ms']:.3f} ms in the same "
        f"run ({r['ratio_p50']:.2f}× the mapper; {r['root_share_of_frame']:.1%} of a frame "
        f"period at {r['rate_hz']:.0f} Hz) (`python -m bench.live_root`).",
        "",
        "Foot locking by the legs' IK on the live path (`--root legs`, after root motion, same "
        f"run): added latency **{r['lookahead_frames']} frames** as well (the foot-locked "
        "rotations of frame i are unchanged when every later frame is replaced); CPU time per "
        f"frame p50 {r['lock_p50_ms']:.3f} ms, p99 {r['lock_p99_ms']:.3f} ms, mean "
        f"{r['lock_mean_ms']:.3f} ms ({r['lock_to_root_p50']:.2f}× root motion alone, "
        f"{r['lock_to_mapper_p50']:.2f}× the mapper alone, p50; "
        f"{r['lock_share_of_frame']:.1%} of a frame period at {r['rate_hz']:.0f} Hz); the legs "
        f"moved on {r['lock_frames']:.0%} of the frames. After a backlog, in chunks of {CHUNK} "
        f"frames, p50 {r['lock_chunk_p50_ms']:.3f} ms a frame."]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.live_root", description=__doc__)
    ap.add_argument("--frames", type=int, help="frames of the stream to use (default all)")
    a = ap.parse_args(argv)
    r = measure(a.frames)
    for k, v in r.items():
        print(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")
    print("\n".join(lines(r)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
