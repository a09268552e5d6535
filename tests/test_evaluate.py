"""The evaluator on cases with a known answer, built with scipy; and the two commands."""

import json
import sys
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from imurig import evaluate as E
from imurig.animation import Animation
from imurig.errors import ImuRigError
from imurig.rigs import builtin_rig

from .conftest import AXES_BY_HAND, needs, optional, shared
from .conftest import imurig_cli as imurig
from .test_synth import R, random_clip

C_GLTF = np.array(AXES_BY_HAND["gltf"], float)  # rows: glTF axes in R (x fwd, y left, z up)


def animation_from_world(sk, times, world_m) -> Animation:
    """An Animation of ``sk`` whose joints have the world rotation matrices (N, J, 3, 3)."""
    N, J = world_m.shape[:2]
    parent = np.empty_like(world_m)
    for j, p in enumerate(sk.parents):
        parent[:, j] = R(sk.root_parent).as_matrix()[0] if p < 0 else world_m[:, p]
    local = Rotation.from_matrix((np.swapaxes(parent, -1, -2) @ world_m).reshape(-1, 3, 3))
    return Animation(sk, times, local.as_quat(scalar_first=True).reshape(N, J, 4))


def world_of(anim) -> np.ndarray:
    """(N, J, 3, 3) world rotations composed with scipy from the local ones."""
    sk = anim.skeleton
    out = np.empty((anim.n_frames, sk.n_joints, 3, 3))
    for j, p in enumerate(sk.parents):
        par = R(sk.root_parent).as_matrix()[0] if p < 0 else out[:, p]
        out[:, j] = par @ R(anim.local[:, j]).as_matrix()
    return out


def retargeted_by_hand(truth, rig, A_R=None, flip=None):
    """The truth's motion on another glTF rig facing +z, every world motion conjugated by the
    constant rotation ``A_R`` (given in R), and optionally one bone turned by 180° about up:
    world_j(t) = A_W D_j(t) A_Wᵀ T_j with D_j the truth's motion since its T-pose."""
    Tt = R(truth.skeleton.tpose_world()).as_matrix()
    Tr = R(rig.tpose_world()).as_matrix()
    D = world_of(truth) @ np.swapaxes(Tt, -1, -2)[None]
    A_W = C_GLTF @ (np.eye(3) if A_R is None else A_R) @ C_GLTF.T
    world = np.empty((truth.n_frames, rig.n_joints, 3, 3))
    for bone, j in rig.humanoid.items():
        world[:, j] = A_W @ D[:, truth.skeleton.humanoid[bone]] @ A_W.T @ Tr[j]
    if flip is not None:
        up = C_GLTF @ np.array([0.0, 0.0, 1.0])
        world[:, rig.humanoid[flip]] = Rotation.from_rotvec(np.pi * up).as_matrix() @ \
            world[:, rig.humanoid[flip]]
    return animation_from_world(rig, truth.times, world)


def test_truth_against_itself_is_zero():
    truth = random_clip(n=80, seed=3)
    ev = E.evaluate(truth, truth)
    assert ev.max_deg.max() < 1e-9
    assert E.Q.angle(ev.alignment) < 1e-12 and abs(ev.heading_error_deg) < 1e-9
    assert ev.bones == list(truth.skeleton.humanoid)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_known_constant_rotation_is_found_and_removed(seed):
    truth = random_clip(n=80, seed=seed)
    rig = builtin_rig("b")  # other bone axes everywhere
    A = Rotation.random(random_state=seed)
    anim = retargeted_by_hand(truth, rig, A.as_matrix())
    ev = E.evaluate(anim, truth)
    assert ev.max_deg.max() < 1e-8
    got = R(ev.alignment)[0]
    assert np.rad2deg((got.inv() * A).magnitude()) < 1e-8
    # with no alignment the same animation is far off
    assert E.evaluate(anim, truth, align="none").max_deg.max() > 1.0


def test_a_pure_heading_offset_is_the_heading_error():
    truth = random_clip(n=80, seed=5)
    anim = retargeted_by_hand(truth, builtin_rig("a"),
                              Rotation.from_euler("z", 33.0, degrees=True).as_matrix())
    for align in ("full", "yaw"):
        ev = E.evaluate(anim, truth, align=align)
        assert ev.heading_error_deg == pytest.approx(33.0, abs=1e-8)
        assert ev.max_deg.max() < 1e-8
    d = E.evaluate(anim, truth).to_dict()
    assert d["alignment"]["angle_deg"] == pytest.approx(33.0, abs=1e-8)
    np.testing.assert_allclose(d["alignment"]["axis_R"], [0, 0, 1], atol=1e-9)


