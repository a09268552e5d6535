"""``imurig angles``: joint angles (ISB or an OpenSim model's coordinates) and gait cycles."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..errors import ImuRigError
from .formats_help import FormatsHelp
from .outputs import check_output

EXAMPLE = """example:
  imurig angles walk/IMUData --map myIMUMappings.xml --heading pelvis:+z -o angles.csv \\
      --plot gait.png --cycles cycles.csv
  imurig angles trial.sto --convention opensim --model Rajagopal_2015.osim -o coords.csv

The subject stands still at the start (or at --tpose) in the model's neutral pose: upright,
feet forward. --convention isb (default) gives the ISB joint coordinate systems (Wu et al.
2002, 2005; Grood & Suntay for the knee): flexion, adduction, internal rotation,
dorsiflexion, inversion, pronation positive on both sides. --convention opensim gives the
coordinates of the model's joints (Rajagopal 2015 unless --model), as `imurig retarget
REC -o walk.mot` writes them for OpenSim. Walking: heel strikes from the shanks' (or feet's)
angular rate, strides normalised to 0-100 % of the gait cycle, mean ± SD per angle
(--plot, --cycles)."""


def register(sub) -> None:
    a = sub.add_parser("angles", help="joint angles (ISB or OpenSim coordinates), gait cycles",
                       epilog=EXAMPLE, formatter_class=argparse.RawTextHelpFormatter)
    a.add_argument("recording", help=FormatsHelp("recording: {readers}"))
    a.add_argument("-o", "--output", required=True, metavar="ANGLES.csv",
                   help="the angles over time (degrees), one column per angle")
    a.add_argument("--convention", choices=("isb", "opensim"), default="isb",
                   help="ISB joint angles (default) or the OpenSim model's coordinates")
    a.add_argument("--model", metavar="FILE.osim",
                   help="--convention opensim: the model whose joints define the coordinates "
                        "(default: Rajagopal 2015)")
    a.add_argument("--plot", metavar="GAIT.png",
                   help="gait curves (mean ± SD over the strides) as a grid; the angles over "
                        "time when no stride is found")
    a.add_argument("--cycles", metavar="CYCLES.csv",
                   help="the gait curves: percent of the cycle, then mean and SD per angle")
    a.add_argument("--skip", type=float, default=1.0, metavar="S",
                   help="leave out strides that start in the first S seconds (default 1: the "
                        "standing start)")
    a.add_argument("--map", help="TOML map or OpenSense's myIMUMappings.xml")
    a.add_argument("--rate", type=float, metavar="HZ", help="sample rate if the file has none")
    a.add_argument("--quat-order", choices=["wxyz", "xyzw"])
    a.add_argument("--frame", help="earth frame of the recording if the file does not say")
    a.add_argument("--tpose", help="time in s or window T0:T1 of the neutral pose (default: "
                                   "the first sample)")
    a.add_argument("--heading", default=None,
                   help="the pelvis sensor's axis that points forward (pelvis:+x, the "
                        "default) or the subject's azimuth in degrees")
    a.set_defaults(func=run)


def segments(args):
    """(recording, segment orientations q_GB per bone in OpenSim's ground)."""
    from .. import angles as A
    from ..mapping import DEFAULT_HEADING, retarget
    from ..recording import read_recording
    from ..rigs import builtin_rig

    rec = read_recording(args.recording, frame=args.frame, sensor_map=args.map,
                         rate=args.rate, quat_order=args.quat_order)
    anim = retarget(rec, builtin_rig("a"), tpose=args.tpose,
                    heading=DEFAULT_HEADING if args.heading is None else args.heading)
    return anim, A.segments_from_animation(anim)


def strikes_of(times, seg) -> dict[str, np.ndarray]:
    """Heel strikes per side from the shank, else the foot."""
    from .. import angles as A

    out = {}
    for s, side in (("r", "right"), ("l", "left")):
        for bone in (side + "LowerLeg", side + "Foot"):
            if bone in seg:
                out[s] = A.heel_strikes(times, A.sagittal_rate(times, seg[bone]))
                break
    return out


def write_csv(path, header: list[str], data: np.ndarray) -> Path:
    from ..io.atomic import atomic_open

    with atomic_open(path) as f:
        f.write(",".join(header) + "\n")
        np.savetxt(f, data, fmt="%.6g", delimiter=",")
    return Path(path)


def _base(name: str) -> str:
    return name[:-2] if name[-2:] in ("_r", "_l") else name


def plot(path, cycles, series, times, title: str) -> Path:
    """A grid of gait curves (right and left on one panel, mean ± SD), or of the angles over
    time when ``cycles`` is None."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImuRigError("plotting needs matplotlib, which is not installed",
                          fix="pip install 'imurig[plot]' (or pip install matplotlib)") from None
    from ..io.atomic import atomic_path

    names = list(cycles.mean) if cycles is not None else list(series)
    panels = list(dict.fromkeys(_base(n) for n in names))
    ncol = 3
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 2.6 * nrow), squeeze=False)
    colours = {"_r": "#1a9850", "_l": "#d73027", "": "#2f64c9"}
    for ax, panel in zip(axes.flat, panels, strict=False):
        for suffix, label in (("_r", "right"), ("_l", "left"), ("", None)):
            name = panel + suffix
            if name not in names:
                continue
            c = colours[suffix]
            if cycles is not None:
                m, sd = cycles.mean[name], cycles.sd[name]
                n = cycles.count[name]
                ax.fill_between(cycles.percent, m - sd, m + sd, color=c, alpha=0.2, lw=0)
                ax.plot(cycles.percent, m, color=c,
                        label=f"{label or 'mean'} (n={n})")
            else:
                ax.plot(times, series[name], color=c, lw=0.8, label=label)
        ax.set_title(panel.replace("_", " "), fontsize=10)
        ax.axhline(0, color="0.6", lw=0.6)
        ax.grid(alpha=0.3)
        ax.set_xlabel("% gait cycle" if cycles is not None else "time (s)", fontsize=8)
        ax.set_ylabel("degrees", fontsize=8)
        ax.tick_params(labelsize=8)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(Path(path)) as part:
        fig.savefig(part, dpi=90)
    plt.close(fig)
    return Path(path)


def run(args) -> int:
    from .. import angles as A
    from .. import progress

    inputs = [args.recording, args.map, args.model]
    check_output(args.output, inputs, [".csv"])
    if args.plot:
        check_output(args.plot, inputs + [args.output], [".png", ".svg", ".pdf"],
                     option="--plot")
    if args.cycles:
        check_output(args.cycles, inputs + [args.output, args.plot], [".csv"],
                     option="--cycles")
    if args.model and args.convention != "opensim":
        raise ImuRigError("--model defines OpenSim coordinates: it needs --convention opensim",
                          fix="add --convention opensim, or drop --model")
    if not (np.isfinite(args.skip) and args.skip >= 0):
        raise ImuRigError(f"--skip {args.skip:g} is not a duration", fix="give --skip 1")
    step = progress.steps("angles", 3)
    step(f"reading {Path(args.recording).name}")
    anim, seg = segments(args)
    step("angles")
    times = anim.times
    if args.convention == "isb":
        series = A.isb_angles(seg)
        what = "ISB joint angles"
    else:
        from ..io.mot import model_of

        model = model_of(args.model)
        c = A.coordinates(model, A.bodies_of(seg, model))
        series = A.coordinates_deg(c, model)
        what = f"{model.name} coordinates"
        if c.undetermined:
            print("not determined by these sensors: " + ", ".join(c.undetermined))
    if not series:
        raise ImuRigError("no joint has a sensor on both of its segments", file=args.recording,
                          expected="sensors on the pelvis and thighs, shanks, feet, trunk or "
                                   "arms", fix="check the sensor map (`imurig info REC`)")
    names = list(series)
    write_csv(args.output, ["time", *names], np.column_stack([times] + [series[n]
                                                                       for n in names]))
    print(f"{args.output}: {len(names)} {what} over {anim.n_frames} frames")
    step("gait cycles")
    strikes = strikes_of(times, seg)
    cycles = A.gait_cycles(times, series, strikes, skip=args.skip) if strikes else None
    for s, side in (("r", "right"), ("l", "left")):
        if s in strikes:
            st = cycles.strides[s] if cycles else ()
            dur = np.mean([b - a for a, b in st]) if st else float("nan")
            print(f"{side}: {len(strikes[s])} heel strikes, {len(st)} strides used"
                  + (f", {dur:.2f} s per stride ({120 / dur:.0f} steps/min)" if st else ""))
    if cycles is not None and not cycles.mean:
        cycles = None
    if args.cycles:
        if cycles is None:
            raise ImuRigError("no gait cycle found: --cycles needs walking with sensors on "
                              "the shanks or feet", file=args.recording,
                              fix="drop --cycles, or record a walk")
        cn = list(cycles.mean)
        cols = ["percent"] + [f"{n}_{k}" for n in cn for k in ("mean", "sd")]
        data = np.column_stack([cycles.percent] + [v for n in cn
                                                   for v in (cycles.mean[n], cycles.sd[n])])
        write_csv(args.cycles, cols, data)
        print(f"{args.cycles}: mean and SD of {len(cn)} angles over 0-100 % of the cycle")
    if args.plot:
        title = f"{Path(args.recording).name}: {what}" + (
            ", mean ± SD over strides" if cycles is not None else "")
        plot(args.plot, cycles, series, times, title)
        print(f"{args.plot}: " + ("gait curves" if cycles is not None else "angles over time"))
    step.close()
    return 0
