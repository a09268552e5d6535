"""``imurig fuse``: raw accelerometer/gyroscope(/magnetometer) signals -> an orientation CSV."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from .formats_help import FormatsHelp
from .outputs import check_output
from .raw_args import (
    add_heading6_flags,
    add_mag_flags,
    add_unit_flags,
    check_heading6_args,
    heading6_of,
)

EXAMPLE = """example:
  imurig fuse walk-raw.csv -o walk.csv
  imurig fuse MT_012005D6_031-000_00B421AF.txt MT_012005D6_031-000_00B4227B.txt -o rec.csv
  imurig fuse trackers.csv --no-mag --map sensors.toml --tpose 0:2 --second-pose 4:5 -o rec.csv
  imurig retarget rec.csv --rig a --tpose 0:2 --heading 0 -o rec.bvh

RAW is a native raw CSV (time,<sensor>.acc_x..z,<sensor>.gyr_x..z[,<sensor>.mag_x..z] with
'# acc_unit:' / '# gyr_unit:' / '# mag_unit:' lines), Xsens MT Manager exports with
Acc/Gyr(/Mag) columns (one file per sensor, or their folder), RepoIMU CSV files or a BROAD
.hdf5 trial. The output is in the ENU earth frame (x east, y north, z up) unless --frame says.

Without a magnetometer (--no-mag, or 6-axis sensors) every sensor has its own heading zero:
give --tpose and --second-pose (a squat: knees forward, trunk leaning, arms out in the T,
heels up; see docs/fusion.md) and the offsets are estimated and applied; then retarget with
--heading 0. --reset T0:T1 (repeatable) re-aligns the headings at a later T-pose."""


def register(sub) -> None:
    r = sub.add_parser("fuse", help="fuse raw IMU signals (vqf) into an orientation recording",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    r.add_argument("raw", nargs="+", metavar="RAW",
                   help=FormatsHelp("raw recording file(s) or folder: {raw}"))
    r.add_argument("-o", "--output", required=True, help="output orientation recording (.csv)")
    add_mag_flags(r, "9-axis: use the magnetometer (an error if a sensor has none)",
                  "6-axis: ignore the magnetometer (heading from the gyroscope only)")
    add_unit_flags(r, "when the file does not say")
    r.add_argument("--rate", type=float, help="sample rate in Hz for Xsens exports without one")
    r.add_argument("--frame", default="enu", help="earth frame of the output (default enu)")
    r.add_argument("--online", action="store_true",
                   help="use the causal filter (vqf.VQF) instead of the offline one")
    r.add_argument("--no-rest-bias", dest="rest_bias", action="store_false",
                   help="do not subtract the gyroscope bias measured at the first rest")
    r.add_argument("--map", help="TOML map [sensors] \"<id>\" = \"<bone>\" (for the heading "
                                 "procedure and the output)")
    r.add_argument("--tpose", help="T-pose window T0:T1 in s (heading procedure)")
    add_heading6_flags(r)
    r.set_defaults(func=run)


def run(args) -> int:
    from ..fusion import fuse
    from ..io.csv import write_recording_csv
    from ..raw import read_raw
    from ..recording import read_sensor_map, resolve_bones
    from ..validate import captured

    out = Path(args.output)
    check_output(out, [*args.raw, args.map], (".csv",))
    check_heading6_args(args)
    with captured() as notes:
        raw = read_raw(args.raw if len(args.raw) > 1 else args.raw[0], acc_unit=args.acc_unit,
                       gyr_unit=args.gyr_unit, mag_unit=args.mag_unit, rate=args.rate)
        smap, map_file = None, None
        if args.map:
            map_file = args.map
            smap, _ = read_sensor_map(args.map)
        raw = replace(raw, bones=resolve_bones(raw.sensors, smap, map_file))
        rec = fuse(raw, mag=args.mag, offline=not args.online, rest_bias=args.rest_bias,
                   frame=args.frame)
        rec, off = heading6_of(rec, args)
    for n in notes:
        print(f"warning: {n}", file=sys.stderr)
    write_recording_csv(rec, out)  # atomic: the previous file survives a failed write
    f = rec.report.fusion
    modes = ", ".join(f"{s} {m}" for s, m in f["mode"].items())
    print(f"{out}: {rec.n_frames} frames at {f['rate_hz']:.4g} Hz, {len(rec.sensors)} sensors "
          f"({modes}), earth frame {rec.frame}, filter {f['filter']}"
          + ("; signals resampled onto a uniform grid" if f["resampled"] else ""))
    for s, b in f["gyro_bias_deg_s"].items():
        w = f["rest_window_s"].get(s)
        if w:
            print(f"  {s}: gyroscope bias {b} °/s from the rest {w[0]:.2f}-{w[1]:.2f} s")
        elif args.rest_bias:
            print(f"  {s}: no rest of 0.5 s found; the filter estimates the bias alone")
    six = [s for s, m in f["mode"].items() if m == "6D"]
    if off is not None:
        print("heading offsets (6-axis procedure, degrees):")
        print(off.table())
        print("retarget with --heading 0: the performer faces the frame's forward at the "
              "calibration")
    elif six:
        print("note: " + ", ".join(six) + " fused without a magnetometer: each has its own "
              "heading zero; add --tpose and --second-pose (docs/fusion.md)", file=sys.stderr)
    return 0
