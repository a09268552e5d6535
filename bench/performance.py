"""Speed, latency and footprint of imurig beside its peers, all measured in one run.

``python -m bench`` (or ``imurig bench``) prints a table and writes ``docs/performance.md``.
Peers run in their own virtual environments made by ``bench/peers/setup.sh`` (x-io IMU-Mocap
needs Python >= 3.12; OpenSense is ``pip install opensim``); a peer that is not set up is
reported as such, never estimated. ``--tiny`` runs every step on tiny inputs (the CI smoke
test: it checks the harness, not the speed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from . import batch_throughput, live_root, rig_load

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
WALK = SHARED / "data" / "opensense_walking_xsens8"
PEERS = Path(__file__).resolve().parent / "peers"
FULL = ("hips", "chest", "head", "leftShoulder", "leftUpperArm", "leftLowerArm", "leftHand",
        "rightShoulder", "rightUpperArm", "rightLowerArm", "rightHand", "leftUpperLeg",
        "leftLowerLeg", "leftFoot", "rightUpperLeg", "rightLowerLeg", "rightFoot")


def best_of(fn, repeat: int) -> float:
    """Smallest wall time of ``repeat`` calls (seconds)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def synthetic(n: int, sensors=FULL, rate: float = 100.0, seed: int = 0):
    """A recording of ``n`` frames: each sensor turns smoothly (random angular velocity)."""
    from imurig.recording import Recording

    rng = np.random.default_rng(seed)
    S = len(sensors)
    mount = Rotation.random(S, random_state=rng)
    # smooth motion: rotation vector = slowly varying sines, different per sensor
    t = np.arange(n) / rate
    f = rng.uniform(0.1, 1.0, (S, 3))
    ph = rng.uniform(0, 2 * np.pi, (S, 3))
    q = np.empty((n, S, 4))
    for k in range(S):  # one vectorised call per sensor (bounded temporaries)
        rv = 0.8 * np.sin(2 * np.pi * f[k] * t[:, None] + ph[k])
        rv -= rv[:1]  # the first frame is the T-pose
        q[:, k] = (Rotation.from_rotvec(rv) * mount[k]).as_quat(scalar_first=True)
    return Recording(times=t, sensors=list(sensors), q_GS=q, frame="enu",
                     bones={s: s for s in sensors})


def scipy_loop(rec, rig, heading: float) -> float:
    """The straightforward implementation a user would write: per frame, per sensor, with
    scipy ``Rotation`` objects; returns seconds."""
    from imurig import frames as fr

    C = fr.matrix(rig.frame, rec.frame)
    rest = Rotation.from_quat(rig.rest_world(), scalar_first=True)
    joints = [rig.humanoid[b] for b in (rec.bones[s] for s in rec.sensors)]
    q0 = [Rotation.from_quat(rec.q_GS[0, k], scalar_first=True) for k in range(len(joints))]
    yaw = Rotation.from_euler("z", 0.0)
    start = time.perf_counter()
    for i in range(rec.n_frames):
        world = {}
        for k, j in enumerate(joints):
            d = Rotation.from_quat(rec.q_GS[i, k], scalar_first=True) * q0[k].inv()
            dW = Rotation.from_matrix(C @ d.as_matrix() @ C.T)
            world[j] = yaw * dW * yaw.inv() * rest[j]
        for j in range(rig.n_joints):
            p = rig.parents[j]
            if j not in world:
                world[j] = (world[p] if p >= 0 else Rotation.identity()) * \
                    Rotation.from_quat(rig.rest_local[j], scalar_first=True)
            parent = world[p] if p >= 0 else Rotation.identity()
            (parent.inv() * world[j]).as_quat()
    return time.perf_counter() - start


def walking():
    """The OpenSense walking trial (8 Xsens MTw) through imurig's own readers."""
    from imurig.recording import read_recording

    return read_recording(WALK / "IMUData", sensor_map=WALK / "myIMUMappings.xml")


def peer_python(name: str) -> Path | None:
    p = PEERS / f".venv-{name}" / "bin" / "python"
    return p if p.exists() else None


