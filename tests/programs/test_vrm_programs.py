"""VRM Animation files in the real loaders: ``@pixiv/three-vrm-animation`` reads them with
three's ``GLTFLoader``, and ``@pixiv/three-vrm`` plays them on a VRM (node, ``vrm_probe.mjs``).

One recording (:func:`.subjects.recording`) is written three ways: ``.vrm`` onto the VRM sample
sphere (the GLB export, played by a plain ``AnimationMixer``), ``.vrma`` with ``--rig`` the
sphere and ``.vrma`` without a rig (onto the normalised humanoid). The raw bones' world
rotations three-vrm shows are compared with the GLB's and with what the file says, using
scipy; nothing of imurig's writers or readers builds the references.
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.animation import Animation
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.samples import FILES

from ..conftest import REPO
from ..vrm_files import vrm1_sphere
from .subjects import HEADING_DEG, N_SAMPLES, recording

HERE = REPO / "tests" / "programs"
SPHERE = FILES / "sphere.vrm"
TOL_DEG = 0.5
# VRM 0.x characters face -z; three-vrm turns a VRM Animation (facing +z) by 180° about y
VRM0_TURN = Rotation.from_euler("y", 180, degrees=True)


def _deg(a: Rotation, b: Rotation) -> np.ndarray:
    return np.rad2deg((a.inv() * b).magnitude())


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node not installed")
    for mod in ("three", "@pixiv/three-vrm", "@pixiv/three-vrm-animation"):
        if not (REPO / "node_modules" / mod).exists():
            pytest.skip(f"node_modules/{mod} missing (CI: npm ci, .ci/install.d/30-npm.sh)")
    tmp = tmp_path_factory.mktemp("vrm-programs")
    sphere = load_rig(SPHERE)
    on_sphere = retarget(recording(), sphere, heading=HEADING_DEG)
    sphere1_file = vrm1_sphere(tmp / "sphere-1.0.vrm")  # VRM 1.0, facing +z
    sphere1 = load_rig(sphere1_file)
    on_sphere1 = retarget(recording(), sphere1, heading=HEADING_DEG)
    on_a = retarget(recording(), load_rig("a"), heading=HEADING_DEG)
    t = on_a.times - on_a.times[0]
    walk = np.stack([0.2 * np.sin(t), 0.03 * np.sin(3 * t), 0.4 * t], axis=-1)
    moving = Animation(skeleton=on_a.skeleton, times=on_a.times, local=on_a.local,
                       root_translation=on_a.root_translation + walk, report=on_a.report)
    files = {"glb": on_sphere.save(tmp / "sphere.vrm"),
             "vrma_rig": on_sphere.save(tmp / "sphere.vrma"),
             "vrma": on_a.save(tmp / "normalised.vrma"),
             "vrma_moving": moving.save(tmp / "moving.vrma"),
             "glb1": on_sphere1.save(tmp / "sphere1-out.vrm"),
             "vrma_rig1": on_sphere1.save(tmp / "sphere1.vrma")}
    n = on_a.n_frames
    sample = np.unique(np.linspace(0, n - 1, N_SAMPLES).round().astype(int))
    times = t[sample].tolist()
    nodes = {b: sphere.source.nodes[j] for b, j in sphere.humanoid.items()}
    nodes1 = {b: sphere1.source.nodes[j] for b, j in sphere1.humanoid.items()}
    keys = ("vrma_rig", "vrma", "vrma_moving", "vrma_rig1", "vrma1", "vrma_moving1")
    jobs = [{"vrma": str(files[k]), "vrm": str(SPHERE), "glb": str(files["glb"]),
             "clip": "imurig", "nodes": nodes, "times": times} for k in keys[:3]]
    jobs += [{"vrma": str(files[k]), "vrm": str(sphere1_file), "glb": str(files["glb1"]),
              "clip": "imurig", "nodes": nodes1, "times": times}
             for k in ("vrma_rig1", "vrma", "vrma_moving")]
    (tmp / "jobs.json").write_text(json.dumps(jobs))
    r = subprocess.run([node, str(HERE / "vrm_probe.mjs"), str(tmp / "jobs.json"),
                        str(tmp / "out.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"vrm probe failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    out = dict(zip(keys, json.loads((tmp / "out.json").read_text()), strict=True))
    for k, v in out.items():
        assert v["ok"], (k, v.get("error"))
    return {"out": out, "sample": sample, "sphere": on_sphere, "sphere1": on_sphere1,
            "a": on_a, "moving": moving, "walk": walk}


def test_three_vrm_animation_reads_a_rotation_track_for_every_driven_bone(probe):
    for key in ("vrma", "vrma_rig", "vrma_rig1"):
        res = probe["out"][key]
        driven = probe["a"].driven_bones
        assert set(driven) <= set(res["rotation"]), (key, set(driven) - set(res["rotation"]))
        assert set(res["rotation"]) == set(probe["a"].skeleton.humanoid)  # every bone written
        moves = bool(np.ptp(probe["a"].root_translation, axis=0).max() > 0)  # root motion
        assert res["translation"] == (["hips"] if moves else [])
        span = probe["a"].times[-1] - probe["a"].times[0]
        assert abs(res["duration"] - span) < 1e-4
    assert probe["out"]["vrma_moving"]["translation"] == ["hips"]


VERSIONS = {"0.x": ("", "0"), "1.0": ("1", "1")}  # key suffix, three-vrm's metaVersion


@pytest.mark.parametrize("version", VERSIONS)
def test_vrma_written_for_a_vrm_moves_it_as_the_glb_export_does(version, probe,
                                                                record_property):
    """``-o x.vrma --rig sphere.vrm`` played by three-vrm on the sphere (VRM 0.x, facing -z;
    and made a VRM 1.0 facing +z): every humanoid bone's world rotation equals the one the
    ``.vrm`` export shows in three.js's AnimationMixer."""
    suffix, meta = VERSIONS[version]
    res = probe["out"]["vrma_rig" + suffix]
    assert res["metaVersion"] == meta
    worst = {b: float(_deg(Rotation.from_quat(res["vrm"][b]),
                           Rotation.from_quat(res["glb"][b])).max()) for b in res["glb"]}
    bone = max(worst, key=worst.get)
    record_property("max_deg", worst[bone])
    assert worst[bone] <= TOL_DEG, f"{bone} off by {worst[bone]:.4f}°"


