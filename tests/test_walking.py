"""The real walking trial (8 Xsens MTw, OpenSense example) through the command line: what a
walking trial must show, read back from the BVH it writes.

Gait measures from the BVH's world rotations relative to the T-pose, as physical directions in
the character's sagittal plane (``forward = left × up``, from its own hips):

* knee flexion: the shank's direction in the thigh's frame, degrees behind straight (flexion
  swings the foot backwards);
* hip flexion: the thigh's direction in the pelvis's frame, degrees in front of straight;
* pelvis yaw: the pelvis's forward turned about up, unwrapped.

Measured on rig a and rig b alike (the same motion, different bone axes): knee peaks per
stride 53-70° left and 57-65° right (DESIGN.md: OpenSense finds 62°), alternating left,
right, left... for all 24 strides; hip flexion peaks per stride 21-30°; the pelvis turns
through 5 turns of -77, +175, +172, +152, +116° (the last runs to the end of the recording).
"""


import numpy as np
import pytest
from scipy.ndimage import uniform_filter1d
from scipy.signal import find_peaks
from scipy.spatial.transform import Rotation

from imurig import frames as fr
from imurig.io.bvh import read_bvh

from .conftest import imurig_cli as imurig
from .conftest import shared

WALK = ("data", "opensense_walking_xsens8")


def retarget_walk(tmp_path, rig, heading):
    out = tmp_path / f"walk-{rig}-{heading.replace(':', '')}.bvh"
    r = imurig("retarget", shared(*WALK, "IMUData"), "--map", shared(*WALK, "myIMUMappings.xml"),
               "--rig", rig, "--heading", heading, "-o", out)
    return r, out


def gait(path):
    """Knee and hip flexion (degrees) per side and pelvis yaw from a BVH file."""
    anim = read_bvh(path)
    sk = anim.skeleton
    F = fr.get(sk.frame)
    world = anim.world()
    rest = sk.rest_world()
    rel = {b: Rotation.from_quat(world[:, j], scalar_first=True)
           * Rotation.from_quat(rest[j], scalar_first=True).inv()
           for b, j in sk.humanoid.items()}
    pos = sk.rest_positions()

    def at(b):
        return pos[sk.humanoid[b]]

    up = F.up
    left = at("leftUpperLeg") - at("rightUpperLeg")
    left = left - left @ up * up
    left /= np.linalg.norm(left)
    fwd = np.cross(left, up) * (1 if F.handed == "right" else -1)

    def ahead(d):  # signed angle of limb directions d (N, 3) from straight down, + forward
        return np.degrees(np.arctan2(d @ fwd, -(d @ up)))

    def along(a, b):
        d = at(b) - at(a)
        return d / np.linalg.norm(d)

    out = {}
    for side in ("left", "right"):
        thigh, shank = rel[side + "UpperLeg"], rel[side + "LowerLeg"]
        out[side + "_knee"] = -ahead((thigh.inv() * shank).apply(
            along(side + "LowerLeg", side + "Foot")))
        out[side + "_hip"] = ahead((rel["hips"].inv() * thigh).apply(
            along(side + "UpperLeg", side + "LowerLeg")))
    pf = rel["hips"].apply(fwd)
    out["pelvis_yaw"] = np.degrees(np.unwrap(np.arctan2(np.cross(fwd, pf) @ up, pf @ fwd)))
    out["rate"] = anim.fps
    return out


def turns(yaw, rate, min_rate=30.0):
    """Yaw change (degrees) of each stretch where the stride-smoothed yaw rate exceeds
    ``min_rate`` °/s."""
    smooth = uniform_filter1d(yaw, int(1.2 * rate) | 1, mode="nearest")
    fast = np.abs(np.gradient(smooth) * rate) > min_rate
    edges = np.flatnonzero(np.diff(np.concatenate(([0], fast.astype(int), [0]))))
    return [smooth[min(b, yaw.size - 1)] - smooth[a] for a, b in zip(edges[::2], edges[1::2],
                                                                     strict=True)]


