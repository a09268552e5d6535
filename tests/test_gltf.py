"""glTF rigs and animations: rest pose from the inverse bind matrices, write/read round trips."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from imurig import quat as Q
from imurig.animation import Animation
from imurig.errors import FormatError, RigError
from imurig.io.gltf import read_gltf_animation, read_gltf_rig, write_glb
from imurig.reports import RigSource
from imurig.skeleton import Skeleton

from .conftest import ASSETS_REASON, SHARED, missing_assets

CHARS = SHARED / "assets" / "characters"
FILES = sorted(CHARS.glob("*")) if CHARS.is_dir() else []
NO_ASSETS = f"{CHARS} not present ({ASSETS_REASON})"
ROBOT = CHARS / "quaternius_RobotExpressive.glb"
SOLDIER = CHARS / "mixamo_Soldier.glb"
COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _needs(path: Path):
    if not path.is_file():
        missing_assets(path)


def _load(path) -> pygltflib.GLTF2:
    return pygltflib.GLTF2().load_binary(str(path))


def _view_bytes(g: pygltflib.GLTF2, view: int) -> bytes:
    bv = g.bufferViews[view]
    start = bv.byteOffset or 0
    return bytes(g.binary_blob()[start:start + bv.byteLength])


def _read(g: pygltflib.GLTF2, index: int) -> np.ndarray:
    """Tightly packed, non-sparse accessors only (enough for the files the tests check)."""
    acc = g.accessors[index]
    bv = g.bufferViews[acc.bufferView]
    dt = np.dtype(COMPONENT[acc.componentType])
    n = NCOMP[acc.type]
    assert bv.byteStride in (None, 0, n * dt.itemsize)
    return np.frombuffer(g.binary_blob(), dt, acc.count * n,
                         (bv.byteOffset or 0) + (acc.byteOffset or 0)).reshape(acc.count, n)


def _node_world(g: pygltflib.GLTF2) -> np.ndarray:
    """World matrices of all nodes, composed independently of imurig (scipy rotations)."""
    local = []
    for n in g.nodes:
        if n.matrix is not None:
            local.append(np.asarray(n.matrix, float).reshape(4, 4).T)
            continue
        M = np.eye(4)
        M[:3, :3] = Rotation.from_quat(n.rotation or [0, 0, 0, 1]).as_matrix() \
            * np.asarray(n.scale or [1, 1, 1], float)
        M[:3, 3] = n.translation or [0, 0, 0]
        local.append(M)
    parent = {c: i for i, n in enumerate(g.nodes) for c in n.children or []}
    world = {}

    def w(i):
        if i not in world:
            world[i] = local[i] if i not in parent else w(parent[i]) @ local[i]
        return world[i]

    return np.array([w(i) for i in range(len(g.nodes))])


def _angle_deg(a, b) -> np.ndarray:
    return np.rad2deg(Q.angle_between(a, b))


def _random_animation(rig: Skeleton, n: int = 10, seed: int = 0, spread: float = 0.4):
    rng = np.random.default_rng(seed)
    delta = Q.from_rotvec(rng.normal(0.0, spread, (n, rig.n_joints, 3)))
    root_t = rig.offsets[0] + rng.normal(0.0, 0.05, (n, 3))
    return Animation(rig, np.arange(n) / 30.0, Q.mul(rig.rest_local[None], delta),
                     root_translation=root_t)


# --------------------------------------------------------------------------------------------
# characters
# --------------------------------------------------------------------------------------------
@pytest.mark.skipif(not FILES, reason=NO_ASSETS)
@pytest.mark.parametrize("path", FILES, ids=[p.name for p in FILES])
def test_character_rest_pose_comes_from_inverse_bind_matrices(path):
    rig = read_gltf_rig(path)
    g = _load(path)
    assert g.skins, f"{path.name} has no skin"
    assert rig.frame == "gltf" and rig.source.kind == "gltf"
    skin = g.skins[rig.source.skin]
    nodes = rig.source.nodes
    assert set(skin.joints) <= set(nodes)
    assert len(set(nodes)) == len(nodes) == rig.n_joints
    ibm = _read(g, skin.inverseBindMatrices).astype(float).reshape(-1, 4, 4).transpose(0, 2, 1)
    world = _node_world(g)
    space = rig.source.bind_space_node  # None: scene space; else the skinned mesh node
    if space is not None:
        assert g.nodes[space].skin == rig.source.skin
    A = np.eye(4) if space is None else world[space]
    bind = A @ np.linalg.inv(ibm)
    # scipy's from_matrix takes a nearly orthogonal matrix as it is; polar-decompose first so
    # that the float32 rounding of the IBMs does not change the reference by ~1e-5 degrees
    expected = Rotation.from_matrix([polar(m)[0] for m in bind[:, :3, :3]])
    rest_world = rig.rest_world()
    got = Rotation.from_quat(rest_world[[nodes.index(n) for n in skin.joints]][:, [1, 2, 3, 0]])
    assert np.rad2deg((expected.inv() * got).magnitude()).max() < 1e-6
    pos = rig.rest_positions()[[nodes.index(n) for n in skin.joints]]
    np.testing.assert_allclose(pos, bind[:, :3, 3], atol=1e-9 * max(1.0, np.abs(pos).max()))
    # the bind pose is reachable by rotating joints: its scale is the node tree's
    s_bind = np.cbrt(np.linalg.det(bind[:, :3, :3]))
    s_node = np.cbrt(np.linalg.det(world[skin.joints][:, :3, :3]))
    np.testing.assert_allclose(s_bind, s_node, rtol=1e-3)
    # the root parent is the root joint's parent node in the node tree
    root = nodes[int(np.nonzero(rig.parents < 0)[0][0])]
    parent = next((i for i, n in enumerate(g.nodes) if root in (n.children or [])), None)
    if parent is not None:
        R = Rotation.from_matrix(world[parent][:3, :3])
        got_rp = Rotation.from_quat(rig.root_parent[[1, 2, 3, 0]])
        assert np.rad2deg((R.inv() * got_rp).magnitude()) < 1e-6
        np.testing.assert_allclose(rig.root_parent_position, world[parent][:3, 3], atol=1e-9)


@pytest.mark.skipif(not FILES, reason=NO_ASSETS)
@pytest.mark.parametrize("name", ["khronos_CesiumMan.glb", "khronos_RiggedFigure.glb",
                                  "vrm0_sphere.vrm"])
def test_bind_pose_equals_node_pose_where_the_exporter_bound_in_the_node_pose(name):
    """These files keep their IBMs relative to the skinned mesh node (Z-up fix-up matrix,
    VRM's -Z facing); read in that space the bind pose is exactly the node pose, upright."""
    _needs(CHARS / name)
    src = read_gltf_rig(CHARS / name).source
    assert src.bind_vs_node_deg < 1e-3
    assert src.bind_vs_node_position < 1e-4
    assert src.bind_space_node is not None


@pytest.mark.parametrize("name", ["quaternius_RobotExpressive.glb", "mixamo_Soldier.glb"])
def test_bind_pose_differs_from_node_pose(name):
    _needs(CHARS / name)
    bind = read_gltf_rig(CHARS / name)
    node = read_gltf_rig(CHARS / name, rest="node")
    assert bind.source.bind_vs_node_deg > 5.0
    assert node.source.rest == "node"
    assert node.source.bind_vs_node_deg == bind.source.bind_vs_node_deg
    g = _load(CHARS / name)
    world = _node_world(g)
    got = Rotation.from_quat(node.rest_world()[:, [1, 2, 3, 0]])
    want = Rotation.from_matrix(world[list(node.source.nodes)][:, :3, :3])
    assert np.rad2deg((want.inv() * got).magnitude()).max() < 1e-6
    diff = _angle_deg(bind.rest_world(), node.rest_world()).max()
    assert diff == pytest.approx(bind.source.bind_vs_node_deg, abs=1e-6)


# upper-arm elevation (degrees above the horizontal) of the bind and node poses, from the
# caveats of shared/assets/SOURCES.txt: Mixamo and Quaternius bind in a T-pose, Ready Player
# Me binds in an A-pose (-54.5) with a T-pose node tree, the Khronos figures stand in -27.
ARM_ELEVATION = {
    "mixamo_Soldier.glb": (0.0, "down"),
    "mixamo_Xbot_blender.glb": (0.0, None),
    "quaternius_RobotExpressive.glb": (0.0, "down"),
    "rpm_brunette-t.glb": (-54.5, 0.0),
    "khronos_CesiumMan.glb": (-27.0, -27.0),
    "khronos_RiggedFigure.glb": (-27.0, -27.0),
    "vrm0_sphere.vrm": (0.0, 0.0),
}


def _pose_facts(rig: Skeleton) -> tuple[float, float]:
    """(arm elevation in degrees, cosine between hips->head and +y) of the rest pose."""
    pos = rig.rest_positions()
    h = rig.humanoid
    arm = pos[h["leftLowerArm"]] - pos[h["leftUpperArm"]]
    up = pos[h["head"]] - pos[h["hips"]]
    return (float(np.degrees(np.arcsin(arm[1] / np.linalg.norm(arm)))),
            float(up[1] / np.linalg.norm(up)))


@pytest.mark.parametrize("name", sorted(ARM_ELEVATION))
def test_bind_pose_is_upright_and_as_documented(name):
    _needs(CHARS / name)
    want_bind, want_node = ARM_ELEVATION[name]
    bind = read_gltf_rig(CHARS / name)
    node = read_gltf_rig(CHARS / name, rest="node")
    if not {"hips", "head", "leftUpperArm", "leftLowerArm"} <= set(bind.humanoid):
        pytest.skip(f"humanoid bones not detected in {name}")
    el, upright = _pose_facts(bind)
    assert upright > 0.9, "the bind pose must stand up along +y"
    assert el == pytest.approx(want_bind, abs=6.0)
    el_node, upright_node = _pose_facts(node)
    assert upright_node > 0.9
    if want_node == "down":
        assert el_node < -40.0
    elif want_node is not None:
        assert el_node == pytest.approx(want_node, abs=6.0)


def test_vrm_humanoid_comes_from_the_extension():
    path = CHARS / "vrm0_sphere.vrm"
    _needs(path)
    rig = read_gltf_rig(path)
    g = pygltflib.GLTF2().load_binary(str(path))
    bones = g.extensions["VRM"]["humanoid"]["humanBones"]
    assert rig.source.vrm == "0.x"
    for b in bones:
        j = rig.humanoid[b["bone"]]
        assert rig.source.nodes[j] == b["node"]


# --------------------------------------------------------------------------------------------
# writing into the original file
# --------------------------------------------------------------------------------------------
def test_write_round_trip_keeps_the_original_and_adds_one_animation(tmp_path):
    _needs(ROBOT)
    rig = read_gltf_rig(ROBOT)
    anim = _random_animation(rig)
    out = write_glb(anim, tmp_path / "robot_anim.glb", keep_mesh=True)
    a, b = _load(ROBOT), _load(out)

    # (i) with keep_mesh, meshes, skins, materials, textures, images, nodes unchanged; their
    # bytes identical (the default's rescaled weights: tests/test_cli.py)
    ja, jb = json.loads(a.gltf_to_json()), json.loads(b.gltf_to_json())
    for what in ("meshes", "skins", "materials", "textures", "images", "samplers", "nodes",
                 "scenes", "extensions"):
        assert ja.get(what) == jb.get(what), what
    assert jb["animations"][:-1] == ja["animations"]
    assert jb["accessors"][:len(ja["accessors"])] == ja["accessors"]
    assert jb["bufferViews"][:len(ja["bufferViews"])] == ja["bufferViews"]
    used = set()
    for m in ja["meshes"]:
        for p in m["primitives"]:
            used.update(p["attributes"].values())
            used.update(v for t in p.get("targets", []) for v in t.values())
            if "indices" in p:
                used.add(p["indices"])
    used.update(s.inverseBindMatrices for s in a.skins if s.inverseBindMatrices is not None)
    for i in sorted(used):
        assert _view_bytes(a, a.accessors[i].bufferView) == \
            _view_bytes(b, b.accessors[i].bufferView), f"accessor {i}"
    for im in a.images:
        if im.bufferView is not None:
            assert _view_bytes(a, im.bufferView) == _view_bytes(b, im.bufferView)
    assert b.buffers[0].byteLength <= len(b.binary_blob()) < b.buffers[0].byteLength + 4
    assert all((v.byteOffset or 0) % 4 == 0 for v in b.bufferViews[len(a.bufferViews):])

    # (ii) exactly one more animation, well formed
    assert len(b.animations) == len(a.animations) + 1
    new = b.animations[-1]
    assert new.name == "imurig"
    t32 = (anim.times - anim.times[0]).astype(np.float32)
    inputs = {s.input for s in new.samplers}
    assert len(inputs) == 1
    inp = b.accessors[inputs.pop()]
    assert inp.min == [float(t32.min())] and inp.max == [float(t32.max())]
    np.testing.assert_array_equal(_read(b, new.samplers[0].input)[:, 0], t32)
    targets = [(c.target.node, c.target.path) for c in new.channels]
    assert len(targets) == len(set(targets)) == rig.n_joints + 1
    assert [n for n, p in targets if p == "rotation"] == list(rig.source.nodes)
    assert [n for n, p in targets if p == "translation"] == [rig.source.nodes[0]]
    for c in new.channels:
        s = new.samplers[c.sampler]
        assert s.interpolation == "LINEAR"
        if c.target.path == "rotation":
            q = _read(b, s.output).astype(float)
            assert q.shape == (anim.n_frames, 4)
            np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
            assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0)  # sign-continuous

    # (iii) read back: local and world rotations as written
    back = read_gltf_animation(out)
    assert back.local.shape == anim.local.shape
    np.testing.assert_allclose(back.times, t32, atol=1e-7)
    assert _angle_deg(back.local, anim.local).max() < 1e-4
    assert _angle_deg(back.skeleton.fk(back.local), rig.fk(anim.local)).max() < 1e-4
    np.testing.assert_allclose(back.root_translation, anim.root_translation, atol=1e-5)
    # the original clips still read the same
    first = read_gltf_animation(ROBOT, animation=0)
    again = read_gltf_animation(out, animation=0)
    np.testing.assert_array_equal(first.local, again.local)


