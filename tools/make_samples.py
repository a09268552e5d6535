"""Make the sample files `imurig samples` ships (src/imurig/samples/files/) from the original
data: ``python tools/make_samples.py SHARED`` where SHARED holds ``assets/`` and ``data/``.

Characters are copied unchanged. The recordings are cut, as src/imurig/samples/README.md says:
the OpenSense walking trial to its first WALK_ROWS rows per sensor file (headers kept, values
untouched), the CMU clip to its first CMU_SECONDS at 60 Hz (every second frame of the 120 Hz
original, header untouched but for the frame count and time), and the BROAD trial to
BROAD_SECONDS of raw signals from BROAD_START (its last seconds standing still, then fast
rotations; times from 0), rewritten in imurig's raw CSV layout.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from imurig.io.broad import read_broad
from imurig.io.raw_csv import write_raw_csv

OUT = Path(__file__).resolve().parents[1] / "src" / "imurig" / "samples" / "files"
CHARACTERS = {"khronos_CesiumMan.glb": "CesiumMan.glb",
              "quaternius_RobotExpressive.glb": "RobotExpressive.glb",
              "vrm0_sphere.vrm": "sphere.vrm"}
WALK_ROWS = 1300            # 13 s at 100 Hz: standing still, then walking with a turn
CMU_CLIP, CMU_SECONDS, CMU_STEP = "cmu_13_29_jumpingjacks.bvh", 10.0, 2
# the trial stands still for its first 24 s: the cut keeps 4 s of that rest (for the gyroscope
# bias) and 8 s of the fast rotations after it
BROAD_TRIAL, BROAD_START, BROAD_SECONDS = "07_undisturbed_fast_rotation_B.hdf5", 20.0, 12.0


def cut_xsens(src: Path, dst: Path, rows: int) -> None:
    lines = src.read_text(encoding="utf-8").splitlines(keepends=True)
    head = next(i for i, s in enumerate(lines) if s.startswith("PacketCounter")) + 1
    dst.write_text("".join(lines[:head + rows]), encoding="utf-8", newline="")


def cut_bvh(src: Path, dst: Path, seconds: float, step: int) -> None:
    lines = src.read_text(encoding="utf-8").splitlines()
    m = next(i for i, s in enumerate(lines) if s.strip() == "MOTION")
    dt = float(lines[m + 2].split(":")[1])
    frames = lines[m + 3:m + 3 + round(seconds / dt)][::step]
    out = lines[:m + 1] + [f"Frames: {len(frames)}", f"Frame Time: {dt * step:.7f}"] + frames
    dst.write_text("\n".join(out) + "\n", encoding="utf-8")


def main(shared: Path) -> None:
    if OUT.exists():
        shutil.rmtree(OUT)
    (OUT / "walking" / "IMUData").mkdir(parents=True)
    for src, name in CHARACTERS.items():
        shutil.copyfile(shared / "assets" / "characters" / src, OUT / name)
    walk = shared / "data" / "opensense_walking_xsens8"
    shutil.copyfile(walk / "myIMUMappings.xml", OUT / "walking" / "myIMUMappings.xml")
    for f in sorted((walk / "IMUData").glob("*.txt")):
        cut_xsens(f, OUT / "walking" / "IMUData" / f.name, WALK_ROWS)
    cut_bvh(shared / "assets" / "motions" / CMU_CLIP, OUT / "jumping_jacks.bvh", CMU_SECONDS,
            CMU_STEP)
    raw = read_broad(shared / "data" / "broad" / BROAD_TRIAL)
    i0 = int(round(BROAD_START * raw.meta["rate_hz"]))
    cut = slice(i0, i0 + int(round(BROAD_SECONDS * raw.meta["rate_hz"])))
    raw.times = raw.times[cut] - raw.times[i0]
    raw.acc, raw.gyr, raw.mag = raw.acc[cut], raw.gyr[cut], raw.mag[cut]
    write_raw_csv(raw, OUT / "broad_rotation.csv")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
