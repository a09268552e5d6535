"""A slice of the accuracy matrix (bench/accuracy.py) in CI: one real clip, three rigs (one a
real character), two target frames, random mountings; noise-free error below 1e-6° on every
bone that carries a sensor, by the evaluator and by an independent scipy computation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import synth
from imurig.evaluate import compare
from imurig.mapping import retarget
from imurig.rigs import load_rig

from .conftest import AXES_BY_HAND, shared

BOUND_DEG = 1e-6


def R(q):
    q = np.asarray(q)
    return Rotation.from_quat(q.reshape(-1, 4), scalar_first=True)


def scipy_world_motion(anim, bones) -> np.ndarray:
    """(N, B, 3, 3): each bone's world rotation relative to its skeleton's T-pose, in R
    (x forward, y left, z up) turned so the character faces +x; composed with scipy."""
    sk = anim.skeleton
    world = np.empty((anim.n_frames, sk.n_joints, 3, 3))
    for j, p in enumerate(sk.parents):
        par = R(sk.root_parent).as_matrix()[0] if p < 0 else world[:, p]
        world[:, j] = par @ R(anim.local[:, j]).as_matrix()
    C = np.array(AXES_BY_HAND[sk.frame], float)  # rows: W's axes in R
    f = C.T @ sk.facing()
    Yf = Rotation.from_euler("z", np.arctan2(f[1], f[0])).as_matrix()
    T = R(sk.tpose_world()).as_matrix()
    idx = [sk.humanoid[b] for b in bones]
    D_W = world[:, idx] @ np.swapaxes(T[idx], -1, -2)[None]
    return Yf.T @ C.T @ D_W @ C @ Yf


@pytest.fixture(scope="module")
def clip():
    c = synth.load_clip(shared("assets", "motions", "cmu_13_29_jumpingjacks.bvh"))
    return synth.clip_slice(c, 0.0, 4.0, 30.0)


@pytest.fixture(scope="module")
def rigs():
    soldier = shared("assets", "characters", "mixamo_Soldier.glb")  # faces -Z
    return {"a": load_rig("a"), "b": load_rig("b"), "soldier": load_rig(soldier)}


@pytest.mark.parametrize("seed, earth, heading", [(11, "enu", 77.0), (12, "ned", -140.0)])
@pytest.mark.parametrize("frame", ["unity", "blender"])
@pytest.mark.parametrize("rig", ["a", "b", "soldier"])
def test_noise_free_cells_are_exact(clip, rigs, rig, frame, seed, earth, heading):
    res = synth.synthesize(clip, "full", mounting="random", seed=seed, frame=earth,
                           heading_deg=heading)
    rec = res.recording
    sk = rigs[rig]
    anim = retarget(rec, sk, heading=heading, target_frame=frame)
    assert anim.skeleton.frame == frame
    bones = [b for b in rec.sensors if b in sk.humanoid]
    assert len(bones) == 17
    idx = [rec.sensors.index(b) for b in bones]
    ev = compare(anim.times, synth.world_deltas(anim, bones), res.truth_R[:, idx], bones)
    assert ev.max_deg.max() < BOUND_DEG
    assert abs(ev.heading_error_deg) < BOUND_DEG
    # independently: the animation's world motion against the clip's, both composed by scipy
    got = scipy_world_motion(anim, bones)
    expect = scipy_world_motion(res.truth, bones)
    err = Rotation.from_matrix((np.swapaxes(expect, -1, -2) @ got).reshape(-1, 3, 3))
    assert np.rad2deg(err.magnitude().max()) < BOUND_DEG
    # and the motion is not trivial: the bones really move
    assert np.rad2deg(Rotation.from_matrix(expect.reshape(-1, 3, 3)).magnitude().max()) > 60
