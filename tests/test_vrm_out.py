"""VRM, glTF (JSON + .bin) and VRM Animation outputs.

* ``.vrm``: the character's VRM extension (0.x and 1.0) and every byte of its buffers kept,
  the animation added, no validator error; refused with the fix for a rig that is no VRM; a
  VRM written as ``.glb`` is told it is one.
* ``.gltf``: JSON and a ``.bin`` beside it, the ``.bin`` never replacing an input.
* ``.vrma``: written without a rig onto the normalised humanoid, read back with the same
  rotations (scipy), the same motion whatever rig it was mapped onto, no validator error,
  ``imurig info`` shows its tracks.

The files are parsed here with ``struct``/``json`` and pygltflib, not with imurig's reader, and
rotations compared with scipy.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import ImuRigError
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.samples import FILES

from .conftest import REPO, SHARED
from .programs.subjects import HEADING_DEG, recording
from .vrm_files import read_glb as _glb
from .vrm_files import vrm1_sphere

SPHERE = FILES / "sphere.vrm"  # VRM 0.x, CC0, shipped; tests/vrm_files makes a 1.0 one of it
SOLDIER = SHARED / "assets" / "characters" / "mixamo_Soldier.glb"
VALIDATOR = REPO / "tests" / "programs" / "validate.mjs"
VRM_KEYS = ("VRM", "VRMC_vrm", "VRMC_springBone", "VRMC_node_constraint")


def _vrm1(tmp_path) -> Path:
    return vrm1_sphere(tmp_path / "sphere-1.0.vrm")


def _animation(rig):
    return retarget(recording(), rig, heading=HEADING_DEG)


def _validate(*files) -> list[dict]:
    node = shutil.which("node")
    if node is None or not (REPO / "node_modules" / "gltf-validator").exists():
        pytest.skip("node or node_modules/gltf-validator missing (CI: npm ci)")
    r = subprocess.run([node, str(VALIDATOR), *map(str, files)], cwd=REPO, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout)


def _deg(a_wxyz, b_wxyz) -> np.ndarray:
    a = Rotation.from_quat(np.reshape(a_wxyz, (-1, 4)), scalar_first=True)
    b = Rotation.from_quat(np.reshape(b_wxyz, (-1, 4)), scalar_first=True)
    return np.rad2deg((a.inv() * b).magnitude())


# --------------------------------------------------------------------------------------------
# .vrm
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vrm_outputs(tmp_path_factory):
    """(input, output, animation) per VRM version, written with Animation.save."""
    tmp = tmp_path_factory.mktemp("vrm")
    out = {}
    for version, src in (("0.x", SPHERE), ("1.0", _vrm1(tmp))):
        rig = load_rig(src)
        anim = _animation(rig)
        out[version] = (src, anim.save(tmp / f"out-{version}.vrm", keep_mesh=True), anim)
    return out


@pytest.mark.parametrize("version", ["0.x", "1.0"])
def test_vrm_output_keeps_the_vrm_extension_and_every_byte(version, vrm_outputs):
    src, out, anim = vrm_outputs[version]
    js_in, bin_in = _glb(src)
    js_out, bin_out = _glb(out)
    kept = [k for k in VRM_KEYS if k in js_in["extensions"]]
    assert kept and kept[0] == ("VRM" if version == "0.x" else "VRMC_vrm")
    for k in kept:  # meta, humanoid, expressions, look-at, first person, spring bones
        assert js_out["extensions"][k] == js_in["extensions"][k], k
    assert js_out["extensionsUsed"] == js_in["extensionsUsed"]
    for key in ("nodes", "skins", "meshes", "materials", "scenes"):
        assert js_out.get(key) == js_in.get(key), key
    # every buffer view of the character (mesh, morph targets, bind matrices) byte for byte
    for i, bv in enumerate(js_in["bufferViews"]):
        o, n = bv.get("byteOffset", 0), bv["byteLength"]
        ob = js_out["bufferViews"][i]
        assert ob == bv
        assert bin_out[o:o + n] == bin_in[o:o + n], f"bufferViews[{i}]"
    # the animation added: a rotation channel on every humanoid bone's node, keyed as mapped
    a = js_out["animations"][-1]
    assert a["name"] == "imurig" and len(js_out.get("animations", [])) == \
        len(js_in.get("animations", [])) + 1
    rig = anim.skeleton
    nodes = rig.source.nodes
    by_node = {c["target"]["node"]: c for c in a["channels"] if c["target"]["path"] == "rotation"}
    for bone, j in rig.humanoid.items():
        ch = by_node[nodes[j]]
        acc = js_out["accessors"][a["samplers"][ch["sampler"]]["output"]]
        bv = js_out["bufferViews"][acc["bufferView"]]
        q = np.frombuffer(bin_out, "<f4", acc["count"] * 4,
                          bv.get("byteOffset", 0) + acc.get("byteOffset", 0)).reshape(-1, 4)
        got = Rotation.from_quat(q.astype(float))  # x, y, z, w
        want = Rotation.from_quat(anim.local[:, j], scalar_first=True)
        assert np.rad2deg((want.inv() * got).magnitude()).max() < 1e-3, bone


def test_vrm_outputs_have_no_validator_error(vrm_outputs, tmp_path):
    """Written with the default repair: the sphere's own normals of length 100 (errors in the
    input) are rescaled, and nothing else is reported as an error."""
    files = []
    for version, (_, _, anim) in vrm_outputs.items():
        files.append(anim.save(tmp_path / f"default-{version}.vrm"))
    for rep in _validate(*files):
        assert rep["numErrors"] == 0, (rep["file"], rep["errors"][:5])


def test_vrm_output_of_a_rig_that_is_no_vrm_is_refused_with_the_fix(tmp_path, run_cli):
    rec = tmp_path / "rec.csv"
    r = run_cli("synth", FILES / "jumping_jacks.bvh", "--duration", "2", "-o", rec, "-q")
    assert r.returncode == 0, r.stderr
    r = run_cli("retarget", rec, "--rig", "a", "-o", tmp_path / "out.vrm")
    assert r.returncode == 2
    assert "is not a VRM character" in r.stderr and "fix:" in r.stderr
    assert ".vrma" in r.stderr and ".glb" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out.vrm").exists()
    with pytest.raises(ImuRigError, match="not a VRM character"):
        _animation(load_rig("a")).save(tmp_path / "lib.vrm")
    assert not (tmp_path / "lib.vrm").exists()


def test_a_vrm_written_as_glb_is_told_it_is_a_vrm(tmp_path, run_cli):
    rec = tmp_path / "rec.csv"
    assert run_cli("synth", FILES / "jumping_jacks.bvh", "--duration", "2", "-o", rec,
                   "-q").returncode == 0
    r = run_cli("retarget", rec, "--rig", SPHERE, "-o", tmp_path / "out.glb")
    assert r.returncode == 0, r.stderr
    assert "out.glb is a VRM 0.x character" in r.stderr and "-o out.vrm" in r.stderr
    assert "VRM" in _glb(tmp_path / "out.glb")[0]["extensions"]
    r = run_cli("retarget", rec, "--rig", "a", "-o", tmp_path / "plain.glb")
    assert r.returncode == 0 and "VRM" not in r.stderr


# --------------------------------------------------------------------------------------------
# .gltf + .bin
# --------------------------------------------------------------------------------------------
def test_gltf_output_writes_json_and_bin_and_leaves_no_temporary_file(tmp_path, run_cli):
    import pygltflib

    rec = tmp_path / "rec.csv"
    assert run_cli("synth", FILES / "jumping_jacks.bvh", "--duration", "2", "-o", rec,
                   "-q").returncode == 0
    r = run_cli("retarget", rec, "--rig", SPHERE, "-o", tmp_path / "out" / "walk.gltf")
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "out"
    assert sorted(p.name for p in folder.iterdir()) == ["walk.bin", "walk.gltf"]
    js = json.loads((folder / "walk.gltf").read_text())
    assert js["buffers"][0] == {"byteLength": (folder / "walk.bin").stat().st_size,
                                "uri": "walk.bin"}
    assert js["extensions"]["VRM"] == _glb(SPHERE)[0]["extensions"]["VRM"]
    g = pygltflib.GLTF2().load(str(folder / "walk.gltf"))  # an independent reader
    assert g.animations[-1].name == "imurig"
    rep = _validate(folder / "walk.gltf")[0]  # the validator reads walk.bin beside it
    assert rep["numErrors"] == 0, rep["errors"][:5]


def test_gltf_output_never_replaces_an_input_with_its_bin(tmp_path, run_cli):
    rec = tmp_path / "rec.csv"
    assert run_cli("synth", FILES / "jumping_jacks.bvh", "--duration", "2", "-o", rec,
                   "-q").returncode == 0
    # the command: walk.bin is an input (here the sensor map), so -o walk.gltf is refused
    keep = tmp_path / "walk.bin"
    keep.write_bytes(b"precious")
    r = run_cli("retarget", rec, "--rig", "a", "--map", keep, "-o", tmp_path / "walk.gltf")
    assert r.returncode == 2 and "walk.bin" in r.stderr and "fix:" in r.stderr, r.stderr
    assert keep.read_bytes() == b"precious" and not (tmp_path / "walk.gltf").exists()
    # the library: a .gltf character's own .bin, reached through a link, is left alone
    char = _animation(load_rig("a")).save(tmp_path / "char.gltf")
    before = (tmp_path / "char.bin").read_bytes()
    (tmp_path / "other.bin").symlink_to(tmp_path / "char.bin")
    with pytest.raises(ImuRigError, match="refusing to overwrite the input file"):
        _animation(load_rig(char)).save(tmp_path / "other.gltf")
    assert (tmp_path / "char.bin").read_bytes() == before
    assert not (tmp_path / "other.gltf").exists()


def test_a_gltf_whose_bin_cannot_be_written_leaves_no_json(tmp_path):
    """The .bin is written first: when it fails (here its name is a folder) there is no
    .gltf naming a binary that is not there, and the error names the file and the fix."""
    (tmp_path / "walk.bin").mkdir()
    with pytest.raises(ImuRigError, match="folder") as e:
        _animation(load_rig("a")).save(tmp_path / "walk.gltf")
    assert e.value.fix
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.bin"]


# --------------------------------------------------------------------------------------------
# .vrma
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def vrma(tmp_path_factory):
    """A recording and the VRM Animation the command writes from it without --rig."""
    from .conftest import imurig_cli

    tmp = tmp_path_factory.mktemp("vrma")
    rec = tmp / "rec.csv"
    r = imurig_cli("synth", FILES / "jumping_jacks.bvh", "--duration", "3", "-o", rec, "-q")
    assert r.returncode == 0, r.stderr
    out = tmp / "take.vrma"
    r = imurig_cli("retarget", rec, "--heading", "0", "--tpose", "0:1", "-o", out)
    assert r.returncode == 0, r.stderr
    return rec, out


def test_vrma_needs_no_rig_and_reads_back_with_the_same_rotations(vrma):
    """Our reader gets back, per humanoid bone, the world motion since the T-pose of the
    animation the command mapped (the same recording onto the normalised humanoid, built-in
    a: rest rotations identity, facing +z)."""
    from imurig.io.vrma import read_vrma
    from imurig.recording import read_recording

    rec, out = vrma
    anim = retarget(read_recording(rec), load_rig("a"), heading="0", tpose="0:1")
    back = read_vrma(out)
    assert back.n_frames == anim.n_frames
    np.testing.assert_allclose(back.times, anim.times - anim.times[0], atol=1e-5)
    sk = anim.skeleton
    W, W_T = anim.world(), sk.tpose_world()
    bw = back.world()
    assert set(back.skeleton.humanoid) == set(sk.humanoid)
    for bone, j in sk.humanoid.items():
        want = Rotation.from_quat(W[:, j], scalar_first=True) * \
            Rotation.from_quat(W_T[j], scalar_first=True).inv()
        got = Rotation.from_quat(bw[:, back.skeleton.humanoid[bone]], scalar_first=True)
        assert np.rad2deg((want.inv() * got).magnitude()).max() < 1e-3, bone
    assert back.driven_bones == anim.driven_bones
    # the file: no mesh, no skin, one node per bone at rest rotation identity
    js, _ = _glb(out)
    assert "meshes" not in js and "skins" not in js
    assert js["extensionsUsed"] == ["VRMC_vrm_animation"]
    ext = js["extensions"]["VRMC_vrm_animation"]
    assert ext["specVersion"] == "1.0"
    assert {js["nodes"][v["node"]]["name"] for v in ext["humanoid"]["humanBones"].values()} \
        == set(sk.humanoid)
    assert all("rotation" not in n for n in js["nodes"])


def test_vrma_is_the_same_motion_whatever_rig_it_was_mapped_onto(tmp_path):
    """Built-in a (joint frames the world's) and b (every joint frame turned), CesiumMan (an
    A-pose rig without shoulders or upper chest) and the Soldier when ../shared is there: the
    same normalised motion (facing +z) in every file, each from its rig's T-pose."""
    from imurig.io.vrma import read_vrma

    rigs = {"a": load_rig("a"), "b": load_rig("b"),
            "cesium-man": load_rig(FILES / "CesiumMan.glb")}  # A-pose, no shoulders, Z-up root
    if SOLDIER.exists():
        rigs["soldier"] = load_rig(SOLDIER)
    files = {n: _animation(r).save(tmp_path / f"{n}.vrma") for n, r in rigs.items()}
    ref = read_vrma(files["a"])
    for n, f in files.items():
        back = read_vrma(f)
        for bone in _animation(rigs["a"]).driven_bones:
            d = _deg(ref.world()[:, ref.skeleton.humanoid[bone]],
                     back.world()[:, back.skeleton.humanoid[bone]])
            assert d.max() < 0.01, (n, bone, d.max())


