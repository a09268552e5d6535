"""Root motion in the browser viewer (headless Chromium, tests/viewer_probe.mjs): the hips
walk in the page as in the file, the grid lies at the rig's floor, the camera follows the
character, and a marker shows under each foot on the frames it is planted, where the foot
does not move."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.animation import Animation
from imurig.rigs import load_rig
from imurig.rootmotion import root_motion
from imurig.viewer.scene import SceneOptions, build_scene
from imurig.viewer.server import Site, ViewerServer, find_three

from .conftest import have
from .conftest import imurig_cli as imurig
from .test_viewer import errors_in_page, need_browser, probe

RATE = 30.0
FRAMES = list(range(0, 120, 3))


def gait(rate: float = RATE, seconds: float = 4.0, period: float = 1.0):
    """Rig ``a`` (glTF frame, faces +z, joint frames world-aligned at rest) walking: thighs
    swinging ±22° in anti-phase, each knee bending up to 55° while its leg swings forward;
    scipy rotations about the left-right axis (x). The root translation is root motion's."""
    rig = load_rig("a")  # T-pose normalised, as a retarget and the viewer read it
    assert np.allclose(rig.rest_local, [1, 0, 0, 0])  # local = world rotation since rest
    h = rig.humanoid
    t = np.arange(int(seconds * rate)) / rate
    local = np.tile(rig.rest_local, (len(t), 1, 1))
    for side, ph in (("left", 0.0), ("right", np.pi)):
        a = 2 * np.pi * t / period + ph
        hip = np.deg2rad(22) * np.sin(a)                              # + : thigh forward
        knee = np.deg2rad(55) * np.clip(np.cos(a), 0, None) ** 2
        local[:, h[side + "UpperLeg"]] = Rotation.from_rotvec(
            np.outer(-hip, [1, 0, 0])).as_quat(scalar_first=True)
        local[:, h[side + "LowerLeg"]] = Rotation.from_rotvec(
            np.outer(knee, [1, 0, 0])).as_quat(scalar_first=True)
    rt, report, _ = root_motion(rig, local, t)
    assert report.mode == "legs"
    return Animation(skeleton=rig, times=t, local=local, root_translation=rt)


def rest_floor(rig) -> float:
    """The lowest point (joints and end sites, y up) of the rig in the T-pose the mapper
    refers to (rig ``a``'s rest, its shins turned 2.6° straight down)."""
    pos = rig.positions(rig.tpose_local())
    world = rig.fk(rig.tpose_local())
    tips = [pos[j] + Rotation.from_quat(world[j], scalar_first=True).apply(np.array(e))
            for j, e in rig.end_sites.items()]
    return float(min(np.min(pos[:, 1]), *(p[1] for p in tips)))


@pytest.fixture(scope="module", params=["glb", "bvh"])
def walk(request, tmp_path_factory):
    need_browser()
    anim = gait()
    tmp = tmp_path_factory.mktemp("walk")
    path = anim.save(tmp / f"walk.{request.param}")
    site = Site(find_three())
    config = build_scene(site, [str(path)], SceneOptions())
    steps = [{"eval": "imurigViewer.setCamera('front')"}]
    for f in FRAMES:
        steps.append({"eval": f"(imurigViewer.setFrame({f}), {{"
                              "hips: imurigViewer.bonePosition(0, 'hips'), "
                              "feet: [imurigViewer.bonePosition(0, 'leftFoot'), "
                              "imurigViewer.bonePosition(0, 'rightFoot')], "
                              "markers: imurigViewer.contactMarkers(0), "
                              "ground: imurigViewer.ground(), "
                              "camera: imurigViewer.camera.position})"})
    steps += [{"eval": "(imurigViewer.setOption('contact', false), imurigViewer.setFrame(0), "
                       "imurigViewer.contactMarkers(0))"}]
    with ViewerServer(site) as srv:
        out = probe(srv.url, steps, tmp)
    return {"anim": anim, "config": config, "out": out, "res": out["results"][1:-1],
            "hidden": out["results"][-1], "kind": request.param}


def test_page_loads_with_floor_feet_and_contact(walk):
    assert errors_in_page(walk["out"]) == []
    m = walk["config"]["models"][0]
    assert [f["side"] for f in m["feet"]] == ["left", "right"]
    assert m["contact"] is not None and len(m["contact"]["planted"]) == 2
    assert len(m["contact"]["times"]) == walk["anim"].n_frames
    assert all(r["ground"]["path"] for r in walk["res"])  # the hips' path on the floor


def test_hips_walk_in_the_page_as_in_the_file(walk):
    anim = walk["anim"]
    sk = anim.skeleton
    want = anim.positions()[FRAMES, sk.humanoid["hips"]]
    got = np.array([r["hips"] for r in walk["res"]])
    np.testing.assert_allclose(got, want, atol=2e-3)
    assert got[-1, 2] - got[0, 2] > 4.0  # about 1.4 m/s forward (+z) over 4 s


