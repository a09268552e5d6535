"""Fusion accuracy on BROAD (and the RepoIMU pendulum): imurig's wrapper vs vqf called directly.

    python bench/fusion_broad.py [--data ../shared/data] [--json out.json]

BROAD (``<data>/broad/*.hdf5``), per trial, the paper's metric (total, heading and inclination
RMSE in degrees over the ``movement`` samples, :func:`imurig.io.broad.errors`):

* ``imurig 9D`` = ``imurig.fusion.fuse(raw)``; ``vqf 9D`` = ``vqf.offlineVQF(gyr, acc, mag,
  Ts)["quat9D"]`` on the file's arrays as they are. BROAD's reference is already expressed in
  the IMU frame and an ENU frame whose y is magnetic north (the dataset's constant rotations
  are applied), so 9D estimates are compared directly;
* ``imurig 6D`` = ``fuse(raw, mag=False)``; ``vqf 6D`` = ``offlineVQF(gyr, acc, None, Ts)``.
  A 6-axis heading zero is arbitrary, so each 6D estimate first gets the constant heading
  offset (:func:`imurig.io.broad.heading_offset`) estimated over the initial rest (the
  samples before the first movement sample): what a T-pose at the start does;
* ``vqf 9D no rejection``: ``offlineVQF`` with ``magDistRejectionEnabled=False``, a 9-axis
  filter that trusts the magnetometer, as most AHRS filters do.

The wrapper "adds no error" when ``imurig`` is within 10 % of ``vqf`` (column ``ratio``, total
RMSE imurig / vqf).

RepoIMU (``<data>/repoimu_subset/Pendulum``): the relative orientation of adjacent pendulum
segments from the raw IMUs through ``fuse`` against Vicon, after estimating for every segment
the constant rotations between IMU and marker frames from the data
(:func:`imurig.evaluate.estimate_constant_rotations`), with and without the rows where the
Vicon reference was gap-filled (:func:`imurig.io.repoimu.reference_gaps`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from imurig import quat as Q  # noqa: E402
from imurig.evaluate import estimate_constant_rotations  # noqa: E402
from imurig.fusion import fuse  # noqa: E402
from imurig.io.broad import errors, heading_offset, load_broad  # noqa: E402
from imurig.reports import thaw  # noqa: E402


def _yawed(q, psi):
    return Q.mul(Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(psi)), q)


def broad_trial(path: Path) -> dict:
    import vqf

    tr = load_broad(path)
    raw = tr.raw
    gyr, acc, mag = (np.ascontiguousarray(getattr(raw, k)[:, 0]) for k in ("gyr", "acc", "mag"))
    Ts = 1.0 / raw.report.rate_hz
    mov = tr.movement
    first = int(np.argmax(mov))
    init = np.arange(raw.n_frames) < first
    est = {
        "imurig 9D": fuse(raw).q_GS[:, 0],
        "vqf 9D": vqf.offlineVQF(gyr, acc, mag, Ts)["quat9D"],
        "imurig 6D": fuse(raw, mag=False).q_GS[:, 0],
        "vqf 6D": vqf.offlineVQF(gyr, acc, None, Ts)["quat6D"],
        "vqf 9D no rejection": vqf.offlineVQF(gyr, acc, mag, Ts,
                                              {"magDistRejectionEnabled": False})["quat9D"],
    }
    out = {"trial": tr.name, "movement_s": float(mov.sum() * Ts)}
    for name, q in est.items():
        if "6D" in name:
            psi = heading_offset(q, tr.q_ref, init)
            q = _yawed(q, psi)
            out[name + " offset_deg"] = float(np.rad2deg(psi))
        out[name] = errors(q, tr.q_ref, mov)
        if name == "imurig 6D":
            out[name]["heading_drift_deg_min"] = heading_drift(q, tr.q_ref, mov, Ts)
    return out


def heading_drift(q, q_ref, mask, Ts) -> float:
    """Slope (°/min) of the signed heading error over the ``mask`` samples (least squares)."""
    e = Q.mul(q, Q.conj(q_ref))
    h = np.rad2deg(Q.twist_angle(e, np.array([0.0, 0.0, 1.0])))
    ok = mask & np.isfinite(h)
    t = np.arange(len(h))[ok] * Ts / 60.0
    return float(np.polyfit(t, h[ok], 1)[0])


def repoimu_pendulum(folder: Path) -> dict:
    from imurig.io.repoimu import load_repoimu, reference_gaps

    files = sorted(folder.glob("Pendulum_Test03_Trial1_Segment_*.csv"))
    tr = load_repoimu(files)
    gaps = reference_gaps(tr.raw.times, tr.q_ref)
    out = {"files": [f.name for f in files],
           "reference_gap_fraction": np.round(gaps.mean(axis=0), 4).tolist()}
    for mode, kw in (("9D", {}), ("6D", {"mag": False})):
        rec = fuse(tr.raw, **kw)
        res = {}
        for excl in (False, True):
            for k in range(len(files) - 1):
                bad = (gaps[:, k] | gaps[:, k + 1]) if excl else np.zeros(rec.n_frames, bool)
                est, consts = [], {}
                for j in (k, k + 1):
                    E, B, it = estimate_constant_rotations(rec.q_GS[:, j], tr.q_ref[:, j], ~bad)
                    est.append(Q.mul(Q.mul(E, rec.q_GS[:, j]), B))
                    consts[rec.sensors[j]] = {
                        "E_rotvec_deg": np.round(np.rad2deg(Q.to_rotvec(E)), 2).tolist(),
                        "B_rotvec_deg": np.round(np.rad2deg(Q.to_rotvec(B)), 2).tolist()}
                e = Q.angle_between(Q.mul(Q.conj(est[0]), est[1]),
                                    Q.mul(Q.conj(tr.q_ref[:, k]), tr.q_ref[:, k + 1]))
                ok = np.isfinite(e) & ~bad
                key = f"{rec.sensors[k]}-{rec.sensors[k + 1]}" + (" (gaps out)" if excl else "")
                res[key] = {"rms_deg": float(np.rad2deg(np.sqrt(np.mean(e[ok] ** 2)))),
                            "max_deg": float(np.rad2deg(np.max(e[ok]))),
                            "constants": consts}
        out[mode] = res
        out[mode + " bias_deg_s"] = thaw(rec.report.fusion["gyro_bias_deg_s"])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    p.add_argument("--json", help="write the numbers to this file")
    a = p.parse_args(argv)
    data = Path(a.data)
    trials = [broad_trial(f) for f in sorted((data / "broad").glob("*.hdf5"))]
    cols = ["imurig 9D", "vqf 9D", "imurig 6D", "vqf 6D", "vqf 9D no rejection"]
    print("BROAD: RMSE in degrees over the movement samples, total / heading / inclination\n")
    print("| trial | " + " | ".join(cols) + " | ratio 9D | ratio 6D |")
    print("|---" * (len(cols) + 3) + "|")
    for t in trials:
        cells = [f"{t[c]['total']:.2f} / {t[c]['heading']:.2f} / {t[c]['inclination']:.2f}"
                 for c in cols]
        r9 = t["imurig 9D"]["total"] / t["vqf 9D"]["total"]
        r6 = t["imurig 6D"]["total"] / t["vqf 6D"]["total"]
        print(f"| {t['trial']} | " + " | ".join(cells) + f" | {r9:.3f} | {r6:.3f} |")
    print("\n6D heading drift (slope of the heading error, °/min): " + ", ".join(
        f"{t['trial'][:2]}: {t['imurig 6D']['heading_drift_deg_min']:+.2f}" for t in trials))
    out = {"broad": trials}
    pend = data / "repoimu_subset" / "Pendulum"
    if pend.exists():
        r = repoimu_pendulum(pend)
        out["repoimu"] = r
        print("\nRepoIMU pendulum, relative orientation of adjacent segments vs Vicon (RMS, max °)")
        print(f"reference gap-filled rows per segment: {r['reference_gap_fraction']}")
        for mode in ("9D", "6D"):
            for key, v in r[mode].items():
                print(f"  {mode} {key}: RMS {v['rms_deg']:.2f}°, max {v['max_deg']:.1f}°")
        seen = {}
        for key, v in r["9D"].items():
            if "gaps" in key:
                for s, c in v["constants"].items():
                    seen.setdefault(s, c)
        for s, c in seen.items():
            print(f"  9D constants {s}: E {c['E_rotvec_deg']} B {c['B_rotvec_deg']} (rotvec °)")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
