"""x-io IMU-Mocap on the same data: calibration pose + ``set_pose_from_imus`` per frame.

Run with the peer's own interpreter: ``python imumocap_peer.py IN.npz`` where IN.npz holds
``q_GS`` (N, S, 4) w-first and ``bones`` (S,) canonical bone names; prints JSON timings.
The model is a 23-link body like x-io's example (links we have no IMU for follow).
"""

import json
import sys
import time

import numpy as np
from imumocap import Link, Matrix, Model
from imumocap.solvers import calibrate

# link name, parent, end vector (metres, x forward, y left, z up in the T-pose)
BODY = [
    ("hips", None, (0, 0, 0.1)), ("spine", "hips", (0, 0, 0.12)),
    ("chest", "spine", (0, 0, 0.12)), ("upperChest", "chest", (0, 0, 0.12)),
    ("neck", "upperChest", (0, 0, 0.1)), ("head", "neck", (0, 0, 0.2)),
    ("leftShoulder", "upperChest", (0, 0.15, 0)), ("leftUpperArm", "leftShoulder", (0, 0.28, 0)),
    ("leftLowerArm", "leftUpperArm", (0, 0.26, 0)), ("leftHand", "leftLowerArm", (0, 0.17, 0)),
    ("rightShoulder", "upperChest", (0, -0.15, 0)),
    ("rightUpperArm", "rightShoulder", (0, -0.28, 0)),
    ("rightLowerArm", "rightUpperArm", (0, -0.26, 0)),
    ("rightHand", "rightLowerArm", (0, -0.17, 0)),
    ("leftUpperLeg", "hips", (0, 0, -0.43)), ("leftLowerLeg", "leftUpperLeg", (0, 0, -0.44)),
    ("leftFoot", "leftLowerLeg", (0.12, 0, -0.06)), ("leftToes", "leftFoot", (0.07, 0, 0)),
    ("rightUpperLeg", "hips", (0, 0, -0.43)), ("rightLowerLeg", "rightUpperLeg", (0, 0, -0.44)),
    ("rightFoot", "rightLowerLeg", (0.12, 0, -0.06)), ("rightToes", "rightFoot", (0.07, 0, 0)),
    ("jaw", "head", (0.05, 0, 0)),
]


def build() -> Model:
    links = {n: Link(n, Matrix(xyz=np.array(e, float))) for n, _, e in BODY}
    for n, p, _ in BODY:
        if p is not None:
            links[p].connect(links[n])
    return Model(links["hips"])


def main(path: str) -> None:
    data = np.load(path)
    q, bones = data["q_GS"], [str(b) for b in data["bones"]]
    model = build()
    t0 = time.perf_counter()
    imus = {b: Matrix(quaternion=q[0, k]) for k, b in enumerate(bones) if b in model.links}
    calibrate(model, imus)
    t1 = time.perf_counter()
    n = q.shape[0]
    for i in range(n):  # the peer's API is one frame at a time
        model.set_pose_from_imus({b: Matrix(quaternion=q[i, k]) for k, b in enumerate(bones)
                                  if b in model.links})
        model.get_pose()
    t2 = time.perf_counter()
    print(json.dumps({"frames": n, "links": len(model.links), "calibrate_s": t1 - t0,
                      "loop_s": t2 - t1, "frames_per_s": n / (t2 - t1)}))


if __name__ == "__main__":
    main(sys.argv[1])
