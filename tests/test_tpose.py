"""T-pose normalisation, facing, real rigs and motions, humanoid map files.

Poses are built with scipy; what is checked are physical facts (arms horizontal and lateral,
legs vertical, bone twist kept) and the equality of motion between rigs that differ only in
their rest pose, never a transcription of imurig's formulas.
"""

from __future__ import annotations

import re
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import quat as Q
from imurig.errors import RigError
from imurig.io.bvh import read_bvh, write_bvh
from imurig.mapping import retarget
from imurig.rigs import apply_humanoid_map, builtin_rig, humanoid_map_text, load_rig
from imurig.skeleton import Skeleton
from imurig.synth import expected_world_delta, virtual_recording
from imurig.tpose import normalise

from .conftest import imurig_cli as _imurig
from .conftest import shared
from .programs.subjects import full_body_truth

UP, LEFT, FWD = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
ARMS = ("UpperArm", "LowerArm")
LEGS = ("UpperLeg", "LowerLeg")


def _r(q) -> Rotation:
    return Rotation.from_quat(np.asarray(q), scalar_first=True)


def _q(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def _deg(a, b) -> np.ndarray:
    return np.rad2deg((_r(a).inv() * _r(b)).magnitude())


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _reposed(sk: Skeleton, turns: dict[str, Rotation]) -> Skeleton:
    """``sk`` with its rest pose changed: every bone in ``turns`` gets its world rotation
    turned by that rotation (applied root first, children carried along), in scipy."""
    world = [None] * sk.n_joints
    rest = _r(sk.rest_world())
    new = []
    for j, p in enumerate(sk.parents):
        parent = _r(sk.root_parent) if p < 0 else world[p]
        old_parent = _r(sk.root_parent) if p < 0 else rest[p]
        w = parent * old_parent.inv() * rest[j]  # carried along by the parent
        bone = sk.bone_of_joint().get(j)
        if bone in turns:
            w = turns[bone] * w
        world[j] = w
        new.append(_q(parent.inv() * w))
    return replace(sk, rest_local=np.array(new), tpose_correction=None, source=sk.source)


def _a_pose(sk: Skeleton, arm_deg: float, elbow_deg: float = 20.0, leg_deg: float = 8.0):
    """An A-pose of a T-pose rig in the glTF frame (facing +z, left = +x): arms lowered by
    ``arm_deg`` about the forward axis, elbows bent forward, legs spread; all swings (axes
    perpendicular to the bones), so normalising must undo them exactly."""
    fwd = sk.facing()
    left = np.cross(UP, fwd)
    lower = {"left": Rotation.from_rotvec(-np.deg2rad(arm_deg) * fwd),
             "right": Rotation.from_rotvec(np.deg2rad(arm_deg) * fwd)}
    turns = {}
    for side, sign in (("left", 1.0), ("right", -1.0)):
        turns[side + "UpperArm"] = lower[side]
        # the elbow bends forward about up, measured in the lowered arm's world
        bend = Rotation.from_rotvec(sign * np.deg2rad(elbow_deg) * UP)
        turns[side + "LowerArm"] = lower[side] * bend * lower[side].inv()
        turns[side + "UpperLeg"] = Rotation.from_rotvec(sign * np.deg2rad(leg_deg) * fwd)
    assert np.dot(left, LEFT * np.sign(fwd[2])) > 0.99
    return _reposed(sk, turns)


def _descends(sk: Skeleton, j: int, a: int) -> bool:
    while j >= 0:
        j = int(sk.parents[j])
        if j == a:
            return True
    return False


def _dirs(sk: Skeleton, local: np.ndarray) -> dict[str, np.ndarray]:
    """Bone directions of a pose from joint positions: upper/lower arm and leg, hips ->
    head; a bone whose end joint does not hang below it (RobotExpressive's IK-driven feet
    sit under another joint) has no position-defined direction and is left out."""
    pos = sk.positions(local)
    h = sk.humanoid
    out = {"torso": _unit(pos[h["head"]] - pos[h["hips"]])}
    for s in ("left", "right"):
        for a, b in (("UpperArm", "LowerArm"), ("LowerArm", "Hand"),
                     ("UpperLeg", "LowerLeg"), ("LowerLeg", "Foot")):
            if _descends(sk, h[s + b], h[s + a]):
                out[s + a] = _unit(pos[h[s + b]] - pos[h[s + a]])
    return out


def _assert_canonical(sk: Skeleton, tol_deg: float = 1e-6, torso_deg: float = 30.0):
    """The normalised pose is a T-pose: arms horizontal along the character's left/right,
    legs straight down, torso within its tolerance of up (physical facts from positions)."""
    fwd = sk.facing()
    left = _unit(np.cross(UP, fwd)) if sk.frame in ("gltf", "bvh") else None
    d = _dirs(sk, sk.tpose_local())
    cos = np.cos(np.deg2rad(tol_deg))
    for s, sign in (("left", 1.0), ("right", -1.0)):
        for b in ARMS:
            assert np.dot(d[s + b], sign * left) >= cos, (s + b, d[s + b], left)
        for b in LEGS:
            if s + b in d:
                assert np.dot(d[s + b], -UP) >= cos, (s + b, d[s + b])
    assert np.dot(d["torso"], UP) >= np.cos(np.deg2rad(torso_deg))


# --------------------------------------------------------------------------------------------
# A-pose against T-pose
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def full_body():
    t, truth = full_body_truth(rate=30.0)
    return truth, virtual_recording(t, truth, frame="enu", heading_deg=-40.0, seed=3)


@pytest.mark.parametrize("variant", ["a", "b"])
@pytest.mark.parametrize("arm_deg", [27.0, 54.5, 80.0])
def test_a_pose_rig_moves_exactly_like_the_t_pose_rig(variant, arm_deg, full_body):
    """One recording on a T-pose rig and on the same rig bound in an A-pose: every joint
    ends up with the same world rotation and position at every frame; motion relative to
    each rig's T-pose is the same within 0.5° (here: to rounding)."""
    _, rec = full_body
    t_rig = normalise(builtin_rig(variant))
    a_rig = normalise(_a_pose(builtin_rig(variant), arm_deg))
    assert a_rig.rest_pose_kind() in ("A-pose", "arms down")
    # the A-pose really differs: the rest world rotations of the arms are arm_deg apart
    ua = t_rig.humanoid["leftUpperArm"]
    assert _deg(t_rig.rest_world()[ua], a_rig.rest_world()[ua]) == pytest.approx(arm_deg)
    np.testing.assert_array_less(_deg(t_rig.tpose_world(), a_rig.tpose_world()), 1e-6)
    A = retarget(rec, a_rig, heading=-40.0)
    T = retarget(rec, t_rig, heading=-40.0)
    assert _deg(A.world().reshape(-1, 4), T.world().reshape(-1, 4)).max() < 1e-6
    np.testing.assert_allclose(A.positions(), T.positions(), atol=1e-9)
    rel = [_r(anim.world().reshape(-1, 4)) * _r(np.tile(rig.tpose_world(), (anim.n_frames, 1)))
           .inv() for rig, anim in ((a_rig, A), (t_rig, T))]
    assert np.rad2deg((rel[0].inv() * rel[1]).magnitude()).max() < 0.5


@pytest.mark.parametrize("name,arm_deg", [("rpm_brunette-t.glb", 54.5),
                                          ("mixamo_Soldier.glb", 27.0),
                                          ("khronos_RiggedFigure.glb", 40.0)])
def test_a_pose_of_a_real_rig_normalises_back(name, arm_deg, full_body):
    """A real rig re-posed into its T-pose needs no correction any more (idempotence); bound
    in an A-pose made from that, it normalises back and moves the same."""
    _, rec = full_body
    rig = load_rig(shared("assets", "characters", name))
    t_rig = normalise(replace(rig, rest_local=rig.tpose_local(), tpose_correction=None))
    assert _deg(t_rig.tpose_correction, Q.identity(rig.n_joints)).max() < 1e-6
    a_rig = normalise(_a_pose(replace(t_rig, tpose_correction=None), arm_deg))
    assert a_rig.source.tpose.reference_kind != "T-pose"
    np.testing.assert_array_less(_deg(t_rig.tpose_world(), a_rig.tpose_world()), 1e-6)
    A, T = retarget(rec, a_rig, heading=-40.0), retarget(rec, t_rig, heading=-40.0)
    h = list(t_rig.humanoid.values())
    assert _deg(A.world()[:, h].reshape(-1, 4), T.world()[:, h].reshape(-1, 4)).max() < 0.5


def test_arm_moves_as_the_truth_on_an_a_pose_character(full_body):
    """CesiumMan binds in an A-pose (-27°): with the normalisation, the right upper arm's
    direction at every frame is the truth's rotation applied to the canonical T-pose
    direction (the character's right), all computed with scipy."""
    truth, rec = full_body
    rig = load_rig(shared("assets", "characters", "khronos_CesiumMan.glb"))
    assert rig.source.tpose.reference_kind == "A-pose"
    anim = retarget(rec, rig, heading=-40.0)
    pos = anim.positions()
    h = rig.humanoid
    right = -np.cross(UP, rig.facing())
    for a, b in (("rightUpperArm", "rightLowerArm"), ("rightLowerArm", "rightHand")):
        got = _unit(pos[:, h[b]] - pos[:, h[a]])
        delta = _r(expected_world_delta(truth[a], rig.frame, rig.facing()))
        want = delta.apply(right)
        err = np.rad2deg(np.arccos(np.clip(np.sum(got * want, axis=-1), -1, 1)))
        assert err.max() < 0.5, (a, err.max())


def test_bone_twist_is_kept():
    """Corrections are swings: a bone's rotation about its own direction does not change."""
    sk = _a_pose(builtin_rig("b"), 45.0)
    n = normalise(sk)
    h = sk.humanoid["leftUpperArm"]
    d_rest = sk.rest_positions()[sk.humanoid["leftLowerArm"]] - sk.rest_positions()[h]
    c = _r(n.tpose_correction[h])
    axis = c.as_rotvec()
    assert abs(np.dot(_unit(axis), _unit(d_rest))) < 1e-9  # rotation axis ⟂ the bone


# --------------------------------------------------------------------------------------------
# every character
# --------------------------------------------------------------------------------------------
CHARACTERS = {  # file: (kind of the rest pose loaded, arm elevation in degrees, facing z sign)
    "khronos_CesiumMan.glb": ("A-pose", -27.0, 1),
    "khronos_RiggedFigure.glb": ("A-pose", -27.0, 1),
    "mixamo_Soldier.glb": ("T-pose", 0.0, -1),
    "mixamo_Xbot_blender.glb": ("T-pose", 0.0, 1),
    "quaternius_RobotExpressive.glb": ("T-pose", 0.0, 1),
    "rpm_brunette-t.glb": ("A-pose", -54.5, 1),
    "vrm0_sphere.vrm": ("T-pose", 0.0, -1),
}


@pytest.mark.parametrize("name", sorted(CHARACTERS))
def test_every_character_loads_normalised(name):
    kind, elevation, facing_z = CHARACTERS[name]
    rig = load_rig(shared("assets", "characters", name))
    tp = rig.source.tpose
    assert tp.reference_kind == kind
    assert tp.reference_arm_elevation_deg == pytest.approx(elevation, abs=3.0)
    f = rig.facing()
    assert f[2] * facing_z > 0.99 and abs(f[1]) < 1e-9, f
    _assert_canonical(rig)
    # the rig's own rest frames are kept: rest_local is the file's, not the T-pose
    assert np.allclose(rig.rest_local, load_rig(shared("assets", "characters", name),
                                                normalise=False).rest_local)


def test_ready_player_me_bind_a_pose_normalises_to_its_node_t_pose():
    """Ready Player Me's nodes stand in a T-pose, its bind matrices in an A-pose: both
    normalise to the same arm and leg orientations (within 2°: the A-pose also bends the
    wrists and drops the shoulders, which the T-pose keeps as they are)."""
    path = shared("assets", "characters", "rpm_brunette-t.glb")
    bind, node = load_rig(path, rest="bind"), load_rig(path, rest="node")
    assert bind.rest_pose_kind() == "A-pose" and node.rest_pose_kind() == "T-pose"
    d = _deg(bind.tpose_world(), node.tpose_world())
    for s in ("left", "right"):
        for b in ARMS + LEGS:
            assert d[bind.humanoid[s + b]] < 2.0, (s + b, d[bind.humanoid[s + b]])


@pytest.mark.parametrize("name,kind", [("cmu_131_01_walk_3dsmax.bvh", "arms down"),
                                       ("cmu_13_29_jumpingjacks.bvh", "T-pose"),
                                       ("threejs_pirouette_daz.bvh", "T-pose")])
def test_bvh_skeletons_normalise(name, kind):
    rig = load_rig(shared("assets", "motions", name))
    assert rig.source.tpose.reference == "zero pose"
    assert rig.source.tpose.reference_kind == kind
    assert rig.facing()[2] > 0.99
    _assert_canonical(rig)


def test_bandai_uses_frame_0_and_exports_keep_its_offsets(tmp_path, full_body):
    """Bandai's zero pose lies along +x; frame 0 stands. The rig keeps the zero pose as its
    rest (the file's joint frames), frame 0 becomes the reference that is normalised, and a
    BVH written for it has the file's own OFFSETs."""
    path = shared("assets", "motions", "bandai2_raise-up-both-hands_normal_001.bvh")
    rig = load_rig(path)
    assert rig.rest_pose_kind() == "not upright"
    assert rig.source.tpose.reference == "frame 0"
    assert np.allclose(rig.rest_local, Q.identity(rig.n_joints))
    _assert_canonical(rig)
    assert abs(rig.facing()[1]) < 1e-9
    frame0 = read_bvh(path).local[0]
    _assert_canonical(normalise(rig, frame0))
    anim = retarget(full_body[1], rig, heading=-40.0)
    out = write_bvh(anim, tmp_path / "bandai.bvh")
    offsets = [re.findall(r"OFFSET (.*)", p.read_text()) for p in (path, out)]
    got = np.array([list(map(float, s.split())) for s in offsets[1]])
    want = np.array([list(map(float, s.split())) for s in offsets[0]])
    np.testing.assert_allclose(got[1:], want[1:], atol=1e-5)  # the root's is its position


def _floats(g, acc, n: int) -> np.ndarray:
    """A tightly packed float accessor of a GLB, read with numpy."""
    bv = g.bufferViews[acc.bufferView]
    off = (bv.byteOffset or 0) + (acc.byteOffset or 0)
    return np.frombuffer(g.binary_blob(), "<f4", acc.count * n, off).reshape(acc.count, n)


def test_vrma_motion_reads_onto_its_own_skeleton():
    """VRMA clips load as a rig (T-pose node pose) and as motion whose rotations are the
    file's keys (read here with pygltflib directly)."""
    import pygltflib

    from imurig.io.vrma import read_vrma

    for name, bones in (("vrma_test.vrma", 21), ("vrma_idle_loop.vrma", 22)):
        path = shared("assets", "vrma", name)
        rig = load_rig(path)
        assert len(rig.humanoid) == bones and rig.rest_pose_kind() == "T-pose"
        anim = read_vrma(path)
        g = pygltflib.GLTF2().load_binary(str(path))
        ch = next(c for c in g.animations[0].channels if c.target.path == "rotation")
        sampler = g.animations[0].samplers[ch.sampler]
        acc_t, acc_q = g.accessors[sampler.input], g.accessors[sampler.output]
        keys, vals = _floats(g, acc_t, 1)[:, 0], _floats(g, acc_q, 4)
        j = rig.source.nodes.index(ch.target.node)
        idx = np.searchsorted(anim.times, keys)
        assert np.allclose(anim.times[idx], keys)
        assert _deg(anim.local[idx, j], Rotation.from_quat(vals).as_quat(scalar_first=True)
                    ).max() < 1e-4


def test_vrma_motion_retargets_onto_the_soldier():
    """A VRMA idle clip read by virtual sensors and mapped onto the Soldier (which faces -z
    where the clip's skeleton faces +z): each sensored bone's world motion since the T-pose
    is the clip's, turned onto the Soldier's facing."""
    from imurig.io.vrma import read_vrma

    clip = read_vrma(shared("assets", "vrma", "vrma_idle_loop.vrma"))
    sk = clip.skeleton
    bones = ["hips", "chest", "head", "leftUpperArm", "leftLowerArm", "rightUpperArm",
             "rightLowerArm", "leftUpperLeg", "rightLowerLeg"]
    world = _r(clip.world().reshape(-1, 4))
    rest = _r(np.tile(sk.rest_world(), (clip.n_frames, 1)))
    rel = (world * rest.inv()).as_quat(scalar_first=True).reshape(clip.n_frames, -1, 4)
    # the subject stands in the T-pose (the clip's rest) first, then moves
    rel = np.concatenate((np.tile(Q.identity(), (1, sk.n_joints, 1)), rel))
    times = np.concatenate(([clip.times[0] - 0.1], clip.times))
    # clip frame (glTF, facing +z) -> reference frame R (x forward, y left, z up)
    C = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    truth = {b: _q(Rotation.from_matrix(C @ _r(rel[:, sk.humanoid[b]]).as_matrix() @ C.T))
             for b in bones}
    rec = virtual_recording(times, truth, frame="xsens-nwu", heading_deg=25.0, seed=5)
    soldier = load_rig(shared("assets", "characters", "mixamo_Soldier.glb"))
    anim = retarget(rec, soldier, heading=25.0)
    got = _r(anim.world().reshape(-1, 4)) * _r(np.tile(soldier.tpose_world(),
                                                      (anim.n_frames, 1))).inv()
    got = got.as_quat(scalar_first=True).reshape(anim.n_frames, -1, 4)
    for b in bones:
        want = expected_world_delta(truth[b], soldier.frame, soldier.facing())
        assert _deg(got[:, soldier.humanoid[b]], want).max() < 1e-6, b


# --------------------------------------------------------------------------------------------
# unmappable rigs and map files
# --------------------------------------------------------------------------------------------
def _renamed(tmp_path, rename, twist: bool = False) -> tuple:
    """The built-in rig written as BVH with joints renamed by ``rename`` (name -> name);
    ``twist`` adds a leaf joint ``armTwist`` under the left upper arm, so that the upper arm
    has two children and the hierarchy alone cannot tell which one is the forearm."""
    from imurig.animation import Animation

    rig = builtin_rig("a")
    sk = replace(rig, names=[rename.get(n, n) for n in rig.names])
    if twist:
        ua = rig.names.index("leftUpperArm")
        sk = Skeleton(names=list(sk.names) + ["armTwist"], parents=np.append(sk.parents, ua),
                      rest_local=np.vstack((sk.rest_local, Q.identity())),
                      offsets=np.vstack((sk.offsets, [0.1, 0.0, 0.0])), frame=sk.frame,
                      end_sites=sk.end_sites, name="odd")
    path = tmp_path / "odd.bvh"
    write_bvh(Animation(sk, np.zeros(2) + [0, 1 / 30], np.tile(sk.rest_local, (2, 1, 1))), path)
    return rig, path


def test_unrecognisable_rig_lists_its_joints_and_the_map_that_fixes_it(tmp_path):
    rig, path = _renamed(tmp_path, {n: f"bone{i:02d}" for i, n in enumerate(builtin_rig().names)})
    with pytest.raises(RigError) as e:
        load_rig(path)
    text = str(e.value)
    assert "no recognisable humanoid" in text and "odd.bvh" in text
    assert all(f"bone{i:02d}" in text for i in range(rig.n_joints))
    assert "--humanoid-map" in text and "[bones]" in text
    # the map file, completed, makes the rig load
    lines = e.value.map_file.replace('# hips = ""', 'hips = "bone00"')
    for i, n in enumerate(rig.names):
        lines = re.sub(rf'# {n} = "".*', f'{n} = "bone{i:02d}"', lines)
    m = tmp_path / "odd.toml"
    m.write_text(lines)
    fixed = load_rig(path, humanoid_map=m)
    assert fixed.humanoid == {n: i for i, n in enumerate(rig.names)}
    assert fixed.source.tpose.reference_kind == "T-pose"


def test_missing_required_bone_is_named(tmp_path):
    _, path = _renamed(tmp_path, {"leftLowerArm": "thing1", "leftHand": "thing2"}, twist=True)
    with pytest.raises(RigError) as e:
        load_rig(path)
    text = str(e.value)
    assert "humanoid incomplete" in text and "leftLowerArm, leftHand" in text
    assert "thing1" in text and 'leftUpperArm = "leftUpperArm"' in e.value.map_file
    rig = load_rig(path, humanoid_map={"leftLowerArm": "thing1", "leftHand": "thing2"})
    assert rig.names[rig.humanoid["leftHand"]] == "thing2"


def test_map_file_errors(tmp_path):
    rig = builtin_rig("a")
    with pytest.raises(RigError, match="unknown bone 'leftElbow'"):
        apply_humanoid_map(rig, {"leftElbow": "hips"})
    with pytest.raises(RigError, match="no such joint"):
        apply_humanoid_map(rig, {"leftHand": "nope"})
    with pytest.raises(RigError, match="several bones"):
        apply_humanoid_map(rig, {"leftHand": "rightHand"})
    bad = tmp_path / "bad.toml"
    bad.write_text("[bones\n")
    with pytest.raises(RigError, match="not valid TOML"):
        apply_humanoid_map(rig, bad)
    bone_lines = [ln for ln in humanoid_map_text(rig).splitlines() if re.match(r"\w+ = ", ln)]
    assert len(bone_lines) == len(rig.names)


def test_cli_info_reports_the_normalisation_and_writes_a_map(tmp_path):
    r = _imurig("info", shared("assets", "characters", "rpm_brunette-t.glb"))
    assert r.returncode == 0, r.stderr
    assert "rest_pose: A-pose" in r.stdout and "reference_pose: bind pose" in r.stdout
    assert re.search(r"leftUpperArm: 5\d\.\d", r.stdout) and "facing: +z" in r.stdout
    r = _imurig("info", shared("assets", "characters", "mixamo_Soldier.glb"))
    assert "facing: -z" in r.stdout
    _, path = _renamed(tmp_path, {"leftLowerArm": "thing1", "leftHand": "thing2"}, twist=True)
    m = tmp_path / "map.toml"
    r = _imurig("info", path, "--write-humanoid-map", m)
    assert r.returncode == 0 and "missing_required: leftLowerArm, leftHand" in r.stdout
    text = m.read_text().replace('# leftLowerArm = ""', 'leftLowerArm = "thing1"')
    m.write_text(text.replace('# leftHand = ""', 'leftHand = "thing2"'))
    r = _imurig("info", path, "--humanoid-map", m)
    assert "missing_required: -" in r.stdout


def test_cli_retarget_with_a_map_file_and_no_blender_for_fbx(tmp_path):
    from imurig.io.csv import write_recording_csv

    t, truth = full_body_truth(rate=10.0)
    rec = write_recording_csv(virtual_recording(t[:20], {b: q[:20] for b, q in truth.items()},
                                                frame="enu"), tmp_path / "rec.csv")
    _, path = _renamed(tmp_path, {"leftLowerArm": "thing1", "leftHand": "thing2"}, twist=True)
    r = _imurig("retarget", rec, "--rig", path, "-o", tmp_path / "x.bvh")
    assert r.returncode == 2 and "--humanoid-map" in r.stderr
    m = tmp_path / "map.toml"
    m.write_text('[bones]\nleftLowerArm = "thing1"\nleftHand = "thing2"\n')
    r = _imurig("retarget", rec, "--rig", path, "--humanoid-map", m, "--heading", "0",
                "-o", tmp_path / "x.bvh")
    assert r.returncode == 0, r.stderr
    assert "thing2" in (tmp_path / "x.bvh").read_text()
    env_path = tmp_path / "empty"
    env_path.mkdir()
    r = subprocess.run([sys.executable, "-m", "imurig", "retarget", str(rec), "--rig", "a",
                        "--heading", "0", "-o", str(tmp_path / "x.fbx")],
                       capture_output=True, text=True, env={"PATH": str(env_path)})
    assert r.returncode == 2 and "needs Blender" in r.stderr
