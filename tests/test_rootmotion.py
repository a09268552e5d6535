"""Root motion from the legs and the pose of free limbs, on the packaged walking recording
(eight real Xsens sensors on the pelvis, torso, thighs, shanks and feet)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from imurig.errors import MappingError
from imurig.freelimbs import ARM_DOWN_DEG, ELBOW_BEND_DEG
from imurig.mapping import retarget
from imurig.recording import Recording, read_recording
from imurig.rigs import builtin_rig
from imurig.rootmotion import RootMotion, contact_points, foot_geometry, root_motion

WALK = Path(__file__).resolve().parents[1] / "src" / "imurig" / "samples" / "files" / "walking"


@pytest.fixture(scope="module")
def walk():
    return read_recording(WALK / "IMUData", sensor_map=WALK / "myIMUMappings.xml")


@pytest.fixture(scope="module")
def walked(walk):
    return retarget(walk, builtin_rig("a"), heading="pelvis:+z")


def _up(anim):
    return foot_geometry(anim.skeleton).up


def test_the_online_class_frame_by_frame_gives_the_offline_take(walk, walked):
    sk = walked.skeleton
    rm = RootMotion(sk)
    assert rm.latency_frames == 0
    one = np.array([rm.step(walked.local[i], walked.times[i]).root_translation[0]
                    for i in range(walked.n_frames)])
    np.testing.assert_allclose(one, walked.root_translation, atol=1e-12)
    rt, _, _ = root_motion(sk, walked.local, walked.times, chunk=97)  # chunks of any size
    np.testing.assert_allclose(rt, walked.root_translation, atol=1e-12)


def test_the_walking_sample_walks_on_its_floor(walked):
    rep = walked.report.root_motion
    assert rep.mode == "legs"
    geo = foot_geometry(walked.skeleton)
    up = geo.up
    pos = walked.positions()  # the skeleton's own forward kinematics with the root moved
    hips = pos[:, walked.skeleton.humanoid["hips"]]
    path = np.diff(hips, axis=0)
    path = path - np.outer(path @ up, up)
    travelled = np.linalg.norm(path, axis=-1).sum()
    assert travelled > 4 * geo.leg_length  # 13 s: standing, then several strides
    assert rep.stride_length is not None and 1.0 < rep.stride_length / geo.leg_length < 2.0
    # no foot joint ever goes below the floor (the floor is the lowest foot point at rest)
    feet = [j for b, j in walked.skeleton.humanoid.items() if b.endswith(("Foot", "Toes"))]
    assert (pos[:, feet] @ up).min() >= geo.floor - 1e-9
    # the contact points from the animation's own positions: the lowest is on the floor
    P = contact_points(walked.skeleton, geo, walked.local)
    rest_root = walked.skeleton.positions(walked.local)[:, geo.root]
    P = P + (pos[:, geo.root] - rest_root)[:, None]
    np.testing.assert_allclose((P @ up).min(axis=1), geo.floor, atol=1e-9)


def test_a_planted_point_does_not_slide(walked):
    sk = walked.skeleton
    geo = foot_geometry(sk)
    _, _, steps = root_motion(sk, walked.local, walked.times)
    pos = walked.positions()
    P = contact_points(sk, geo, walked.local) \
        + (pos[:, geo.root] - sk.positions(walked.local)[:, geo.root])[:, None]
    up = geo.up
    H = P - (P @ up)[..., None] * up
    w = steps.weights[1:]
    moved = H[1:] - H[:-1]  # each point's horizontal motion in the world, frame to frame
    contact = w.sum(axis=1) > 0
    assert contact.mean() > 0.9  # a walk: a foot is on the floor almost always
    # foot locking: the contacts' weighted mean does not move in the world, a flat foot (heel
    # and ball down) counted by its pivot, the point between them that moves least relative
    # to the body (the root)
    root = pos[:, geo.root] - (pos[:, geo.root] @ up)[:, None] * up
    rel = moved - np.diff(root, axis=0)[:, None]
    pivot = moved.copy()
    for side in (0, 1):
        ks = np.nonzero((geo.side == side) & geo.on_foot)[0]  # heel and ball
        flat = (w[:, ks] > 0).all(axis=1)
        a, b = moved[:, ks[0]], moved[:, ks[1]]
        d = b - a
        ra = rel[:, ks[0]]
        lam = np.clip(-np.sum(ra * d, -1) / np.maximum(np.sum(d * d, -1), 1e-300), 0.0, 1.0)
        p = a + lam[:, None] * d
        for k in ks:
            pivot[flat, k] = p[flat]
    locked = np.einsum("nk,nkc->nc", w, pivot)[contact] / w.sum(axis=1)[contact, None]
    assert np.abs(locked).max() < 1e-9 * geo.leg_length
    # and a point planted alone stays where it is
    alone = (w > 0).sum(axis=1) == 1
    k = np.argmax(w, axis=1)
    slide = np.linalg.norm(moved[np.arange(len(k)), k], axis=-1)[alone]
    assert alone.sum() > 10 and slide.max() < 1e-9 * geo.leg_length


def test_without_leg_sensors_the_root_stays_and_the_report_says_why(walk):
    keep = [k for k, s in enumerate(walk.sensors) if walk.bones.get(s) in ("hips", "spine",
                                                                           "chest",
                                                                           "upperChest")]
    rec = Recording(times=walk.times, sensors=[walk.sensors[k] for k in keep],
                    q_GS=walk.q_GS[:, keep], frame=walk.frame,
                    bones={walk.sensors[k]: walk.bones[walk.sensors[k]] for k in keep})
    rig = builtin_rig("a")
    anim = retarget(rec, rig, heading="pelvis:+z")
    rep = anim.report.root_motion
    assert rep.mode == "fixed" and "leftUpperLeg" in rep.why
    assert "leftUpperLeg" in rep.lines()[0]
    root = int(np.nonzero(rig.parents < 0)[0][0])
    np.testing.assert_array_equal(anim.root_translation, np.tile(rig.offsets[root],
                                                                 (anim.n_frames, 1)))
    with pytest.raises(MappingError, match="thighs and shanks"):
        retarget(rec, rig, heading="pelvis:+z", root="legs")


def test_root_fixed_and_tpose_limbs_are_the_old_output(walk, walked):
    old = retarget(walk, builtin_rig("a"), heading="pelvis:+z", root="fixed",
                   free_limbs="tpose")
    rig = old.skeleton
    root = int(np.nonzero(rig.parents < 0)[0][0])
    np.testing.assert_array_equal(old.root_translation, np.tile(rig.offsets[root],
                                                                (old.n_frames, 1)))
    # the free arms held in the T-pose: their local rotations are the T-pose's
    j = rig.humanoid["leftLowerArm"]
    np.testing.assert_allclose(np.abs(np.sum(old.local[:, j] * rig.tpose_local()[j], -1)), 1,
                               atol=1e-12)
    # the driven bones move the same whatever the free limbs do
    driven = [rig.humanoid[v["bone"]] for v in walked.report.sensors.values()]
    w_new, w_old = walked.world()[:, driven], old.world()[:, driven]
    np.testing.assert_allclose(np.abs(np.sum(w_new * w_old, -1)), 1.0, atol=1e-12)


def test_free_arms_hang_at_the_sides_with_the_elbows_bent(walked):
    sk = walked.skeleton
    up = _up(walked)
    pos = walked.positions()[0]
    h = sk.humanoid
    for side in ("left", "right"):
        upper = pos[h[side + "LowerArm"]] - pos[h[side + "UpperArm"]]
        fore = pos[h[side + "Hand"]] - pos[h[side + "LowerArm"]]
        below = np.degrees(np.arcsin(-upper @ up / np.linalg.norm(upper)))
        bend = np.degrees(np.arccos(upper @ fore / np.linalg.norm(upper) / np.linalg.norm(fore)))
        assert below == pytest.approx(ARM_DOWN_DEG, abs=0.5)
        assert bend == pytest.approx(ELBOW_BEND_DEG, abs=0.5)
        # the hand hangs beside the hips, on its own side
        assert (pos[h[side + "Hand"]] - pos[h["hips"]]) @ up < 0
    assert walked.report.free_limbs["pose"] == "arms hanging"


@pytest.mark.parametrize("ext", [".bvh", ".glb", ".csv"])
def test_the_moving_root_survives_the_file(walked, tmp_path, ext):
    from imurig.evaluate import load_animation

    out = walked.save(tmp_path / f"walk{ext}")
    back = load_animation(out, rig="a" if ext == ".csv" else None)
    hips = walked.skeleton.humanoid["hips"]
    a = walked.positions()[:, hips]
    b = back.positions()[:, back.skeleton.humanoid["hips"]]
    if ext == ".bvh":  # read in the BVH's own frame (the same axes as glTF's) and units
        assert back.skeleton.frame in ("bvh", "gltf")
    travelled = np.linalg.norm(a - a[0], axis=-1).max()
    assert travelled > 1.0
    # the hips' path read back from the file is the one written, to the file's precision
    np.testing.assert_allclose(b - b[0], a - a[0], atol=1e-4 * travelled)


def test_evaluate_judges_root_motion_from_the_command_line(tmp_path, run_cli):
    clip = Path(__file__).resolve().parents[1] / "src" / "imurig" / "samples" / "files" \
        / "jumping_jacks.bvh"
    rec, truth, anim, js = (tmp_path / n for n in ("jj.csv", "truth.bvh", "jj.glb", "e.json"))
    r = run_cli("synth", str(clip), "--seed", "2", "--truth-out", str(truth), "-o", str(rec))
    assert r.returncode == 0, r.stderr
    # synth says how to judge it: from the clip's start, after the T-pose lead and its blend
    then = next(x for x in r.stdout.splitlines() if x.startswith("then: imurig evaluate"))
    start = float(then.split("--root-from")[1].split()[0])
    from imurig.io.bvh import read_bvh

    full, own = read_bvh(truth), read_bvh(clip)
    np.testing.assert_allclose(start, full.times[full.n_frames - own.n_frames], atol=1e-4)
    r = run_cli("retarget", str(rec), "--rig", "a", "--heading", "0", "--tpose", "0:1", "-o",
                str(anim))
    assert r.returncode == 0, r.stderr
    assert "root motion from the legs" in r.stdout
    r = run_cli("evaluate", str(anim), "--truth", str(truth), "--root-from", f"{start:g}",
                "--json", str(js))
    assert r.returncode == 0, r.stderr
    assert "root motion: hips path error" in r.stdout
    d = json.loads(js.read_text())["root_motion"]
    assert d["below_floor_max_cm"] <= 1.0 and d["stances"] > 0
    assert d["path_error_pct"] >= 0 and d["skate_median_cm"] >= 0


def test_a_squat_lowers_the_hips_and_keeps_the_feet_on_the_floor():
    from scipy.spatial.transform import Rotation

    rig = builtin_rig("a")  # glTF frame: y up, the character faces +z, +x is its left
    h = rig.humanoid
    n = 121
    bend = np.deg2rad(60.0) * np.sin(np.linspace(0, np.pi, n))  # down to 60° and back up
    local = np.repeat(rig.tpose_local()[None], n, axis=0)
    thigh = Rotation.from_rotvec(np.outer(-bend, [1.0, 0, 0]))  # knees forward (+z)
    shank = Rotation.from_rotvec(np.outer(2 * bend, [1.0, 0, 0]))  # shins back
    foot = Rotation.from_rotvec(np.outer(-bend, [1.0, 0, 0]))  # soles flat again
    for side in ("left", "right"):
        for b, r in (("UpperLeg", thigh), ("LowerLeg", shank), ("Foot", foot)):
            j = h[side + b]
            local[:, j] = (r * Rotation.from_quat(local[:, j], scalar_first=True)).as_quat(
                scalar_first=True)
    times = np.arange(n) / 60.0
    rt, rep, steps = root_motion(rig, local, times)
    up = np.array([0.0, 1.0, 0.0])
    hips = rig.positions(local, rt)[:, h["hips"]] @ up
    # the rig's rest pose is its T-pose with identity rotations: the hip -> ankle vector is
    # the thigh's offset turned by the thigh's bend plus the shin's turned by the knee's net
    knee, ankle = np.array(rig.offsets[h["leftLowerLeg"]]), np.array(rig.offsets[h["leftFoot"]])
    height = -(thigh.apply(knee) + (thigh * shank).apply(ankle)) @ up
    drop = height[0] - height
    np.testing.assert_allclose(hips[0] - hips, drop, atol=1e-9)
    assert rep.flight_frames == 0  # a slow squat is no jump
    geo = foot_geometry(rig)
    P = contact_points(rig, geo, local) + (rt - rt[0])[:, None]
    np.testing.assert_allclose((P @ up).min(axis=1), geo.floor, atol=1e-9)
    # the planted feet do not move while the hips go down and forward over them (the
    # knees go forward with the hips)
    H = P[:, geo.on_foot] - (P[:, geo.on_foot] @ up)[..., None] * up
    assert np.abs(H - H[:1]).max() < 1e-9


def test_relaxed_free_arms_of_an_a_pose_rig_take_its_rest_pose(walk):
    from imurig.rigs import load_rig

    rig = load_rig(WALK.parent / "CesiumMan.glb")
    assert rig.rest_pose_kind() == "A-pose"
    anim = retarget(walk, rig, heading="pelvis:+z")
    assert "A-pose" in anim.report.free_limbs["pose"]
    for b in ("leftUpperArm", "rightLowerArm"):
        j = rig.humanoid[b]
        np.testing.assert_allclose(np.abs(np.sum(anim.local[:, j] * rig.rest_local[j], -1)),
                                   1.0, atol=1e-9)
    tpose = retarget(walk, rig, heading="pelvis:+z", free_limbs="tpose")
    j = rig.humanoid["leftUpperArm"]
    assert np.abs(np.sum(tpose.local[0, j] * rig.rest_local[j])) < 1 - 1e-3  # a T, not rest


def test_synth_keeps_the_truths_root_path(tmp_path, run_cli):
    from imurig.io.bvh import read_bvh

    clip = WALK.parent / "jumping_jacks.bvh"
    truth = tmp_path / "truth.bvh"
    r = run_cli("synth", str(clip), "--truth-out", str(truth), "-o", str(tmp_path / "r.csv"))
    assert r.returncode == 0, r.stderr
    a, b = read_bvh(clip), read_bvh(truth)
    lead = b.n_frames - a.n_frames  # the T-pose and blend prepended
    assert lead > 0
    np.testing.assert_allclose(b.root_translation[lead:], a.root_translation, atol=1e-4)
    np.testing.assert_allclose(b.root_translation[:lead], a.root_translation[:1].repeat(lead, 0),
                               atol=1e-4)


def test_a_frame_of_nan_moves_nothing_and_is_forgotten(walked):
    sk = walked.skeleton
    rm, clean = RootMotion(sk), RootMotion(sk)
    bad = walked.local[50].copy()
    bad[sk.humanoid["leftLowerLeg"]] = np.nan
    out = []
    for i in range(100):
        out.append(rm.step(walked.local[i], walked.times[i]).root_translation[0])
        if i == 50:
            held = rm.step(bad, walked.times[i] + 1e-3).root_translation[0]
            np.testing.assert_array_equal(held, out[-1])
            rm.step(walked.local[i], np.nan)
    ref = clean.step(walked.local[:100], walked.times[:100]).root_translation
    np.testing.assert_allclose(np.array(out), ref, atol=1e-12)


def test_pelvis_thighs_and_shanks_are_enough(walk, walked):
    keep = [k for k, s in enumerate(walk.sensors) if not walk.bones.get(s, "").endswith("Foot")]
    assert len(keep) == len(walk.sensors) - 2
    rec = Recording(times=walk.times, sensors=[walk.sensors[k] for k in keep],
                    q_GS=walk.q_GS[:, keep], frame=walk.frame,
                    bones={walk.sensors[k]: walk.bones[walk.sensors[k]] for k in keep})
    anim = retarget(rec, builtin_rig("a"), heading="pelvis:+z", root="legs")
    rep, full = anim.report.root_motion, walked.report.root_motion
    assert rep.mode == "legs"
    # the feet follow the shanks rigidly: the walk is the same within a tenth
    assert rep.distance == pytest.approx(full.distance, rel=0.1)
    assert rep.stride_length == pytest.approx(full.stride_length, rel=0.1)


def test_a_toes_joint_short_of_the_ball_puts_the_ball_along_the_foot():
    # CesiumMan's toes joint sits 8 % of a leg ahead of its heel (its mid-foot); a human's
    # ball is 15 % (rootmotion.BALL_MIN): the ball goes that far along the foot, on the floor,
    # in the toes' direction. Rig b's toes lie beyond that and keep their own point.
    from imurig.rigs import load_rig
    from imurig.rootmotion import BALL_MIN

    for rig, moved in ((load_rig(WALK.parent / "CesiumMan.glb"), True), (builtin_rig("b"), False)):
        geo = foot_geometry(rig)
        up = geo.up
        pos = rig.positions(rig.tpose_local())
        P = contact_points(rig, geo, rig.tpose_local())  # (K, 3) in W, the root at rest
        for s in ("left", "right"):
            heel = P[geo.labels.index(f"{s} heel")]
            ball = P[geo.labels.index(f"{s} ball")]
            toe = pos[rig.humanoid[s + "Toes"]]
            toe_floor = toe - (toe @ up - geo.floor) * up
            np.testing.assert_allclose([heel @ up, ball @ up], geo.floor, atol=1e-12)
            own = np.linalg.norm(toe_floor - heel)
            assert (own < BALL_MIN * geo.leg_length) == moved, (rig.name, own / geo.leg_length)
            if moved:
                np.testing.assert_allclose(np.linalg.norm(ball - heel),
                                           BALL_MIN * geo.leg_length, rtol=1e-12)
                np.testing.assert_allclose(np.cross(ball - heel, toe_floor - heel), 0.0,
                                           atol=1e-12)
                assert (ball - heel) @ (toe_floor - heel) > 0
            else:
                np.testing.assert_allclose(ball, toe_floor, atol=1e-12)


def test_a_kneel_puts_the_knees_on_the_floor_not_through_it():
    from scipy.spatial.transform import Rotation

    from imurig.rootmotion import KNEE_RADIUS

    rig = builtin_rig("a")  # glTF frame: y up, the character faces +z, +x is its left
    h = rig.humanoid
    n = 241
    # down onto both knees (shins back to horizontal, the feet pointed behind), held, and up
    s = np.clip(1.6 * np.sin(np.linspace(0, np.pi, n)), 0, 1)
    local = np.repeat(rig.tpose_local()[None], n, axis=0)
    shank = Rotation.from_rotvec(np.outer(s * np.pi / 2, [1.0, 0, 0]))
    foot = Rotation.from_rotvec(np.outer(s * 0.4 * np.pi, [1.0, 0, 0]))
    for side in ("left", "right"):
        for b, r in (("LowerLeg", shank), ("Foot", foot)):
            j = h[side + b]
            local[:, j] = (r * Rotation.from_quat(local[:, j], scalar_first=True)).as_quat(
                scalar_first=True)
    times = np.arange(n) / 60.0
    rt, rep, steps = root_motion(rig, local, times)
    geo = foot_geometry(rig)
    up = geo.up
    pos = rig.positions(local, rt)
    rest = rig.positions(rig.tpose_local())
    P = contact_points(rig, geo, local) + (pos[:, geo.root] - rig.positions(local)[:, geo.root]
                                           )[:, None]
    # nothing goes through the floor, the lowest point is on it
    np.testing.assert_allclose((P @ up).min(axis=1), geo.floor, atol=1e-9)
    knelt = np.nonzero(s == 1.0)[0]
    r = KNEE_RADIUS * geo.leg_length
    for side in ("left", "right"):
        knee = pos[knelt, h[side + "LowerLeg"]] @ up
        np.testing.assert_allclose(knee, geo.floor + r, atol=1e-9)  # its front on the floor
    # the hips come down to the thigh's length above the knees (the thighs stay vertical)
    thigh = (rest[h["leftUpperLeg"]] - rest[h["leftLowerLeg"]]) @ up
    np.testing.assert_allclose(pos[knelt, h["leftUpperLeg"]] @ up, geo.floor + r + thigh,
                               atol=1e-9)
    assert rep.stances["left knee"] >= 1 and rep.flight_frames == 0
    assert any("knee" in line for line in rep.lines())
