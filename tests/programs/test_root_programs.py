"""Root motion in the real programs: a walk retargeted with ``root="legs"`` onto built-in rig
a, the Mixamo Soldier (centimetre bones, facing -z) and CesiumMan (an A-pose rig), written as
GLB and BVH, opened by Blender 3.4's stock importers, three.js' GLTFLoader + AnimationMixer
(headless Chromium) and three.js' BVHLoader + AnimationMixer (node).

What must hold in each program: the hips walk imurig's path (every sampled time, within 1e-3
of the character's height), the feet are where imurig planted them (foot and toe joints
likewise), so none sinks below the rig's floor, and the distance walked is imurig's. The
references are imurig's forward kinematics converted with the hand-written axes of
``tests/conftest.py``; nothing of imurig's readers is used.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.rootmotion import foot_geometry
from imurig.synth import virtual_recording

from ..conftest import AXES_BY_HAND, REPO, SHARED
from ..test_live_root import walking_truth
from .test_programs import _node_of_joint, run_blender

HERE = Path(__file__).resolve().parent
CHARS = SHARED / "assets" / "characters"
SUBJECTS = {"builtin-a": "a", "soldier": CHARS / "mixamo_Soldier.glb",
            "cesium-man": CHARS / "khronos_CesiumMan.glb"}
POS_TOL = 1e-3  # of the height
RATE = 30.0
N_SAMPLES = 25


def _basis(to: str, frm: str) -> np.ndarray:
    return np.array(AXES_BY_HAND[to], float) @ np.array(AXES_BY_HAND[frm], float).T


@dataclass
class Walk:
    name: str
    anim: object
    glb: Path
    bvh: Path
    sample: np.ndarray
    floor: float     # the rig floor along its frame's up
    height: float

    @property
    def times(self) -> np.ndarray:
        return self.anim.times[self.sample] - self.anim.times[0]

    def feet(self) -> list[int]:
        h = self.anim.skeleton.humanoid
        return [h[b] for b in ("leftFoot", "rightFoot", "leftToes", "rightToes") if b in h]


@pytest.fixture(scope="module")
def walks(tmp_path_factory):
    t, truth = walking_truth(rate=RATE, seconds=6.0)
    rec = virtual_recording(t, truth, frame="xsens-nwu", heading_deg=40.0, seed=21)
    out = tmp_path_factory.mktemp("root-programs")
    res = {}
    for name, spec in SUBJECTS.items():
        if isinstance(spec, Path) and not spec.exists():
            continue
        rig = load_rig(spec)
        anim = retarget(rec, rig, heading=40.0, root="legs")
        n = anim.n_frames
        geo = foot_geometry(anim.skeleton)
        pos = anim.skeleton.rest_positions()
        res[name] = Walk(name, anim, anim.save(out / f"{name}.glb"),
                         anim.save(out / f"{name}.bvh", names="portable"),
                         np.unique(np.linspace(0, n - 1, N_SAMPLES).round().astype(int)),
                         geo.floor, float(np.ptp(pos, axis=0).max()))
    if not res:
        pytest.skip("no rig")
    return res


def _walk(name, walks) -> Walk:
    if name not in walks:
        pytest.skip(f"{name} needs ../shared/assets")
    return walks[name]


def _check(w: Walk, got: np.ndarray, C: np.ndarray, where: str, record=None) -> None:
    """``got`` (K, J', 3): hips then :meth:`Walk.feet` joints at the sampled times, in a
    program's frame whose axes are ``C`` @ the rig's; compared with imurig's."""
    sk = w.anim.skeleton
    joints = [sk.humanoid["hips"]] + w.feet()
    want = w.anim.positions()[w.sample][:, joints] @ C.T
    err = np.abs(got - want).max(axis=(0, 2)) / w.height
    assert err[0] <= POS_TOL, f"{where}: the hips are off by {err[0]:.2e} x height"
    assert err[1:].max() <= POS_TOL, f"{where}: a foot is off by {err[1:].max():.2e} x height"
    up = C @ _up(sk.frame)  # the rig's up in the program's axes
    heights = got[:, 1:] @ up  # C keeps lengths: heights along up are the rig's own
    assert heights.min() >= w.floor - 0.01 * w.height, f"{where}: a foot below the floor"
    # the walk: the hips' horizontal travel, as imurig's
    hips = got[:, 0] - np.outer(got[:, 0] @ up, up)
    ref = want[:, 0] - np.outer(want[:, 0] @ up, up)
    travel = np.linalg.norm(np.diff(hips, axis=0), axis=1).sum()
    assert travel == pytest.approx(np.linalg.norm(np.diff(ref, axis=0), axis=1).sum(),
                                   rel=1e-3)
    assert travel > 2.0 * (w.height / 1.8)  # it walked several metres (at human scale)
    if record is not None:
        record("hips_err_x_height", float(err[0]))
        record("feet_err_x_height", float(err[1:].max()))
        record("travel", float(travel))
        record("lowest_foot_joint_above_floor", float(heights.min() - w.floor))


def _up(frame: str) -> np.ndarray:
    """The frame's up axis in its own coordinates, from the hand-written axes (the row of the
    reference's z, up, in that frame's basis)."""
    A = np.array(AXES_BY_HAND[frame], float)  # rows: the frame's axes in the reference
    return A @ np.array([0.0, 0.0, 1.0])


def test_the_walk_is_on_the_rig_floor_in_imurig(walks):
    """The premise: imurig's own take walks on its floor (contact points, not joints)."""
    from imurig.rootmotion import contact_points

    for w in walks.values():
        sk = w.anim.skeleton
        geo = foot_geometry(sk)
        p = contact_points(sk, geo, w.anim.local)
        # the root's displacement from its rest offset, turned into the world by its parent
        disp = Rotation.from_quat(sk.root_parent, scalar_first=True).apply(
            w.anim.root_translation - sk.offsets[geo.root])
        lowest = (p @ geo.up).min(axis=1) + disp @ geo.up
        walking = slice(int(1.0 * RATE), None)
        on = np.abs(lowest[walking] - geo.floor) <= 0.015 * w.height / 1.8
        assert on.mean() >= 0.95, (w.name, on.mean())
        assert lowest.min() >= geo.floor - 0.01 * w.height / 1.8, w.name


# --------------------------------------------------------------------------------------------
# Blender
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def blender(walks, tmp_path_factory):
    return run_blender(walks, tmp_path_factory.mktemp("blender-root"), timeout=900)


@pytest.mark.parametrize("kind", ["glb", "bvh"])
@pytest.mark.parametrize("name", list(SUBJECTS))
def test_blender_walks_the_hips_path_with_the_feet_on_the_floor(name, kind, walks, blender,
                                                               record_property):
    w = _walk(name, walks)
    res = blender[(name, kind)]
    assert res["ok"], res.get("error")
    sk = w.anim.skeleton
    from imurig.io.bvh import portable_names

    bvh_names = portable_names(sk.names)
    A = np.asarray(res["armature_world"])
    joints = [sk.humanoid["hips"]] + w.feet()
    got = np.stack([(A @ np.asarray(res["pose"][sk.names[j] if kind == "glb"
                                                else bvh_names[j]]))[:, :3, 3]
                    for j in joints], axis=1)
    _check(w, got, _basis("blender", sk.frame), f"Blender {name}.{kind}", record_property)


# --------------------------------------------------------------------------------------------
# three.js
# --------------------------------------------------------------------------------------------
def _need_node(*mods):
    if shutil.which("node") is None:
        pytest.skip("node not installed")
    for mod in mods:
        if not (REPO / "node_modules" / mod).exists():
            pytest.skip(f"node_modules/{mod} missing (CI: npm ci)")


@pytest.fixture(scope="module")
def three_glb(walks, tmp_path_factory):
    _need_node("three", "playwright-core")
    chromium = os.environ.get("CHROMIUM", "/usr/bin/chromium")
    if not Path(chromium).exists():
        pytest.skip(f"{chromium} not installed")
    work = tmp_path_factory.mktemp("three-root")
    names = list(walks)
    jobs = [{"file": str(walks[n].glb), "clip": "imurig", "times": walks[n].times.tolist()}
            for n in names]
    (work / "jobs.json").write_text(json.dumps(jobs))
    r = subprocess.run(["node", str(HERE / "three_probe.mjs"), str(work / "jobs.json"),
                        str(work / "out.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, f"three.js probe failed:\n{r.stderr[-3000:]}"
    return dict(zip(names, json.loads((work / "out.json").read_text()), strict=True))


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_threejs_gltf_walks_the_hips_path_with_the_feet_on_the_floor(name, walks, three_glb,
                                                                    record_property):
    w = _walk(name, walks)
    res = three_glb[name]
    assert res["ok"], res
    sk = w.anim.skeleton
    nodes = _node_of_joint(w)
    joints = [sk.humanoid["hips"]] + w.feet()
    got = np.stack([res["positions"][str(nodes[j])] for j in joints], axis=1)
    _check(w, got, _basis("gltf", sk.frame), f"three.js {name}.glb", record_property)


@pytest.fixture(scope="module")
def three_bvh(walks, tmp_path_factory):
    _need_node("three")
    work = tmp_path_factory.mktemp("three-bvh-root")
    names = list(walks)
    (work / "jobs.json").write_text(json.dumps(
        [{"file": str(walks[n].bvh), "times": walks[n].times.tolist()} for n in names]))
    r = subprocess.run(["node", str(HERE / "bvh_mixer_probe.mjs"), str(work / "jobs.json"),
                        str(work / "out.json")], cwd=REPO, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, f"three.js BVH probe failed:\n{r.stderr[-3000:]}"
    return dict(zip(names, json.loads((work / "out.json").read_text()), strict=True))


def _root_offset(bvh: Path) -> np.ndarray:
    """The ROOT's OFFSET line of a BVH file, read here."""
    lines = bvh.read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("ROOT"))
    off = next(ln for ln in lines[k:] if ln.strip().startswith("OFFSET"))
    return np.array(off.split()[1:4], float)


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_threejs_bvh_walks_the_hips_path(name, walks, three_bvh, record_property):
    """three.js' BVHLoader adds a joint's OFFSET to its position channel where Blender and
    MotionBuilder take the channel as the position (docs/programs.md); imurig writes the
    ROOT's OFFSET as 0 0 0, so both readings put the hips where the channels say: the walk,
    the feet and the floor hold in three.js as they are."""
    from imurig.io.bvh import portable_names

    w = _walk(name, walks)
    res = three_bvh[name]
    assert not [m for m in res["messages"] if "No target node found" in m]
    sk = w.anim.skeleton
    names = portable_names(sk.names)
    joints = [sk.humanoid["hips"]] + w.feet()
    got = np.stack([res["position"][names[j]] for j in joints], axis=1)
    off = _root_offset(w.bvh)
    assert np.all(off == 0)  # the two readings of a position channel agree only then
    _check(w, got, _basis("bvh", sk.frame), f"three.js {name}.bvh", record_property)
