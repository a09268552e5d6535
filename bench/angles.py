"""Joint angles on OpenSense's walking trial beside OpenSense's own IK, in one run.

``python -m bench.angles`` runs OpenSense (IMUPlacer, then IMUInverseKinematicsTool with the
trial's own settings, as ``bench/peers`` does, over the whole trial) in the peer's virtual
environment, computes imurig's coordinates of the same model from the same files, and prints
per coordinate the RMS difference and both peaks after the first second, the speed of both
(frames/s, measured side by side) and writes ``docs/img/angles_vs_opensense.png``.
``--markdown FILE`` writes the table as a Markdown section (docs/accuracy.md quotes it).

OpenSense locks nothing of the model but its IK holds the subtalar and toe joints at their
defaults in this set-up (the tutorial's): its subtalar column is zero throughout, so that
row compares our subtalar angle with 0. The pelvis angles depend on where each tool puts the
ground's heading: OpenSense leaves the subject facing its own calibrated heading (here the
pelvis starts at -113° pelvis rotation), imurig turns the subject to face +x at the start;
the pelvis rows compare ours after the same turn about the vertical (OpenSense's pelvis
rotation at the first frame), everything else is relative and needs no such turn.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .performance import ROOT, WALK, best_of, read_mot, run_opensense, walking

HEADING = "pelvis:+z"  # the pelvis sensor's z points forward: OpenSense's base heading axis
SKIP = 1.0  # s: the comparison starts after the first second
TARGETS = {"hip_flexion": 3.0, "knee_angle": 3.0, "ankle_angle": 6.0, "hip_adduction": 6.0,
           "hip_rotation": 6.0}


def ours(rec, yaw_deg: float = 0.0, model=None):
    """(times, coordinates in degrees, Coordinates) of the trial in ``model`` (default the
    built-in Rajagopal conventions); the pelvis turned by ``yaw_deg`` about the vertical
    (y) first."""
    from imurig import angles as A
    from imurig import quat as Q
    from imurig.mapping import retarget
    from imurig.rigs import builtin_rig

    anim = retarget(rec, builtin_rig("a"), heading=HEADING)
    seg = A.segments_from_animation(anim)
    if yaw_deg:
        turn = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.radians(yaw_deg))
        seg = {b: Q.mul(turn, q) for b, q in seg.items()}
    m = model or A.RAJAGOPAL
    c = A.coordinates(m, A.bodies_of(seg, m))
    return anim.times, A.coordinates_deg(c, m), c


def speed(rec, repeat: int = 3) -> float:
    """imurig's frames/s from the recording in memory to the coordinates (map + angles)."""
    return rec.n_frames / best_of(lambda: ours(rec), repeat)


def compare(times, deg, mot_path, pelvis_deg) -> dict:
    t_mot, cols = read_mot(mot_path)
    keep = t_mot >= t_mot[0] + SKIP
    idx = np.clip(np.searchsorted(times, t_mot - 1e-6), 0, len(times) - 1)
    rows = {}
    for name in deg:
        if name not in cols:
            continue
        mine = (pelvis_deg if name.startswith("pelvis_") else deg)[name][idx][keep]
        theirs = cols[name][keep]
        d = mine - theirs
        rows[name] = {"rms": float(np.sqrt(np.mean(d ** 2))), "mean": float(d.mean()),
                      "ours": (float(mine.min()), float(mine.max())),
                      "opensense": (float(theirs.min()), float(theirs.max()))}
    return {"rows": rows, "t": t_mot, "cols": cols, "idx": idx, "keep": keep}


