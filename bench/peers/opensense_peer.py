"""OpenSense (OpenSim 4.x) on the walking trial: IMUPlacer, then IMUInverseKinematicsTool.

Run with the peer's own interpreter:
``python opensense_peer.py DATA_DIR OUT_DIR [T0 T1]`` where DATA_DIR is
``shared/data/opensense_walking_xsens8``; prints JSON timings and writes the IK ``.mot``
into OUT_DIR (used for the agreement plot).
"""

import json
import shutil
import sys
import time
from pathlib import Path

import opensim as osim


def main(data: str, out: str, t0: float = 0.0, t1: float | None = None) -> None:
    data, out = Path(data), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for f in ("walking_orientations.sto", "placement_orientations.sto"):
        shutil.copy(data / f, out / f)
    shutil.copy(data / "model" / "Rajagopal_2015.osim", out / "Rajagopal_2015.osim")
    osim.Logger.setLevelString("Warn")  # per-frame info lines would be timed too
    rot = osim.Vec3(-1.5707963267948966, 0, 0)  # as the trial's own setup files
    start = time.perf_counter()
    placer = osim.IMUPlacer()
    placer.set_model_file(str(out / "Rajagopal_2015.osim"))
    placer.set_orientation_file_for_calibration(str(out / "placement_orientations.sto"))
    placer.set_sensor_to_opensim_rotations(rot)
    placer.set_base_imu_label("pelvis_imu")
    placer.set_base_heading_axis("z")
    placer.run(False)
    model = placer.getCalibratedModel()
    model.printToXML(str(out / "calibrated.osim"))
    placed = time.perf_counter()
    table = osim.TimeSeriesTableQuaternion(str(out / "walking_orientations.sto"))
    times = table.getIndependentColumn()
    t1 = times[-1] if t1 is None else t1
    ik = osim.IMUInverseKinematicsTool()
    ik.set_model_file(str(out / "calibrated.osim"))
    ik.set_orientations_file(str(out / "walking_orientations.sto"))
    ik.set_sensor_to_opensim_rotations(rot)
    ik.set_results_directory(str(out))
    ik.set_time_range(0, t0)
    ik.set_time_range(1, t1)
    ik_start = time.perf_counter()
    ik.run(False)
    done = time.perf_counter()
    frames = sum(1 for t in times if t0 - 1e-9 <= t <= t1 + 1e-9)
    mot = sorted(out.glob("ik_*.mot"))
    print(json.dumps({"frames": frames, "placer_s": placed - start, "ik_s": done - ik_start,
                      "frames_per_s": frames / (done - ik_start),
                      "mot": str(mot[-1]) if mot else None}))


if __name__ == "__main__":
    a = sys.argv[1:]
    main(a[0], a[1], *(float(x) for x in a[2:4]))
