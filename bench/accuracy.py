"""The accuracy matrix: virtual IMUs on real motion capture, retargeted, compared with the truth.

Run from the repository root::

    python -m bench.accuracy                 # the full matrix, writes docs/accuracy.md
    python -m bench.accuracy --quick         # two clips, one seed: a smoke run

Cells: every clip in ``../shared/assets/motions`` (its first ``--seconds`` at ``--rate`` Hz
at most) × every rig (the two built-in and every character in ``../shared/assets/characters``
that :func:`imurig.rigs.load_rig` reads) × target frames unity, unreal, blender, gltf ×
mounting variants (3 random seeds, each with its own earth frame and subject heading, plus
one "aligned" variant whose heading comes from the pelvis sensor's +x) × conditions
(noise-free; 1° white noise; 3°/min heading drift). Each cell: :func:`imurig.synth.synthesize`
with the full 17-sensor suit, :func:`imurig.mapping.retarget`, and the per-bone error of
:func:`imurig.evaluate.compare` over the bones that carry a sensor. Also: a drift sweep, the
first-sample-vs-window ablation for noise, the T-pose reference check with and without the
rig loader's normalisation, and the seed paper's arm-circle experiment. Writes
``docs/accuracy.md`` and plots in ``docs/img/``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "assets"
FRAMES = ("unity", "unreal", "blender", "gltf")
# name, synthesize() options, retarget heading (None: the subject's azimuth in degrees)
VARIANTS = (
    ("seed0", {"mounting": "random", "seed": 0, "frame": "xsens-nwu", "heading_deg": 17.0}, None),
    ("seed1", {"mounting": "random", "seed": 1, "frame": "enu", "heading_deg": 143.0}, None),
    ("seed2", {"mounting": "random", "seed": 2, "frame": "ned", "heading_deg": -101.0}, None),
    ("aligned", {"mounting": "aligned", "seed": 3, "frame": "enu", "heading_deg": 64.0},
     "pelvis:+x"),
)
NOISE_DEG = 1.0
DRIFT = 3.0  # heading drift, degrees per minute
CONDITIONS = (("clean", {}), ("noise", {"noise_deg": NOISE_DEG}),
              ("drift", {"heading_drift_deg_per_min": DRIFT}))
BOUND_DEG = 1e-6
RATIO_BOUND = 1.2
LEAD = {"tpose_seconds": 1.0, "blend_seconds": 1.0}

_RIGS: dict = {}


def rig_specs() -> list[str]:
    """The built-in rigs and every character file in ../shared/assets/characters."""
    chars = sorted(str(p) for p in (SHARED / "characters").glob("*") if p.is_file())
    return ["a", "b", *chars]


def rig_name(spec: str) -> str:
    return {"a": "builtin a", "b": "builtin b"}.get(spec, Path(spec).stem)


def load_rigs(specs, *, normalise: bool = True) -> tuple[dict, dict]:
    """(name -> Skeleton, name -> why it could not be loaded)."""
    from imurig.errors import ImuRigError
    from imurig.rigs import load_rig

    rigs, failed = {}, {}
    for spec in specs:
        try:
            rigs[rig_name(spec)] = load_rig(spec, normalise=normalise)
        except ImuRigError as e:
            failed[rig_name(spec)] = str(e).splitlines()[0]
    return rigs, failed


def _init_worker(specs):
    _RIGS.update(load_rigs(specs)[0])


def prepare_clip(path, seconds: float, rate: float):
    """The clip (normalised skeleton), its slice at ``min(rate, clip rate)`` Hz and the
    sensor bones of the full suit."""
    from imurig import synth

    clip = synth.load_clip(path)
    r = min(rate, round(clip.fps, 6))
    sl = synth.clip_slice(clip, 0.0, seconds, None if r == round(clip.fps, 6) else r)
    return clip, sl


_IN_FRAME: dict = {}


def in_frame(rig, frame):
    """``rig`` converted into ``frame`` and its facing yaw, computed once per rig and frame
    (``retarget(target_frame=frame)`` would convert it for every cell)."""
    from imurig import synth

    key = (id(rig), frame)
    if key not in _IN_FRAME:
        sk = rig.in_frame(frame)
        _IN_FRAME[key] = (rig, sk, synth.facing_yaw(sk))
    return _IN_FRAME[key][1:]


def cell(rec, truth_R, sensors, rig, frame, *, heading, tpose):
    """Per-bone errors of one cell: (bones, rms (B,), max (B,), heading error°)."""
    from imurig import synth
    from imurig.evaluate import compare
    from imurig.mapping import retarget

    sk, yaw = in_frame(rig, frame)
    anim = retarget(rec, sk, heading=heading, tpose=tpose)
    assert anim.skeleton.frame == frame
    bones = [b for b in sensors if b in rig.humanoid]
    idx = [sensors.index(b) for b in bones]
    ev = compare(anim.times, synth.world_deltas(anim, bones, yaw=yaw), truth_R[:, idx], bones)
    return bones, ev.rms_deg, ev.max_deg, ev.heading_error_deg


def run_clip(task) -> dict:
    """All cells of one clip (runs in a worker; the rigs are loaded once per worker)."""
    from imurig import synth

    path, seconds, rate, variants, conditions = task
    t0, c0 = time.perf_counter(), time.process_time()
    _, sl = prepare_clip(path, seconds, rate)
    rows = []
    notes: list[str] = []
    for vname, vopts, vheading in variants:
        for cname, copts in conditions:
            if vname == "aligned" and cname != "clean":
                continue
            res = synth.synthesize(sl, "full", **vopts, **copts, **LEAD)
            notes = res.notes
            rec = res.recording
            heading = vheading if vheading is not None else vopts["heading_deg"]
            tpose = None if cname == "clean" else res.tpose_window
            for rname, rig in _RIGS.items():
                for frame in FRAMES:
                    bones, rms, mx, herr = cell(rec, res.truth_R, rec.sensors, rig, frame,
                                                heading=heading, tpose=tpose)
                    rows.append({"clip": Path(path).stem, "rig": rname, "frame": frame,
                                 "variant": vname, "condition": cname, "bones": bones,
                                 "rms": rms, "max": mx, "heading_err": herr})
    return {"clip": Path(path).stem, "rows": rows, "frames": int(rec.n_frames),
            "rate": float(rec.rate), "clip_frames": int(sl.n_frames),
            "duration": float(rec.duration), "notes": notes,
            "tpose_ref": {} if sl.skeleton.source.tpose is None
            else sl.skeleton.source.tpose.as_dict(),
            "seconds": time.perf_counter() - t0, "cpu": time.process_time() - c0}


# --------------------------------------------------------------------------------------------
# extra experiments (main process)
# --------------------------------------------------------------------------------------------
def ablation_first_sample(clip_path, rig, seconds, rate) -> dict:
    """1° noise with the T-pose from the first sample vs from the 1 s still window."""
    from imurig import synth

    _, sl = prepare_clip(clip_path, seconds, rate)
    out = {"first": [], "window": []}
    for seed in range(3):
        res = synth.synthesize(sl, "full", seed=seed, heading_deg=30.0, noise_deg=NOISE_DEG,
                               **LEAD)
        rec = res.recording
        for key, tpose in (("first", None), ("window", res.tpose_window)):
            _, rms, _, _ = cell(rec, res.truth_R, rec.sensors, rig, "unity", heading=30.0,
                                tpose=tpose)
            out[key].append(rms / NOISE_DEG)
    k = int(round(LEAD["tpose_seconds"] * sl.fps)) + 1
    return {key: np.concatenate(v) for key, v in out.items()} | {"window_samples": k}


def drift_sweep(clip_path, rig, seconds, rate, rates=(1.0, 3.0, 10.0, 30.0)) -> dict:
    """Error against time for heading drift and 3D drift at several rates (3 seeds)."""
    from imurig import synth
    from imurig.evaluate import compare
    from imurig.mapping import retarget

    _, sl = prepare_clip(clip_path, seconds, rate)
    out = {}
    for kind, key in (("heading", "heading_drift_deg_per_min"), ("3D", "drift_deg_per_min")):
        for r in rates:
            curves, rms, mx, end = [], [], [], []
            for seed in range(3):
                res = synth.synthesize(sl, "full", seed=seed, heading_deg=30.0, **{key: r},
                                       **LEAD)
                rec = res.recording
                anim = retarget(rec, rig, heading=30.0, target_frame="unity",
                                tpose=res.tpose_window)
                bones = [b for b in rec.sensors if b in rig.humanoid]
                idx = [rec.sensors.index(b) for b in bones]
                ev = compare(anim.times, synth.world_deltas(anim, bones), res.truth_R[:, idx],
                             bones)
                curves.append(ev.error_deg.mean(axis=1))
                rms.append(ev.rms_deg)
                mx.append(ev.max_deg)
                end.append(ev.error_deg[-1])
            out[(kind, r)] = {"times": anim.times, "mean_curve": np.mean(curves, axis=0),
                              "rms": np.concatenate(rms), "max": np.concatenate(mx),
                              "end": np.concatenate(end), "T": float(anim.times[-1])}
    return out


def tpose_check(clip_paths, specs) -> dict:
    """Largest limb-direction mismatch (°) between clip and rig T-poses, with and without
    the loader's normalisation: (clip, rig) -> (raw, normalised)."""
    from imurig import synth
    from imurig.evaluate import tpose_mismatch
    from imurig.io.bvh import read_bvh

    raw_rigs, _ = load_rigs(specs, normalise=False)
    norm_rigs, _ = load_rigs(specs)
    out = {}
    for p in clip_paths:
        raw_clip = read_bvh(p).skeleton
        norm_clip = synth.load_clip(p).skeleton
        for name in norm_rigs:
            vals = []
            for clip, rig in ((raw_clip, raw_rigs[name]), (norm_clip, norm_rigs[name])):
                mm = tpose_mismatch(rig, clip, list(rig.humanoid))
                vals.append(max(mm.values()) if mm else float("nan"))
            out[(Path(p).stem, name)] = tuple(vals)
    return out