def run_imumocap(rec, limit: int | None) -> dict:
    py = peer_python("imumocap")
    if py is None:
        return {"status": "not set up (bash bench/peers/setup.sh)"}
    with tempfile.TemporaryDirectory() as d:
        n = rec.n_frames if limit is None else min(limit, rec.n_frames)
        path = Path(d) / "in.npz"
        q = rec.q_GS[:n]
        np.savez(path, q_GS=np.nan_to_num(q, nan=0.0) + np.isnan(q[..., :1]) * [1, 0, 0, 0],
                 bones=np.array([rec.bones[s] for s in rec.sensors]))
        out = subprocess.run([str(py), str(PEERS / "imumocap_peer.py"), str(path)],
                             capture_output=True, text=True, timeout=3600)
    if out.returncode:
        return {"status": "failed: " + out.stderr.strip().splitlines()[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1]) | {"status": "ok"}


def run_opensense(t0: float, t1: float | None) -> dict:
    py = peer_python("opensim")
    if py is None:
        return {"status": "not set up (bash bench/peers/setup.sh)"}
    out_dir = ROOT / "bench" / "out" / "opensense"
    args = [str(py), str(PEERS / "opensense_peer.py"), str(WALK), str(out_dir), str(t0)]
    if t1 is not None:
        args.append(str(t1))
    out = subprocess.run(args, capture_output=True, text=True, timeout=3600)
    if out.returncode:
        return {"status": "failed: " + (out.stderr.strip().splitlines() or ["?"])[-1]}
    return json.loads(out.stdout.strip().splitlines()[-1]) | {"status": "ok"}


JOINTS = {  # OpenSim coordinate -> (child bone, parent bone, sign of the flexion angle)
    "hip_flexion_r": ("rightUpperLeg", "hips", 1.0), "hip_flexion_l": ("leftUpperLeg", "hips", 1.0),
    "knee_angle_r": ("rightLowerLeg", "rightUpperLeg", -1.0),
    "knee_angle_l": ("leftLowerLeg", "leftUpperLeg", -1.0),
}


def read_mot(path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """An OpenSim ``.mot`` table: times and columns (degrees)."""
    lines = Path(path).read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if ln.strip() == "endheader")
    cols = lines[h + 1].split("\t")
    data = np.loadtxt(lines[h + 2:], ndmin=2)
    return data[:, 0], {c: data[:, i] for i, c in enumerate(cols)}


def agreement(rec, mot_path, plot_path) -> dict:
    """Hip and knee flexion from imurig against OpenSense's IK on the same trial: RMS of the
    difference per joint (degrees). imurig's angle is the first of the intrinsic ZXY angles
    (OpenSim's flexion, adduction, rotation order) of the child's rotation relative to its
    parent on the normalised humanoid in OpenSim's frame (z = the subject's right)."""
    from imurig import quat as Q
    from imurig.euler import to_euler
    from imurig.mapping import retarget
    from imurig.rigs import builtin_rig

    hum = builtin_rig("a").in_frame("opensim")
    anim = retarget(rec, hum, heading="pelvis:+z")
    world = anim.world()
    t_mot, cols = read_mot(mot_path)
    idx = np.clip(np.searchsorted(anim.times, t_mot - 1e-6), 0, anim.n_frames - 1)
    out, series = {}, {}
    for coord, (child, parent, sign) in JOINTS.items():
        rel = Q.mul(Q.conj(world[idx, hum.humanoid[parent]]), world[idx, hum.humanoid[child]])
        ours = sign * to_euler(rel, "ZXY", degrees=True)[:, 0]
        diff = ours - cols[coord]
        out[coord] = {"rms_deg": float(np.sqrt(np.mean(diff ** 2))),
                      "imurig_peak_deg": float(ours.max()),
                      "opensense_peak_deg": float(cols[coord].max())}
        series[coord] = (ours, cols[coord])
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(series), 1, figsize=(9, 8), sharex=True)
        for ax, (coord, (ours, theirs)) in zip(axes, series.items(), strict=True):
            ax.plot(t_mot, theirs, label="OpenSense IK", color="0.45")
            ax.plot(t_mot, ours, label="imurig", color="#2f64c9")
            ax.set_ylabel(coord + " (°)")
            ax.grid(alpha=0.3)
        axes[0].legend(loc="upper right")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle("Walking trial: imurig vs OpenSense, hip and knee flexion")
        fig.tight_layout()
        fig.savefig(plot_path, dpi=110)
        plt.close(fig)
        out["plot"] = str(plot_path)
    except ImportError:
        out["plot"] = None
    return out