def test_a_bone_flipped_by_180_degrees_shows_180():
    truth = random_clip(n=80, seed=6)
    anim = retargeted_by_hand(truth, builtin_rig("b"), flip="leftLowerArm")
    ev = E.evaluate(anim, truth)
    k = ev.bones.index("leftLowerArm")
    np.testing.assert_allclose(ev.error_deg[:, k], 180.0, atol=1e-6)
    others = np.delete(ev.error_deg, k, axis=1)
    assert others.max() < 1e-8  # the bad bone does not pull the fit
    assert E.Q.angle(ev.alignment) < 1e-10


def test_truth_is_slerped_to_the_animation_times():
    truth = random_clip(n=241, rate=120.0, seed=7)
    t = np.arange(0.0, 2.0, 1 / 50.0)  # 50 Hz, mostly between truth samples
    world = world_of(truth)
    sl = np.stack([Slerp(truth.times, Rotation.from_matrix(world[:, j]))(t).as_matrix()
                   for j in range(truth.skeleton.n_joints)], axis=1)
    anim = animation_from_world(truth.skeleton, t, sl)
    ev = E.evaluate(anim, truth)
    assert ev.max_deg.max() < 1e-8
    assert any("resampled by slerp" in n and "50 Hz" in n for n in ev.notes)


def test_offset_and_frames_outside_the_truth():
    truth = random_clip(n=60, rate=30.0, seed=8)
    late = replace(truth, times=truth.times + 2.0)
    assert E.evaluate(late, truth, offset=2.0).max_deg.max() < 1e-9
    longer = Animation(truth.skeleton, np.arange(90) / 30.0,
                       np.concatenate([truth.local, np.repeat(truth.local[-1:], 30, 0)]))
    ev = E.evaluate(longer, truth)
    assert ev.times.size == 60 and any("left out" in n for n in ev.notes)
    with pytest.raises(ImuRigError, match="do not overlap"):
        E.evaluate(late, truth, offset=10.0)


def test_tpose_mismatch_sees_an_a_pose_the_rotation_error_cannot():
    truth = random_clip(n=40, seed=9)
    rig = builtin_rig("a")
    # the same rig with its arms 40° down at rest, and no T-pose correction: an A-pose
    rest = rig.rest_local.copy()
    for side, sign in (("left", -1.0), ("right", 1.0)):
        j = rig.humanoid[side + "UpperArm"]
        rest[j] = Rotation.from_euler("z", sign * 40.0, degrees=True).as_quat(
            scalar_first=True)  # about glTF +z (forward): left arm down is negative
    apose = replace(rig, rest_local=rest, tpose_correction=None)
    anim = retargeted_by_hand(truth, apose)
    ev = E.evaluate(anim, truth)
    assert ev.max_deg.max() < 1e-8
    for b in ("leftUpperArm", "rightUpperArm", "leftLowerArm", "rightLowerArm"):
        assert ev.tpose_mismatch_deg[b] == pytest.approx(40.0, abs=1e-6)
    for b in ("leftUpperLeg", "rightLowerLeg"):
        assert ev.tpose_mismatch_deg[b] < 1e-6


