"""`imurig view take.vrma --rig model.vrm`: the viewer page (headless Chromium) plays a VRM
Animation on a VRM character with three-vrm, and moves it as imurig's `.vrm` export does;
without --rig it shows the motion on the file's own skeleton.

The references are imurig's forward kinematics of the retargeted animation (what the `.vrm`/
`.glb` export shows in three.js, tests/programs), compared with scipy.
"""

from __future__ import annotations

import numpy as np
import pytest

from imurig.io.vrma import read_vrma
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.samples import FILES
from imurig.viewer.scene import SceneOptions, build_scene
from imurig.viewer.server import Site, ViewerServer, find_three

from .programs.subjects import HEADING_DEG, recording
from .test_viewer import angle_deg, errors_in_page, need_browser, probe, wxyz_to_rot, xyzw_to_rot

SPHERE = FILES / "sphere.vrm"
FRAMES = [0, 90, 200, 350, 500, 630]


def _page(files, opts, tmp):
    site = Site(find_three())
    config = build_scene(site, [str(f) for f in files], opts)
    steps = [{"eval": "imurigViewer.models"}, {"eval": "imurigViewer.frameCount"}]
    steps += [{"eval": f"(imurigViewer.setFrame({f}), {{frame: imurigViewer.frame, "
                       "bones: imurigViewer.boneWorldQuaternions(0)})"} for f in FRAMES]
    with ViewerServer(site) as srv:
        out = probe(srv.url, steps, tmp)
    return config, out


@pytest.fixture(scope="module")
def on_vrm(tmp_path_factory):
    need_browser()
    tmp = tmp_path_factory.mktemp("viewer-vrma")
    anim = retarget(recording(), load_rig(SPHERE), heading=HEADING_DEG)
    vrma = anim.save(tmp / "take.vrma")  # written for the sphere: poses it as take.vrm does
    config, out = _page([vrma], SceneOptions(rig=str(SPHERE)), tmp)
    return anim, config, out


def test_vrma_on_a_vrm_loads_without_errors(on_vrm):
    anim, config, out = on_vrm
    assert config["models"][0]["kind"] == "vrm"
    assert not errors_in_page(out), errors_in_page(out)
    models, count = out["results"][:2]
    assert models[0]["kind"] == "vrm" and models[0]["joints"] == anim.skeleton.n_joints
    assert count == anim.n_frames


def test_vrma_on_a_vrm_moves_it_as_the_vrm_export_does(on_vrm, record_property):
    anim, _, out = on_vrm
    sk = anim.skeleton
    world = anim.world()
    worst, moved = 0.0, 0.0
    first = out["results"][2]["bones"]
    for f, res in zip(FRAMES, out["results"][2:], strict=True):
        assert res["frame"] == f
        for j in sk.humanoid.values():
            got = xyzw_to_rot(res["bones"][sk.names[j]])
            worst = max(worst, float(angle_deg(got, wxyz_to_rot(world[f, j]))))
        arm = sk.names[sk.humanoid["rightUpperArm"]]
        moved = max(moved, float(angle_deg(xyzw_to_rot(first[arm]),
                                           xyzw_to_rot(res["bones"][arm]))))
    record_property("max_deg", worst)
    assert worst <= 0.5, f"{worst:.4f}°"
    assert moved > 60  # the frames show different poses


def test_vrma_without_a_rig_plays_on_its_own_skeleton(tmp_path):
    need_browser()
    anim = retarget(recording(), load_rig("a"), heading=HEADING_DEG)
    vrma = anim.save(tmp_path / "take.vrma")
    config, out = _page([vrma], SceneOptions(), tmp_path)
    assert config["models"][0]["kind"] == "gltf"
    assert not errors_in_page(out), errors_in_page(out)
    back = read_vrma(vrma)
    assert out["results"][1] == back.n_frames
    world = back.world()
    for f, res in zip(FRAMES, out["results"][2:], strict=True):
        for bone, j in back.skeleton.humanoid.items():
            got = xyzw_to_rot(res["bones"][back.skeleton.names[j]])
            assert float(angle_deg(got, wxyz_to_rot(world[f, j]))) <= 0.5, (f, bone)


def test_vrma_on_a_rig_that_is_no_vrm_is_refused_with_the_fix(tmp_path):
    from imurig.errors import ImuRigError

    anim = retarget(recording(), load_rig("a"), heading=HEADING_DEG)
    vrma = anim.save(tmp_path / "take.vrma")
    with pytest.raises(ImuRigError, match="plays on a VRM character") as e:
        build_scene(Site(find_three()), [str(vrma)], SceneOptions(rig="a"))
    assert "--rig model.vrm" in e.value.fix
    assert np.isfinite(anim.local).all()