def online_latency(n: int) -> dict:
    """Per-frame time of the online mapper, 17 sensors -> 22 bones (ms, p50/p99)."""
    from imurig.live.online import OnlineMapper
    from imurig.live.sinks import normalised_humanoid

    rec = synthetic(n + 1)
    m = OnlineMapper(normalised_humanoid(), rec.bones, rec.frame, heading=0.0)
    m.update([(0.0, s, tuple(rec.q_GS[0, k]), 0.0) for k, s in enumerate(rec.sensors)], 0.0)
    m.capture_tpose()
    lat = np.empty(n)
    for i in range(1, n + 1):  # the live path is one frame at a time by nature
        samples = [(float(i), s, tuple(rec.q_GS[i, k]), 0.0) for k, s in enumerate(rec.sensors)]
        t = time.perf_counter()
        m.update(samples, 0.0)
        m.local()
        lat[i - 1] = time.perf_counter() - t
    return {"p50_ms": float(np.percentile(lat, 50) * 1e3),
            "p99_ms": float(np.percentile(lat, 99) * 1e3)}


def udp_to_vmc_latency(n: int) -> dict:
    """Loopback: JSON datagram sent -> VMC bundle received, through a live Session (ms)."""
    from imurig.live.session import Session
    from imurig.live.sources import UdpSource, parse_json

    rec = synthetic(n + 1)
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    src = UdpSource("127.0.0.1", 0, parse_json)
    session = Session(src, rec.bones, rec.frame, heading=0.0, vmc=rx.getsockname(),
                      tpose_first=True)
    stop = threading.Event()
    th = threading.Thread(target=session.run, kwargs={"out": None, "stop": stop.is_set},
                          daemon=True)
    th.start()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    lat = []
    for i in range(n + 1):  # one packet in flight at a time: latency, not throughput
        pkt = json.dumps({"t": float(i), "sensors": {s: rec.q_GS[i, k].tolist()
                                                     for k, s in enumerate(rec.sensors)}})
        t = time.perf_counter()
        tx.sendto(pkt.encode(), src.address)
        try:
            rx.recv(65536)
        except TimeoutError:
            break
        lat.append(time.perf_counter() - t)
    stop.set()
    th.join(5)
    lat = np.array(lat[1:])
    return {"p50_ms": float(np.percentile(lat, 50) * 1e3),
            "p99_ms": float(np.percentile(lat, 99) * 1e3), "frames": int(lat.size)}


def reader_speed(mb: float) -> dict:
    """MB/s of the native CSV reader and the Xsens text reader on generated files."""
    from imurig.io.csv import write_recording_csv
    from imurig.recording import read_recording

    out = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        rows = int(mb * 1e6 / (17 * 4 * 12 + 10))
        rec = synthetic(rows)
        p = write_recording_csv(rec, d / "big.csv")
        size = p.stat().st_size / 1e6
        out["csv"] = {"MB": size, "MB_per_s": size / best_of(lambda: read_recording(p), 2)}
        from imurig.io.xsens_write import write_xsens_txt

        one = synthetic(int(mb * 1e6 / 110), sensors=("hips",))
        paths = write_xsens_txt(one, d / "xs")
        size = sum(Path(x).stat().st_size for x in paths) / 1e6
        out["xsens"] = {"MB": size,
                        "MB_per_s": size / best_of(lambda: read_recording(paths[0]), 2)}
    return out


