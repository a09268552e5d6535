"""The mapper against truth built independently with scipy (no imurig rotation code)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imurig.errors import MappingError
from imurig.mapping import retarget
from imurig.recording import Recording
from imurig.rigs import builtin_rig
from imurig.skeleton import Skeleton

from .conftest import AXES_BY_HAND as AXES

EARTH = ["xsens-nwu", "enu", "ned"]
TARGET = ["unity", "unreal", "blender", "gltf", "opensim"]
# a small humanoid in the reference frame: name, parent, position (x fwd, y left, z up)
BODY = [
    ("hips", None, (0, 0, 1.0)), ("spine", "hips", (0, 0, 1.15)),
    ("chest", "spine", (0, 0, 1.3)), ("neck", "chest", (0, 0, 1.5)),
    ("head", "neck", (0, 0, 1.6)),
    ("leftUpperArm", "chest", (0, 0.18, 1.45)), ("leftLowerArm", "leftUpperArm", (0, 0.45, 1.45)),
    ("leftHand", "leftLowerArm", (0, 0.7, 1.45)),
    ("rightUpperArm", "chest", (0, -0.18, 1.45)),
    ("rightLowerArm", "rightUpperArm", (0, -0.45, 1.45)),
    ("rightHand", "rightLowerArm", (0, -0.7, 1.45)),
    ("leftUpperLeg", "hips", (0, 0.09, 0.95)), ("leftLowerLeg", "leftUpperLeg", (0, 0.09, 0.5)),
    ("leftFoot", "leftLowerLeg", (0, 0.09, 0.08)),
    ("rightUpperLeg", "hips", (0, -0.09, 0.95)),
    ("rightLowerLeg", "rightUpperLeg", (0, -0.09, 0.5)),
    ("rightFoot", "rightLowerLeg", (0, -0.09, 0.08)),
]
SENSORED = ["hips", "rightUpperArm", "rightLowerArm", "rightHand", "leftUpperLeg",
            "leftLowerLeg"]


def q(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def random_rig(frame: str, seed: int) -> Skeleton:
    """The BODY humanoid in `frame` with random rest world rotations (random local axes)."""
    rng = np.random.default_rng(seed)
    C = np.array(AXES[frame], float)
    names = [n for n, _, _ in BODY]
    parents = [-1 if p is None else names.index(p) for _, p, _ in BODY]
    pos = np.array([p for _, _, p in BODY], float) @ C.T
    world = Rotation.random(len(names), random_state=rng)
    local, offs = [], []
    for j, p in enumerate(parents):
        pw = Rotation.identity() if p < 0 else world[p]
        local.append(q(pw.inv() * world[j]))
        offs.append(pw.inv().apply(pos[j] - (0 if p < 0 else pos[p])))
    return Skeleton(names, parents, np.array(local), np.array(offs), frame=frame,
                    humanoid={n: i for i, n in enumerate(names)})


def scenario(G: str, heading_deg: float, seed: int, n: int = 40):
    """Truth D (n, S) world rotations relative to the T-pose (the first is the T-pose) in the
    reference frame, and the recording the sensors would give."""
    rng = np.random.default_rng(seed)
    D = Rotation.random(n * len(SENSORED), random_state=rng)
    D = Rotation.from_quat(np.where(np.arange(n)[:, None, None] == 0, [0, 0, 0, 1],
                                    D.as_quat().reshape(n, len(SENSORED), 4)).reshape(-1, 4))
    mount = Rotation.random(len(SENSORED), random_state=rng)
    C = np.array(AXES[G], float)
    Y = Rotation.from_euler("z", -heading_deg, degrees=True)  # compass: clockwise from above
    world_G = Rotation.from_matrix(C @ (Y * D * Y.inv()).as_matrix() @ C.T)
    q_GS = q(world_G * Rotation.concatenate([mount] * n)).reshape(n, len(SENSORED), 4)
    rec = Recording(times=np.arange(n) / 60.0, sensors=list(SENSORED), q_GS=q_GS, frame=G,
                    bones={s: s for s in SENSORED})
    # pelvis axis (sensor coordinates) pointing forward at the T-pose
    fwd_G = C @ Y.apply([1.0, 0, 0])
    axis_S = Rotation.from_quat(q_GS[0, 0], scalar_first=True).inv().apply(fwd_G)
    return D.as_matrix().reshape(n, len(SENSORED), 3, 3), rec, axis_S


def max_error_deg(anim, D, W):
    """Largest angle between the animation's world motion since rest and C_WR D C_WRᵀ."""
    sk = anim.skeleton
    world = Rotation.from_quat(anim.world().reshape(-1, 4), scalar_first=True)
    world = world.as_matrix().reshape(anim.n_frames, sk.n_joints, 3, 3)
    rest = Rotation.from_quat(sk.rest_world(), scalar_first=True).as_matrix()
    C = np.array(AXES[W], float)
    err = 0.0
    for k, b in enumerate(SENSORED):
        j = sk.humanoid[b]
        got = world[:, j] @ rest[j].T
        exp = C @ D[:, k] @ C.T
        rel = Rotation.from_matrix(np.swapaxes(exp, -1, -2) @ got)
        err = max(err, rel.magnitude().max())
    return np.rad2deg(err)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(G=st.sampled_from(EARTH), W=st.sampled_from(TARGET),
       heading=st.floats(-180, 180), seed=st.integers(0, 2**31 - 1),
       by_axis=st.booleans(), convert=st.booleans())