def paper_experiment() -> list[dict]:
    """The seed paper's experiment: two arm-circle recordings (random mountings) × two
    models with different bone axes, noise-free and with 1° noise."""
    from imurig import quat as Q
    from imurig import synth
    from imurig.evaluate import compare
    from imurig.mapping import retarget
    from imurig.recording import Recording
    from imurig.rigs import builtin_rig

    times, truth = synth.arm_circles(rate=60.0)
    bones = list(synth.PAPER_SENSORS)
    D = np.stack([truth[b] for b in bones], axis=1)
    out = []
    locals_ = {}
    for seed in (7, 8):
        rec = synth.virtual_recording(times, truth, frame="xsens-nwu", heading_deg=63.0,
                                      seed=seed)
        noisy = Recording(times=rec.times, sensors=rec.sensors,
                                q_GS=synth.add_noise(rec.q_GS, NOISE_DEG,
                                                     np.random.default_rng(seed)),
                                frame=rec.frame, bones=rec.bones)
        for model in ("a", "b"):
            rig = builtin_rig(model)
            anim = retarget(rec, rig, heading=63.0)
            locals_[(seed, model)] = anim.local
            ev = compare(anim.times, synth.world_deltas(anim, bones), D, bones)
            anim_n = retarget(noisy, rig, heading=63.0, tpose=(0.0, 1.0))
            ev_n = compare(anim_n.times, synth.world_deltas(anim_n, bones), D, bones)
            out.append({"seed": seed, "model": model, "max": float(ev.max_deg.max()),
                        "heading": ev.heading_error_deg,
                        "rms_noise": dict(zip(bones, ev_n.rms_deg.tolist(), strict=True))})
    for seed in (7, 8):
        d = np.rad2deg(Q.angle_between(locals_[(seed, "a")], locals_[(seed, "b")]))
        for r in out:
            if r["seed"] == seed:
                r["local_a_vs_b_max"] = float(d.max())
    return out


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------
def _fmt(x: float) -> str:
    if not np.isfinite(x):
        return "–"
    if x == 0:
        return "0"
    if abs(x) < 1e-3:
        return f"{x:.1e}"
    return f"{x:.3g}"