def test_vrma_of_a_vrm_is_its_motion_from_its_own_rest_turned_to_face_plus_z(tmp_path):
    """The sphere faces -z and its rest pose is its VRM T-pose: the file holds each bone's world
    motion since that rest, turned 180° about y (scipy)."""
    from imurig.io.vrma import read_vrma

    anim = _animation(load_rig(SPHERE))
    sk = anim.skeleton
    Y = Rotation.from_euler("y", 180, degrees=True)
    back = read_vrma(anim.save(tmp_path / "sphere.vrma"))
    rest = sk.rest_world()
    for bone, j in sk.humanoid.items():
        delta = Rotation.from_quat(anim.world()[:, j], scalar_first=True) * \
            Rotation.from_quat(rest[j], scalar_first=True).inv()
        want = Y * delta * Y.inv()
        got = Rotation.from_quat(back.world()[:, back.skeleton.humanoid[bone]],
                                 scalar_first=True)
        assert np.rad2deg((want.inv() * got).magnitude()).max() < 1e-3, bone


def test_vrma_carries_the_hips_translation_when_the_root_moves(tmp_path):
    from imurig.animation import Animation
    from imurig.io.vrma import read_vrma

    anim = _animation(load_rig("a"))
    t = anim.times - anim.times[0]
    path = np.stack([0.3 * np.sin(t), 0.05 * np.cos(2 * t), 0.5 * t], axis=-1)
    moving = Animation(skeleton=anim.skeleton, times=anim.times, local=anim.local,
                       root_translation=anim.root_translation + path, report=anim.report)
    back = read_vrma(moving.save(tmp_path / "moving.vrma"))
    hips = back.skeleton.humanoid["hips"]
    np.testing.assert_allclose(back.positions()[:, hips], moving.positions()[:, 0], atol=1e-5)
    js, _ = _glb(tmp_path / "moving.vrma")
    paths = {(js["nodes"][c["target"]["node"]]["name"], c["target"]["path"])
             for c in js["animations"][0]["channels"]}
    assert ("hips", "translation") in paths
    assert not any(p == "translation" and b != "hips" for b, p in paths)
    fixed = Animation(skeleton=anim.skeleton, times=anim.times, local=anim.local,
                      report=anim.report)  # the root at its rest offset throughout
    still = read_vrma(fixed.save(tmp_path / "still.vrma"))
    np.testing.assert_allclose(still.positions()[:, hips],
                               np.broadcast_to(fixed.positions()[0, 0], (still.n_frames, 3)),
                               atol=1e-6)
    js, _ = _glb(tmp_path / "still.vrma")
    assert all(c["target"]["path"] == "rotation" for c in js["animations"][0]["channels"])