def footprint(hour_frames: int) -> dict:
    """Wall time of ``imurig --help`` and ``import imurig``; peak RSS mapping the hour."""
    exe = [sys.executable, "-m", "imurig", "--help"]
    helps = best_of(lambda: subprocess.run(exe, capture_output=True, check=True), 5)
    imp = best_of(lambda: subprocess.run([sys.executable, "-c", "import imurig"], check=True), 5)
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss across exec from this (large) process
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); from bench.performance "
            "import synthetic; from imurig.rigs import builtin_rig; from imurig.mapping import "
            f"retarget; r=synthetic({hour_frames}); a=retarget(r, builtin_rig('a'), heading=0.0); "
            "print(next(ln.split()[1] for ln in open('/proc/self/status') "
            "if ln.startswith('VmHWM')))")
    rss = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return {"help_s": helps, "import_s": imp, "hour_peak_rss_MB": int(rss.stdout) / 1024,
            "hour_frames": hour_frames}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    ap.add_argument("--tiny", action="store_true", help="tiny inputs: check the harness only")
    ap.add_argument("--out", default=str(ROOT / "docs" / "performance.md"))
    ap.add_argument("--no-peers", action="store_true", help="skip x-io and OpenSense")
    ap.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)
    from imurig import progress
    from imurig.mapping import retarget
    from imurig.rigs import builtin_rig

    tiny = a.tiny
    res: dict = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} "
                            f"cores, Python {platform.python_version()}, numpy {np.__version__}"}
    rig = builtin_rig("a")
    progress.enable(not a.quiet)
    step = progress.steps("bench", 6)
    # 1. batch: the walking trial
    step("walking trial")
    if WALK.exists():
        rec = walking()
        if tiny:
            rec = type(rec)(rec.times[:200], rec.sensors, rec.q_GS[:200], rec.frame, rec.bones)
        t = best_of(lambda: retarget(rec, rig, heading="pelvis:+z"), 3 if tiny else 7)
        walk = {"frames": rec.n_frames, "imurig_fps": rec.n_frames / t,
                "imurig_bone_fps": rec.n_frames * rig.n_joints / t,
                "scipy_loop_fps": rec.n_frames / scipy_loop(rec, rig, 0.0)}
        if not a.no_peers:
            walk["xio"] = run_imumocap(rec, 200 if tiny else None)
            walk["opensense"] = run_opensense(7.25, 7.5 if tiny else 15.0)
            if walk["opensense"].get("mot"):
                walk["agreement"] = agreement(rec, walk["opensense"]["mot"],
                                              ROOT / "docs" / "img" / "opensense_agreement.png")
        res["walking"] = walk
    # 2. batch: a synthetic hour of 17 sensors at 100 Hz
    step("an hour of 17 sensors")
    n = 2000 if tiny else 360_000
    hour = synthetic(n)
    t = best_of(lambda: retarget(hour, rig, heading=0.0), 1 if tiny else 3)
    res["hour"] = {"frames": n, "imurig_fps": n / t, "imurig_bone_fps": n * rig.n_joints / t,
                   "scipy_loop_fps": min(n, 3000) / scipy_loop(
                       type(hour)(hour.times[:3000], hour.sensors, hour.q_GS[:3000],
                                  hour.frame, hour.bones), rig, 0.0)}
    # 3. live
    step("live latency")
    res["online"] = online_latency(200 if tiny else 20_000)
    res["udp_vmc"] = udp_to_vmc_latency(50 if tiny else 2000)
    res["live_root"] = live_root.measure(300 if tiny else None)
    # 4. readers, 5. footprint
    step("readers")
    res["readers"] = reader_speed(1 if tiny else 100)
    step("footprint")
    res["footprint"] = footprint(2000 if tiny else 360_000)
    if rig_load.WALK.is_dir() and rig_load.SOLDIER.is_file():
        res["footprint"]["rig_load"] = rig_load.measure(2 if tiny else 7)
    step("batch throughput")
    res["batch"] = batch_throughput.measure(2 if tiny else 24, 1 if tiny else 3)
    step.close()
    text = report(res, argv)
    print(text)
    if not tiny:
        Path(a.out).write_text(text)
        out = ROOT / "bench" / "out"
        out.mkdir(parents=True, exist_ok=True)
        (out / "performance.json").write_text(json.dumps(res, indent=1, default=str))
    return 0