def test_world_motion_equals_truth(G, W, heading, seed, by_axis, convert):
    D, rec, axis = scenario(G, heading, seed)
    if convert:  # rig authored in glTF, output asked in W
        rig, kw = random_rig("gltf", seed + 1), {"target_frame": W}
    else:
        rig, kw = random_rig(W, seed + 1), {}
    h = "hips:{:.17g},{:.17g},{:.17g}".format(*axis) if by_axis else heading
    anim = retarget(rec, rig, heading=h, **kw)
    assert anim.skeleton.frame == W
    assert max_error_deg(anim, D, W) < 1e-6


@settings(max_examples=20, deadline=None)
@given(G=st.sampled_from(EARTH), heading=st.floats(-180, 180), seed=st.integers(0, 2**31 - 1))
def test_both_builtin_rigs_move_the_same(G, heading, seed):
    D, rec, _ = scenario(G, heading, seed)
    a = retarget(rec, builtin_rig("a"), heading=heading)
    b = retarget(rec, builtin_rig("b"), heading=heading)
    # the local rotations differ completely, the world motion does not
    assert np.abs(a.local - b.local).max() > 0.1
    wa = Rotation.from_quat(a.world_relative_to_rest().reshape(-1, 4), scalar_first=True)
    wb = Rotation.from_quat(b.world_relative_to_rest().reshape(-1, 4), scalar_first=True)
    assert np.rad2deg((wa.inv() * wb).magnitude().max()) < 1e-6
    assert max_error_deg(a, D, "gltf") < 1e-6


def test_unsensored_joints_follow_their_parent():
    D, rec, _ = scenario("enu", 30.0, 5)
    rig = builtin_rig("b")
    anim = retarget(rec, rig, heading=30.0, free_limbs="tpose")  # the T-pose of before
    for name in ("spine", "chest", "head", "leftUpperArm", "rightFoot"):
        j = rig.humanoid[name]
        np.testing.assert_allclose(np.abs(np.sum(anim.local[:, j] * rig.rest_local[j], -1)),
                                   1.0, atol=1e-12)


def test_interpolated_spine_lies_between_pelvis_and_chest():
    n = 30
    turn = Rotation.from_euler("z", np.linspace(0, 80, n)[:, None], degrees=True)
    bones = ["hips", "upperChest"]
    q_GS = np.stack([q(Rotation.identity(n)), q(turn)], axis=1)
    rec = Recording(np.arange(n) / 30, bones, q_GS, frame="xsens-nwu",
                    bones={b: b for b in bones})
    anim = retarget(rec, builtin_rig("a"), heading=0.0, interpolate=True)
    rel = Rotation.from_quat(anim.world_relative_to_rest()[-1], scalar_first=True)
    sk = anim.skeleton
    ang = rel.magnitude()
    assert ang[sk.humanoid["hips"]] < 1e-9
    assert np.rad2deg(ang[sk.humanoid["upperChest"]]) == pytest.approx(80, abs=1e-9)
    s, c = np.rad2deg(ang[sk.humanoid["spine"]]), np.rad2deg(ang[sk.humanoid["chest"]])
    assert 0 < s < c < 80