def test_a_vrma_is_a_motion_clip_for_synth_and_back(tmp_path):
    """``imurig synth take.vrma``: virtual sensors on a VRM Animation, retargeted onto the
    built-in a, give back the motion the file was written from (every sensored bone's world
    rotation since the T-pose, scipy, after the synthesised T-pose lead)."""
    from imurig.synth import load_clip, synthesize

    source = _animation(load_rig("a"))
    path = source.save(tmp_path / "take.vrma")
    clip = load_clip(path)
    syn = synthesize(clip, "full", heading_deg=30.0, seed=3)
    anim = retarget(syn.recording, load_rig("a"), heading=30.0, tpose="0:1")
    sk, ck = anim.skeleton, clip.skeleton
    k = np.searchsorted(anim.times, syn.offset + clip.times - clip.times[0])
    k = np.clip(k, 0, anim.n_frames - 1)
    W, W_T = anim.world()[k], sk.tpose_world()
    C, C_T = source.world(), source.skeleton.tpose_world()  # what was written
    assert clip.n_frames == source.n_frames and ck.humanoid
    for bone in syn.recording.sensors:
        j = source.skeleton.humanoid[bone]
        want = Rotation.from_quat(C[:, j], scalar_first=True) * \
            Rotation.from_quat(C_T[j], scalar_first=True).inv()
        got = Rotation.from_quat(W[:, sk.humanoid[bone]], scalar_first=True) * \
            Rotation.from_quat(W_T[sk.humanoid[bone]], scalar_first=True).inv()
        assert np.rad2deg((want.inv() * got).magnitude()).max() < 0.05, bone