def _table(header, rows) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return out


def _short(name: str) -> str:
    return (name.replace("quaternius_", "").replace("khronos_", "").replace("mixamo_", "")
            .replace("_blender", "").replace("rpm_", "").replace("builtin ", ""))


def plots(img: Path, rows, ablation, sweep, example) -> dict[str, str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from imurig.evaluate import plot_errors

    img.mkdir(parents=True, exist_ok=True)
    files = {}
    ratios = np.concatenate([r["rms"] for r in rows if r["condition"] == "noise"]) / NOISE_DEG
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=90)
    bins = np.linspace(0.7, 2.1, 71)
    ax.hist(ratios, bins=bins, alpha=0.75, density=True,
            label=f"matrix, T-pose = 1 s window mean ({ratios.size} bone-cells)")
    ax.hist(ablation["first"], bins=bins, alpha=0.55, density=True,
            label=f"ablation, T-pose = first sample ({ablation['first'].size} bones)")
    pred = np.sqrt(1 + 1 / ablation["window_samples"])
    ax.axvline(pred, color="k", ls=":", label=f"predicted √(1+1/K) = {pred:.3f}")
    ax.axvline(np.sqrt(2), color="grey", ls=":", label="first sample: √2 on average")
    ax.axvline(RATIO_BOUND, color="r", ls="--", label=f"bound {RATIO_BOUND}×")
    ax.set_xlabel("per-bone RMS error / injected RMS noise")
    ax.set_ylabel("density")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    files["noise"] = "img/accuracy_noise_ratio.png"
    fig.savefig(img / "accuracy_noise_ratio.png")
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), dpi=90, sharey=True)
    for ax, kind in zip(axes, ("heading", "3D"), strict=True):
        for (k, r), v in sweep.items():
            if k != kind:
                continue
            line, = ax.plot(v["times"], v["mean_curve"], lw=1.2, label=f"{r:g}°/min")
            ax.plot(v["times"], r / 60.0 * np.abs(v["times"] - 0.5), color=line.get_color(),
                    ls=":", lw=0.8)
        ax.set_title(f"{kind} drift: mean error over the sensored bones")
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("error (°); dotted: rate × |t − 0.5 s|")
    fig.tight_layout()
    files["drift"] = "img/accuracy_drift.png"
    fig.savefig(img / "accuracy_drift.png")
    plt.close(fig)

    if example is not None:
        plot_errors(example[0], img / "accuracy_example.png", title=example[1])
        files["example"] = "img/accuracy_example.png"
    return files


