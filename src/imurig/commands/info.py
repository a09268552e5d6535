"""``imurig info``: what a recording or a rig contains."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

RIG_EXTENSIONS = (".glb", ".gltf", ".vrm", ".bvh")


def register(sub) -> None:
    i = sub.add_parser("info", help="what a recording or a rig contains",
                       epilog="example: imurig info character.glb\n"
                              "         imurig info walk.csv --map sensors.toml",
                       formatter_class=argparse.RawTextHelpFormatter)
    i.add_argument("file", help="recording, rig file, or built-in rig a/b")
    i.add_argument("--map", help="sensor map for a recording")
    i.add_argument("--json", action="store_true", help="print JSON")
    i.set_defaults(func=run)


def rig_info(spec: str) -> dict:
    from ..humanoid import missing_required
    from ..rigs import load_rig

    sk = load_rig(spec, require_humanoid=False)
    info = sk.summary()
    info["humanoid"] = {b: sk.names[j] for b, j in sk.humanoid.items()}
    info["missing_required"] = missing_required(sk.humanoid)
    for k in ("bind_vs_node_deg", "bind_vs_node_position"):
        if k in sk.source:
            info[k] = sk.source[k]
    return info


def run(args) -> int:
    from ..rigs import BUILTIN

    if Path(args.file).suffix.lower() in RIG_EXTENSIONS or args.file.lower() in BUILTIN:
        info = rig_info(args.file)
    else:
        from ..recording import read_recording

        info = read_recording(args.file, sensor_map=args.map).summary()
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
        elif isinstance(v, list):
            print(f"{indent}{k}: {', '.join(map(str, v)) if v else '-'}")
        else:
            print(f"{indent}{k}: {v}")