def targets(r: dict) -> list[str]:
    """The issue's targets, each met or not, with the plan where not."""
    rows = []

    def row(name, value, goal, ok, plan):
        rows.append(f"| {name} | {value} | {goal} | {'met' if ok else 'not met: ' + plan} |")

    w = r.get("walking", {})
    for key, goal, label in (("xio", 100, "x-io IMU-Mocap"), ("opensense", 1000, "OpenSense IK")):
        p = w.get(key, {})
        if p.get("status") == "ok":
            ratio = w["imurig_fps"] / p["frames_per_s"]
            row(f"batch vs {label}", f"{ratio:,.0f}×", f"≥ {goal}×", ratio >= goal,
                "see the plan for bone-frames/s below")
    h = r["hour"]["imurig_bone_fps"]
    row("bone-frames/s, one core", f"{h / 1e6:.1f} M", "≥ 10 M", h >= 10e6,
        "the remaining time is numpy temporaries in the quaternion products; fusing them "
        "(one pass over (N, J, 4) with preallocated outputs, or a small compiled kernel) is "
        "the next step")
    o = r["online"]["p99_ms"]
    row("online mapper p99", f"{o:.3f} ms", "≤ 0.2 ms", o <= 0.2,
        "per-call numpy overhead on tiny arrays; a 4x4-matrix path without temporaries")
    u = r["udp_vmc"]["p99_ms"]
    row("UDP -> VMC p99", f"{u:.3f} ms", "≤ 2 ms", u <= 2, "measure on an idle machine first")
    for k, v in r["readers"].items():
        if "MB_per_s" in v:
            row(f"{k} reader", f"{v['MB_per_s']:.0f} MB/s", "≥ 50 MB/s", v["MB_per_s"] >= 50,
                "most of the time is numpy.loadtxt's float parsing itself, so the next step "
                "is a faster parser (e.g. pyarrow's CSV reader as an optional fast path)")
    f = r["footprint"]
    row("`imurig --help`", f"{f['help_s']:.3f} s", "≤ 0.3 s", f["help_s"] <= 0.3,
        "interpreter start-up dominates")
    if "rig_load" in f:
        g = f["rig_load"]["ratio"]
        row("whole-process retarget onto the Soldier", f"{g:.2f}× the numpy+scipy import",
            f"≤ {rig_load.TARGET:g}×", g <= rig_load.TARGET, "profile the rig loader")
    row("hour of 17 sensors, peak RSS", f"{f['hour_peak_rss_MB']:.0f} MB", "≤ 1 GB",
        f["hour_peak_rss_MB"] <= 1024, "stream the input in chunks too")
    return ["## Targets", "", "| target | measured | goal | |", "|---|---|---|---|"] + rows + [""]


def _ratio(a, b):
    return f"{a / b:,.0f}×" if b else "-"