def report(args, results, failed_rigs, ablation, sweep, tcheck, paper, files, elapsed,
           command, cpu, load) -> str:
    rows = [r for res in results for r in res["rows"]]
    clips = [res["clip"] for res in results]
    rigs = list(dict.fromkeys(r["rig"] for r in rows))
    n_cells = len(rows)
    clean = [r for r in rows if r["condition"] == "clean"]
    noise = [r for r in rows if r["condition"] == "noise"]
    drift = [r for r in rows if r["condition"] == "drift"]
    worst_clean = max(float(r["max"].max()) for r in clean)
    bad_clean = [r for r in clean if r["max"].max() >= BOUND_DEG]
    ratio_all = np.concatenate([r["rms"] for r in noise]) / NOISE_DEG
    drift_rms = np.concatenate([r["rms"] for r in drift])
    ks = [int(round(LEAD["tpose_seconds"] * res["rate"])) + 1 for res in results]
    pred_lo, pred_hi = np.sqrt(1 + 1 / max(ks)), np.sqrt(1 + 1 / min(ks))
    bad_noise = [(r, b, x) for r in noise for b, x in zip(r["bones"], r["rms"], strict=True)
                 if x / NOISE_DEG > RATIO_BOUND]
    L = []
    L += ["# Accuracy", "",
          "Virtual IMUs strapped on real motion capture at random, retargeted onto real rigs in",
          "every target frame, compared bone by bone with the motion they were strapped on.",
          "Generated by `bench/accuracy.py`; do not edit by hand. The command that made it:", "",
          "```", command, "```", "",
          f"{n_cells} cells ({len(clips)} clips × {len(rigs)} rigs × {len(FRAMES)} frames × "
          f"mounting variants × conditions) in {elapsed:.0f} s wall on {os.cpu_count()} cores "
          f"with {args.jobs} worker processes ({sum(cpu):.0f} s of CPU in all, so about "
          f"{cpu[0] + cpu[1] / max(1, args.jobs):.0f} s wall on an otherwise idle machine; the "
          "load "
          f"average was {load[0]:.1f} → {load[1]:.1f} during this run; "
          f"{platform.python_implementation()} {platform.python_version()}).", ""]
    L += ["## Summary", "",
          f"* **Noise-free**: the largest error of any bone that carries a sensor, over all "
          f"{len(clean)} noise-free cells, every frame of every clip, is "
          f"**{worst_clean:.1e}°** (bound {BOUND_DEG:g}°). "
          + (f"{len(bad_clean)} cells exceed the bound (listed below)." if bad_clean
             else "No cell exceeds the bound."),
          f"* **1° white noise** (RMS angle): per-bone RMS error / injected noise over "
          f"{ratio_all.size} bone-cells: median {np.median(ratio_all):.3f}, 99th percentile "
          f"{np.percentile(ratio_all, 99):.3f}, maximum {ratio_all.max():.3f} "
          f"(bound {RATIO_BOUND}; {len(bad_noise)} above it). The method adds no error of its "
          f"own: what remains is the sample's own noise plus the T-pose reference's, "
          f"√(1 + 1/K) = {pred_lo:.3f}–{pred_hi:.3f} predicted for a "
          f"{LEAD['tpose_seconds']:g} s T-pose window of K samples at 60–30 Hz.",
          f"* **Heading drift** grows the error linearly with drift × time: at {DRIFT:g}°/min "
          f"the median per-bone RMS error is {np.median(drift_rms):.3g}° "
          f"and the largest error {max(float(r['max'].max()) for r in drift):.3g}° over clips of "
          f"up to {max(res['duration'] for res in results):.0f} s (see the drift sweep).",
          "* **T-pose references**: with the rig loader's normalisation every clip/rig pair "
          "agrees on its limbs' T-pose directions within "
          f"{max(v[1] for v in tcheck.values()):.2g}°; without it they differ by up to "
          f"{max(v[0] for v in tcheck.values()):.0f}° (table below): the rotation error "
          "cannot see that, the direction check does.", ""]
    if failed_rigs:
        L += ["Rigs the loader could not read (not in the matrix): "
              + "; ".join(f"{k}: {v}" for k, v in failed_rigs.items()), ""]

    L += ["## Method", "",
          f"* **Clips**: every BVH in `../shared/assets/motions/`, the first {args.seconds:g} s "
          f"at {args.rate:g} Hz (clips recorded at 120 Hz are decimated, 30 Hz clips kept as they "
          "are), loaded with the rig loader's T-pose normalisation (`imurig.synth.load_clip`: "
          "CMU zero pose, Bandai frame 0 as the reference). The slices keep the matrix to a "
          "few minutes on two cores; nothing in the method depends on the length.",
          "* **Truth** per bone: `D = q_WJ(t) ⊗ q_WJ(T)*`, the world rotation relative to the "
          "skeleton's canonical T-pose (`Skeleton.tpose_world()`), written in the reference "
          "frame R (x forward, y left, z up) with the character's own forward on +x "
          "(`imurig.synth.world_deltas`). The same function reduces the retargeted animation, "
          "so rigs with different bone axes compare directly.",
          f"* **Lead-in**: {LEAD['tpose_seconds']:g} s of still T-pose and a "
          f"{LEAD['blend_seconds']:g} s eased slerp into the clip's first frame are prepended "
          "to every clip (none of them starts exactly in its T-pose).",
          "* **Sensors**: the 17 segments of an Xsens suit (pelvis, T8, head, shoulders, upper "
          "arms, forearms, hands, upper legs, lower legs, feet); T8 sits on `chest` where a clip "
          "has no `upperChest`. A sensor reads "
          "`q_GS = C_GR(Y_h D Y_h*) ⊗ q_GB(T) ⊗ M` (`imurig.synth`).",
          "* **Mounting variants**: seeds 0, 1, 2 draw uniformly random mountings, each with "
          "its own earth frame (xsens-nwu, enu, ned) and subject heading (17°, 143°, −101°); "
          "the mapper is given the heading in degrees. The `aligned` variant (noise-free only) "
          "straps every sensor with +x forward and lets the mapper find the heading from the "
          "pelvis sensor (`--heading pelvis:+x`).",
          f"* **Rigs**: {', '.join(rigs)}, each retargeted into unity, unreal, blender and gltf "
          "(`retarget(target_frame=...)`).",
          "* **Error**: `imurig.evaluate.compare` over the bones that carry a sensor and exist "
          "in the rig: the angle between the animation's and the truth's `D` after removing "
          "one constant rotation between the two worlds (a weighted Wahba fit; its yaw is the "
          "heading error); RMS and maximum over time.",
          "* **Noise** (`--noise-deg X`): `q_GS ⊗ exp(n)`, `n` a rotation vector with per-axis "
          "σ = X/√3, so that the RMS angle `sqrt(E|n|²)` is X. **Heading drift**: each sensor's "
          "earth frame turns about up at ±rate (random sign) from t = 0.", ""]

    L += ["## Noise-free", "",
          f"Largest error (°) of any sensored bone over all frames, the {len(FRAMES)} target "
          f"frames and the {len(VARIANTS)} mounting variants. Bound: {BOUND_DEG:g}°.", ""]
    hdr = ["clip"] + [_short(r) for r in rigs]
    tab = []
    for c in clips:
        line = [c]
        for rg in rigs:
            v = [float(r["max"].max()) for r in clean if r["clip"] == c and r["rig"] == rg]
            line.append(_fmt(max(v)) if v else "–")
        tab.append(line)
    L += _table(hdr, tab) + [""]
    herr = max(abs(r["heading_err"]) for r in clean)
    L += [f"The heading error (the yaw of the constant rotation removed) is at most "
          f"{herr:.1e}° in any noise-free cell, including the `aligned` variant whose heading "
          "the mapper found from the pelvis sensor.", ""]

    L += ["## 1° white noise", "",
          f"Per-bone RMS error divided by the injected {NOISE_DEG:g}°, over the sensored bones "
          f"of every rig, frame and seed; bound {RATIO_BOUND}. The mapper took its T-pose as "
          f"the mean of the {LEAD['tpose_seconds']:g} s still window "
          "(`retarget(tpose=(0, 1))`) of K samples; n is the number of samples per bone. "
          "Expected: √(1 + 1/K), with a statistical scatter of about 1/√(6n) per bone (the "
          "mean of n squared 3-D Gaussian angles).", ""]
    tab = []
    spread = spread_all = 0.0
    for res in results:
        c = res["clip"]
        rr = [r for r in noise if r["clip"] == c]
        v = np.concatenate([r["rms"] for r in rr]) / NOISE_DEG
        k = int(round(LEAD["tpose_seconds"] * res["rate"])) + 1
        n = res["frames"]
        tab.append([c, n, k, f"{np.sqrt(1 + 1 / k):.3f}", f"±{1 / np.sqrt(6 * n):.3f}",
                    f"{np.median(v):.3f}", f"{v.max():.3f}"])
        for key in {(r["variant"], tuple(r["bones"])) for r in rr}:
            per = [r for r in rr if (r["variant"], tuple(r["bones"])) == key]
            spread = max(spread, float(np.ptp([r["rms"] for r in per], axis=0).max()))
            for b in key[1]:
                vals = [float(r["rms"][r["bones"].index(b)]) for r in rr
                        if r["variant"] == key[0] and b in r["bones"]]
                spread_all = max(spread_all, max(vals) - min(vals))
    L += _table(["clip", "n", "K", "expected", "1σ scatter", "median ratio", "max ratio"], tab)
    L += ["", "A bone's error is the same on every rig and in every frame: a sensored bone gets "
          "exactly its sensor's motion, whatever the rig's bone axes (largest spread of one "
          f"bone's RMS across rigs and frames that have the same sensored bones: {spread:.1e}°; "
          f"across all rigs {spread_all:.1e}°, because the constant rotation is fitted to the "
          "bones a rig has and the Khronos figures have no upperChest or shoulders). The short "
          "Bandai clips (3.7–11 s at 30 Hz) scatter most.", ""]
    K = ablation["window_samples"]
    L += ["**Why the window.** A bone's output is `Δ(t) = q(t) ⊗ q(t0)*`; with noise "
          "`q = q_true ⊗ exp(n)` its error is the rotation `exp(n_t) ⊗ exp(n_0)*`, whose angle "
          "is about `|n_t − n_0|`. Over time its mean square is `X² + |n_0|²`: the sample's "
          "own noise plus a constant offset, the T-pose sample's noise, fixed for the whole "
          "recording. With one T-pose sample `E|n_0|² = X²`, so the RMS error is √2·X on "
          "average and for an unlucky bone far more; no mapper can do better from one sample. "
          f"Averaging K samples of the still T-pose (Markley mean) shrinks the offset to X/√K: "
          f"with K = {K} the expected ratio is √(1 + 1/K) = {np.sqrt(1 + 1 / K):.3f}. "
          "The ablation (cmu_13_29, Xbot, unity, 3 seeds, 17 bones each):", ""]
    L += _table(["T-pose from", "median ratio", "max ratio", f"bones > {RATIO_BOUND}"],
                [[name, f"{np.median(ablation[k]):.3f}", f"{ablation[k].max():.3f}",
                  f"{int((ablation[k] > RATIO_BOUND).sum())} of {ablation[k].size}"]
                 for name, k in (("first sample", "first"), (f"{K}-sample window", "window"))])
    L += [""]
    if "noise" in files:
        L += [f"![RMS error ratio]({files['noise']})", ""]

    L += ["## Drift", "",
          f"Matrix condition: heading drift {DRIFT:g}°/min per sensor (about the earth's up "
          "axis, random sign), T-pose from the 1 s window. Median of the per-bone RMS error and "
          "the largest error (°), over rigs, frames and seeds:", ""]
    tab = []
    for res in results:
        c = res["clip"]
        rr = [r for r in drift if r["clip"] == c]
        rms = np.concatenate([r["rms"] for r in rr])
        mx = max(float(r["max"].max()) for r in rr)
        tab.append([c, f"{res['duration']:.1f}", f"{np.median(rms):.3g}", f"{mx:.3g}",
                    f"{DRIFT / 60 * (res['duration'] - 0.5):.3g}"])
    L += _table(["clip", "length (s)", "median RMS °", "max °", "rate × (T − 0.5 s) °"], tab)
    L += ["", "A drifting sensor's bone is off by exactly the drift accumulated since the T-pose "
          "reference (the window's centre, 0.5 s): `Δ' = Z(r·t) ⊗ Δ`, an angle of "
          "`r·|t − 0.5 s|`, whatever the motion; the error at the end of the clip is "
          "`r·(T − 0.5 s)` (last column). The one constant rotation the evaluator removes is "
          "fitted to all sensors together, so it takes out the heading offset they share and "
          "shifts each bone by it: the maximum over bones can exceed `r·(T − 0.5 s)` by that "
          "shift. The sweep (cmu_13_29, first "
          f"{args.seconds:g} s, Xbot, unity, 3 seeds, 17 bones each):", ""]
    tab = []
    for (kind, r), v in sweep.items():
        tab.append([kind, f"{r:g}", f"{np.median(v['rms']):.3g}", f"{v['max'].max():.3g}",
                    f"{np.median(v['end']):.3g}", f"{r / 60 * (v['T'] - 0.5):.3g}"])
    L += _table(["drift", "rate °/min", "median RMS °", "max °", "median at the end °",
                 "rate × (T − 0.5 s) °"], tab)
    L += ["", "Both grow in proportion to the rate: heading drift is invisible to the T-pose "
          "trick and must be corrected by the sensors' fusion (magnetometer) or a later reset."
          " 3D drift (about a random axis) behaves the same way.", ""]
    if "drift" in files:
        L += [f"![drift]({files['drift']})", ""]

    L += ["## T-pose references", "",
          "The rotation error compares motion relative to each skeleton's own T-pose, so it "
          "cannot tell whether the two T-poses are the same pose. `evaluate` therefore also "
          "reports the angle between each limb's direction (upper arm, forearm, thigh, shank) "
          "in the two T-poses. Largest such angle (°) per clip and rig, without / with the "
          "rig loader's T-pose normalisation (`load_rig(normalise=False)` vs the default):", ""]
    tab = []
    for c in clips:
        line = [c]
        for rg in rigs:
            v = tcheck.get((c, rg))
            line.append("–" if v is None else f"{v[0]:.0f} / {v[1]:.2g}")
        tab.append(line)
    L += _table(hdr, tab)
    L += ["", "Without normalisation the CMU MotionBuilder clips differ from upright rigs at "
          "the legs (their zero pose has the legs splayed by 20°), the 3ds Max CMU clip at the "
          "arms (its zero pose has them down), the Bandai clips everywhere (their zero pose lies "
          "along +x) and the A-pose characters (CesiumMan, RiggedFigure, the Ready Player Me "
          "bind pose) at the arms: in those pairs a noise-free cell is exact in the rotation "
          "metric and still wrong on screen. With the normalisation the limbs of every pair "
          "agree. RobotExpressive's IK feet hang off the root, not off the shins, so its shins "
          "are measured to their end sites: they end 0.2° off vertical, because the normaliser "
          "aims them at the detached feet.", ""]

    L += ["## The seed paper's experiment", "",
          "Four sensors (pelvis, right upper arm, forearm, hand), the right arm swung through "
          "frontal, horizontal and sagittal circles and a cone, elbow, wrist and pelvis moving "
          "too (`imurig.synth.arm_circles`, 60 Hz, 21 s); two recordings with different random "
          "mountings (seeds 7 and 8), subject facing 63°, xsens-nwu; each retargeted onto the "
          "two built-in models, whose bone axes differ at every joint:", ""]
    tab = []
    for r in paper:
        tab.append([f"seed {r['seed']}", f"model {r['model'].upper()}", f"{r['max']:.1e}",
                    f"{r['heading']:+.1e}", f"{r['local_a_vs_b_max']:.0f}",
                    ", ".join(f"{v:.3f}" for v in r["rms_noise"].values())])
    L += _table(["recording", "model", "max error ° (noise-free)", "heading error °",
                 "local rotations A vs B differ by up to °",
                 "RMS ° with 1° noise (hips, upper arm, forearm, hand)"], tab)
    L += ["", "Same world motion on both models, to rounding, although their local rotations "
          "(what a BVH or glTF file stores) differ by up to the angle shown; with 1° of sensor "
          "noise the error is the noise (the 1 s still start is averaged as the T-pose).", ""]

    L += ["## Cells that fail", ""]
    if not bad_clean and not bad_noise:
        L += ["None. Every noise-free cell is below "
              f"{BOUND_DEG:g}° and every noisy bone within {RATIO_BOUND}× of the noise.", ""]
    for r in bad_clean:
        L += [f"* noise-free {r['clip']} / {r['rig']} / {r['frame']} / {r['variant']}: "
              f"{r['max'].max():.2e}°"]
    for r, b, x in bad_noise:
        L += [f"* noise {r['clip']} / {r['rig']} / {r['frame']} / {r['variant']} / {b}: "
              f"RMS {x:.3f}°"]
    notes = sorted({f"{res['clip']}: {n}" for res in results for n in res["notes"]})
    if notes:
        L += ["Notes from the synthesiser:", ""] + [f"* {n}" for n in notes] + [""]
    L += ["CPU time per clip (s, 360 cells each in the full run): "
          + ", ".join(f"{res['clip']} {res['cpu']:.0f}" for res in results) + ".", ""]
    if "example" in files:
        L += ["## Example", "", "`imurig evaluate --plot` of one cell with every error model at "
              "once (cmu_13_29 on the Xbot, unity, seed 0): 0.3° white noise, 10°/min heading "
              "drift (each bone's line climbs at its sensor's rate, shifted by the common part "
              "the constant rotation removes) and 2% dropouts in bursts of 20 samples (the "
              "mapper holds the last pose: spikes while the bone moves on):", "",
              f"![example]({files['example']})", ""]
    return "\n".join(L)


