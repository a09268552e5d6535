"""``imurig synth``: virtual IMUs strapped on a motion clip, a recording with a known answer."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ImuRigError
from .outputs import check_output

EXAMPLE = """example:
  imurig synth cmu_13_29_jumpingjacks.bvh --sensors full --seed 3 --heading 40 \\
      --noise-deg 1 --duration 20 --rate 60 --truth-out truth.bvh -o jacks.csv
  imurig retarget jacks.csv --rig character.glb --heading 40 --tpose 0:1 -o jacks.glb
  imurig evaluate jacks.glb --truth truth.bvh

Each sensor reads the segment's true world orientation (relative to the clip's T-pose),
turned into the earth frame for a subject facing --heading degrees (compass, clockwise from
north), times its mounting (random, or aligned: +x forward at the T-pose). A still T-pose of
--tpose-seconds and a --blend-seconds ease into the first frame are prepended (always when
the first frame is not a T-pose). --noise-deg is the RMS angle of white orientation noise
(per-axis sigma X/sqrt(3) on the rotation vector); drifts are linear, in degrees per minute.
--truth-out writes the clip as recorded (lead included, same times) for imurig evaluate.
With --format xsens, -o is a folder of MT Manager-style text files, one per sensor."""


def register(sub) -> None:
    s = sub.add_parser("synth", help="virtual IMUs on a motion clip: a recording with a known "
                                     "answer", epilog=EXAMPLE,
                       formatter_class=argparse.RawTextHelpFormatter)
    s.add_argument("clip", help="motion clip (.bvh, or .glb/.gltf with an animation)")
    s.add_argument("--sensors", default="full",
                   help="paper (pelvis, right arm), full (17 Xsens segments) or a list "
                        "hips,rightUpperArm,... (default full)")
    s.add_argument("--mounting", choices=("random", "aligned"), default="random",
                   help="random (uniform, seeded) or aligned (+x forward at the T-pose)")
    s.add_argument("--seed", type=int, default=0, help="random seed (mountings, noise...)")
    s.add_argument("--frame", default="xsens-nwu", choices=("xsens-nwu", "enu", "ned"),
                   help="earth frame of the recording (default xsens-nwu)")
    s.add_argument("--heading", type=float, default=0.0,
                   help="subject's compass azimuth in degrees (default 0 = north)")
    s.add_argument("--noise-deg", type=float, default=0.0, metavar="X",
                   help="white orientation noise, RMS angle in degrees")
    s.add_argument("--drift-deg-per-min", type=float, default=0.0, metavar="X",
                   help="linear drift about a random axis per sensor")
    s.add_argument("--heading-drift-deg-per-min", type=float, default=0.0, metavar="X",
                   help="linear drift about the earth's up axis, random sign per sensor")
    s.add_argument("--dropout-rate", type=float, default=0.0, metavar="P",
                   help="probability that a sample is missing")
    s.add_argument("--dropout-burst", type=float, default=1.0, metavar="L",
                   help="mean length of a dropout burst in samples (default 1: single)")
    s.add_argument("--tpose-seconds", type=float, default=1.0, metavar="S",
                   help="still T-pose prepended (default 1)")
    s.add_argument("--blend-seconds", type=float, default=1.0, metavar="B",
                   help="eased blend from the T-pose into the first frame (default 1)")
    s.add_argument("--pose", default="t", type=str.lower, choices=["t", "n", "a"],
                   help="the pose of the lead: t (default), n (arms at the sides) or a (arms "
                        "45° down), as imurig retarget --pose reads them")
    s.add_argument("--start", type=float, default=0.0, help="clip start in seconds")
    s.add_argument("--duration", type=float, help="clip length in seconds (default: all)")
    s.add_argument("--rate", type=float, help="sample rate in Hz (default: the clip's)")
    s.add_argument("--animation", default="-1",
                   help="glTF clip: animation index or name (default the last)")
    s.add_argument("--format", choices=("csv", "xsens"), default="csv",
                   help="csv (native recording) or xsens (one MT Manager file per sensor)")
    s.add_argument("--truth-out", metavar="FILE",
                   help="also write the clip as recorded (.bvh, lead-in included) for "
                        "imurig evaluate --truth")
    s.add_argument("-o", "--output", required=True, help="recording .csv, or a folder for xsens")
    s.set_defaults(func=run)


def _load_clip(path: Path, animation: str):
    from ..synth import load_clip

    try:
        which = int(animation)
    except ValueError:
        which = animation
    return load_clip(path, animation=which)


def check_options(args) -> None:
    """The checks of the synthesis options alone, before any file is read (``imurig batch
    --synth`` runs them once for all its clips)."""
    for name, v in (("--dropout-rate", args.dropout_rate),):
        if not 0 <= v < 1:
            raise ImuRigError(f"{name} must be in [0, 1), got {v}", fix=f"give {name} 0.01")
    for name, v in (("--noise-deg", args.noise_deg), ("--tpose-seconds", args.tpose_seconds),
                    ("--blend-seconds", args.blend_seconds)):
        if v < 0:
            raise ImuRigError(f"{name} must not be negative, got {v}", fix=f"give {name} 0")
    if args.rate is not None and not args.rate > 0:
        raise ImuRigError(f"--rate must be positive, got {args.rate}", fix="give --rate 60")


def make(args, check=None):
    """Load ``args.clip``, slice it and strap the virtual sensors on as ``args`` say; returns
    (the clip as an Animation, :class:`imurig.synth.Synthesis`). ``check()`` runs once the
    clip is read, before the synthesis (the command's --truth-out check)."""
    from .. import progress, synth

    clip_path = Path(args.clip)
    step = progress.steps("synth", 2)
    step(f"reading {clip_path.name}")
    anim = _load_clip(clip_path, args.animation)
    if not anim.skeleton.humanoid:
        raise ImuRigError("the clip has no recognisable humanoid", file=clip_path,
                          fix="check the clip's bone names with `imurig info CLIP`")
    if args.start or args.duration or args.rate:
        anim = synth.clip_slice(anim, args.start, args.duration, args.rate)
    if check is not None:
        check()
    if anim.n_frames < 2:
        raise ImuRigError("the clip (slice) has fewer than two frames", file=clip_path,
                          fix="choose a longer --duration or an earlier --start")
    step("synthesising")
    res = synth.synthesize(
        anim, args.sensors, mounting=args.mounting, seed=args.seed, frame=args.frame,
        heading_deg=args.heading, noise_deg=args.noise_deg,
        drift_deg_per_min=args.drift_deg_per_min,
        heading_drift_deg_per_min=args.heading_drift_deg_per_min,
        dropout_rate=args.dropout_rate, dropout_burst=args.dropout_burst,
        tpose_seconds=args.tpose_seconds, blend_seconds=args.blend_seconds,
        pose=getattr(args, "pose", "t"))
    step.close()
    return anim, res


def run(args) -> int:
    from .. import synth

    clip_path = Path(args.clip)
    out = Path(args.output)
    check_output(out, [clip_path], (".csv",), folder=args.format == "xsens")
    check_options(args)

    def truth_out_check():
        if args.truth_out:
            check_output(args.truth_out, [clip_path, out], (".bvh",), option="--truth-out")

    anim, res = make(args, truth_out_check)
    params = {**res.recording.report.synthesis, "clip": str(clip_path)}
    rec = res.recording.with_report(synthesis=params)
    tp = anim.skeleton.source.tpose
    if tp is not None and not tp.is_tpose:
        print(f"note: the clip's {tp.reference} is {tp.reference_kind}; the recording starts "
              "in its normalised T-pose (`imurig info CLIP` shows the correction)",
              file=sys.stderr)
    elif not tp and anim.skeleton.rest_pose_kind() != "T-pose":
        print(f"warning: the clip's rest pose looks like '{anim.skeleton.rest_pose_kind()}' "
              "and was not normalised: the recording starts in that pose, not a T-pose",
              file=sys.stderr)
    for note in res.notes:
        print(f"note: {note}", file=sys.stderr)
    comments = {f"synth_{k}": v for k, v in params.items()}
    if args.format == "csv":
        from ..io.csv import write_recording_csv

        write_recording_csv(rec, out, comments=comments)
        where = str(out)
    else:
        from ..io.xsens_write import write_xsens_txt

        paths = write_xsens_txt(rec, out, stem=clip_path.stem)
        where = f"{out}/ ({len(paths)} files)"
    if args.truth_out:
        from ..io.bvh import write_bvh
        write_bvh(res.truth, args.truth_out, decimals=9)
    print(f"{where}: {len(rec.sensors)} sensors ({', '.join(rec.sensors)}), {rec.n_frames} "
          f"frames at {rec.rate:.4g} Hz, {rec.duration:.2f} s, earth frame {rec.frame}, "
          f"mounting {args.mounting} (seed {args.seed}), subject facing {args.heading:g}°")
    print(f"the clip starts at t = {res.offset:.4g} s (still T-pose 0..{args.tpose_seconds:g} s"
          f"{', then a blend' if res.offset > 0 else ''}); missing samples: "
          f"{params['missing_samples']}")
    if "hips" in rec.sensors:
        ax = synth.forward_axis(rec, "hips")
        print("heading for retarget: --heading {:g}  (or --heading hips:{:.6f},{:.6f},{:.6f})"
              .format(args.heading, *ax))
    tpose = f"--tpose 0:{args.tpose_seconds:g} " if args.tpose_seconds > 0 else ""
    src = str(out) if args.format == "csv" else f"{out} --map {out / 'sensors.toml'}"
    print(f"next: imurig retarget {src} --rig RIG --heading {args.heading:g} {tpose}"
          "-o anim.glb")
    if args.truth_out:
        # the truth holds the T-pose lead too, where the legs move and the hips do not: root
        # motion is judged from the clip's start
        start = f" --root-from {res.offset:.6g}" if res.offset > 0 else ""
        print(f"then: imurig evaluate anim.glb --truth {args.truth_out}{start}")
    else:
        print(f"then: imurig evaluate anim.glb --truth {clip_path} "
              f"--offset {res.offset - args.start:.6g}")
    return 0
