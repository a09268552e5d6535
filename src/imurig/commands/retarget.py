"""``imurig retarget``: map a recording onto a rig and write BVH, GLB or CSV."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import ImuRigError
from ..formats import REGISTRY
from .formats_help import FormatsHelp
from .outputs import check_output
from .raw_args import (
    add_heading6_flags,
    add_mag_flags,
    add_unit_flags,
    calibration_pose,
    check_heading6_args,
    heading6_of,
    units_of,
)

EXAMPLE = """example:
  imurig retarget walk.csv --rig character.glb --map sensors.toml --tpose 0:1 -o walk.glb
  imurig retarget walk.csv --rig a --heading 90 --target-frame unity -o walk.csv
  imurig retarget trial.sto --calibration standing.sto --align 0:0.3 --rig b -o trial.bvh
  imurig retarget walk.csv --rig a --root fixed --free-limbs tpose -o in_place.bvh
  imurig retarget trackers-raw.csv --no-mag --tpose 0:2 --second-pose 4:5 --rig a -o take.glb
  imurig retarget walk.csv --rig model.vrm -o walk.vrm     (a VRM character with the motion)
  imurig retarget walk.csv -o walk.vrma                    (a VRM Animation: no rig needed)

The output format follows the extension of -o (.fbx through Blender when `blender` is on
PATH). --heading is either the
pelvis sensor's axis that points forward at the T-pose (pelvis:+x, pelvis:-z), the subject's
compass azimuth in degrees (0 = the earth frame's north), or auto (the default): the facing
read from how the knees bend. Sensors with ids that name no segment (serials) are placed
from the motion (--map auto): imurig assign REC -o map.toml writes that map to check.
Sensors without a magnetometer: --tpose plus --second-pose (a squat, docs/fusion.md) estimate
every sensor's heading zero; the facing then comes from them (no --heading)."""
BVH_ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def register(sub) -> None:
    r = sub.add_parser("retarget", help="map a recording onto a rig and write BVH/GLB/CSV",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    r.add_argument("recording", help=FormatsHelp("recording: {readers}"))
    r.add_argument("--rig", help="rig file (.glb .gltf .vrm .bvh) or built-in a/b; not needed for "
                              "-o x.vrma (the VRM normalised humanoid, built-in a) nor for "
                              "-o x.mot (OpenSim joint angles)")
    r.add_argument("--humanoid-map", metavar="FILE.toml",
                   help='rig bone names when they are not detected: [bones] leftUpperArm = '
                        '"Arm_L" (`imurig info RIG --write-humanoid-map F` writes a template)')
    r.add_argument("--rest", default="auto", choices=["auto", "bind", "node", "zero", "frame0"],
                   help="rig pose normalised into the T-pose (default auto: glTF bind pose, "
                        "BVH zero pose or frame 0 when that lies down)")
    r.add_argument("--map", help="TOML map: frame = \"...\" and [sensors] \"<id>\" = \"<bone>\"; "
                                 "or OpenSense's myIMUMappings.xml; or auto (default when no "
                                 "sensor is named after a segment): found from the motion")
    r.add_argument("--rate", type=float, metavar="HZ",
                   help="sample rate for files that do not state one (Xsens exports without "
                        "'Update Rate', tables without a time column)")
    r.add_argument("--quat-order", choices=["wxyz", "xyzw"],
                   help="order of numbered quaternion columns (q0..q3) in a table")
    raw = r.add_argument_group("raw accelerometer/gyroscope input (fused with vqf)")
    raw.add_argument("--fuse", action="store_true", default=None,
                     help="fuse raw signals even when the file has orientations too")
    add_mag_flags(raw, "9-axis: use the magnetometer (default: when present)",
                  "6-axis: ignore the magnetometer (each sensor has its own heading zero: "
                  "add --second-pose)")
    add_unit_flags(raw, "when the file does not say")
    add_heading6_flags(r.add_argument_group(
        "heading without a magnetometer (6-axis sensors: T-pose + second pose)"))
    r.add_argument("--tpose", help="T-pose time in s or window T0:T1 (default: first sample)")
    r.add_argument("--calibration", metavar="FILE",
                   help="take the T-pose from this recording (--tpose then applies to it)")
    r.add_argument("--align", metavar="T0:T1",
                   help="with --calibration from another session: re-align every sensor's "
                        "heading at this moment of the recording, where the performer stands "
                        "as at the calibration (headings from the recording, tilts from the "
                        "calibration)")
    r.add_argument("--heading", default=None,
                   help="pelvis:+x style sensor axis pointing forward, degrees, or auto "
                        "(default: from the knees)")
    r.add_argument("--frame", help="earth frame of the recording if the file does not say")
    r.add_argument("--target-frame", help="frame of the output rotations (default: the rig's)")
    r.add_argument("--root", choices=("legs", "fixed"), default=None,
                   help="legs: the hips move with the steps, feet planted on the rig's floor, "
                        "and where two planted feet disagree the legs' IK keeps each put (a "
                        "few degrees on the thighs and shanks); default when both thighs and "
                        "shanks have sensors: the same root motion with the sensors' "
                        "rotations untouched (no leg IK); fixed: the hips stay at their rest "
                        "position (in place)")
    r.add_argument("--free-limbs", choices=("relaxed", "rest", "tpose"), default="relaxed",
                   help="bones without a sensor below them: relaxed (arms hang at the sides, "
                        "or the rig's own A-pose; default), rest (the rig's rest pose) or "
                        "tpose (held in the T-pose)")
    r.add_argument("--interpolate", action="store_true",
                   help="spread motion over joints between two sensors (spine)")
    r.add_argument("--bvh-order", default="ZXY", choices=BVH_ORDERS, type=str.upper,
                   help="BVH rotation channel order (default ZXY: Zrotation Xrotation Yrotation)")
    r.add_argument("--bvh-names", default="keep", choices=("keep", "portable"),
                   help="BVH joint names: keep the rig's (Blender, MotionBuilder bind by them; "
                        "default) or portable, without the characters []:./ that three.js's "
                        "AnimationMixer cannot bind (mixamorig:Hips -> mixamorigHips)")
    r.add_argument("--keep-mesh", action="store_true",
                   help="GLB: keep the character's own normals of non-unit length and skin "
                        "weights not summing to 1 as they are (default: rescaled, as glTF "
                        "requires, with a warning; everything else is always kept)")
    r.add_argument("--model", metavar="FILE.osim",
                   help="-o x.mot: the OpenSim model whose joints' axes define the coordinates "
                        "(default: the Rajagopal 2015 model's conventions)")
    r.add_argument("--resample", type=float, metavar="HZ",
                   help="write the motion on a uniform grid of HZ (slerp): for BVH, which has "
                        "one frame time, when the recording's time stamps have gaps or jitter")
    r.add_argument("-o", "--output", required=True,
                   help=FormatsHelp("output {writers} (a missing folder is created)"))
    r.set_defaults(func=run)


def print_warnings(notes) -> None:
    """What the readers repaired or assumed, one line each on stderr."""
    from .. import progress

    for n in notes:
        progress.write(f"warning: {n}")


MOTION_CLIPS = (".bvh", ".fbx", ".vrma")  # motion, not sensors (.glb/.gltf are not told apart)


def _refuse_motion_clip(given) -> None:
    """A motion clip given where sensor data belongs: say how to get sensor data from it."""
    if given is None or Path(given).suffix.lower() not in MOTION_CLIPS:
        return
    raise ImuRigError("this is a motion clip (joint rotations), not a sensor recording",
                      file=given, expected="IMU orientations: CSV/TSV, Xsens .txt, OpenSense "
                                           ".sto, APDM .csv, raw IMU signals",
                      fix=f"put virtual sensors on it first: imurig synth {given} -o rec.csv, "
                          "then imurig retarget rec.csv --rig RIG -o OUT")


def _rig_spec(rig, writer: str, out: Path) -> str:
    """The rig to map onto: ``--rig``, or for a VRM Animation without one the built-in ``a``,
    which is the normalised humanoid VRM Animation files are written on (y up, facing +z,
    every joint frame the world's)."""
    if rig is not None:
        return rig
    if writer in ("vrma", "mot"):  # .mot: joint angles, from the segments alone
        return "a"
    raise ImuRigError(f"-o {out.name} needs a character to move: --rig is missing",
                      expected="--rig FILE (.glb .gltf .vrm .bvh) or a built-in rig a/b",
                      fix=f"add --rig character.glb (or --rig a), or write -o "
                          f"{out.with_suffix('.vrma').name}, a VRM Animation, or -o "
                          f"{out.with_suffix('.mot').name}, OpenSim joint angles: they need "
                          "none")


def run(args) -> int:
    out, anim, rig = convert(args)
    return report(out, anim, rig)


def check_options(args) -> None:
    """The checks of the options alone, before any file is read (``imurig batch`` runs them
    once for all its tasks)."""
    if args.resample is not None and not (args.resample > 0 and args.resample < 1e5):
        raise ImuRigError(f"--resample {args.resample:g} is not a usable rate",
                          expected="a rate in Hz, 0 < RATE < 100000", fix="give --resample 60")
    check_heading6_args(args, tpose_alone=True)
    if args.second_pose and (args.calibration or args.heading is not None):
        raise ImuRigError("--second-pose estimates every sensor's heading from this recording's "
                          "T-pose and second pose; it takes no --calibration or --heading",
                          fix="drop --calibration/--heading, or drop --second-pose")


def convert(args, notes: list[str] | None = None):
    """Read, map and write one recording as ``args`` say; returns (output, Animation, rig).
    What it would print on the way (warnings, the 6-axis heading offsets) is appended to
    ``notes`` instead when given (a batch task, which prints nothing)."""
    from .. import progress
    from ..mapping import DEFAULT_HEADING, retarget
    from ..recording import read_recording
    from ..rigs import load_rig
    from ..validate import captured

    say = print if notes is None else notes.append
    warn = print_warnings if notes is None else (
        lambda found: notes.extend(f"warning: {n}" for n in found))
    out = Path(args.output)
    for given in (args.recording, args.calibration):
        _refuse_motion_clip(given)
    check_output(out, [args.recording, args.rig, args.map, args.calibration, args.humanoid_map,
                       getattr(args, "model", None)], REGISTRY.writer_extensions())
    check_options(args)
    writer = REGISTRY.writer(out).name
    if getattr(args, "model", None) and writer != "mot":
        raise ImuRigError("--model gives an OpenSim model's joints for -o x.mot only",
                          file=out, fix="write -o walk.mot, or drop --model")
    rig_spec = _rig_spec(args.rig, writer, out)
    heading = DEFAULT_HEADING if args.heading is None else args.heading
    step = progress.steps("retarget", 4)
    step(f"reading {Path(args.recording).name}")
    with captured() as found:
        rec = read_recording(args.recording, frame=args.frame, sensor_map=args.map,
                             rate=args.rate, quat_order=args.quat_order, fuse=args.fuse,
                             mag=args.mag, units=units_of(args))
        rec, offsets = heading6_of(rec, args)
    warn(found)
    if offsets is not None:
        heading = 0.0  # the corrected frame: the performer faces its forward at the T-pose
        say("heading offsets (6-axis procedure, degrees):")
        say(offsets.table())
    step("loading the rig")
    rig = load_rig(rig_spec, humanoid_map=args.humanoid_map, rest=args.rest)
    if writer == "vrm":
        from ..io.vrm_write import check_vrm_rig
        check_vrm_rig(rig, out)  # before the mapping: a refused output costs little
    tpose = args.tpose
    if args.calibration:
        with captured() as found:
            calib = read_recording(args.calibration, frame=args.frame, sensor_map=args.map,
                                   rate=args.rate, quat_order=args.quat_order)
        warn(found)
        tpose = (calib, args.tpose)
    step("mapping")
    auto = (args.map or "").strip().lower() == "auto"
    anim = retarget(rec, rig, sensor_map="auto" if auto else None, tpose=tpose, heading=heading,
                    target_frame=args.target_frame, interpolate=args.interpolate,
                    align=args.align, root=args.root or "auto", free_limbs=args.free_limbs,
                    pose=calibration_pose(args))
    if args.resample is not None:
        anim = anim.resample(args.resample)
    step(f"writing {out.name}")
    opts = {"order": args.bvh_order, "names": args.bvh_names} if writer == "bvh" else {}
    if args.keep_mesh and writer in ("gltf", "vrm"):
        opts["keep_mesh"] = True
    if writer == "mot" and getattr(args, "model", None):
        opts["model"] = args.model
    with captured() as found:
        anim.save(out, **opts)
    warn(found)
    step.close()
    return out, anim, rig


def report(out, anim, rig) -> int:
    """Print what one retarget did (the rig's reference pose, frames, heading, gaps)."""
    r = anim.report
    if rig.source.tpose is not None:
        for line in rig.source.tpose.lines():
            print(line, file=sys.stderr)
    print(f"{out}: {anim.n_frames} frames, {len(r.sensors)} sensors on rig "
          f"{rig.name} ({anim.skeleton.frame}); " + "; ".join(r.heading.lines()))
    for line in r.lines():
        print(line)
    return 0