def test_rotation_only_when_asked_or_when_the_root_does_not_move(tmp_path):
    _needs(ROBOT)
    rig = read_gltf_rig(ROBOT)
    anim = _random_animation(rig, n=4)
    still = Animation(rig, anim.times, anim.local)  # root_translation: the rest offset
    for a, kw in ((anim, {"root_motion": False}), (still, {})):
        g = _load(write_glb(a, tmp_path / "rot.glb", name="clip", **kw))
        assert g.animations[-1].name == "clip"
        assert {c.target.path for c in g.animations[-1].channels} == {"rotation"}


def test_written_file_plays_the_rest_pose_as_the_bind_pose(tmp_path):
    """Node rotations = local rotations: writing rest_local puts every joint at its IBM pose."""
    _needs(SOLDIER)
    rig = read_gltf_rig(SOLDIER)
    anim = Animation(rig, np.arange(3) / 30.0, np.repeat(rig.rest_local[None], 3, axis=0))
    out = write_glb(anim, tmp_path / "soldier_rest.glb")
    g = _load(out)
    world = _node_world(g)
    for c in g.animations[-1].channels:
        g.nodes[c.target.node].rotation = _read(g, g.animations[-1].samplers[c.sampler]
                                                .output)[0].astype(float).tolist()
    posed = _node_world(g)[list(rig.source.nodes)]
    assert world.shape[0] == len(g.nodes)
    got = Rotation.from_matrix(posed[:, :3, :3])
    want = Rotation.from_quat(rig.rest_world()[:, [1, 2, 3, 0]])
    assert np.rad2deg((want.inv() * got).magnitude()).max() < 1e-4