def report(r: dict, argv) -> str:
    """Markdown with the table, the machine and the command."""
    cmd = "python -m bench " + " ".join(argv or [])
    lines = ["# Performance", "", f"Measured by `{cmd.strip()}` on {r['machine']}, "
             f"{time.strftime('%Y-%m-%d')}. Every number below comes from that one run.", ""]
    w = r.get("walking")
    if w:
        lines += ["## Batch retarget: OpenSense walking trial (8 sensors)", "",
                  "| implementation | frames/s | bone-frames/s | imurig is |", "|---|---|---|---|",
                  f"| imurig | {w['imurig_fps']:,.0f} | {w['imurig_bone_fps']:,.0f} | |",
                  f"| scipy Rotation, per frame | {w['scipy_loop_fps']:,.0f} | | "
                  f"{_ratio(w['imurig_fps'], w['scipy_loop_fps'])} faster |"]
        for key, label in (("xio", "x-io IMU-Mocap (per frame)"),
                           ("opensense", "OpenSense IMU IK")):
            p = w.get(key, {"status": "skipped (--no-peers)"})
            if p.get("status") == "ok":
                lines.append(f"| {label} | {p['frames_per_s']:,.1f} | | "
                             f"{_ratio(w['imurig_fps'], p['frames_per_s'])} faster |")
            else:
                lines.append(f"| {label} | {p['status']} | | |")
        lines.append("")
        if w.get("opensense", {}).get("status") == "ok":
            lines.append(f"OpenSense IK ran on {w['opensense']['frames']} frames (7.25-15 s, the "
                         "trial's own IK setup); x-io and imurig on the whole trial.")
            lines.append("")
        ag = w.get("agreement")
        if ag:
            lines += ["## Agreement with OpenSense (walking trial, 7.25-15 s)", "",
                      "| coordinate | RMS difference | imurig peak | OpenSense peak |",
                      "|---|---|---|---|"]
            lines += [f"| {c} | {v['rms_deg']:.1f}° | {v['imurig_peak_deg']:.1f}° | "
                      f"{v['opensense_peak_deg']:.1f}° |" for c, v in ag.items() if c != "plot"]
            if ag.get("plot"):
                lines += ["", "![hip and knee flexion, imurig vs OpenSense]"
                              "(img/opensense_agreement.png)"]
            lines.append("")
    h = r["hour"]
    lines += ["## Batch retarget: synthetic hour, 17 sensors at 100 Hz", "",
              f"{h['frames']:,} frames: {h['imurig_fps']:,.0f} frames/s, "
              f"{h['imurig_bone_fps']:,.0f} bone-frames/s (22 bones); the scipy per-frame loop "
              f"{h['scipy_loop_fps']:,.0f} frames/s ({_ratio(h['imurig_fps'], h['scipy_loop_fps'])}"
              " slower).", "",
              "## Live", "",
              f"Online mapper, 17 sensors -> 22 bones, per frame: p50 {r['online']['p50_ms']:.3f} "
              f"ms, p99 {r['online']['p99_ms']:.3f} ms.  ",
              f"UDP in -> VMC out on loopback: p50 {r['udp_vmc']['p50_ms']:.3f} ms, p99 "
              f"{r['udp_vmc']['p99_ms']:.3f} ms ({r['udp_vmc']['frames']} frames).", "",
              *(live_root.lines(r["live_root"]) + [""] if "live_root" in r else []),
              "## Readers", ""]
    for k, v in r["readers"].items():
        lines.append(f"- {k}: " + (f"{v['MB_per_s']:.1f} MB/s on {v['MB']:.0f} MB"
                                   if "MB_per_s" in v else v["status"]))
    f = r["footprint"]
    lines += ["", "## Footprint", "",
              f"`imurig --help` {f['help_s']:.3f} s, `import imurig` {f['import_s']:.3f} s, "
              f"peak RSS retargeting {f['hour_frames']:,} frames of 17 sensors "
              f"{f['hour_peak_rss_MB']:.0f} MB.", ""]
    if "rig_load" in f:
        g = f["rig_load"]
        lines[-1:] = ["", f"A whole `imurig retarget` of the walking trial onto the Mixamo Soldier "
                      f"(load the rig, read, map, write the GLB) as one process: "
                      f"{g['retarget_s']:.3f} s, beside {g['imports_s']:.3f} s for "
                      "`python -c \"import numpy, scipy.spatial.transform\"` in the same run: "
                      f"{g['ratio']:.2f}× (`python -m bench.rig_load`).", ""]
    if "batch" in r:
        lines += batch_throughput.lines(r["batch"]) + [""]
    lines += targets(r)
    lines += ["Peers: `bash bench/peers/setup.sh` makes their virtual environments "
              "(bench/peers/requirements-*.txt); x-io runs `set_pose_from_imus` per frame on "
              "a 23-link body after its calibration, OpenSense runs IMUPlacer then "
              "IMUInverseKinematicsTool with the trial's own settings. The ratios compare "
              "runs made side by side on the same machine, in the same run.", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
