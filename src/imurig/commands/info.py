"""``imurig info``: what a recording or a rig contains."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RIG_EXTENSIONS = (".glb", ".gltf", ".vrm", ".vrma", ".bvh")


def register(sub) -> None:
    i = sub.add_parser("info", help="what a recording or a rig contains",
                       epilog="example: imurig info character.glb\n"
                              "         imurig info walk.csv --map sensors.toml",
                       formatter_class=argparse.RawTextHelpFormatter)
    i.add_argument("file", help="recording (file, folder or glob of Xsens exports), rig file, "
                                "or built-in rig a/b")
    i.add_argument("--map", help="sensor map for a recording (TOML or myIMUMappings.xml), or "
                                 "auto: found from the motion (the default when no sensor "
                                 "is named after a segment)")
    i.add_argument("--rate", type=float, metavar="HZ",
                   help="recording: sample rate when the files do not state one")
    i.add_argument("--frame", help="recording: earth frame when the file does not say")
    i.add_argument("--quat-order", choices=["wxyz", "xyzw"],
                   help="recording: order of numbered quaternion columns (q0..q3)")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.add_argument("--humanoid-map", metavar="FILE.toml",
                   help='rig: bone names to use, [bones] leftUpperArm = "Arm_L"')
    i.add_argument("--rest", default="auto",
                   choices=["auto", "bind", "node", "zero", "frame0"],
                   help="rig: pose normalised into the T-pose (default auto)")
    i.add_argument("--write-humanoid-map", metavar="FILE.toml",
                   help="rig: write its humanoid map (found bones filled in) to complete")
    i.set_defaults(func=run)


def rig_info(spec: str, humanoid_map=None, rest: str = "auto") -> dict:
    """What ``imurig info RIG`` shows: joints, humanoid map, facing, the rest pose's kind and
    arm elevation, and the T-pose normalisation (reference pose, degrees per bone)."""
    from ..humanoid import missing_required
    from ..rigs import load_rig

    sk = load_rig(spec, require_humanoid=False, humanoid_map=humanoid_map, rest=rest)
    info = sk.summary()
    info["facing_vector"] = [round(float(v), 3) for v in sk.facing()]
    info["humanoid"] = {b: sk.names[j] for b, j in sk.humanoid.items()}
    info["missing_required"] = missing_required(sk.humanoid)
    for k in ("bind_vs_node_deg", "bind_vs_node_position"):
        if getattr(sk.source, k) is not None:
            info[k] = getattr(sk.source, k)
    tp = sk.source.tpose
    if tp is not None:
        info["normalisation"] = {
            "reference_pose": tp.reference,
            "reference_kind": tp.reference_kind,
            "reference_arm_elevation_deg": tp.reference_arm_elevation_deg,
            "corrected_deg": dict(tp.corrected_deg) or "none (already a canonical T-pose)",
        }
    return info


def write_map(spec: str, out: str, humanoid_map=None, rest: str = "auto") -> str:
    """Write the rig's humanoid map as TOML to ``out``; returns the path."""
    from ..io.atomic import write_text
    from ..rigs import humanoid_map_text, load_rig
    from .outputs import check_output

    check_output(out, [spec, humanoid_map], (".toml",), option="--write-humanoid-map")
    sk = load_rig(spec, require_humanoid=False, humanoid_map=humanoid_map, rest=rest,
                  normalise=False)
    write_text(out, humanoid_map_text(sk))
    return out


def assignment_info(rec) -> dict:
    """What ``imurig info`` shows of the segments found from the motion (``imurig assign``):
    sensor -> bone with its confidence, or why the motion cannot decide."""
    from ..errors import ImuRigError
    from .assign import find

    try:
        found = find(rec)
    except ImuRigError as e:
        return {"refused": e.message, "movement": e.expected}
    return {"facing_azimuth_deg": found.facing_azimuth_deg,
            **{s: f"{b} (confidence {found.confidence[s]:.2f})"
               for s, b in found.bones.items()}}


def run(args) -> int:
    from ..rigs import BUILTIN

    if Path(args.file).suffix.lower() in RIG_EXTENSIONS or args.file.lower() in BUILTIN:
        if args.write_humanoid_map:
            print("humanoid map written to "
                  + write_map(args.file, args.write_humanoid_map, args.humanoid_map, args.rest))
        info = rig_info(args.file, args.humanoid_map, args.rest)
        if Path(args.file).suffix.lower() == ".vrma":  # a VRM Animation: its motion too
            from ..io.vrma import vrma_summary
            info["animation"] = vrma_summary(args.file)
    else:
        from ..recording import read_recording
        from ..validate import captured

        # the warnings are part of the summary printed below
        with captured():
            rec = read_recording(args.file, sensor_map=args.map, rate=args.rate,
                                 frame=args.frame, quat_order=args.quat_order)
            info = rec.summary()
        if (args.map or "").strip().lower() == "auto" or (not args.map and not rec.bones):
            info["assignment"] = assignment_info(rec)
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        print_tree(info)
    return 0


def print_tree(info: dict, indent: str = "") -> None:
    """Print nested plain data as an indented ``key: value`` listing."""
    for k, v in info.items():
        if isinstance(v, dict):
            print(f"{indent}{k}:")
            print_tree(v, indent + "  ")
        elif isinstance(v, list) and any(len(str(x)) > 40 for x in v):
            print(f"{indent}{k}:")  # long entries (warnings): one per line
            for x in v:
                print(f"{indent}  - {x}")
        elif isinstance(v, list):
            print(f"{indent}{k}: {', '.join(map(str, v)) if v else '-'}")
        else:
            print(f"{indent}{k}: {v}")
