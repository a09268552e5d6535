"""``imurig assign``: which sensor is on which segment, found from the motion."""

from __future__ import annotations

import argparse
from pathlib import Path

EXAMPLE = """example:
  imurig assign IMUData/ -o map.toml
  imurig retarget IMUData/ --map map.toml --rig a -o walk.bvh

The recording needs about 10 s of ordinary movement after the calibration (walking, arm
swings): the knees' hinge gives the heading and the legs, the elbows the arms. The map says
how sure each line is; where the motion cannot decide (a T-pose only, two sensors moving as
one), imurig names the sensors and the movement that would decide instead of guessing.
imurig retarget does the same by itself when no sensor is named after a segment."""


def register(sub) -> None:
    a = sub.add_parser("assign", help="find which sensor is on which segment from the motion",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    a.add_argument("recording", help="recording (file, folder or glob of Xsens exports)")
    a.add_argument("-o", "--output", required=True, help="the map to write (.toml)")
    a.add_argument("--tpose", help="calibration time in s or window T0:T1 (default: first "
                                   "sample)")
    a.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate when the files do not state one")
    a.add_argument("--frame", help="earth frame of the recording if the file does not say")
    a.add_argument("--quat-order", choices=["wxyz", "xyzw"],
                   help="order of numbered quaternion columns (q0..q3) in a table")
    a.set_defaults(func=run)


def find(rec, tpose=None):
    """The :class:`imurig.assign.Assignment` of a recording, the sensors it names kept."""
    from ..assign import assign

    return assign(rec.q_GS, rec.times, rec.sensors, rec.frame, tpose=tpose,
                  known=dict(rec.bones), source=rec.source)


def run(args) -> int:
    from ..io.atomic import write_text
    from ..recording import read_recording
    from ..validate import captured
    from .outputs import check_output
    from .retarget import print_warnings

    out = Path(args.output)
    check_output(out, [args.recording], (".toml",))
    with captured() as notes:
        rec = read_recording(args.recording, rate=args.rate, frame=args.frame,
                             quat_order=args.quat_order)
    print_warnings(notes)
    found = find(rec, args.tpose)
    text = found.toml()
    if rec.frame:
        text = f'frame = "{rec.frame}"\n' + text
    write_text(out, text)
    print(f"{out}: {len(found.bones)} sensors placed from the motion, subject faced "
          f"{found.facing_azimuth_deg:.1f}° azimuth")
    for s, b in found.bones.items():
        print(f"  {s} = {b}  ({found.confidence[s]:.2f}: {found.how.get(s, '')})")
    return 0
