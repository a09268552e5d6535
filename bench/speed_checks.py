"""Speed of two inner loops the tests used to time, each as a ratio to a floor measured in
the same run on the same machine (a loaded machine slows both alike).

``python -m bench.speed_checks`` prints one line per check:

* ``continuous_euler`` on 100,000 frames x 60 joints against ``numpy.unwrap`` of the same
  angles (the unavoidable pass over the array: a per-frame Python loop would be ~1000x);
* ``humanoid.detect`` on a 450-joint rig against lower-casing and sorting its names (the
  least any name matcher does).

No test asserts these figures: speed lives here, not in the test suite.
"""

from __future__ import annotations

import argparse

import numpy as np

from .performance import best_of


def continuous_euler(frames: int, repeat: int) -> dict:
    from imurig import euler as E

    raw = np.random.default_rng(9).uniform(-180, 180, (frames, 60, 3))
    t = best_of(lambda: E.continuous_euler(raw, "ZXY", degrees=True), repeat)
    floor = best_of(lambda: np.unwrap(raw, period=360.0, axis=0), repeat)
    return {"name": "continuous_euler", "size": f"{frames:,} frames x 60 joints", "s": t,
            "floor": "numpy.unwrap", "floor_s": floor}


def humanoid_detect(extra: int, repeat: int) -> dict:
    from imurig import humanoid as H

    names = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm",
             "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm",
             "RightHand", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg",
             "RightLeg", "RightFoot", "RightToeBase"]
    parents = [-1, 0, 1, 2, 3, 4, 3, 6, 7, 8, 3, 10, 11, 12, 0, 14, 15, 16, 0, 18, 19, 20]
    names = ["mixamorig:" + n for n in names] + [f"extra_{i}" for i in range(extra)]
    parents = parents + [0] * extra
    t = best_of(lambda: H.detect(names, parents), repeat)
    floor = best_of(lambda: sorted(n.lower() for n in names), repeat)
    return {"name": "humanoid.detect", "size": f"{len(names)} joints", "s": t,
            "floor": "lower-case + sort the names", "floor_s": floor}


def lines(results) -> list[str]:
    return [f"{r['name']:18s} {r['size']:28s} {r['s'] * 1e3:9.2f} ms  "
            f"{r['s'] / r['floor_s']:8.1f}x {r['floor']} ({r['floor_s'] * 1e3:.3f} ms)"
            for r in results]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.speed_checks", description=__doc__)
    ap.add_argument("--tiny", action="store_true", help="tiny inputs: check the harness only")
    a = ap.parse_args(argv)
    results = [continuous_euler(1000 if a.tiny else 100_000, 1 if a.tiny else 3),
               humanoid_detect(40 if a.tiny else 400, 1 if a.tiny else 10)]
    print("\n".join(lines(results)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
