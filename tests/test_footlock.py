"""Foot locking by two-bone leg IK (``--root legs``): the ankle goes where it is asked, the
bones keep their lengths, the knee stays a hinge, the foot keeps its sensored rotation, and
a planted foot no longer slides when two planted feet disagree."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.footlock import MAX_TURN_DEG, corrections, lock_feet
from imurig.mapping import retarget
from imurig.recording import read_recording
from imurig.rigs import builtin_rig
from imurig.rootmotion import contact_points, foot_geometry, root_motion

from .conftest import seed

WALK = Path(__file__).resolve().parents[1] / "src" / "imurig" / "samples" / "files" / "walking"


def _xyzw(q):
    return np.asarray(q)[..., [1, 2, 3, 0]]


def _bent_legs(sk, n, rng):
    """n poses (n, J, 4): knees bent 20-60° about the thigh's x axis, thighs swung a little."""
    local = np.tile(sk.tpose_local(), (n, 1, 1))
    h = sk.humanoid
    for side in ("left", "right"):
        th, sh = h[side + "UpperLeg"], h[side + "LowerLeg"]
        swing = Rotation.from_rotvec(rng.normal(0, 0.15, (n, 3)))
        bend = Rotation.from_rotvec(np.outer(np.radians(rng.uniform(20, 60, n)), [1, 0, 0]))
        for j, r in ((th, swing), (sh, bend)):
            q = (r * Rotation.from_quat(_xyzw(local[:, j]))).as_quat()
            local[:, j] = q[:, [3, 0, 1, 2]]
    return local


def test_the_ankle_goes_where_asked_and_the_leg_stays_a_leg():
    sk = builtin_rig("a")
    rng = np.random.default_rng(seed("footlock", "ik"))
    n = 50
    local = _bent_legs(sk, n, rng)
    up = foot_geometry(sk).up
    corr = rng.normal(0, 0.006, (n, 2, 3))  # within what the legs may turn (MAX_TURN_DEG)
    corr -= (corr @ up)[..., None] * up  # horizontal, as foot locking asks
    rt = np.tile(sk.offsets[0], (n, 1))
    new, rep = lock_feet(sk, local, rt, corr)
    p0, p1 = sk.positions(local, rt), sk.positions(new, rt)
    h = sk.humanoid
    R0 = Rotation.from_quat(_xyzw(sk.fk(local)).reshape(-1, 4))
    R1 = Rotation.from_quat(_xyzw(sk.fk(new)).reshape(-1, 4))
    w0 = R0.as_matrix().reshape(n, sk.n_joints, 3, 3)
    w1 = R1.as_matrix().reshape(n, sk.n_joints, 3, 3)
    legs = set()
    for s, side in enumerate(("left", "right")):
        th, sh, ft = (h[side + b] for b in ("UpperLeg", "LowerLeg", "Foot"))
        legs |= {th, sh}
        np.testing.assert_allclose(p1[:, ft], p0[:, ft] + corr[:, s], atol=1e-9)
        np.testing.assert_allclose(p1[:, th], p0[:, th], atol=1e-12)  # the hip stays
        for a, b in ((th, sh), (sh, ft)):  # bone lengths kept
            np.testing.assert_allclose(np.linalg.norm(p1[:, b] - p1[:, a], axis=-1),
                                       np.linalg.norm(p0[:, b] - p0[:, a], axis=-1), atol=1e-9)
        # the foot's world rotation is the sensors'
        np.testing.assert_allclose(w1[:, ft], w0[:, ft], atol=1e-9)
        # the knee is a hinge: its change (shank relative to thigh) turns about the knee
        # plane's normal, the axis (thigh x shank) of the new pose
        rel0 = np.einsum("nji,njk->nik", w0[:, th], w0[:, sh])
        rel1 = np.einsum("nji,njk->nik", w1[:, th], w1[:, sh])
        dk = Rotation.from_matrix(np.einsum("nij,nkj->nik", rel1, rel0)).as_rotvec()
        normal = np.cross(p1[:, sh] - p1[:, th], p1[:, ft] - p1[:, sh])
        normal_th = np.einsum("nji,nj->ni", w1[:, th], normal)  # in the thigh's frame
        cos = np.abs(np.sum(dk * normal_th, -1)) / (np.linalg.norm(dk, axis=-1)
                                                   * np.linalg.norm(normal_th, axis=-1))
        big = np.linalg.norm(dk, axis=-1) > 1e-6
        assert big.any() and np.all(cos[big] > 1 - 1e-6)
    # everything but the two thighs and shanks (and the feet's locals) keeps its world pose
    others = [j for j in range(sk.n_joints) if j not in legs]
    np.testing.assert_allclose(w1[:, others], w0[:, others], atol=1e-9)
    assert rep.frames == n and 0 < rep.median_deg <= rep.max_deg
    # a frame without a pose is left as it is, the others locked as before
    broken = local.copy()
    broken[3] = np.nan
    again, _ = lock_feet(sk, broken, rt, corr)
    assert np.all(np.isnan(again[3]))
    np.testing.assert_allclose(np.delete(again, 3, 0), np.delete(new, 3, 0))


