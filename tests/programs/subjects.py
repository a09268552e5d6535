"""The subjects of the real-program checks: every character animated from one synthetic
full-body recording, exported as GLB and BVH, with imurig's own forward kinematics of the
result to compare the programs against.

The recording: the seed paper's arm circles (:func:`imurig.synth.arm_circles`: pelvis and the
right arm) plus a mirrored left arm, chest twist, head nod, and leg swings, built with scipy,
read by virtual sensors strapped on at random (:func:`imurig.synth.virtual_recording`) in the
Xsens earth frame, the subject facing 63° azimuth.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from ..conftest import SHARED

CHARS = SHARED / "assets" / "characters"
MOTIONS = SHARED / "assets" / "motions"
HEADING_DEG = 63.0
RATE = 30.0  # Hz; keeps the files and the programs' import time small
# name -> rig spec (built-in name or a file in ../shared)
SUBJECTS = {
    "builtin-a": "a",
    "builtin-b": "b",
    "soldier": CHARS / "mixamo_Soldier.glb",
    "robot-expressive": CHARS / "quaternius_RobotExpressive.glb",
    "cesium-man": CHARS / "khronos_CesiumMan.glb",
    "rigged-figure": CHARS / "khronos_RiggedFigure.glb",
    "ready-player-me": CHARS / "rpm_brunette-t.glb",
    "vrm-sphere": CHARS / "vrm0_sphere.vrm",
    "cmu-13-29": MOTIONS / "cmu_13_29_jumpingjacks.bvh",
}
N_SAMPLES = 17  # sampled times per file, the T-pose at t0 included


def _q(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def full_body_truth(rate: float = RATE) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times (N,) and truth ``{bone: D_R (N, 4)}``: each segment's world rotation since the
    T-pose in the reference frame (x forward, y left, z up)."""
    t, truth = arm_circles(rate=rate)
    R = {b: Rotation.from_quat(q, scalar_first=True) for b, q in truth.items()}
    s = t - t[0]
    env = np.clip(s, 0, 1) * np.clip(t[-1] - t, 0, 1)

    def rv(axis, deg):
        return Rotation.from_rotvec(np.outer(np.deg2rad(deg) * env, axis))

    pelvis = R["hips"]
    # mirror the right arm through the sagittal plane (y -> -y): (w,x,y,z) -> (w,-x,y,-z)
    for seg in ("UpperArm", "LowerArm", "Hand"):
        q = _q(R["right" + seg]) * np.array([1.0, -1.0, 1.0, -1.0])
        R["left" + seg] = Rotation.from_quat(q, scalar_first=True)
    R["chest"] = pelvis * rv([0, 0, 1], 20 * np.sin(2 * np.pi * s / 4.0)) \
        * rv([0, 1, 0], 10 * np.sin(2 * np.pi * s / 6.0))
    R["head"] = R["chest"] * rv([0, 1, 0], 25 * np.sin(2 * np.pi * s / 3.0)) \
        * rv([1, 0, 0], 15 * np.sin(2 * np.pi * s / 5.0))
    for side, ph in (("left", 0.0), ("right", np.pi)):
        hip = rv([0, 1, 0], -35 * np.sin(2 * np.pi * s / 2.0 + ph)) \
            * rv([1, 0, 0], (12 if side == "left" else -12) * np.sin(2 * np.pi * s / 7.0))
        R[side + "UpperLeg"] = pelvis * hip
        R[side + "LowerLeg"] = R[side + "UpperLeg"] * rv(
            [0, 1, 0], 40 * (1 - np.cos(2 * np.pi * s / 2.0 + ph)))
        R[side + "Foot"] = R[side + "LowerLeg"] * rv([0, 1, 0], -20 * np.sin(2 * np.pi * s / 2.0))
    return t, {b: _q(r) for b, r in R.items()}


@cache
def recording():
    t, truth = full_body_truth()
    return virtual_recording(t, truth, frame="xsens-nwu", heading_deg=HEADING_DEG, seed=11)


@dataclass
class Export:
    """One subject's animation and its files; ``world`` (N, J, 4) imurig's FK in the rig's
    frame, ``rest_world`` (J, 4), ``sample`` (K,) frame indices checked by the programs."""

    name: str
    anim: object
    glb: Path
    bvh: Path
    world: np.ndarray
    rest_world: np.ndarray
    sample: np.ndarray

    @property
    def humanoid(self) -> dict[str, int]:
        return self.anim.skeleton.humanoid

    @property
    def times(self) -> np.ndarray:
        return self.anim.times[self.sample] - self.anim.times[0]


def export(name: str, out_dir: Path) -> Export:
    """Animate subject ``name`` from :func:`recording` and write ``name.glb``, ``name.bvh``."""
    rig = load_rig(SUBJECTS[name])
    # in place: the leg swings would walk the character (root motion's own program checks
    # are test_root_programs.py); these compare rotations and the rig's offsets
    anim = retarget(recording(), rig, heading=HEADING_DEG, root="fixed")
    out_dir.mkdir(parents=True, exist_ok=True)
    glb = anim.save(out_dir / f"{name}.glb")
    bvh = anim.save(out_dir / f"{name}.bvh")
    n = anim.n_frames
    sample = np.unique(np.linspace(0, n - 1, N_SAMPLES).round().astype(int))
    return Export(name, anim, glb, bvh, anim.world(), anim.skeleton.rest_world(), sample)


def available() -> list[str]:
    """Subjects whose files are present (all when ../shared is there)."""
    return [n for n, s in SUBJECTS.items() if not isinstance(s, Path) or s.exists()]