def test_the_grid_lies_at_the_rigs_floor(walk):
    floor = rest_floor(walk["anim"].skeleton)
    for r in walk["res"]:
        assert r["ground"]["floor"] == pytest.approx(floor, abs=1e-5)
        assert r["ground"]["grid"][1] == pytest.approx(floor, abs=1e-5)
    # and the feet stand on it: the lower foot joint is the same height above it all along
    lows = [min(p[1] for p in r["feet"]) for r in walk["res"]]
    assert min(lows) >= floor - 1e-3


def test_the_camera_follows_the_character_and_keeps_its_angle(walk):
    res = walk["res"]
    target = np.array([r["ground"]["target"] for r in res])
    hips = np.array([r["hips"] for r in res])
    cam = np.array([r["camera"] for r in res])
    assert all(r["ground"]["following"] for r in res)
    # the target goes where the hips went (smoothed: within 25 cm of them), at one height
    d = np.linalg.norm((target - hips)[:, [0, 2]] - (target - hips)[0, [0, 2]], axis=1)
    assert d.max() < 0.25, d.max()
    assert np.ptp(target[:, 1]) < 1e-6
    assert target[-1, 2] - target[0, 2] > 3.5
    # the view from the camera is kept: camera - target stays the same vector
    np.testing.assert_allclose(cam - target, np.tile(cam[0] - target[0], (len(res), 1)),
                               atol=1e-6)
    # smoothly: no step of the target is more than twice the mean step
    step = np.linalg.norm(np.diff(target, axis=0), axis=1)
    assert step.max() < 2 * step.mean()


def test_a_marker_shows_under_each_planted_foot_and_only_then(walk):
    planted = np.array(walk["config"]["models"][0]["contact"]["planted"]).T  # (N, 2)
    shown = np.zeros((len(FRAMES), 2), bool)
    for i, r in enumerate(walk["res"]):
        for k, mk in enumerate(r["markers"]):
            assert mk["side"] == ("left", "right")[k]
            shown[i, k] = mk["visible"]
            if mk["visible"]:  # under the foot joint, on the floor
                foot = r["feet"][k]
                assert np.hypot(mk["position"][0] - foot[0], mk["position"][2] - foot[2]) < 1e-6
                assert mk["position"][1] == pytest.approx(r["ground"]["floor"], abs=0.01)
    np.testing.assert_array_equal(shown, planted[FRAMES].astype(bool))
    assert shown[:, 0].any() and shown[:, 1].any() and not shown.all()  # both, in turn
    # planted means in place in the page: the marked foot only rolls over its contact point
    # (its ankle moves less than a fifth of what the body travels meanwhile), while a
    # swinging foot travels faster than the body
    feet = np.array([r["feet"] for r in walk["res"]])  # (F, 2, 3)
    hips = np.array([r["hips"] for r in walk["res"]])
    body = np.hypot(*(hips[-1, [0, 2]] - hips[0, [0, 2]])) / (len(FRAMES) - 1)  # per step
    slide, swing = [], []
    for i in range(len(FRAMES) - 1):
        for k in range(2):
            move = np.hypot(*(feet[i + 1, k, [0, 2]] - feet[i, k, [0, 2]]))
            (slide if shown[i, k] and shown[i + 1, k] else swing).append(move)
    assert max(slide) < 0.2 * body, (max(slide), body)
    assert max(swing) > 2 * body
    # the contact checkbox hides them
    assert not any(mk["visible"] for mk in walk["hidden"])


def test_render_sheet_tiles_frames_with_their_times(tmp_path):
    need_browser()
    if not have("PIL"):
        pytest.skip("--sheet needs Pillow")
    from PIL import Image

    glb = gait().save(tmp_path / "walk.glb")
    out = tmp_path / "sheet.png"
    r = imurig("render", glb, "--sheet", 6, "--size", "200x160", "--camera", "side", "-o", out)
    assert r.returncode == 0, r.stderr
    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert img.shape == (2 * 160 + 2, 3 * 200 + 2 * 2, 3)  # 3 x 2 pictures, 2 px apart
    tiles = [img[y:y + 160, x:x + 200] for y in (0, 162) for x in (0, 202, 404)]
    # six different moments: every two pictures differ somewhere below their time label
    for a in range(6):
        for b in range(a + 1, 6):
            assert (np.abs(tiles[a][30:] - tiles[b][30:]).sum(axis=-1) > 40).mean() > 0.002
    r = imurig("render", glb, "--sheet", 6, "-o", tmp_path / "sheet.gif")
    assert r.returncode == 2 and "contact sheet is a .png" in r.stderr
    r = imurig("render", glb, "--sheet", 1, "-o", out)
    assert r.returncode == 2 and "2 to 64" in r.stderr
