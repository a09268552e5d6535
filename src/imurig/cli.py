"""The ``imurig`` command. Heavy modules are imported inside each command."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import ImuRigError

_RETARGET_EXAMPLE = """example:
  imurig retarget walk.csv --rig character.glb --map sensors.toml --tpose 0:1 -o walk.glb
  imurig retarget walk.csv --rig a --heading 90 --target-frame unity -o walk.csv

The output format follows the extension of -o (.bvh, .glb, .csv). --heading is either the
pelvis sensor's axis that points forward at the T-pose (pelvis:+x, pelvis:-z, the default
pelvis:+x) or the subject's compass azimuth in degrees (0 = the earth frame's north)."""


def _cmd_retarget(args) -> int:
    from .mapping import retarget
    from .recording import read_recording
    from .rigs import load_rig

    out = Path(args.output)
    inputs = {Path(args.recording).resolve()}
    if Path(args.rig).exists():
        inputs.add(Path(args.rig).resolve())
    if args.map:
        inputs.add(Path(args.map).resolve())
    if out.resolve() in inputs:
        raise ImuRigError(f"refusing to overwrite the input file {out}", file=out,
                          fix="choose another output name with -o")
    if out.suffix.lower() not in (".bvh", ".glb", ".csv"):
        raise ImuRigError(f"cannot write {out.name}: unknown output format {out.suffix!r}",
                          file=out, expected=".bvh, .glb or .csv",
                          fix="give -o a file name ending in .bvh, .glb or .csv")
    rec = read_recording(args.recording, frame=args.frame, sensor_map=args.map)
    rig = load_rig(args.rig)
    anim = retarget(rec, rig, tpose=args.tpose, heading=args.heading,
                    target_frame=args.target_frame, interpolate=args.interpolate)
    anim.save(out, **({"order": args.bvh_order.upper()} if out.suffix.lower() == ".bvh" else {}))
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


def _cmd_demo(args) -> int:
    from .demo import run

    res = run(args.output)
    return 0 if res["max_error_deg"] < 1e-6 else 1


def _cmd_info(args) -> int:
    path = Path(args.file)
    ext = path.suffix.lower()
    from .rigs import BUILTIN, load_rig

    if ext in (".glb", ".gltf", ".vrm", ".bvh") or args.file.lower() in BUILTIN:
        from .humanoid import missing_required

        sk = load_rig(args.file, require_humanoid=False)
        info = sk.summary()
        info["humanoid"] = {b: sk.names[j] for b, j in sk.humanoid.items()}
        info["missing_required"] = missing_required(sk.humanoid)
        for k in ("bind_vs_node_deg", "bind_vs_node_position"):
            if k in sk.source:
                info[k] = sk.source[k]
    else:
        from .recording import read_recording

        info = read_recording(args.file, sensor_map=args.map).summary()
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        _print_info(info)
    return 0


def _print_info(info: dict, indent: str = "") -> None:
    for k, v in info.items():
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            _print_info(v, indent + "  ")
        elif isinstance(v, list):
            print(f"{indent}{k}: {', '.join(map(str, v)) if v else '-'}")
        else:
            print(f"{indent}{k}: {v}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="imurig",
        description="Turn body-worn IMU recordings into character animation, no calibration: "
                    "stand in a T-pose, strap the sensors on any way, move.",
        epilog="example: imurig demo -o imurig-demo", formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--version", action="version", version="imurig 0.1.0")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("retarget", help="map a recording onto a rig and write BVH/GLB/CSV",
                       epilog=_RETARGET_EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    r.add_argument("recording", help="recording file (native CSV)")
    r.add_argument("--rig", required=True, help="rig file (.glb .gltf .vrm .bvh) or built-in a/b")
    r.add_argument("--map", help="TOML map: frame = \"...\" and [sensors] \"<id>\" = \"<bone>\"")
    r.add_argument("--tpose", help="T-pose time in s or window T0:T1 (default: first sample)")
    r.add_argument("--heading", default="pelvis:+x",
                   help="pelvis:+x style sensor axis pointing forward, or degrees (default "
                        "pelvis:+x)")
    r.add_argument("--frame", help="earth frame of the recording if the file does not say")
    r.add_argument("--target-frame", help="frame of the output rotations (default: the rig's)")
    r.add_argument("--interpolate", action="store_true",
                   help="spread motion over joints between two sensors (spine)")
    r.add_argument("--bvh-order", default="ZXY", choices=["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"],
                   type=str.upper, help="BVH rotation channel order (default ZXY: Zrotation "
                                        "Xrotation Yrotation)")
    r.add_argument("-o", "--output", required=True, help="output .bvh, .glb or .csv")
    r.set_defaults(func=_cmd_retarget)

    d = sub.add_parser("demo", help="the seed paper's experiment, synthesised and checked",
                       epilog="example: imurig demo -o imurig-demo")
    d.add_argument("-o", "--output", default="imurig-demo", help="output folder")
    d.set_defaults(func=_cmd_demo)

    i = sub.add_parser("info", help="what a recording or a rig contains",
                       epilog="example: imurig info character.glb\n"
                              "         imurig info walk.csv --map sensors.toml",
                       formatter_class=argparse.RawTextHelpFormatter)
    i.add_argument("file", help="recording, rig file, or built-in rig a/b")
    i.add_argument("--map", help="TOML sensor map for a recording")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(func=_cmd_info)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ImuRigError as e:
        print(f"imurig {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
