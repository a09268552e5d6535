"""``imurig evaluate``: per-bone angular error of an animation against a ground truth."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..io.atomic import write_text
from .outputs import check_output

EXAMPLE = """example:
  imurig evaluate jacks.glb --truth truth.bvh --json err.json --plot err.png
  imurig evaluate jacks.csv --rig character.glb --truth cmu_13_29.bvh --offset 2

Per humanoid bone (matched by canonical name, so the two may be different rigs): the angle
between the world rotation relative to the T-pose in the animation and in the truth, after
removing one constant rotation between the two worlds (reported; its yaw is the heading
error). RMS, 95th percentile and maximum over time. The truth is resampled by slerp to the
animation's times; --offset is the animation time of the truth's first frame (imurig synth
prints it). 'T-pose Δdir' is the angle between a limb's direction in the two T-poses: the
rotation error cannot see a rig or clip whose T-pose is not one; this column does."""


def _root_motion(anim, truth, ev, args):
    """The root motion's evaluation (:mod:`imurig.rooteval`), or None with a note when
    either skeleton has no feet to judge it by."""
    from .. import progress
    from ..errors import ImuRigError
    from ..rooteval import evaluate_root

    try:
        return evaluate_root(anim, truth, alignment=ev.alignment, offset=args.offset,
                             start=args.root_from)
    except ImuRigError as e:
        progress.write(f"note: root motion not judged: {e.message}")
        return None


def register(sub) -> None:
    e = sub.add_parser("evaluate", help="per-bone error of an animation against a ground truth",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    e.add_argument("animation", help="animation to judge (.bvh, .glb/.gltf/.vrm, or retarget "
                                     ".csv with --rig)")
    e.add_argument("--truth", required=True, help="ground-truth clip (.bvh or .glb/.gltf)")
    e.add_argument("--rig", help="rig of a CSV animation (or to read a glTF animation onto)")
    e.add_argument("--offset", type=float, default=0.0,
                   help="animation time (s) of the truth's first frame (default 0)")
    e.add_argument("--bones", help="canonical bones to compare, comma-separated, or paper / "
                                   "full (the synth sensor sets) or all (every bone both "
                                   "have); default the bones the animation's sensors drove "
                                   "(recorded in its .glb/.csv by imurig retarget), else all")
    e.add_argument("--fit-bones", help="bones the constant-rotation fit may use (default the "
                                       "compared ones, reweighted by how well they match)")
    e.add_argument("--align", choices=("full", "yaw", "none"), default="full",
                   help="constant rotation removed: full 3D (default), yaw only, or none")
    e.add_argument("--animation-index", default="-1",
                   help="glTF files: which animation (index or name; default the last)")
    e.add_argument("--json", metavar="OUT", help="write the results as JSON")
    e.add_argument("--plot", metavar="OUT.png", help="plot error over time per bone")
    e.add_argument("--root-from", type=float, metavar="S",
                   help="judge root motion from this animation time (default the first "
                        "common frame; for imurig synth's truth, its clip start: T-pose and "
                        "blend seconds, 2 by default)")
    e.add_argument("--fail-above", type=float, metavar="DEG",
                   help="exit with code 1 if any compared bone's maximum error exceeds DEG")
    e.set_defaults(func=run)


def _bones(text):
    if text is None:
        return None
    from ..synth import sensor_bones

    return sensor_bones(text)[0]


def run(args) -> int:
    from .. import progress
    from ..evaluate import evaluate, load_animation, plot_errors

    inputs = [args.animation, args.truth, args.rig]
    if args.json:
        check_output(args.json, inputs, (".json",), option="--json")
    if args.plot:
        check_output(args.plot, inputs + [args.json], (".png",), option="--plot")
    try:
        which = int(args.animation_index)
    except ValueError:
        which = args.animation_index
    step = progress.steps("evaluate", 4 if args.plot else 3)
    step(f"reading {Path(args.animation).name}")
    anim = load_animation(args.animation, rig=args.rig, animation=which)
    step(f"reading {Path(args.truth).name}")
    truth = load_animation(args.truth, animation=which if Path(args.truth).suffix.lower()
                           in (".glb", ".gltf", ".vrm") else -1)
    step("comparing")
    every = args.bones is not None and args.bones.strip().lower() == "all"
    ev = evaluate(anim, truth, bones="all" if every else _bones(args.bones),
                  fit_bones=_bones(args.fit_bones),
                  align=args.align, offset=args.offset)
    if args.plot:
        step("plotting")
        plot_errors(ev, args.plot)  # atomic itself
    step.close()
    d = ev.to_dict()
    d["animation"], d["truth"] = str(args.animation), str(args.truth)
    root = _root_motion(anim, truth, ev, args)
    if root is not None:
        d["root_motion"] = root.to_dict()
    if args.json:
        write_text(args.json, json.dumps(d, indent=2) + "\n")
    al = d["alignment"]
    print(f"{args.animation} against {args.truth}: {d['frames']} frames "
          f"({d['time_range_s'][0]:.3f}..{d['time_range_s'][1]:.3f} s), {len(ev.bones)} bones")
    print("bones compared: " + {
        "driven": f"the {len(ev.bones)} its sensors drove ({', '.join(ev.bones)}); --bones all "
                  "adds the bones that only follow them",
        "all": f"all {len(ev.bones)} both skeletons have"
               + ("" if args.bones else " (the animation does not say which bones its sensors "
                                        "drove: a BVH, or not written by imurig retarget)"),
        "given": f"the {len(ev.bones)} given with --bones"}[ev.bone_set])
    for note in ev.notes:
        print(f"note: {note}")
    print(f"constant rotation removed ({args.align}): {al['angle_deg']:.4g}° about "
          f"[{', '.join(f'{c:.3f}' for c in al['axis_R'])}] (x forward, y left, z up); "
          f"heading error {al['heading_error_deg']:+.4g}°")
    print(ev.table())
    print(f"overall: rms {d['overall']['rms_deg']:.4g}°, max {d['overall']['max_deg']:.4g}°")
    for line in root.lines() if root is not None else ():
        print(f"root motion: {line}")
    if args.fail_above is not None and d["overall"]["max_deg"] > args.fail_above:
        worst = ev.bones[int(ev.max_deg.argmax())]
        print(f"FAIL: {worst} reaches {d['overall']['max_deg']:.4g}° > {args.fail_above:g}°")
        return 1
    return 0