def test_errors_and_plot(tmp_path, monkeypatch):
    truth = random_clip(n=40, seed=10)
    (tmp_path / "x.csv").write_text("# frame: gltf\n")
    with pytest.raises(ImuRigError, match="needs the rig"):
        E.load_animation(tmp_path / "x.csv")
    with pytest.raises(ImuRigError, match="not in both"):
        E.evaluate(truth, truth, bones=["hips", "tail"])
    ev = E.evaluate(truth, truth)
    optional("matplotlib")
    out = E.plot_errors(ev, tmp_path / "e.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(ImuRigError, match=r"imurig\[plot\]"):
        E.plot_errors(ev, tmp_path / "f.png")


@needs("matplotlib")  # --plot
def test_synth_retarget_evaluate_from_the_command_line(tmp_path):
    clip = shared("assets", "motions", "cmu_13_29_jumpingjacks.bvh")
    rig = shared("assets", "characters", "vrm0_sphere.vrm")
    rec, truth = tmp_path / "rec.csv", tmp_path / "truth.bvh"
    r = imurig("synth", clip, "--sensors", "full", "--seed", "4", "--heading", "40",
               "--frame", "ned", "--duration", "3", "--rate", "30", "--truth-out", truth,
               "-o", rec)
    assert r.returncode == 0, r.stderr
    assert "17 sensors" in r.stdout and "--heading 40" in r.stdout
    assert "# synth_clip_offset_s: 2.0" in rec.read_text()
    glb = tmp_path / "anim.glb"
    r = imurig("retarget", rec, "--rig", rig, "--heading", "40", "-o", glb)
    assert r.returncode == 0, r.stderr
    js, png = tmp_path / "e.json", tmp_path / "e.png"
    r = imurig("evaluate", glb, "--truth", truth, "--bones", "full", "--json", js,
               "--plot", png, "--fail-above", "1e-3")
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads(js.read_text())
    assert len(d["bones"]) == 17 and d["overall"]["max_deg"] < 1e-3  # float32 in the GLB
    assert abs(d["alignment"]["heading_error_deg"]) < 1e-3
    assert png.read_bytes()[:4] == b"\x89PNG"
    # against the original clip: the lead-in is 2 s long
    r = imurig("evaluate", glb, "--truth", clip, "--offset", "2", "--bones", "full",
               "--fail-above", "1e-3")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "left out" in r.stdout and "resampled by slerp" in r.stdout
    r = imurig("evaluate", glb, "--truth", clip, "--bones", "full", "--fail-above", "1e-3")
    assert r.returncode == 1 and "FAIL" in r.stdout  # without the offset it is wrong
    # a retarget CSV is read onto its rig, in the frame its header names
    from imurig.mapping import retarget
    from imurig.recording import read_recording
    from imurig.rigs import load_rig
    anim = retarget(read_recording(rec), load_rig("b"), heading=40.0, target_frame="unity")
    anim.save(tmp_path / "anim.csv")
    back = E.load_animation(tmp_path / "anim.csv", rig="b")
    assert back.skeleton.frame == "unity"
    ev = E.evaluate(back, E.load_animation(truth), bones=["hips", "rightHand", "leftFoot"])
    assert ev.max_deg.max() < 1e-3


def test_synth_xsens_folder_from_the_command_line(tmp_path):
    clip = shared("assets", "motions", "bandai2_raise-up-right-hand_normal_001.bvh")
    out = tmp_path / "xs"
    r = imurig("synth", clip, "--sensors", "paper", "--frame", "enu", "--format", "xsens",
               "--mounting", "aligned", "-o", out)
    assert r.returncode == 0, r.stderr
    assert len(list(out.glob("*_00B4D00?.txt"))) == 4 and (out / "sensors.toml").exists()
    import imurig as top
    from imurig.io.xsens import read_xsens
    back = read_xsens(out)
    assert back.n_frames > 0 and back.frame == "enu"
    rec = top.read_recording(out, sensor_map=out / "sensors.toml")
    assert rec.frame == "enu"
    assert sorted(rec.bones.values()) == sorted(["hips", "rightUpperArm", "rightLowerArm",
                                                 "rightHand"])
    # aligned mounting: every sensor's +x points north (heading 0) at the first sample
    x = R(rec.q_GS[0]).apply([1.0, 0, 0])
    np.testing.assert_allclose(x, np.tile([0, 1, 0], (4, 1)), atol=1e-8)


def test_help_has_examples_and_stays_fast():
    for cmd in ("synth", "evaluate"):
        r = imurig(cmd, "--help")
        assert r.returncode == 0 and "example:" in r.stdout


def _paper_take(tmp_path):
    """A recording with the paper's four sensors and its truth: (recording path, truth path)."""
    clip = shared("assets", "motions", "bandai2_raise-up-right-hand_normal_001.bvh")
    rec, truth = tmp_path / "rec.csv", tmp_path / "truth.bvh"
    r = imurig("synth", clip, "--sensors", "paper", "--seed", "2", "--heading", "20",
               "--duration", "2", "--truth-out", truth, "-o", rec)
    assert r.returncode == 0, r.stderr
    return rec, truth


PAPER = {"hips", "rightUpperArm", "rightLowerArm", "rightHand"}


@pytest.mark.parametrize("ext", [".csv", ".glb"])
def test_evaluate_compares_the_driven_bones_by_default(tmp_path, ext):
    rec, truth = _paper_take(tmp_path)
    out = tmp_path / f"anim{ext}"
    r = imurig("retarget", rec, "--rig", "b", "--heading", "20", "-o", out)
    assert r.returncode == 0, r.stderr
    rig = ["--rig", "b"] if ext == ".csv" else []
    js = tmp_path / "d.json"
    r = imurig("evaluate", out, *rig, "--truth", truth, "--json", js)
    assert r.returncode == 0, r.stdout + r.stderr
    d = json.loads(js.read_text())
    assert set(d["bones"]) == PAPER and d["bone_set"] == "driven"
    assert "bones compared: the 4 its sensors drove" in r.stdout
    # the headline is over those four: the followers (e.g. the left arm) are left out
    assert d["overall"]["max_deg"] == max(b["max_deg"] for b in d["bones"].values())
    r = imurig("evaluate", out, *rig, "--truth", truth, "--bones", "all", "--json", js)
    assert r.returncode == 0, r.stdout + r.stderr
    d_all = json.loads(js.read_text())
    assert d_all["bone_set"] == "all" and set(d_all["bones"]) > PAPER
    assert "leftUpperArm" in d_all["bones"]


def test_evaluate_of_a_bvh_says_it_compares_all_bones(tmp_path):
    rec, truth = _paper_take(tmp_path)
    out = tmp_path / "anim.bvh"
    assert imurig("retarget", rec, "--rig", "b", "--heading", "20", "-o", out).returncode == 0
    r = imurig("evaluate", out, "--truth", truth)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "bones compared: all" in r.stdout and "does not say which bones" in r.stdout


def test_driven_bones_come_from_the_mapper_and_survive_a_csv_round_trip(tmp_path):
    from imurig.io.csv import read_animation_csv
    from imurig.mapping import retarget
    from imurig.recording import read_recording

    rec, truth = _paper_take(tmp_path)
    anim = retarget(read_recording(rec), builtin_rig("b"), heading=20.0)
    assert set(anim.driven_bones) == PAPER
    back = read_animation_csv(anim.save(tmp_path / "a.csv"), anim.skeleton)
    assert back.driven_bones == anim.driven_bones
    ev = E.evaluate(back, E.load_animation(truth))
    assert set(ev.bones) == PAPER and ev.bone_set == "driven"
    assert E.load_animation(truth).driven_bones is None  # a mocap clip: unknown


def test_plot_title_and_legend_fit_the_figure(tmp_path):
    optional("matplotlib")
    truth = random_clip(n=40, seed=11)
    ev = E.evaluate(truth, truth, bones="all")
    assert len(ev.bones) > 12  # a tall legend beside narrow axes
    long = "a title far longer than the axes are wide, " * 4
    for title in (None, long):
        fig = E.error_figure(ev, title=title)
        renderer = fig.canvas.get_renderer()
        ax = fig.axes[0]
        for box in (ax.title.get_window_extent(renderer),
                    ax.get_legend().get_window_extent(renderer)):
            assert box.x0 >= 0 and box.x1 <= fig.bbox.width, (title, box)
            assert box.y0 >= 0 and box.y1 <= fig.bbox.height, (title, box)
        if title is long:  # wrapped, not cut: every word is still there
            assert "\n" in ax.get_title() and ax.get_title().split() == long.split()
    assert E.plot_errors(ev, tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_a_bvh_read_onto_the_rig_it_was_written_from_keeps_its_motion(tmp_path):
    # a BVH holds the motion since an axis-aligned rest; read onto a glTF rig (its own rest
    # rotations, its own frame) it must pose that rig as it posed the file's skeleton
    rig = shared("assets", "characters", "mixamo_Soldier.glb")
    clip = shared("assets", "motions", "cmu_131_01_walk_3dsmax.bvh")
    rec, truth = tmp_path / "rec.csv", tmp_path / "truth.bvh"
    r = imurig("synth", clip, "--sensors", "full", "--seed", "5", "--duration", "3",
               "--truth-out", truth, "-o", rec)
    assert r.returncode == 0, r.stderr
    for ext in (".bvh", ".glb"):
        r = imurig("retarget", rec, "--rig", rig, "-o", tmp_path / f"anim{ext}")
        assert r.returncode == 0, r.stderr
    out = tmp_path / "anim.bvh"
    plain, onto = E.load_animation(out), E.load_animation(out, rig=rig)
    # joint positions are a physical fact both readings must agree on (in one frame)
    p_plain = plain.in_frame(onto.skeleton.frame).positions()
    np.testing.assert_allclose(onto.positions(), p_plain, atol=1e-4 * np.ptp(p_plain))
    # and the evaluation of the BVH on the rig is the GLB's, bone for bone (the GLB says
    # which bones the sensors drove)
    found = []
    for how in (["anim.glb"], ["anim.bvh", "--rig", rig]):
        js = tmp_path / "e.json"
        r = imurig("evaluate", tmp_path / how[0], *how[1:], "--truth", truth, "--json", js)
        assert r.returncode == 0, r.stdout + r.stderr
        found.append(json.loads(js.read_text())["bones"])
    driven = set(found[0])
    assert {"hips", "leftUpperLeg", "leftFoot", "rightLowerArm", "head"} <= driven
    for b in driven:
        assert found[1][b]["max_deg"] == pytest.approx(found[0][b]["max_deg"], abs=1e-3), b
    assert max(found[1][b]["max_deg"] for b in ("hips", "leftUpperLeg", "leftFoot")) < 1e-3
