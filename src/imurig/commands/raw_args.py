"""The raw-signal flags shared by ``imurig fuse``, ``imurig live`` and ``imurig retarget``."""

from __future__ import annotations

UNITS = {"acc": "m/s2, g, mg", "gyr": "rad/s, deg/s", "mag": "uT, nT, gauss, mG, a.u."}
WHAT = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}


def add_mag_flags(group, mag_help: str, no_mag_help: str) -> None:
    """``--mag`` / ``--no-mag`` (dest ``mag``: True, False, or None = when present)."""
    g = group.add_mutually_exclusive_group()
    g.add_argument("--mag", dest="mag", action="store_true", default=None, help=mag_help)
    g.add_argument("--no-mag", dest="mag", action="store_false", help=no_mag_help)


def add_unit_flags(group, when: str) -> None:
    """``--acc-unit``, ``--gyr-unit``, ``--mag-unit``; ``when`` ends each help text (e.g.
    "when the file does not say")."""
    for kind, units in UNITS.items():
        group.add_argument(f"--{kind}-unit", type=_unit(kind),
                           help=f"{WHAT[kind]} unit {when} ({units})")


def _unit(kind: str):
    """An argparse type: the unit's canonical name, a misspelt one refused when parsed
    (also where the input turns out to need no unit)."""
    import argparse

    from ..errors import FormatError
    from ..raw import parse_unit

    def convert(text: str) -> str:
        try:
            return parse_unit(kind, text)
        except FormatError as e:
            raise argparse.ArgumentTypeError(f"{e.message}; {e.fix}") from None

    convert.__name__ = f"{kind} unit"
    return convert


def units_of(args) -> dict[str, str]:
    """The units given on the command line, {"acc": "g", ...} (absent ones left out)."""
    return {k: v for k in UNITS if (v := getattr(args, f"{k}_unit", None))}


def add_heading6_flags(group) -> None:
    """The two-pose heading procedure for 6-axis sensors (:mod:`imurig.heading6`); the T-pose
    window is the command's own ``--tpose``."""
    group.add_argument("--second-pose", metavar="T0:T1",
                       help="6-axis heading procedure: the second pose's window in s (with "
                            "--tpose; see docs/fusion.md)")
    group.add_argument("--pose", default=None, type=str.lower,
                       choices=["auto", "t", "n", "a", "squat", "bend"],
                       help="the pose stood: at the calibration t (arms out), n (arms at the "
                            "sides), a (arms 45° down) or auto (default: from the elbows); "
                            "for the 6-axis second pose squat (default) or bend")
    group.add_argument("--reset", action="append", default=[], metavar="T0:T1",
                       help="a later T-pose facing forward that re-aligns the headings "
                            "(repeatable)")
    group.add_argument("--blend", default="step", choices=["step", "linear"],
                       help="offsets between estimates: hold (step) or ramp (linear)")


def check_heading6_args(args, tpose_alone: bool = False) -> None:
    """Refuse a half-given heading procedure (``tpose_alone``: a --tpose without
    --second-pose is the command's own T-pose, not half a procedure)."""
    from ..errors import ImuRigError

    if (bool(args.tpose) != bool(args.second_pose)) and not (tpose_alone and args.tpose):
        raise ImuRigError("the heading procedure needs both --tpose and --second-pose",
                          fix="give both windows, e.g. --tpose 0:2 --second-pose 4:5")
    if args.reset and not args.second_pose:
        raise ImuRigError("--reset needs the heading procedure (--tpose and --second-pose)",
                          fix="add --tpose and --second-pose")


def heading6_of(rec, args):
    """``rec`` corrected by the two-pose procedure when ``--second-pose`` was given, and the
    :class:`~imurig.heading6.HeadingOffsets` (None otherwise)."""
    if not args.second_pose:
        return rec, None
    from ..heading6 import calibrate

    return calibrate(rec, args.tpose, args.second_pose, pose=second_pose_kind(args),
                     resets=args.reset, blend=args.blend)


def second_pose_kind(args) -> str:
    """The 6-axis procedure's second pose (``--pose squat|bend``, default squat)."""
    return args.pose if getattr(args, "pose", None) in ("squat", "bend") else "squat"


def calibration_pose(args) -> str:
    """The pose stood at the calibration (``--pose t|n|a|auto``, default auto)."""
    return args.pose if getattr(args, "pose", None) in ("t", "n", "a") else "auto"