def test_missing_samples_hold_the_last_pose():
    D, rec, _ = scenario("xsens-nwu", 0.0, 9)
    q = rec.q_GS.copy()
    q[10:15, 1] = np.nan
    rec = rec.with_q_GS(q)
    anim = retarget(rec, builtin_rig("a"), heading=0.0)
    j = anim.skeleton.humanoid["rightUpperArm"]
    w = anim.world()
    for t in range(10, 15):
        assert np.abs(np.dot(w[t, j], w[9, j])) > 1 - 1e-12
    assert anim.report.sensors["rightUpperArm"]["held_samples"] == 5


def test_tpose_window_is_averaged():
    n = 50
    rng = np.random.default_rng(1)
    still = Rotation.from_rotvec(np.deg2rad(0.5) * rng.normal(size=(n, 3)))
    mount = Rotation.random(random_state=2)
    rec = Recording(np.arange(n) / 50, ["hips"], q(still * mount)[:, None], frame="enu",
                    bones={"hips": "hips"})
    a0 = retarget(rec, builtin_rig("a"), heading=0.0, tpose=(0, 1))
    mean = (still * mount).mean() * mount.inv()  # the T-pose the window stands for
    exp = still * mean.inv()
    got = Rotation.from_quat(a0.world_relative_to_rest()[:, 0], scalar_first=True)
    C = np.array(AXES["gltf"]) @ np.array(AXES["enu"]).T
    exp_W = Rotation.from_matrix(C @ exp.as_matrix() @ C.T)
    assert np.rad2deg((exp_W.inv() * got).magnitude().max()) < 1e-6


def test_heading_needs_a_pelvis_sensor():
    D, rec, _ = scenario("enu", 0.0, 3)
    rec = rec.with_bones({s: b for s, b in rec.bones.items() if s != "hips"})
    with pytest.raises(MappingError, match="heading needs a sensor on 'hips'") as e:
        retarget(rec, builtin_rig("a"), heading="pelvis:+x")
    assert "--heading DEG" in str(e.value)


def test_vertical_heading_axis_is_refused():
    D, rec, axis = scenario("enu", 0.0, 3)
    up_S = Rotation.from_quat(rec.q_GS[0, 0], scalar_first=True).inv().apply([0, 0, 1])
    with pytest.raises(MappingError, match="from horizontal"):
        retarget(rec, builtin_rig("a"), heading="pelvis:{},{},{}".format(*up_S))


def test_tpose_from_a_separate_calibration_recording():
    D, rec, _ = scenario("ned", 75.0, 21)
    calib = Recording(rec.times[:1], rec.sensors, rec.q_GS[:1], frame="ned", bones=rec.bones)
    trial = Recording(rec.times[1:], rec.sensors, rec.q_GS[1:], frame="ned", bones=rec.bones)
    anim = retarget(trial, builtin_rig("b"), heading=75.0, tpose=calib)
    assert max_error_deg(anim, D[1:], "gltf") < 1e-6
    # the calibration may be written in another earth frame
    C = np.array(AXES["enu"]) @ np.array(AXES["ned"]).T
    calib_enu = Recording(calib.times, calib.sensors, q(Rotation.from_matrix(
        C @ Rotation.from_quat(calib.q_GS[0], scalar_first=True).as_matrix() @ C.T))[None],
        frame="enu", bones=rec.bones)
    anim = retarget(trial, builtin_rig("a"), heading=75.0, tpose=(calib_enu, 0.0))
    assert max_error_deg(anim, D[1:], "gltf") < 1e-6