# --------------------------------------------------------------------------------------------
# writing a new file for rigs without one
# --------------------------------------------------------------------------------------------
def _chain(frame: str = "gltf") -> Skeleton:
    rng = np.random.default_rng(7)
    rest = Q.from_rotvec(rng.normal(0.0, 0.6, (5, 3)))
    offsets = np.array([[0.0, 1.0, 0.1], [0.0, 0.25, 0.0], [0.02, 0.3, 0.0], [0.0, 0.2, 0.03],
                        [0.0, 0.15, 0.0]])
    return Skeleton(names=["root", "a", "b", "c", "tip"], parents=[-1, 0, 1, 2, 3],
                    rest_local=rest, offsets=offsets, frame=frame,
                    root_parent=Q.from_rotvec(np.array([0.0, 0.3, 0.0])),
                    root_parent_position=np.array([0.5, 0.0, -0.2]),
                    end_sites={4: np.array([0.0, 0.1, 0.0])}, name="chain",
                    source=RigSource(kind="builtin"))


def test_new_file_for_a_builtin_rig(tmp_path):
    rig = _chain()
    anim = _random_animation(rig, seed=3)
    out = write_glb(anim, tmp_path / "chain.glb")
    g = _load(out)
    assert len(g.meshes) == 1 and len(g.skins) == 1 and len(g.animations) == 1
    prim = g.meshes[0].primitives[0]
    pos_acc = g.accessors[prim.attributes.POSITION]
    pos = _read(g, prim.attributes.POSITION)
    assert pos_acc.min == pos.min(axis=0).tolist() and pos_acc.max == pos.max(axis=0).tolist()
    joints = _read(g, prim.attributes.JOINTS_0)
    weights = _read(g, prim.attributes.WEIGHTS_0)
    assert joints.max() < len(g.skins[0].joints)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    nrm = _read(g, prim.attributes.NORMAL).astype(float)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
    idx = _read(g, prim.indices)
    assert idx.max() < len(pos) and idx.size % 3 == 0
    tri = idx.reshape(-1, 3).astype(int)
    p = pos.astype(float)[tri]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert np.all(np.linalg.norm(face, axis=1) > 0)  # no degenerate triangles
    assert np.all(np.sum(face * nrm[tri].sum(axis=1), axis=1) > 0)  # counter-clockwise outside
    for a in (prim.attributes.POSITION, prim.attributes.NORMAL, prim.attributes.JOINTS_0,
              prim.attributes.WEIGHTS_0):
        assert g.bufferViews[g.accessors[a].bufferView].target == pygltflib.ARRAY_BUFFER
    assert g.bufferViews[g.accessors[prim.indices].bufferView].target == \
        pygltflib.ELEMENT_ARRAY_BUFFER
    assert all((v.byteOffset or 0) % 4 == 0 for v in g.bufferViews)
    assert g.buffers[0].byteLength <= len(g.binary_blob()) < g.buffers[0].byteLength + 4
    # IBM x bind world = identity, with the bind world composed from the node tree
    ibm = _read(g, g.skins[0].inverseBindMatrices).astype(float).reshape(-1, 4, 4)
    ibm = ibm.transpose(0, 2, 1)
    world = _node_world(g)[g.skins[0].joints]
    np.testing.assert_allclose(ibm @ world, np.broadcast_to(np.eye(4), ibm.shape), atol=1e-5)
    # round trip
    back = read_gltf_animation(out)
    assert back.skeleton.names == rig.names
    assert _angle_deg(back.local, anim.local).max() < 1e-4
    assert _angle_deg(back.world(), anim.world()).max() < 1e-4
    np.testing.assert_allclose(back.root_translation, anim.root_translation, atol=1e-6)
    np.testing.assert_allclose(back.positions(), anim.positions(), atol=1e-5)
    assert _angle_deg(back.skeleton.rest_world(), rig.rest_world()).max() < 1e-4