@pytest.mark.parametrize("version", VERSIONS)
def test_vrma_without_a_rig_moves_a_vrm_from_its_own_rest_pose(version, probe,
                                                              record_property):
    """The normalised file on the sphere: each raw bone's world rotation is the file's motion
    since the T-pose (turned to face -z) on the sphere's own rest pose. Against the GLB export
    it differs by the sphere's T-pose correction (its legs stand 1.1° off straight down, which
    the GLB export straightens and a VRM Animation, made for any VRM, cannot know)."""
    suffix, meta = VERSIONS[version]
    res = probe["out"]["vrma" + suffix]
    assert res["metaVersion"] == meta
    turn = VRM0_TURN if version == "0.x" else Rotation.identity()
    anim, sk = probe["a"], probe["a"].skeleton
    sphere = probe["sphere" + suffix].skeleton
    rest = sphere.rest_world()
    W = anim.world()[probe["sample"]]
    W_T = sk.tpose_world()  # a's canonical T-pose (its lower legs 2.6° off in its rest)
    worst, vs_glb = {}, {}
    for b in res["vrm"]:
        j = sk.humanoid[b]
        delta = turn * Rotation.from_quat(W[:, j], scalar_first=True) \
            * Rotation.from_quat(W_T[j], scalar_first=True).inv() * turn.inv()
        want = delta * Rotation.from_quat(rest[sphere.humanoid[b]], scalar_first=True)
        worst[b] = float(_deg(want, Rotation.from_quat(res["vrm"][b])).max())
        vs_glb[b] = float(_deg(Rotation.from_quat(res["glb"][b]),
                               Rotation.from_quat(res["vrm"][b])).max())
    bone = max(worst, key=worst.get)
    record_property("max_deg", worst[bone])
    record_property("max_deg_vs_glb", max(vs_glb.values()))
    assert worst[bone] <= TOL_DEG, f"{bone} off by {worst[bone]:.4f}°"
    # what remains against the GLB is the sphere's own T-pose correction c_j, bone by bone
    c = sphere.tpose_correction
    for b, d in vs_glb.items():
        c_deg = 0.0 if c is None else float(np.rad2deg(Rotation.from_quat(
            c[sphere.humanoid[b]], scalar_first=True).magnitude()))
        assert abs(d - c_deg) < 0.01, (b, d, c_deg)


@pytest.mark.parametrize("version", VERSIONS)
def test_three_vrm_moves_the_hips_by_the_files_translation_scaled_to_the_vrm(version, probe):
    suffix, _ = VERSIONS[version]
    res = probe["out"]["vrma_moving" + suffix]
    moving = probe["moving"]
    hips = moving.positions()[probe["sample"], moving.skeleton.humanoid["hips"]]
    rest_y = moving.skeleton.rest_positions()[moving.skeleton.humanoid["hips"], 1]
    scale = res["vrmRestHips"][1] / rest_y
    if version == "0.x":
        want = hips * scale * np.array([-1.0, 1.0, -1.0])  # x and z turned to face -z
    else:
        want = hips * scale
    got = np.asarray(res["vrmPositions"]["hips"])
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert np.ptp(got[:, 2]) > 0.1  # it walked