def plot(cmp, deg, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [f"{j}_{s}" for j in ("hip_flexion", "hip_adduction", "hip_rotation",
                                  "knee_angle", "ankle_angle") for s in "rl"]
    fig, axes = plt.subplots(5, 2, figsize=(12, 11), sharex=True)
    t, cols, idx = cmp["t"], cmp["cols"], cmp["idx"]
    for ax, name in zip(axes.flat, names, strict=True):
        ax.plot(t, cols[name], color="0.45", lw=1, label="OpenSense IK")
        ax.plot(t, deg[name][idx], color="#2f64c9", lw=1, label="imurig")
        r = cmp["rows"][name]["rms"]
        ax.set_title(f"{name}: {r:.1f}° RMS after {SKIP:g} s", fontsize=9)
        ax.grid(alpha=0.3)
        ax.set_ylabel("°")
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Walking trial, Rajagopal 2015 coordinates: imurig vs OpenSense IK")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def markdown(res: dict, cmd: str) -> str:
    rows = res["cmp"]["rows"]
    lines = [f"Measured by `{cmd}` on {time.strftime('%Y-%m-%d')}: OpenSense IK of the whole "
             f"trial ({res['frames']} frames) beside imurig's coordinates of the same model, "
             f"compared after the first {SKIP:g} s. Speed from the recording in memory to the "
             f"coordinates: imurig {res['ours_fps']:,.0f} frames/s, OpenSense IK "
             f"{res['opensense_fps']:,.1f} frames/s ({res['ours_fps'] / res['opensense_fps']:,.0f}"
             "× faster), measured in the same run.", "",
             "| coordinate | RMS difference | mean difference | imurig range | OpenSense range "
             "| target |", "|---|---|---|---|---|---|"]
    for name, r in rows.items():
        key = name.split(" ")[0]
        base = key[:-2] if key[-2:] in ("_r", "_l") else key
        goal = TARGETS.get(base)
        mark = "" if goal is None else (f"≤ {goal:g}° " + ("met" if r["rms"] <= goal
                                                             else "**not met**"))
        lines.append(f"| {name} | {r['rms']:.1f}° | {r['mean']:+.1f}° | "
                     f"{r['ours'][0]:.1f} to {r['ours'][1]:.1f}° | "
                     f"{r['opensense'][0]:.1f} to {r['opensense'][1]:.1f}° | {mark} |")
    lines += ["", "![hip, knee and ankle coordinates over the trial, imurig and OpenSense IK]"
                  "(img/angles_vs_opensense.png)"]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.angles", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--markdown", metavar="FILE", help="write the table as Markdown")
    ap.add_argument("--docs", action="store_true",
                    help=f"rewrite the section {SECTION!r} of docs/accuracy.md")
    ap.add_argument("--plot", default=str(ROOT / "docs" / "img" / "angles_vs_opensense.png"))
    a = ap.parse_args(argv)
    if not WALK.exists():
        print(f"{WALK} is not there: the walking trial is needed", file=sys.stderr)
        return 2
    rec = walking()
    peer = run_opensense(0.0, None)
    if peer.get("status") != "ok" or not peer.get("mot"):
        print(f"OpenSense: {peer.get('status')}", file=sys.stderr)
        return 2
    t_mot, cols = read_mot(peer["mot"])
    times, deg, c = ours(rec)
    _, pelvis_deg, _ = ours(rec, yaw_deg=float(cols["pelvis_rotation"][0]))
    cmp = compare(times, deg, peer["mot"], pelvis_deg)
    # the model file as OpenSense reads it: its subtalar joints locked
    from imurig.io.osim import read_osim

    _, file_deg, _ = ours(rec, model=read_osim(WALK / "model" / "Rajagopal_2015.osim"))
    extra = compare(times, {f"{k}_{s}": file_deg[f"{k}_{s}"] for k in ("ankle_angle",)
                            for s in "rl"}, peer["mot"], pelvis_deg)["rows"]
    cmp["rows"].update({f"{k} (--model, subtalar locked)": v for k, v in extra.items()})
    res = {"cmp": cmp, "frames": peer["frames"], "opensense_fps": peer["frames_per_s"],
           "ours_fps": speed(rec)}
    plot(cmp, deg, a.plot)
    text = markdown(res, "python -m bench.angles")  # the options only name the outputs
    print(text)
    print("not determined by the 8 sensors: " + ", ".join(c.undetermined))
    if a.markdown:
        Path(a.markdown).write_text(text)
    if a.docs:
        update_section(ROOT / "docs" / "accuracy.md", text)
    return 0


SECTION = "## Joint angles against OpenSense IK"


def update_section(path: Path, table: str) -> None:
    """Put ``table`` under :data:`SECTION` in ``path`` (after the notes kept by hand between
    the heading and the line ``<!-- bench.angles table -->``), replacing the last run's, up to
    the next section; the section is appended when missing (at the end, where
    bench/accuracy.py keeps what other benchmarks wrote)."""
    old = path.read_text(encoding="utf-8")
    mark = "<!-- bench.angles table -->"
    at = old.find("\n" + SECTION + "\n")
    if at < 0:
        path.write_text(old.rstrip("\n") + f"\n\n{SECTION}\n\n{mark}\n\n{table}",
                        encoding="utf-8")
        return
    end = old.find("\n## ", at + 1)
    end = len(old) if end < 0 else end
    body = old[at:end]
    k = body.find(mark)
    head = body[:k + len(mark)] if k >= 0 else body.rstrip("\n") + "\n\n" + mark
    path.write_text(old[:at] + head + "\n\n" + table.rstrip("\n") + "\n" + old[end:],
                    encoding="utf-8")


if __name__ == "__main__":
    sys.exit(main())