def walking_problems(g) -> list[str]:
    """What is wrong with a supposed walking trial; empty when it looks like walking."""
    bad = []
    rate = g["rate"]
    peaks = {}
    for side in ("left", "right"):
        knee, hip = g[side + "_knee"], g[side + "_hip"]
        k, _ = find_peaks(knee, height=20, distance=int(0.4 * rate))
        peaks[side] = k
        if len(k) < 8:
            bad.append(f"{side} knee: {len(k)} flexion peaks over 20°")
            continue
        if not np.all((knee[k] > 40) & (knee[k] < 80)):
            bad.append(f"{side} knee peaks {np.round(knee[k])} outside 40-80°")
        stride_hip = [hip[a:b].max() for a, b in zip(k[:-1], k[1:], strict=True)]
        if not all(15 < h < 45 for h in stride_hip):
            bad.append(f"{side} hip flexion per stride {np.round(stride_hip)} outside 15-45°")
    if all(len(p) >= 8 for p in peaks.values()):
        order = sorted([(t, "L") for t in peaks["left"]] + [(t, "R") for t in peaks["right"]])
        same = sum(a[1] == b[1] for a, b in zip(order[:-1], order[1:], strict=True))
        if same > 1:
            bad.append(f"knee peaks do not alternate ({same} repeats)")
    big = [t for t in turns(g["pelvis_yaw"], rate) if abs(t) > 90]
    if len(big) < 3:
        bad.append(f"pelvis turns over 90°: {np.round(big)}")
    return bad


@pytest.mark.parametrize("rig", ["a", "b"])
def test_walking_trial_looks_like_walking(tmp_path, rig):
    r, out = retarget_walk(tmp_path, rig, "pelvis:+z")
    assert r.returncode == 0, r.stderr
    assert "8 sensors" in r.stdout
    g = gait(out)
    assert walking_problems(g) == []
    k, _ = find_peaks(g["left_knee"], height=20, distance=40)
    assert len(k) >= 10  # the trial holds a dozen strides per leg
    assert max(abs(t) for t in turns(g["pelvis_yaw"], g["rate"])) > 150


def test_wrong_pelvis_axes_are_rejected(tmp_path):
    # +x is the pelvis sensor's long axis, near vertical: the mapper refuses it
    r, _ = retarget_walk(tmp_path, "a", "pelvis:+x")
    assert r.returncode == 2 and "from horizontal" in r.stderr and "Traceback" not in r.stderr
    assert "hips:+z fits" in r.stderr
    # -z faces backwards: the knees would bend the wrong way; +y: sideways, flexion would
    # become sway. The knees' own axis shows it, and the axis that fits is named.
    for heading, way in (("pelvis:-z", "backwards"), ("pelvis:+y", "sideways")):
        r, _ = retarget_walk(tmp_path, "a", heading)
        assert r.returncode == 2, r.stderr
        assert f"the knees would bend {way}" in r.stderr and "use --heading hips:+z" in r.stderr


def test_a_wrong_facing_bends_the_knees_wrongly(tmp_path):
    """What the refusal spares: the facing turned by 180° or 90° (given in degrees, which
    nothing checks) bends the knees backwards or turns flexion into sway."""
    r, _ = retarget_walk(tmp_path, "a", "pelvis:+z")
    az = float(r.stdout.split("subject faced ")[1].split("°")[0])
    for turn in (180.0, 90.0):
        r, out = retarget_walk(tmp_path, "a", f"{(az + turn) % 360:.3f}")
        assert r.returncode == 0, r.stderr
        g = gait(out)
        problems = walking_problems(g)
        assert any("knee" in p for p in problems), (turn, problems)
        assert g["left_knee"].max() < 40 and g["right_knee"].max() < 40


def test_info_reports_the_trim():
    r = imurig("info", shared(*WALK, "IMUData"), "--map", shared(*WALK, "myIMUMappings.xml"),
               "--json")
    assert r.returncode == 0, r.stderr
    import json

    info = json.loads(r.stdout)
    assert info["format"] == "xsens" and info["frames"] == 2432
    assert "Update Rate" in info["rate_source"] and info["frame"] == "xsens-nwu"
    assert info["sensors"]["00B4227D"]["trimmed"]["end"] == 2505 - 2432
