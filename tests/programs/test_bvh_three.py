"""A BVH played by three.js: ``BVHLoader`` reads it and an ``AnimationMixer`` plays it, in
node. three's ``PropertyBinding`` reserves ``[]:./`` in track paths, so a BVH that keeps a
Mixamo rig's ``mixamorig:*`` names loads but does not play; ``--bvh-names portable`` writes
names it binds. The reference is imurig's forward kinematics converted with scipy (as in
:mod:`.test_programs`); nothing of imurig's BVH reader is used.
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.io.bvh import portable_names

from ..conftest import AXES_BY_HAND, REPO
from .subjects import SUBJECTS, available, export

HERE = REPO / "tests" / "programs"
TOL_DEG = 1e-3  # six decimals of degrees in the file


def _probe(jobs, work):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node not installed")
    if not (REPO / "node_modules" / "three").exists():
        pytest.skip("node_modules/three missing (CI: npm ci, .ci/install.d/30-npm.sh)")
    (work / "jobs.json").write_text(json.dumps(jobs))
    r = subprocess.run([node, str(HERE / "bvh_mixer_probe.mjs"), str(work / "jobs.json"),
                        str(work / "out.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"three.js probe failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return json.loads((work / "out.json").read_text())


@pytest.fixture(scope="module")
def soldier(tmp_path_factory):
    if "soldier" not in available():
        pytest.skip("the Mixamo Soldier needs ../shared/assets")
    work = tmp_path_factory.mktemp("bvh-three")
    e = export("soldier", work)
    portable = e.anim.save(work / "soldier-portable.bvh", names="portable")
    times = e.times.tolist()
    keep, port = _probe([{"file": str(e.bvh), "times": times},
                         {"file": str(portable), "times": times}], work)
    return e, keep, port


def test_the_rig_names_hold_characters_three_reserves():
    # the premise: the Soldier's joints are mixamorig:*, which three cannot bind
    if "soldier" not in available():
        pytest.skip("the Mixamo Soldier needs ../shared/assets")
    from imurig.rigs import load_rig

    names = load_rig(SUBJECTS["soldier"]).names
    assert all(":" in n for n in names if n.startswith("mixamorig"))


def test_kept_names_load_but_the_mixer_binds_none_of_their_tracks(soldier):
    e, keep, _ = soldier
    assert any(n.startswith("mixamorig:") for n in keep["names"])
    assert any("No target node found" in m for m in keep["messages"]), keep["messages"][:3]
    # unbound: the arm the recording swings stays at its rest (identity) in three.js
    j = e.humanoid["rightUpperArm"]
    got = Rotation.from_quat(keep["world"][e.anim.skeleton.names[j]])
    assert np.rad2deg(got.magnitude()).max() < 1e-6


def test_portable_names_play_with_the_same_bone_world_rotations(soldier):
    e, _, port = soldier
    sk = e.anim.skeleton
    names = portable_names(sk.names)
    assert not [m for m in port["messages"] if "No target node found" in m]
    assert port["names"] == [names[j] for j in _dfs_order(sk.parents)]
    C = np.array(AXES_BY_HAND["bvh"], float) @ np.array(AXES_BY_HAND[sk.frame], float).T
    worst = 0.0
    for j in sk.humanoid.values():
        since_rest = (Rotation.from_quat(e.world[e.sample, j], scalar_first=True)
                      * Rotation.from_quat(e.rest_world[j], scalar_first=True).inv())
        want = Rotation.from_matrix(C @ since_rest.as_matrix() @ C.T)
        got = Rotation.from_quat(port["world"][names[j]])  # x, y, z, w
        worst = max(worst, float(np.rad2deg((want.inv() * got).magnitude()).max()))
    assert worst <= TOL_DEG, f"a humanoid bone is off by {worst:.2e}° in three.js"
    moved = Rotation.from_quat(port["world"][names[sk.humanoid["rightUpperArm"]]])
    assert np.rad2deg(moved.magnitude()).max() > 30  # the mixer really plays the swing


def test_portable_names_are_three_js_node_names_and_unique():
    got = portable_names(["mixamorig:Hips", "a.b/c[0]", "left arm", ":", "ab", "a:b"])
    # GLTFLoader's sanitizeNodeName: whitespace -> _, reserved characters dropped
    assert got[:3] == ["mixamorigHips", "abc0", "left_arm"]
    assert got[3] == "joint3"  # nothing left of the name
    assert got[4] == "ab" and got[5] == "ab_2"  # a clash gets a suffix
    assert len(set(got)) == len(got)


def _dfs_order(parents) -> list[int]:
    """Joints in the order a BVH lists them (depth first, children in index order)."""
    out, todo = [], [int(np.nonzero(np.asarray(parents) < 0)[0][0])]
    while todo:
        j = todo.pop()
        out.append(j)
        todo.extend(reversed([int(c) for c in np.nonzero(np.asarray(parents) == j)[0]]))
    return out
