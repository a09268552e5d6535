"""``imurig bench``: the performance benchmark of the project checkout (bench/)."""

from __future__ import annotations

import argparse


def register(sub) -> None:
    b = sub.add_parser("bench", help="speed and latency beside the peers (x-io, OpenSense)",
                       epilog="example: imurig bench            (writes docs/performance.md)\n"
                              "         imurig bench --tiny     (a quick check of the harness)",
                       formatter_class=argparse.RawTextHelpFormatter)
    b.add_argument("--tiny", action="store_true", help="tiny inputs: checks the harness only")
    b.add_argument("--no-peers", action="store_true", help="skip x-io and OpenSense")
    b.set_defaults(func=run)


def run(args) -> int:
    import subprocess
    import sys
    from pathlib import Path

    from ..errors import ImuRigError

    root = Path(__file__).resolve().parents[3]
    if not (root / "bench" / "performance.py").is_file():
        raise ImuRigError("the benchmark lives in the project checkout (bench/), not in an "
                          "installed package", fix="run it from a clone: python -m bench")
    cmd = [sys.executable, "-m", "bench"] + (["--tiny"] if args.tiny else []) + \
        (["--no-peers"] if args.no_peers else []) + (["--quiet"] if args.quiet else [])
    return subprocess.call(cmd, cwd=root)