def test_vrma_has_no_validator_error(vrma):
    rep = _validate(vrma[1])[0]
    assert rep["numErrors"] == 0 and rep["numWarnings"] == 0, rep


def test_info_reads_a_vrma(vrma, run_cli):
    r = run_cli("info", vrma[1], "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    from imurig.io.vrma import read_vrma

    a = info["animation"]
    back = read_vrma(vrma[1])
    assert a["frames"] == back.n_frames > 100
    assert a["hips_translation"] is bool(np.ptp(back.root_translation, axis=0).max() > 0)
    assert set(a["driven_bones"]) <= set(a["rotation_tracks"])
    assert set(a["rotation_tracks"]) == set(info["humanoid"])


@pytest.mark.parametrize("name", ["vrma_test.vrma", "vrma_idle_loop.vrma"])
def test_info_reads_the_shared_vrma_files(name, run_cli):
    path = SHARED / "assets" / "vrma" / name
    if not path.exists():
        from .conftest import missing_assets
        missing_assets(path)
    r = run_cli("info", path, "--json")
    assert r.returncode == 0, r.stderr
    a = json.loads(r.stdout)["animation"]
    js, _ = _glb(path)
    rot = {c["target"]["node"] for c in js["animations"][0]["channels"]
           if c["target"]["path"] == "rotation"}
    bones = js["extensions"]["VRMC_vrm_animation"]["humanoid"]["humanBones"]
    want = {b for b, v in bones.items() if v["node"] in rot}
    assert set(a["rotation_tracks"]) == want & set(json.loads(r.stdout)["humanoid"])