def test_gltf_json_output_writes_its_binary_beside_it(tmp_path):
    rig = _chain()
    anim = _random_animation(rig, seed=4)
    out = write_glb(anim, tmp_path / "chain.gltf")
    doc = json.loads(out.read_text())
    assert doc["buffers"][0]["uri"] == "chain.bin"
    data = (tmp_path / "chain.bin").read_bytes()
    assert len(data) == doc["buffers"][0]["byteLength"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.bin", "chain.gltf"]
    back = read_gltf_animation(out)
    assert _angle_deg(back.local, anim.local).max() < 1e-4
    # pygltflib, an independent reader, finds the same key frames in the .bin
    g = pygltflib.GLTF2().load(str(out))
    a = g.animations[-1]
    s = a.samplers[a.channels[0].sampler]
    acc = g.accessors[s.output]
    bv = g.bufferViews[acc.bufferView]
    q = np.frombuffer(data, "<f4", acc.count * 4, (bv.byteOffset or 0)
                      + (acc.byteOffset or 0)).reshape(-1, 4)
    node = g.nodes[a.channels[0].target.node].name
    want = Rotation.from_quat(anim.local[:, rig.names.index(node)], scalar_first=True)
    assert np.rad2deg((want.inv() * Rotation.from_quat(q)).magnitude()).max() < 1e-4


@pytest.mark.parametrize("kind", ["builtin", "gltf"])
def test_other_frames_are_written_as_gltf(tmp_path, kind):
    if kind == "gltf":
        _needs(ROBOT)
        rig = read_gltf_rig(ROBOT)
    else:
        rig = _chain()
    anim = _random_animation(rig, seed=5)
    unity = anim.in_frame("unity")
    assert unity.skeleton.frame == "unity"
    a = _load(write_glb(unity, tmp_path / "unity.glb"))
    b = _load(write_glb(anim.in_frame("gltf"), tmp_path / "gltf.glb"))
    sa, sb = a.animations[-1], b.animations[-1]
    assert [(c.target.node, c.target.path) for c in sa.channels] == \
        [(c.target.node, c.target.path) for c in sb.channels]
    for c, d in zip(sa.channels, sb.channels, strict=True):
        x = _read(a, sa.samplers[c.sampler].output).astype(float)
        y = _read(b, sb.samplers[d.sampler].output).astype(float)
        if c.target.path == "rotation":
            assert _angle_deg(x[:, [3, 0, 1, 2]], y[:, [3, 0, 1, 2]]).max() < 1e-6
        else:
            np.testing.assert_allclose(x, y, atol=1e-6)


def test_animation_selected_by_name_and_missing_channels_keep_rest():
    _needs(ROBOT)
    g = _load(ROBOT)
    names = [a.name for a in g.animations]
    rig = read_gltf_rig(ROBOT)
    anim = read_gltf_animation(ROBOT, rig=rig, animation=names[1])
    assert anim.report.animation == names[1]
    a = g.animations[1]
    moved = {c.target.node for c in a.channels if c.target.path == "rotation"}
    times = np.unique(np.concatenate([_read(g, s.input)[:, 0] for s in a.samplers]))
    np.testing.assert_allclose(anim.times, times.astype(float))
    for j, n in enumerate(rig.source.nodes):
        if n not in moved:
            np.testing.assert_allclose(anim.local[:, j], np.broadcast_to(rig.rest_local[j],
                                                                         anim.local[:, j].shape))


# --------------------------------------------------------------------------------------------
# small hand-made files: closing the hierarchy, errors
# --------------------------------------------------------------------------------------------
def _make_gltf(path: Path, *, skin_joints=(1, 2, 3, 4), skin: bool = True,
               scale_node: int | None = None, scale=(1.0, 1.0, 1.0)) -> Path:
    """An armature node with a 4-node chain; IBMs from the node pose; data embedded."""
    nodes = [{"name": "Armature", "children": [1], "rotation": [0.0, 0.0, 0.0, 1.0]}]
    for i in range(1, 5):
        q = Rotation.from_rotvec([0.1 * i, 0.2, -0.05 * i]).as_quat().tolist()
        nodes.append({"name": f"j{i}", "translation": [0.0, 0.3, 0.01 * i], "rotation": q})
        if i < 4:
            nodes[-1]["children"] = [i + 1]
    if scale_node is not None:
        nodes[scale_node]["scale"] = list(scale)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": nodes}
    if skin:
        g = pygltflib.GLTF2.gltf_from_json(json.dumps(doc))
        world = _node_world(g)
        ibm = np.linalg.inv(world[list(skin_joints)]).transpose(0, 2, 1).astype("<f4")
        data = ibm.tobytes()
        doc.update(
            buffers=[{"byteLength": len(data), "uri": "data:application/octet-stream;base64,"
                      + base64.b64encode(data).decode()}],
            bufferViews=[{"buffer": 0, "byteLength": len(data)}],
            accessors=[{"bufferView": 0, "componentType": 5126, "count": len(skin_joints),
                        "type": "MAT4"}],
            skins=[{"joints": list(skin_joints), "inverseBindMatrices": 0}])
    path.write_text(json.dumps(doc))
    return path


def test_nodes_between_joints_become_joints(tmp_path):
    rig = read_gltf_rig(_make_gltf(tmp_path / "gap.gltf", skin_joints=(1, 3, 4)))
    assert list(rig.source.nodes) == [1, 2, 3, 4]
    assert list(rig.source.extra_joints) == [2]
    assert list(rig.names) == ["j1", "j2", "j3", "j4"]
    assert list(rig.parents) == [-1, 0, 1, 2]
    assert rig.source.bind_vs_node_deg < 1e-4
    assert rig.source.bind_vs_node_position < 1e-6


def test_json_gltf_rig_written_as_glb(tmp_path):
    rig = read_gltf_rig(_make_gltf(tmp_path / "chain.gltf"))
    anim = _random_animation(rig, n=6, seed=9)
    out = write_glb(anim, tmp_path / "chain_anim.glb")
    g = _load(out)
    assert g.buffers[0].uri is None and len(g.skins) == 1 and len(g.animations) == 1
    back = read_gltf_animation(out)
    assert _angle_deg(back.local, anim.local).max() < 1e-4
    np.testing.assert_allclose(back.root_translation, anim.root_translation, atol=1e-6)


def test_random_bytes_raise_format_error(tmp_path):
    path = tmp_path / "noise.glb"
    path.write_bytes(np.random.default_rng(1).bytes(4096))
    with pytest.raises(FormatError) as e:
        read_gltf_rig(path)
    assert "noise.glb" in str(e.value) and e.value.fix


def test_truncated_glb_raises_format_error(tmp_path):
    _needs(ROBOT)
    path = tmp_path / "cut.glb"
    path.write_bytes(ROBOT.read_bytes()[:20000])
    with pytest.raises(FormatError, match="truncated") as e:
        read_gltf_rig(path)
    assert "cut.glb" in str(e.value)


def test_file_without_skin_raises_rig_error(tmp_path):
    path = _make_gltf(tmp_path / "static.gltf", skin=False)
    with pytest.raises(RigError, match="no skin") as e:
        read_gltf_rig(path)
    assert "static.gltf" in str(e.value)


def test_non_uniform_scale_on_an_ancestor_raises_rig_error(tmp_path):
    path = _make_gltf(tmp_path / "squash.gltf", scale_node=0, scale=(1.0, 2.0, 1.0))
    with pytest.raises(RigError, match="non-uniform scale") as e:
        read_gltf_rig(path)
    assert e.value.fix and "Armature" in str(e.value)
    read_gltf_rig(_make_gltf(tmp_path / "big.gltf", scale_node=0, scale=(3.0, 3.0, 3.0)))


def test_the_rig_file_is_parsed_once_in_load_retarget_and_save(tmp_path, monkeypatch):
    """`imurig retarget ... --rig X.glb -o out.glb` parses X's JSON once: the checked document
    travels with the rig to the writer (and the GLB it writes is X plus one animation)."""
    from imurig.cli import main
    from imurig.io import gltf_file

    _needs(SOLDIER)
    from tests.conftest import shared

    trial = shared("data", "opensense_walking_xsens8")
    parsed = []
    real = gltf_file.parse_json

    def counting(text, path, *a, **k):
        parsed.append(Path(path).name)
        return real(text, path, *a, **k)

    monkeypatch.setattr(gltf_file, "parse_json", counting)
    out = tmp_path / "walk.glb"
    assert main(["retarget", str(trial / "IMUData"), "--map",
                 str(trial / "myIMUMappings.xml"), "--rig", str(SOLDIER),
                 "--heading", "pelvis:+z", "-q", "-o", str(out)]) == 0
    assert parsed == [SOLDIER.name]
    a, b = _load(SOLDIER), _load(out)
    assert len(b.animations) == len(a.animations) + 1 and len(b.nodes) == len(a.nodes)
