"""Exports opened by the real programs: Blender 3.4's stock BVH and glTF importers, three.js'
GLTFLoader + AnimationMixer in headless Chromium, and the Khronos glTF validator.

Every subject of :mod:`.subjects` is animated from one synthetic recording and written as GLB
and BVH; each program loads the files and reports bone orientations (and positions) at
sampled times, which must agree with imurig's own forward kinematics within 0.5° for every
humanoid bone. The references are converted with scipy from the animation's world rotations;
nothing of imurig's writers or readers is used to build them. A program that is not installed
skips its tests with the reason (CI installs them: .ci/install.d).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from ..conftest import AXES_BY_HAND, REPO
from .subjects import SUBJECTS, available, export

HERE = Path(__file__).resolve().parent
TOL_DEG = 0.5
POS_TOL = 1e-3  # of the rig's height, for humanoid bone positions relative to the hips
NAMES = list(SUBJECTS)
NODE_MODULES = REPO / "node_modules"
# Blender's embedded Python must find Debian's packages, not a venv's (DESIGN.md section 4)
BLENDER_ENV = {**os.environ, "PATH": "/usr/bin:/bin"}


def _rot(q_wxyz) -> Rotation:
    return Rotation.from_quat(np.asarray(q_wxyz), scalar_first=True)


def _to_frame(r: Rotation, C: np.ndarray) -> Rotation:
    """The same physical rotations written in the axes of a frame with basis change C."""
    return Rotation.from_matrix(C @ r.as_matrix() @ C.T)


def _basis(to: str, frm: str) -> np.ndarray:
    """C_to,frm from the hand-written axes in conftest (rows: the frame's axes in R)."""
    return np.array(AXES_BY_HAND[to], float) @ np.array(AXES_BY_HAND[frm], float).T


def _deg(a: Rotation, b: Rotation) -> np.ndarray:
    return np.rad2deg((a.inv() * b).magnitude())


@pytest.fixture(scope="session")
def exports(tmp_path_factory):
    out = tmp_path_factory.mktemp("program-exports")
    names = available()
    if not names:
        pytest.skip("no subjects: ../shared/assets missing")
    return {n: export(n, out) for n in names}


def _need(name, exports):
    if name not in exports:
        pytest.skip(f"subject {name} needs ../shared/assets")
    return exports[name]


def _height(e) -> float:
    pos = e.anim.skeleton.rest_positions()
    return float(np.ptp(pos, axis=0).max())


def _played_positions(e, kind: str) -> np.ndarray:
    """Joint positions (K, J, 3) in the rig's frame that a player shows for the sampled
    frames: imurig's local rotations on the bone offsets the file plays with. A BVH plays
    the OFFSETs imurig wrote (the rig's rest offsets); a GLB the node translations of its
    node tree, which some files' inverse bind matrices do not match (RobotExpressive's
    differ by 1% of its height), so those come from the file's node pose."""
    from imurig.io.gltf import read_gltf_rig

    local = e.anim.local[e.sample]
    if kind == "bvh":
        return e.anim.positions()[e.sample]
    return read_gltf_rig(e.glb, rest="node").positions(local)


def _from_hips(e, p: np.ndarray) -> np.ndarray:
    """Humanoid bone positions (K, B, 3) relative to the hips, from joint positions (K, J, 3).
    The hips' own translation is left out where a program keeps whatever translation the
    file's first clip left on the root (Blender, docs/programs.md)."""
    h = e.anim.skeleton.humanoid
    return p[:, list(h.values())] - p[:, h["hips"]][:, None]


def _humanoid_positions(e, p: np.ndarray) -> np.ndarray:
    return p[:, list(e.anim.skeleton.humanoid.values())]


# --------------------------------------------------------------------------------------------
# Blender
# --------------------------------------------------------------------------------------------
def _blender() -> str:
    exe = shutil.which("blender", path=BLENDER_ENV["PATH"])
    if exe is None:
        pytest.skip("blender not installed (CI: .ci/install.d/10-blender.sh installs Debian's "
                    "blender and python3-numpy)")
    return exe


def run_blender(exports: dict, work: Path, timeout: float = 600) -> dict:
    """One headless Blender run importing each export's GLB (its ``imurig`` action) and BVH
    (``exports``: name -> an object with ``glb``, ``bvh``, ``times`` and ``anim``); results
    keyed by (name, "glb" | "bvh")."""
    exe = _blender()
    keys, jobs = [], []
    for n, e in exports.items():
        keys += [(n, "glb"), (n, "bvh")]
        jobs.append({"file": str(e.glb), "kind": "glb", "times": e.times.tolist(),
                     "action": "imurig"})
        jobs.append({"file": str(e.bvh), "kind": "bvh", "times": e.times.tolist(),
                     "fps": e.anim.fps})
    (work / "jobs.json").write_text(json.dumps(jobs))
    cmd = [exe, "-b", "--factory-startup", "--python-exit-code", "1", "-P",
           str(HERE / "blender_dump.py"), "--", str(work / "jobs.json"), str(work / "out.json")]
    r = subprocess.run(cmd, env=BLENDER_ENV, cwd=work, capture_output=True, text=True,
                       timeout=timeout)
    assert r.returncode == 0, f"blender failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return dict(zip(keys, json.loads((work / "out.json").read_text()), strict=True))


@pytest.fixture(scope="session")
def blender(exports, tmp_path_factory):
    """One headless Blender run importing every file; results keyed by (subject, kind)."""
    return run_blender(exports, tmp_path_factory.mktemp("blender"))


def _blender_rest_offset(e) -> Rotation:
    """Blender's glTF importer takes the root joint's rest from its node pose and every
    other joint's relative to it from the inverse bind matrices (io_scene_gltf2
    ``pick_bind_pose``), so its rest is imurig's bind pose turned by
    ``G = q_node(root) ⊗ q_bind(root)*`` (identity where the two poses agree at the root)."""
    from imurig.io.gltf import read_gltf_rig

    bind = read_gltf_rig(e.glb)
    node = read_gltf_rig(e.glb, rest="node")
    root = int(np.nonzero(bind.parents < 0)[0][0])
    return _rot(node.rest_world()[root]) * _rot(bind.rest_world()[root]).inv()


def _blender_errors(e, res, kind):
    """Max angle (deg) per humanoid bone between Blender's world rotation since its rest and
    imurig's, and max head position error relative to the rig's height."""
    assert res["ok"], res.get("error")
    sk = e.anim.skeleton
    C = _basis("blender", sk.frame)
    A = np.asarray(res["armature_world"])
    rest_offset = _blender_rest_offset(e) if kind == "glb" else Rotation.identity()
    ang = {}
    pos_imurig = _from_hips(e, _played_positions(e, kind) @ C.T)
    pos_blender = np.empty((len(e.sample), sk.n_joints, 3))
    for j, nm in enumerate(sk.names):
        name = nm if kind == "glb" else "_".join(nm.split())
        pos_blender[:, j] = (A @ np.asarray(res["pose"][name]))[:, :3, 3]
    pos_blender = _from_hips(e, pos_blender)
    for bone, j in sk.humanoid.items():
        name = sk.names[j] if kind == "glb" else "_".join(sk.names[j].split())
        assert name in res["rest"], f"Blender has no bone {name!r}: {res['bones']}"
        rest = Rotation.from_matrix(polar((A @ np.asarray(res["rest"][name]))[:3, :3])[0])
        M = A @ np.asarray(res["pose"][name])  # (K, 4, 4) world
        pose = Rotation.from_matrix([polar(m[:3, :3])[0] for m in M])
        got = pose * rest.inv()
        want = _to_frame(_rot(e.world[e.sample, j]) * _rot(e.rest_world[j]).inv()
                         * rest_offset.inv(), C)
        ang[bone] = float(_deg(want, got).max())
    return ang, float(np.abs(pos_blender - pos_imurig).max()) / _height(e)


@pytest.mark.parametrize("kind", ["glb", "bvh"])
@pytest.mark.parametrize("name", NAMES)
def test_blender_imports_the_export_and_poses_every_humanoid_bone(name, kind, exports,
                                                                  blender, record_property):
    e = _need(name, exports)
    ang, pos = _blender_errors(e, blender[(name, kind)], kind)
    worst = max(ang, key=ang.get)
    record_property("max_deg", ang[worst])
    assert ang[worst] <= TOL_DEG, f"{name}.{kind}: {worst} off by {ang[worst]:.3f}° in Blender"
    if kind == "glb" and _other_clips_move_joints(e):
        return  # Blender keeps their translations on channels our clip does not key
    assert pos <= POS_TOL, f"{name}.{kind}: joint positions off by {pos:.2e} x height"


def _other_clips_move_joints(e) -> bool:
    """Whether the file's own clips key translation or scale on a joint. After import
    Blender has evaluated the first clip, and switching to ours leaves those values on every
    channel ours does not key (three.js, following glTF, falls back to the node's default)."""
    import pygltflib

    g = pygltflib.GLTF2.load(str(e.glb))
    joints = set(e.anim.skeleton.source.nodes)
    return any(c.target.node in joints and c.target.path in ("translation", "scale")
               for a in g.animations if a.name != "imurig" for c in a.channels)


# --------------------------------------------------------------------------------------------
# three.js
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def three(exports, tmp_path_factory):
    node = shutil.which("node")
    chromium = os.environ.get("CHROMIUM", "/usr/bin/chromium")
    if node is None:
        pytest.skip("node not installed")
    if not Path(chromium).exists():
        pytest.skip(f"{chromium} not installed (CI: .ci/install.d/20-chromium.sh)")
    for mod in ("three", "playwright-core"):
        if not (NODE_MODULES / mod).exists():
            pytest.skip(f"node_modules/{mod} missing (CI: npm install, .ci/install.d/30-npm.sh)")
    work = tmp_path_factory.mktemp("three")
    names = list(exports)
    jobs = [{"file": str(exports[n].glb), "clip": "imurig", "times": exports[n].times.tolist()}
            for n in names]
    (work / "jobs.json").write_text(json.dumps(jobs))
    r = subprocess.run([node, str(HERE / "three_probe.mjs"), str(work / "jobs.json"),
                        str(work / "out.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"three.js probe failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return dict(zip(names, json.loads((work / "out.json").read_text()), strict=True))


def _node_of_joint(e) -> list[int]:
    """glTF node index of every joint of the exported file."""
    sk = e.anim.skeleton
    if sk.source.kind == "gltf":
        return list(sk.source.nodes)
    return [1 + j for j in range(sk.n_joints)]  # new documents: node 0 is the armature


@pytest.mark.parametrize("name", NAMES)
def test_threejs_plays_the_export_with_the_same_bone_world_rotations(name, exports, three,
                                                                     record_property):
    e = _need(name, exports)
    res = three[name]
    assert res["ok"], res
    sk = e.anim.skeleton
    nodes = _node_of_joint(e)
    pos_imurig = _humanoid_positions(e, _played_positions(e, "glb"))
    pos_three = _humanoid_positions(
        e, np.stack([res["positions"][str(n)] for n in nodes], axis=1))
    pos = float(np.abs(pos_three - pos_imurig).max())
    ang = {}
    for bone, j in sk.humanoid.items():
        got = Rotation.from_quat(res["nodes"][str(nodes[j])])  # x, y, z, w
        ang[bone] = float(_deg(_rot(e.world[e.sample, j]), got).max())
    worst = max(ang, key=ang.get)
    record_property("max_deg", ang[worst])
    assert ang[worst] <= TOL_DEG, f"{name}: {worst} off by {ang[worst]:.3f}° in three.js"
    assert pos / _height(e) <= POS_TOL, f"{name}: positions off by {pos:.2e}"


# --------------------------------------------------------------------------------------------
# glTF validator
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def validator(exports, tmp_path_factory):
    node = shutil.which("node")
    if node is None or not (NODE_MODULES / "gltf-validator").exists():
        pytest.skip("node or node_modules/gltf-validator missing (CI: npm install)")
    from imurig.io.gltf import write_glb

    files = {n: e.glb for n, e in exports.items()}
    for n, spec in SUBJECTS.items():
        if n in exports and isinstance(spec, Path) and spec.suffix.lower() in (".glb", ".vrm"):
            files["input:" + n] = spec
            files["kept:" + n] = write_glb(exports[n].anim, exports[n].glb.with_name(
                n + "-kept.glb"), keep_mesh=True)
    keys = list(files)
    r = subprocess.run([node, str(HERE / "validate.mjs"), *map(str, files.values())],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return dict(zip(keys, json.loads(r.stdout), strict=True))


def _codes(report, key) -> dict[str, int]:
    out: dict[str, int] = {}
    for m in report[key]:
        out[m["code"]] = out.get(m["code"], 0) + 1
    return out


@pytest.mark.parametrize("name", NAMES)
def test_validator_finds_no_error(name, exports, validator, record_property):
    """Every exported GLB: 0 errors, and no warning the input did not have. RobotExpressive
    (weights summing to 1.07) and the VRM sphere (normals of length 100) bring errors of
    their own, which the default export rescales away (docs/programs.md)."""
    _need(name, exports)
    rep = validator[name]
    record_property("errors", rep["numErrors"])
    assert rep["numErrors"] == 0, rep["errors"][:5]
    inp = validator.get("input:" + name)
    if inp is None:  # a file imurig built from scratch
        assert rep["numWarnings"] == 0, rep["warnings"]
        return
    assert _codes(rep, "warnings") == _codes(inp, "warnings"), rep["warnings"][:5]


@pytest.mark.parametrize("name", [n for n, s in SUBJECTS.items() if isinstance(s, Path)
                                  and s.suffix.lower() in (".glb", ".vrm")])
def test_keep_mesh_keeps_exactly_the_characters_own_errors(name, exports, validator):
    """write_glb(..., keep_mesh=True) adds no error and no warning and fixes none: the
    export has exactly the input's codes (752 weight errors on RobotExpressive, 1984 normal
    errors on the VRM sphere stay)."""
    _need(name, exports)
    rep, inp = validator["kept:" + name], validator["input:" + name]
    assert _codes(rep, "errors") == _codes(inp, "errors"), rep["errors"][:5]
    assert _codes(rep, "warnings") == _codes(inp, "warnings"), rep["warnings"][:5]


def _float_accessor(g, i: int) -> np.ndarray:
    acc = g.accessors[i]
    bv = g.bufferViews[acc.bufferView]
    n = {"VEC3": 3, "VEC4": 4}[acc.type]
    assert acc.componentType == 5126 and bv.byteStride in (None, 0, 4 * n)
    off = (bv.byteOffset or 0) + (acc.byteOffset or 0)
    return np.frombuffer(g.binary_blob(), "<f4", acc.count * n, off).reshape(acc.count, n)


@pytest.mark.parametrize("name,attr", [("vrm-sphere", "NORMAL"),
                                       ("robot-expressive", "WEIGHTS_0")])
def test_repair_rescales_only_what_is_off(name, attr, exports, validator):
    """The default export's repaired attribute is the original scaled per vertex: unit
    normals pointing the same way, weights in the same proportions summing to 1 (read back
    with numpy)."""
    import pygltflib

    e = _need(name, exports)
    orig = pygltflib.GLTF2().load_binary(str(SUBJECTS[name]))
    fixed = pygltflib.GLTF2().load_binary(str(e.glb))
    changed = 0
    for m0, m1 in zip(orig.meshes, fixed.meshes, strict=True):
        for p0, p1 in zip(m0.primitives, m1.primitives, strict=True):
            i0, i1 = getattr(p0.attributes, attr), getattr(p1.attributes, attr)
            if i0 is None:
                continue
            a, b = _float_accessor(orig, i0), _float_accessor(fixed, i1)
            scale = np.linalg.norm(a, axis=1) if attr == "NORMAL" else a.sum(axis=1)
            np.testing.assert_allclose(b * scale[:, None], a, rtol=1e-5, atol=1e-6)
            size = np.linalg.norm(b, axis=1) if attr == "NORMAL" else b.sum(axis=1)
            np.testing.assert_allclose(size, 1.0, atol=1e-6)
            changed += i0 != i1
    assert changed > 0