def test_a_straight_knee_is_not_bent_more_than_the_limit():
    sk = builtin_rig("a")
    n = 20
    local = np.tile(sk.tpose_local(), (n, 1, 1))  # straight legs: a singular knee
    up = foot_geometry(sk).up
    fwd = sk.facing()
    corr = np.zeros((n, 2, 3))
    corr[:, 0] = np.outer(np.linspace(0.001, 0.05, n), fwd - (fwd @ up) * up)
    rt = np.tile(sk.offsets[0], (n, 1))
    new, rep = lock_feet(sk, local, rt, corr)
    h = sk.humanoid
    legs = [h["leftUpperLeg"], h["leftLowerLeg"]]
    turn = Rotation.from_quat(_xyzw(sk.fk(new)[:, legs]).reshape(-1, 4)) \
        * Rotation.from_quat(_xyzw(sk.fk(local)[:, legs]).reshape(-1, 4)).inv()
    deg = np.degrees(turn.magnitude()).reshape(n, 2).max(axis=1)
    assert deg.max() <= MAX_TURN_DEG + 1e-6 and rep.max_deg <= MAX_TURN_DEG + 1e-6
    # the ankle still goes the asked way, as far as the limit lets it
    moved = sk.positions(new, rt)[:, h["leftFoot"]] - sk.positions(local, rt)[:, h["leftFoot"]]
    assert np.all(moved @ fwd > 0) and np.all(np.diff(moved @ fwd) >= -1e-9)


def test_corrections_start_at_the_plant_follow_the_drift_and_fade_out():
    n, dt, blend = 40, 0.01, 0.08
    times = np.arange(n) * dt
    up = np.array([0.0, 0.0, 1.0])
    P = np.zeros((n, 2, 3))  # one point per side
    P[:, 0, 0] = 0.001 * np.arange(n)  # the left point drifts 1 mm a frame along x
    w = np.zeros((n, 2))
    w[5:20, 0] = 1.0  # planted on frames 5..19
    c = corrections(P, w, np.array([0, 1]), up, times, blend, slow=1.0, cap=1.0)
    np.testing.assert_allclose(c[:6, 0], 0.0, atol=1e-15)  # nothing before, zero at the plant
    np.testing.assert_allclose(c[5:20, 0, 0], -0.001 * np.arange(15), atol=1e-12)
    # lifted: fades linearly to zero over blend_s, no jump
    np.testing.assert_allclose(c[20:28, 0, 0], -0.014 * (1 - np.arange(1, 9) * dt / blend),
                               atol=1e-12)
    np.testing.assert_allclose(c[28:, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(c[:, 1], 0.0)  # the other side never planted
    capped = corrections(P, w, np.array([0, 1]), up, times, blend, slow=1.0, cap=0.005)
    assert np.linalg.norm(capped, axis=-1).max() == pytest.approx(0.005)
    # a frame without a pose (NaN) moves nothing and does not poison the rest of the stance
    broken = P.copy()
    broken[10] = np.nan
    c2 = corrections(broken, w, np.array([0, 1]), up, times, blend, slow=1.0, cap=1.0)
    assert np.all(np.isfinite(c2))
    np.testing.assert_allclose(c2[:10], c[:10])
    np.testing.assert_allclose(c2[12:20, 0, 0], c[12:20, 0, 0] + 0.002, atol=1e-12)


@pytest.fixture(scope="module")
def walks():
    rec = read_recording(WALK / "IMUData", sensor_map=WALK / "myIMUMappings.xml")
    sk = builtin_rig("a")
    return (retarget(rec, sk, heading="pelvis:+z", root="auto"),
            retarget(rec, sk, heading="pelvis:+z", root="legs"))


def _planted_slide(anim, weights):
    """Each planted point's horizontal motion in the world, frame to frame, where it and its
    neighbour frame are planted."""
    sk = anim.skeleton
    geo = foot_geometry(sk)
    pos = anim.positions()
    P = contact_points(sk, geo, anim.local) \
        + (pos[:, geo.root] - sk.positions(anim.local)[:, geo.root])[:, None]
    H = P - (P @ geo.up)[..., None] * geo.up
    both = (weights[1:] > 0) & (weights[:-1] > 0)
    return np.linalg.norm(np.diff(H, axis=0), axis=-1)[both]


def test_root_legs_keeps_planted_feet_put_with_a_small_change_of_the_legs(walks):
    plain, locked = walks
    assert plain.report.root_motion.foot_lock is None  # auto: the root alone, as before
    rep = locked.report.root_motion.foot_lock
    assert rep is not None and rep.frames > 0
    np.testing.assert_array_equal(locked.root_translation, plain.root_translation)
    _, _, steps = root_motion(plain.skeleton, plain.local, plain.times)
    before = _planted_slide(plain, steps.weights)
    after = _planted_slide(locked, steps.weights)
    assert after.sum() < 0.5 * before.sum()
    # only the legs change, and by a few degrees
    h = plain.skeleton.humanoid
    legs = [h[s + b] for s in ("left", "right") for b in ("UpperLeg", "LowerLeg", "Foot")]
    others = [j for j in range(plain.skeleton.n_joints) if j not in legs]
    np.testing.assert_allclose(locked.local[:, others], plain.local[:, others])
    d = Rotation.from_quat(_xyzw(locked.world()[:, legs[:2]]).reshape(-1, 4)) \
        * Rotation.from_quat(_xyzw(plain.world()[:, legs[:2]]).reshape(-1, 4)).inv()
    assert 0 < np.degrees(d.magnitude()).max() <= rep.max_deg + 1e-6
    assert rep.max_deg < 10.0 and rep.median_deg < 3.0
