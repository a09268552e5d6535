"""``imurig retarget``: map a recording onto a rig and write BVH, GLB or CSV."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ImuRigError

EXAMPLE = """example:
  imurig retarget walk.csv --rig character.glb --map sensors.toml --tpose 0:1 -o walk.glb
  imurig retarget walk.csv --rig a --heading 90 --target-frame unity -o walk.csv

The output format follows the extension of -o (.bvh, .glb, .csv). --heading is either the
pelvis sensor's axis that points forward at the T-pose (pelvis:+x, pelvis:-z, the default
pelvis:+x) or the subject's compass azimuth in degrees (0 = the earth frame's north)."""
BVH_ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def register(sub) -> None:
    r = sub.add_parser("retarget", help="map a recording onto a rig and write BVH/GLB/CSV",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    r.add_argument("recording", help="recording file (native CSV)")
    r.add_argument("--rig", required=True, help="rig file (.glb .gltf .vrm .bvh) or built-in a/b")
    r.add_argument("--map", help="TOML map: frame = \"...\" and [sensors] \"<id>\" = \"<bone>\"")
    r.add_argument("--tpose", help="T-pose time in s or window T0:T1 (default: first sample)")
    r.add_argument("--calibration", metavar="FILE",
                   help="take the T-pose from this recording (--tpose then applies to it)")
    r.add_argument("--heading", default="pelvis:+x",
                   help="pelvis:+x style sensor axis pointing forward, or degrees (default "
                        "pelvis:+x)")
    r.add_argument("--frame", help="earth frame of the recording if the file does not say")
    r.add_argument("--target-frame", help="frame of the output rotations (default: the rig's)")
    r.add_argument("--interpolate", action="store_true",
                   help="spread motion over joints between two sensors (spine)")
    r.add_argument("--bvh-order", default="ZXY", choices=BVH_ORDERS, type=str.upper,
                   help="BVH rotation channel order (default ZXY: Zrotation Xrotation Yrotation)")
    r.add_argument("-o", "--output", required=True, help="output .bvh, .glb or .csv")
    r.set_defaults(func=run)


def check_output(out: Path, inputs, allowed=(".bvh", ".glb", ".csv")) -> None:
    """Refuse to overwrite an input and refuse unknown output extensions."""
    if out.resolve() in {Path(p).resolve() for p in inputs if p and Path(p).exists()}:
        raise ImuRigError(f"refusing to overwrite the input file {out}", file=out,
                          fix="choose another output name with -o")
    if out.suffix.lower() not in allowed:
        raise ImuRigError(f"cannot write {out.name}: unknown output format {out.suffix!r}",
                          file=out, expected=" or ".join(allowed),
                          fix="give -o a file name ending in " + " or ".join(allowed))


def run(args) -> int:
    from ..mapping import retarget
    from ..recording import read_recording
    from ..rigs import load_rig

    out = Path(args.output)
    check_output(out, [args.recording, args.rig, args.map, args.calibration])
    rec = read_recording(args.recording, frame=args.frame, sensor_map=args.map)
    rig = load_rig(args.rig)
    tpose = args.tpose
    if args.calibration:
        calib = read_recording(args.calibration, frame=args.frame, sensor_map=args.map)
        tpose = (calib, args.tpose)
    anim = retarget(rec, rig, tpose=tpose, heading=args.heading,
                    target_frame=args.target_frame, interpolate=args.interpolate)
    anim.save(out, **({"order": args.bvh_order} if out.suffix.lower() == ".bvh" else {}))
    r = anim.report
    if rig.rest_pose_kind() != "T-pose":
        print(f"warning: the rig's rest pose is {rig.rest_pose_kind()} (arms at "
              f"{rig.arm_elevation_deg():.0f}°), not a T-pose: arm motion will be offset by "
              "that angle", file=sys.stderr)
    held = {s: v["held_samples"] for s, v in r["sensors"].items() if v["held_samples"]}
    print(f"{out}: {anim.n_frames} frames, {len(r['sensors'])} sensors on rig "
          f"{rig.name} ({anim.skeleton.frame}); heading from {r['heading_from']}, subject "
          f"faced {r['facing_azimuth_deg']:.1f}° azimuth")
    if held:
        print("missing samples held at the last valid pose: "
              + ", ".join(f"{s} {n}" for s, n in held.items()))
    for key in ("unmapped_sensors", "bones_not_in_rig"):
        if r.get(key):
            print(f"{key.replace('_', ' ')}: {', '.join(r[key])}")
    return 0
