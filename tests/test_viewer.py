"""The viewer page in headless Chromium (driven by tests/viewer_probe.mjs with playwright-core),
`imurig view` and `imurig render`.

What is checked in the page: no console errors or failed requests; the character is drawn
(pixels that change when it is hidden); frames 0 and N differ around the moving arm; the bone
world rotations three.js computes from imurig's GLB/BVH files equal imurig's ``anim.world()``
within 0.5°; the sensor boxes have the measured orientation ``Ry(heading) · C_WG · R_GS(t)``
(computed here with scipy and hand-written axes) and ride rigidly on their bones.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.io.bvh import read_bvh
from imurig.io.csv import write_recording_csv
from imurig.io.gltf import read_gltf_rig
from imurig.mapping import retarget
from imurig.rigs import builtin_rig
from imurig.synth import arm_circles, virtual_recording
from imurig.viewer.scene import SceneOptions, build_scene, read_errors
from imurig.viewer.server import Site, ViewerServer, find_three

from .conftest import AXES_BY_HAND, have, shared
from .conftest import imurig_cli as imurig

REPO = Path(__file__).resolve().parents[1]
PROBE = REPO / "tests" / "viewer_probe.mjs"
HEADING = 63.0
W, H = 640, 480
FRAMES = [0, 60, 111, 200, 330, 500]   # at 30 Hz: T-pose, arm down, arm up, ...
ARM_FRAME = 111                        # 3.7 s: the right arm raised mid-way round its circle


def node_modules() -> Path:
    """Where the browser-driving tool (playwright-core) is: the page's three.js is imurig's."""
    return Path(os.environ.get("IMURIG_NODE_MODULES") or REPO / "node_modules")


def chromium() -> str | None:
    return os.environ.get("IMURIG_CHROMIUM") or shutil.which("chromium") or \
        shutil.which("chromium-browser") or shutil.which("google-chrome")


def need_browser():
    nm = node_modules()
    if not (nm / "playwright-core" / "package.json").is_file():
        pytest.skip(f"playwright-core not installed in {nm} (run `npm install`)")
    if not shutil.which("node"):
        pytest.skip("node not found (the browser tests drive Chromium with playwright-core)")
    if not chromium():
        pytest.skip("Chromium not found (apt-get install chromium, or set IMURIG_CHROMIUM)")


def probe(url: str, steps: list, tmp: Path) -> dict:
    plan = {"url": url, "chromium": chromium(), "nodeModules": str(node_modules()),
            "width": W, "height": H, "steps": steps, "timeout": 90000}
    f = tmp / f"plan-{time.monotonic_ns()}.json"
    f.write_text(json.dumps(plan))
    r = subprocess.run(["node", str(PROBE), str(f)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["ready"], out
    return out


def pixels(shot: dict) -> np.ndarray:
    a = np.frombuffer(base64.b64decode(shot["data"]), np.uint8)
    return a.reshape(shot["height"], shot["width"], 4)[..., :3].astype(int)


def xyzw_to_rot(q) -> Rotation:
    return Rotation.from_quat(np.asarray(q, float))


def wxyz_to_rot(q) -> Rotation:
    q = np.asarray(q, float)
    return Rotation.from_quat(q[..., [1, 2, 3, 0]])


def angle_deg(a: Rotation, b: Rotation) -> np.ndarray:
    return np.rad2deg((a.inv() * b).magnitude())


def errors_in_page(out: dict) -> list:
    bad = [c for c in out["console"] if c["type"] == "error"]
    return bad + out["pageErrors"] + out["failed"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    t, truth = arm_circles(rate=30.0)
    rec = virtual_recording(t, truth, frame="xsens-nwu", heading_deg=HEADING, seed=7)
    path = write_recording_csv(rec, tmp_path_factory.mktemp("rec") / "arm_circles.csv")
    return rec, path


# --------------------------------------------------------------------------------------------
# a real character: RobotExpressive retargeted from the demo-like recording
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def robot(recording, tmp_path_factory):
    need_browser()
    rig = read_gltf_rig(shared("assets", "characters", "quaternius_RobotExpressive.glb"))
    rec, rec_path = recording
    tmp = tmp_path_factory.mktemp("robot")
    anim = retarget(rec, rig, heading=HEADING)
    glb = anim.save(tmp / "robot.glb")
    site = Site(find_three())
    config = build_scene(site, [str(glb)], SceneOptions(recording=str(rec_path),
                                                         heading=str(HEADING)))
    n = len(FRAMES)
    steps = [{"eval": "imurigViewer.frameCount"}, {"eval": "imurigViewer.models"}]
    for f in FRAMES:
        steps.append({"eval": f"(imurigViewer.setFrame({f}), {{frame: imurigViewer.frame, "
                              "bones: imurigViewer.boneWorldQuaternions(0), "
                              "sensors: imurigViewer.sensorWorldQuaternions(0)})"})
    steps += [
        {"eval": f"imurigViewer.setCamera('front', {{frames: [0, {ARM_FRAME}]}})"},
        {"eval": "(imurigViewer.setFrame(0), {px: imurigViewer.readPixels(), "
                 "hand: imurigViewer.project(0, 'rightHand'), "
                 "elbow: imurigViewer.project(0, 'rightLowerArm')})"},
        {"eval": f"(imurigViewer.setFrame({ARM_FRAME}), {{px: imurigViewer.readPixels(), "
                 "hand: imurigViewer.project(0, 'rightHand'), "
                 "elbow: imurigViewer.project(0, 'rightLowerArm')})"},
        {"eval": "(imurigViewer.setFrame(0), imurigViewer.setVisible(0, false), "
                 "{px: imurigViewer.readPixels()})"},
        {"eval": "(imurigViewer.setVisible(0, true), imurigViewer.setFrame(0))"},
        {"screenshot": str(tmp / "robot-frame0.png")},
    ]
    with ViewerServer(site) as srv:
        out = probe(srv.url, steps, tmp)
    res = out["results"]
    return {"out": out, "anim": anim, "rig": rig, "rec": rec, "config": config,
            "count": res[0], "models": res[1], "frames": res[2:2 + n],
            "still": res[2 + n + 1], "moved": res[2 + n + 2], "hidden": res[2 + n + 3],
            "tmp": tmp}


def test_page_loads_without_console_errors(robot):
    out = robot["out"]
    assert errors_in_page(out) == []
    assert out["error"] is None
    assert robot["count"] == robot["anim"].n_frames
    m = robot["models"][0]
    assert m["kind"] == "gltf" and m["sensors"] == 4 and m["joints"] == robot["rig"].n_joints


def test_character_is_drawn(robot):
    shown, hidden = pixels(robot["still"]["px"]), pixels(robot["hidden"]["px"])
    assert shown.shape == (H, W, 3)
    changed = np.abs(shown - hidden).sum(axis=-1) > 30
    centre = changed[H // 6: H * 5 // 6, W // 4: W * 3 // 4]
    assert centre.mean() > 0.15, f"only {centre.mean():.1%} of the centre shows the character"
    # and it is not everywhere: the background stays background at the image corners
    assert changed[:20, :20].mean() < 0.05 and changed[:20, -20:].mean() < 0.05


def test_frames_differ_where_the_arm_moved(robot):
    a, b = pixels(robot["still"]["px"]), pixels(robot["moved"]["px"])
    diff = np.abs(a - b).sum(axis=-1) > 40
    r = 40
    for shot in (robot["still"], robot["moved"]):
        for joint in ("hand", "elbow"):
            x, y = (int(round(v)) for v in shot[joint])
            assert 0 <= x < W and 0 <= y < H, (joint, x, y)
            win = diff[max(y - r, 0):y + r, max(x - r, 0):x + r]
            assert win.mean() > 0.2, f"{joint} region changed only {win.mean():.1%}"
    # the hand really went up on screen (y grows downwards)
    assert robot["moved"]["hand"][1] < robot["still"]["hand"][1] - 50


def test_bone_rotations_equal_imurigs(robot):
    rig, anim = robot["rig"], robot["anim"]
    world = anim.world()  # (N, J, 4) in the glTF frame, w-first
    assert rig.frame == "gltf"
    moved = 0.0
    for f, res in zip(FRAMES, robot["frames"], strict=True):
        assert res["frame"] == f
        for bone, j in rig.humanoid.items():
            page = xyzw_to_rot(res["bones"][rig.names[j]])
            err = angle_deg(page, wxyz_to_rot(world[f, j]))
            assert err < 0.5, f"frame {f} {bone}: {err:.3f}°"
        arm = rig.names[rig.humanoid["rightUpperArm"]]
        moved = max(moved, angle_deg(xyzw_to_rot(robot["frames"][0]["bones"][arm]),
                                     xyzw_to_rot(res["bones"][arm])))
    assert moved > 60  # the frames really show different poses


def test_sensor_boxes_show_the_measured_orientation(robot):
    rec, rig = robot["rec"], robot["rig"]
    C_WG = np.array(AXES_BY_HAND["gltf"]) @ np.array(AXES_BY_HAND["xsens-nwu"]).T
    # heading: the subject faces azimuth 63° (clockwise from north); the robot faces +z;
    # the yaw that turns one onto the other is +63° about the glTF up axis
    H_yaw = Rotation.from_rotvec([0, np.deg2rad(HEADING), 0])
    f_W = C_WG @ [np.cos(np.deg2rad(HEADING)), -np.sin(np.deg2rad(HEADING)), 0]
    assert np.allclose(H_yaw.apply(f_W), [0, 0, 1])
    mount = {}
    for f, res in zip(FRAMES, robot["frames"], strict=True):
        assert set(res["sensors"]) == set(rec.sensors)
        for s, i in ((s, rec.sensors.index(s)) for s in rec.sensors):
            R_GS = wxyz_to_rot(rec.q_GS[f, i]).as_matrix()
            expect = H_yaw * Rotation.from_matrix(C_WG @ R_GS)
            box = xyzw_to_rot(res["sensors"][s])
            assert angle_deg(box, expect) < 0.5, (f, s)
            # the box rides on its bone: bone* ⊗ box is the same at every frame
            bone = xyzw_to_rot(res["bones"][rig.names[rig.humanoid[rec.bones[s]]]])
            rel = bone.inv() * box
            if s in mount:
                assert angle_deg(mount[s], rel) < 0.5, (f, s)
            mount[s] = rel
    # strapped on at random: the boxes are not aligned with their bones
    assert sum(np.rad2deg(r.magnitude()) > 20 for r in mount.values()) >= 3


def test_screenshot_is_saved(robot):
    png = (robot["tmp"] / "robot-frame0.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert int.from_bytes(png[16:20], "big") == W and int.from_bytes(png[20:24], "big") == H


# --------------------------------------------------------------------------------------------
# two files: a CSV animation on built-in rig b and a BVH of rig a, overlaid, with errors
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pair(recording, tmp_path_factory):
    need_browser()
    rec, rec_path = recording
    tmp = tmp_path_factory.mktemp("pair")
    anim_b = retarget(rec, builtin_rig("b"), heading=HEADING)
    anim_a = retarget(rec, builtin_rig("a"), heading=HEADING)
    csv = anim_b.save(tmp / "anim_b.csv")
    bvh = anim_a.save(tmp / "anim_a.bvh")
    # the layout of `imurig evaluate --json`
    errors = {"frames": 631, "overall": {"rms_deg": 3.0, "max_deg": 30.0},
              "bones": {"rightUpperArm": {"rms_deg": 1.0, "p95_deg": 2.0, "max_deg": 3.0},
                        "rightHand": {"rms_deg": 8.0, "p95_deg": 12.0, "max_deg": 30.0},
                        "hips": {"rms_deg": 0.1, "p95_deg": 0.2, "max_deg": 0.3}}}
    (tmp / "eval.json").write_text(json.dumps(errors))
    site = Site(find_three())
    build_scene(site, [str(csv), str(bvh)],
                SceneOptions(rig="b", recording=str(rec_path), heading=str(HEADING),
                             errors=str(tmp / "eval.json"), layout="overlay"))
    steps = [{"eval": "imurigViewer.models"}]
    for f in FRAMES[:4]:
        steps.append({"eval": f"(imurigViewer.setFrame({f}), {{"
                              "b: imurigViewer.boneWorldQuaternions(0), "
                              "a: imurigViewer.boneWorldQuaternions(1), "
                              "hips: imurigViewer.bonePosition(1, 'hips'), "
                              "hand: imurigViewer.bonePosition(1, 'rightHand')})"})
    steps += [{"eval": "imurigViewer.setLayout('side')"},
              {"eval": "[imurigViewer.bonePosition(0, 'hips'), "
                       "imurigViewer.bonePosition(1, 'hips')]"},
              {"screenshot": str(tmp / "pair.png")}]
    with ViewerServer(site) as srv:
        out = probe(srv.url, steps, tmp)
    return {"out": out, "anim_a": read_bvh(bvh), "anim_b": anim_b, "errors": errors,
            "models": out["results"][0], "frames": out["results"][1:5],
            "side": out["results"][6]}


def test_two_files_load_with_errors_and_sensors(pair):
    assert errors_in_page(pair["out"]) == []
    b, a = pair["models"]
    assert (b["kind"], a["kind"]) == ("gltf", "bvh")
    assert b["sensors"] == a["sensors"] == 4
    assert a["markers"] == len(pair["errors"]["bones"])  # errors belong to the second file


def test_csv_and_bvh_rotations_equal_imurigs(pair):
    anim_a, anim_b = pair["anim_a"], pair["anim_b"]
    wa, wb = anim_a.world(), anim_b.world()
    pos_a = anim_a.positions()
    sk_a, sk_b = anim_a.skeleton, anim_b.skeleton
    for f, res in zip(FRAMES, pair["frames"], strict=False):
        for bone in sk_b.humanoid:
            jb, ja = sk_b.humanoid[bone], sk_a.humanoid[bone]
            assert angle_deg(xyzw_to_rot(res["b"][sk_b.names[jb]]),
                             wxyz_to_rot(wb[f, jb])) < 0.5, (f, bone)
            assert angle_deg(xyzw_to_rot(res["a"][sk_a.names[ja]]),
                             wxyz_to_rot(wa[f, ja])) < 0.5, (f, bone)
        # positions too (BVH root channels read as imurig reads them); the overlay layout
        # leaves the second file where it is
        for bone, key in (("hips", "hips"), ("rightHand", "hand")):
            assert np.allclose(res[key], pos_a[f, sk_a.humanoid[bone]], atol=1e-3), (f, bone)


def test_side_by_side_moves_the_characters_apart(pair):
    p0, p1 = (np.array(p) for p in pair["side"])
    gap = p1 - p0
    assert abs(gap[0]) > 1.0 and abs(gap[1]) < 1e-3  # apart across the view, same height


# --------------------------------------------------------------------------------------------
# the commands
# --------------------------------------------------------------------------------------------
def test_view_prints_the_url_and_serves_the_page(tmp_path, recording):
    rec, rec_path = recording
    bvh = retarget(rec, builtin_rig("a"), heading=HEADING).save(tmp_path / "a.bvh")
    p = subprocess.Popen([sys.executable, "-m", "imurig", "view", str(bvh), "--recording",
                          str(rec_path), "--heading", str(HEADING), "--no-browser"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        assert m, line + p.stderr.read() if p.poll() is not None else line
        url = m.group(1)
        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert 'type="importmap"' in page and "/viewer.js" in page
        cfg = json.loads(urllib.request.urlopen(url + "config.json", timeout=10).read())
        assert cfg["models"][0]["kind"] == "bvh" and len(cfg["models"][0]["sensors"]) == 4
        assert cfg["models"][0]["url"].startswith("/f/")
        assert str(tmp_path) not in json.dumps(cfg)  # no local paths leak into the page
        body = urllib.request.urlopen(url + cfg["models"][0]["url"][1:], timeout=10).read()
        assert body == bvh.read_bytes()
        js = urllib.request.urlopen(url + "three/three.js", timeout=10).read()
        assert b"REVISION" in js or len(js) > 10000
    finally:
        p.terminate()
        p.wait(timeout=10)


def test_error_files_in_both_layouts(tmp_path):
    p = tmp_path / "e.json"
    p.write_text(json.dumps({"bones": {"hips": {"rms_deg": 1, "p95_deg": 2, "max_deg": 3,
                                                "tpose_mismatch_deg": 0.5}}}))
    assert read_errors(p) == {"hips": {"rms": 1.0, "p95": 2.0, "max": 3.0}}
    p.write_text(json.dumps({"leftHand": {"rms": 0.5, "p95": 1, "max": 2.5}}))
    assert read_errors(p) == {"leftHand": {"rms": 0.5, "p95": 1.0, "max": 2.5}}
    for bad in ('{"hips": {"rms": 1, "p95": 2}}', '{"hips": {"rms": "1", "p95": 2, "max": 3}}',
                "[]", "{}", "{nope"):
        p.write_text(bad)
        with pytest.raises(FormatError):
            read_errors(p)


def test_view_and_render_have_examples():
    for cmd in ("view", "render"):
        r = imurig(cmd, "--help")
        assert r.returncode == 0 and "example:" in r.stdout


def test_render_rejects_bad_options(tmp_path):
    bvh = tmp_path / "x.bvh"
    bvh.write_text("x")
    for args, word in ((["-o", tmp_path / "x.jpg"], ".png"),
                       (["-o", tmp_path / "x.png", "--size", "big"], "WxH"),
                       (["-o", tmp_path / "x.png", "--frames", "9:3"], "A <= B"),
                       (["-o", bvh], "overwrite")):
        r = imurig("render", bvh, *args)
        assert r.returncode == 2 and word in r.stderr, (args, r.stderr)


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


@pytest.fixture(scope="module")
def robot_glb(recording, tmp_path_factory):
    rig = read_gltf_rig(shared("assets", "characters", "quaternius_RobotExpressive.glb"))
    rec, rec_path = recording
    out = tmp_path_factory.mktemp("render") / "robot.glb"
    return retarget(rec, rig, heading=HEADING).save(out), rec_path


def test_render_png(robot_glb, tmp_path):
    need_browser()
    glb, rec_path = robot_glb
    out = tmp_path / "robot.png"
    r = imurig("render", glb, "--recording", rec_path, "--heading", HEADING, "--frames",
               ARM_FRAME, "--size", "400x300", "--camera", "orbit", "-o", out)
    assert r.returncode == 0, r.stderr
    assert "warning" not in r.stdout
    data = out.read_bytes()
    assert _png_size(data) == (400, 300)
    if not have("PIL"):
        return
    from PIL import Image

    img = np.asarray(Image.open(out).convert("RGB")).astype(int)
    bg = img[2, 2]
    assert (np.abs(img - bg).sum(axis=-1) > 40).mean() > 0.1  # a character, not just sky


def test_render_gif_and_mp4(robot_glb, tmp_path):
    need_browser()
    glb, _ = robot_glb
    have_pil = have("PIL")
    have_ffmpeg = shutil.which("ffmpeg") is not None
    if not (have_pil or have_ffmpeg):
        pytest.skip("neither Pillow nor ffmpeg installed (pip install pillow / "
                    "apt-get install ffmpeg)")
    gif = tmp_path / "arm.gif"
    r = imurig("render", glb, "--frames", "90:120", "--fps", "10", "--size", "200x160",
               "--camera", "orbit", "-o", gif)
    assert r.returncode == 0, r.stderr
    data = gif.read_bytes()
    assert data[:6] == b"GIF89a"
    assert (int.from_bytes(data[6:8], "little"), int.from_bytes(data[8:10], "little")) == \
        (200, 160)
    if have_pil:
        from PIL import Image

        with Image.open(gif) as im:
            assert im.n_frames == 11   # 1 s at 10 frames per second, both ends included
    if not have_ffmpeg:
        return
    mp4 = tmp_path / "arm.mp4"
    r = imurig("render", glb, "--frames", "90:105", "--size", "200x160", "-o", mp4)
    assert r.returncode == 0, r.stderr
    assert mp4.read_bytes()[4:8] == b"ftyp"