KEPT_FROM = "\n## Fusion\n"  # sections made by other benchmarks (bench/fusion_broad.py)


def kept_sections(path: Path) -> str:
    """The part of an existing report from :data:`KEPT_FROM` on, which this script does not
    make and must not drop when it rewrites the file ("" when there is none)."""
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    at = old.find(KEPT_FROM)
    return "" if at < 0 else old[at:]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.accuracy", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0, help="clip slice length (default 20)")
    p.add_argument("--rate", type=float, default=60.0, help="highest sample rate (default 60)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                   help="worker processes (default 2)")
    p.add_argument("--clips", default="*.bvh", help="glob in ../shared/assets/motions")
    p.add_argument("--quick", action="store_true", help="two clips, one seed (smoke run)")
    p.add_argument("--out", help="report (default docs/accuracy.md; --quick: a temp folder)")
    p.add_argument("--img", help="plot folder (default: img/ next to the report)")
    args = p.parse_args(argv)
    if args.out is None:
        args.out = str(Path("/tmp/imurig-accuracy-quick/accuracy.md") if args.quick
                       else REPO / "docs" / "accuracy.md")
    if args.img is None:
        args.img = str(Path(args.out).parent / "img")
    command = "python -m bench.accuracy" + "".join(f" {a}" for a in (argv or sys.argv[1:]))
    if not SHARED.exists():
        print(f"{SHARED} not found: the matrix needs the shared assets", file=sys.stderr)
        return 2
    t0, c0 = time.perf_counter(), time.process_time()
    load0 = os.getloadavg()[0]
    clip_paths = sorted((SHARED / "motions").glob(args.clips),
                        key=lambda q: -q.stat().st_size)
    variants, conditions = VARIANTS, CONDITIONS
    if args.quick:
        clip_paths = [q for q in clip_paths if q.stem.startswith(("cmu_13_29", "bandai2_walk"))]
        variants = VARIANTS[:1] + VARIANTS[3:]
    specs = rig_specs()
    _, failed = load_rigs(specs)
    tasks = [(str(q), args.seconds, args.rate, variants, conditions) for q in clip_paths]
    with Pool(args.jobs, initializer=_init_worker, initargs=(specs,)) as pool:
        results = []
        for res in pool.imap_unordered(run_clip, tasks):
            print(f"{res['clip']}: {len(res['rows'])} cells in {res['seconds']:.1f} s",
                  flush=True)
            results.append(res)
    order = {q.stem: i for i, q in enumerate(sorted(clip_paths))}
    results.sort(key=lambda r: order[r["clip"]])
    print("extra experiments...", flush=True)
    rigs, _ = load_rigs(specs)
    xbot = rigs.get("mixamo_Xbot_blender", rigs["builtin b"])
    jacks = SHARED / "motions" / "cmu_13_29_jumpingjacks.bvh"
    ablation = ablation_first_sample(jacks, xbot, args.seconds, args.rate)
    sweep = drift_sweep(jacks, xbot, args.seconds, args.rate)
    tcheck = tpose_check(sorted(clip_paths), specs)
    paper = paper_experiment()
    example = None
    from imurig import synth
    from imurig.evaluate import compare
    from imurig.mapping import retarget
    _, sl = prepare_clip(jacks, args.seconds, args.rate)
    res = synth.synthesize(sl, "full", seed=0, heading_deg=17.0, noise_deg=0.3,
                           heading_drift_deg_per_min=10.0, dropout_rate=0.02,
                           dropout_burst=20, **LEAD)
    anim = retarget(res.recording, xbot, heading=17.0, target_frame="unity",
                    tpose=res.tpose_window)
    bones = [b for b in res.recording.sensors if b in xbot.humanoid]
    idx = [res.recording.sensors.index(b) for b in bones]
    ev = compare(anim.times, synth.world_deltas(anim, bones), res.truth_R[:, idx], bones)
    example = (ev, "cmu_13_29 → Xbot: 0.3° noise, 10°/min heading drift, 2% dropouts")
    try:
        files = plots(Path(args.img), [r for x in results for r in x["rows"]], ablation,
                      sweep, example)
    except ImportError:
        print("matplotlib is not installed: no plots (pip install 'imurig[plot]')",
              file=sys.stderr)
        files = {}
    elapsed = time.perf_counter() - t0
    cpu = (time.process_time() - c0, sum(r["cpu"] for r in results))  # main, workers
    text = report(args, results, failed, ablation, sweep, tcheck, paper, files, elapsed,
                  command, cpu, (load0, os.getloadavg()[0]))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    text = text.rstrip("\n") + "\n" + kept_sections(out)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} in {elapsed:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
