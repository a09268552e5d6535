"""Root motion's accuracy: virtual IMUs on CMU walking and playground clips, retargeted onto
four rigs with root motion from the legs, judged against the clip's own root path.

Run from the repository root::

    python -m bench.rootmotion            # the table of docs/accuracy.md "Root motion"
    python -m bench.rootmotion --walk     # and the real OpenSense walking trial's stride
    python -m bench.rootmotion --flight arc   # flight rising and falling under gravity instead

Each cell: the clip (``../shared/assets/motions``, its first ``SECONDS`` s) with the full
17-sensor suit strapped on at random (:func:`imurig.synth.synthesize`, seeds ``SEEDS``),
:func:`imurig.mapping.retarget` onto the rig with ``root="legs"`` (root motion and foot locking
by the legs; the last column the legs' rotation change against ``root="auto"``, the root
alone), and
:func:`imurig.rooteval.evaluate_root` from the clip's first frame (the synthetic T-pose lead
moves the legs with the hips held, which no walk does), the truth turned by the rotation
evaluation's alignment and scaled by the leg-length ratio.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
CLIPS = ("cmu_131_01_walk_3dsmax.bvh", "cmu_01_01_playground.bvh")
#: the Mixamo Soldier and X Bot (T-pose), CesiumMan (A-pose, -27°), Ready Player Me (A-pose)
RIGS = ("mixamo_Soldier.glb", "mixamo_Xbot_blender.glb", "khronos_CesiumMan.glb",
        "rpm_brunette-t.glb")
SEEDS = (1, 2)
SECONDS = 30.0


@dataclass(frozen=True)
class Cell:
    clip: str
    rig: str
    seed: int
    path_error_pct: float
    distance_cm: float
    stances: int
    skate_median_cm: float
    skate_max_cm: float
    on_floor_pct: float
    below_cm: float
    flight_frames: int
    frames: int
    lock_max_deg: float = 0.0
    lock_median_deg: float = 0.0
    lock_frames_pct: float = 0.0


def cell(clip: str, rig: str, seed: int, seconds: float = SECONDS, flight: str = "hold") -> Cell:
    from imurig import evaluate, mapping, rigs, rooteval, synth
    from imurig.rootmotion import RootParams

    anim = synth.load_clip(SHARED / "assets" / "motions" / clip)
    if anim.times[-1] - anim.times[0] > seconds:
        anim = synth.clip_slice(anim, 0.0, seconds)
    res = synth.synthesize(anim, "full", seed=seed)
    sk = rigs.load_rig(SHARED / "assets" / "characters" / rig)
    out = mapping.retarget(res.recording, sk, tpose=res.tpose_window, heading=0.0,
                           root="legs", root_params=RootParams(flight=flight))
    ev = evaluate.evaluate(out, res.truth)
    re = rooteval.evaluate_root(out, res.truth, alignment=ev.alignment, start=res.offset)
    rm = _root_report(out)
    return Cell(clip=clip, rig=rig, seed=seed, path_error_pct=re.path_error_pct,
                distance_cm=re.distance_cm, stances=int(re.skate_cm.size),
                skate_median_cm=re.skate_median_cm, skate_max_cm=re.skate_max_cm,
                on_floor_pct=100 * re.on_floor_fraction(1.5), below_cm=re.deepest_cm,
                flight_frames=int(rm.flight_frames), frames=int(re.floor_cm.size),
                **_lock(out, mapping.retarget(res.recording, sk, tpose=res.tpose_window,
                                              heading=0.0, root="auto"), res.offset))


def _lock(out, plain, start: float) -> dict:
    """The rotation change foot locking made on the thighs and shanks (``--root legs``
    against the root alone, the same rotations otherwise) over the clip's frames: max and
    median over the frames it changed, and the share of frames it changed (> 0.01°)."""
    from imurig import quat as Q

    h = out.skeleton.humanoid
    legs = [h[s + b] for s in ("left", "right") for b in ("UpperLeg", "LowerLeg")]
    sel = out.times >= start - 1e-9
    deg = np.degrees(Q.angle_between(out.world()[sel][:, legs],
                                     plain.world()[sel][:, legs])).max(axis=1)
    on = deg > 0.01
    if not on.any():
        return {}
    return {"lock_max_deg": float(deg.max()), "lock_median_deg": float(np.median(deg[on])),
            "lock_frames_pct": 100.0 * float(on.mean())}


def _root_report(anim):
    r = anim.report
    return r["root_motion"] if isinstance(r, dict) else r.root_motion


def table(cells) -> str:
    """A markdown table, one row per clip and rig; the seeds whose numbers agree to the
    table's precision share a row (noise-free, the mounting cancels exactly)."""
    lines = ["| clip | rig | seeds | hips path error (worst, % of distance) | distance (cm) | "
             "stances | skate median (cm) | skate worst (cm) | lower foot within 1.5 cm "
             "of the floor | deepest below (cm) | flight frames | leg IK change max / "
             "median (°, frames) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    rows: dict = {}
    for c in cells:
        text = (f"{c.path_error_pct:.2f} | {c.distance_cm:.0f} | {c.stances} | "
                f"{c.skate_median_cm:.2f} | {c.skate_max_cm:.2f} | {c.on_floor_pct:.1f}% | "
                f"{c.below_cm:.2f} | {c.flight_frames} of {c.frames} | "
                f"{c.lock_max_deg:.1f} / {c.lock_median_deg:.1f} ({c.lock_frames_pct:.0f}%)")
        rows.setdefault((c.clip, c.rig, text), []).append(str(c.seed))
    for (clip, rig, text), seeds in rows.items():
        lines.append(f"| {clip.removesuffix('.bvh')} | {rig.removesuffix('.glb')} | "
                     f"{', '.join(seeds)} | {text} |")
    return "\n".join(lines)


def walking_trial():
    """The real OpenSense walking trial onto the X Bot: stride length and distance."""
    from imurig import mapping, rigs
    from imurig.recording import read_recording

    d = SHARED / "data" / "opensense_walking_xsens8"
    rec = read_recording(d / "IMUData", sensor_map=d / "myIMUMappings.xml")
    sk = rigs.load_rig(SHARED / "assets" / "characters" / "mixamo_Xbot_blender.glb")
    anim = mapping.retarget(rec, sk, heading="pelvis:+z")
    return anim, _root_report(anim)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--walk", action="store_true", help="also the real walking trial")
    ap.add_argument("--flight", choices=("hold", "arc"), default="hold",
                    help="flight height: the take-off height held (the default), or the "
                         "take-off's arc under gravity (RootParams.flight)")
    args = ap.parse_args(argv)
    cells = [cell(c, r, s, flight=args.flight) for c in CLIPS for r in RIGS for s in SEEDS]
    print(table(cells))
    walk = [c for c in cells if "walk" in c.clip]
    print(f"\nwalking: path error worst {max(c.path_error_pct for c in walk):.2f}%, skate "
          f"median {np.median([c.skate_median_cm for c in walk]):.2f} cm, worst "
          f"{max(c.skate_max_cm for c in walk):.2f} cm, on the floor "
          f"{min(c.on_floor_pct for c in walk):.1f}% (least), deepest "
          f"{max(c.below_cm for c in walk):.2f} cm below")
    if args.walk:
        anim, rep = walking_trial()
        print("\nOpenSense walking trial onto mixamo_Xbot_blender: " + "; ".join(rep.lines()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
