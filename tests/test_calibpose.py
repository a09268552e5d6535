"""The calibration pose: T, N or A (--pose t|n|a|auto).

The rig's reference for N and A is checked against physical facts (the arm's direction,
where the palm faces), the lead-ins of synth against the T-pose result, and auto against
every clip and pose."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import calibpose, synth
from imurig import frames as fr
from imurig.errors import MappingError
from imurig.mapping import retarget
from imurig.rigs import builtin_rig

from .conftest import imurig_cli, shared

CLIPS = ["cmu_131_01_walk_3dsmax.bvh", "bandai2_walk_normal_001.bvh",
         "cmu_01_01_playground.bvh", "cmu_13_29_jumpingjacks.bvh"]


def test_parse_spellings_and_refusal():
    assert [calibpose.parse(s) for s in ("T", "n-pose", "A pose", None, "AUTO")] == \
        ["t", "n", "a", "auto", "auto"]
    with pytest.raises(MappingError) as e:
        calibpose.parse("x")
    assert "unknown calibration pose 'x'" in e.value.message and "--pose n" in e.value.fix


@pytest.mark.parametrize("rig", ["a", "b"])
@pytest.mark.parametrize("pose,down", [("t", 0.0), ("a", 45.0), ("n", 90.0)])
def test_arms_point_where_the_pose_says(rig, pose, down):
    """Upper arm -> lower arm -> hand straight, ``down`` degrees below horizontal, in the
    body's frontal plane; the palm, down in the T, faces the body in the N."""
    sk = builtin_rig(rig)
    world = calibpose.pose_world(sk, pose)
    pos = sk.positions(sk.local_from_world(world))
    F = fr.get(sk.frame)
    fwd = sk.facing()
    T = sk.tpose_world()
    for side in ("left", "right"):
        h = sk.humanoid
        d = pos[h[side + "LowerArm"]] - pos[h[side + "UpperArm"]]
        d /= np.linalg.norm(d)
        elev = np.degrees(np.arcsin(d @ F.up))
        assert elev == pytest.approx(-down, abs=1e-9)
        assert abs(d @ fwd) < 1e-9  # still in the frontal plane
        e = pos[h[side + "Hand"]] - pos[h[side + "LowerArm"]]
        assert np.degrees(np.arccos(np.clip(e @ d / np.linalg.norm(e), -1, 1))) < 1e-6
        # the hand's rotation from the T-pose is the same turn about forward (scipy)
        turn = Rotation.from_quat(world[h[side + "Hand"]], scalar_first=True) * \
            Rotation.from_quat(T[h[side + "Hand"]], scalar_first=True).inv()
        rv = turn.as_rotvec()
        assert np.degrees(np.linalg.norm(rv)) == pytest.approx(down, abs=1e-6)
        if down:
            assert abs(rv @ fwd) / np.linalg.norm(rv) == pytest.approx(1.0, abs=1e-9)
        if pose == "n":  # the T's palm normal (down) now points at the body's midline
            palm = turn.apply(-F.up)
            midline = -np.cross(F.up, fwd) if side == "left" else np.cross(F.up, fwd)
            assert palm @ midline == pytest.approx(1.0, abs=1e-9)


def _angle_deg(a, b):
    ra = Rotation.from_quat(a.reshape(-1, 4), scalar_first=True)
    rb = Rotation.from_quat(b.reshape(-1, 4), scalar_first=True)
    return float(np.degrees((ra.inv() * rb).magnitude()).max())


@pytest.mark.parametrize("clip", CLIPS)
def test_lead_ins_give_the_tpose_result_and_auto_tells_the_pose(clip):
    anim = synth.load_clip(shared("assets", "motions", clip))
    rig = builtin_rig("a")
    out = {}
    for pose in "tna":
        syn = synth.synthesize(anim, "full", seed=11, heading_deg=200.0, pose=pose)
        a = retarget(syn.recording, rig, tpose=syn.tpose_window, heading=200.0)
        assert a.report.calibration_pose.startswith(calibpose.NAMES[pose] + " (from elbow axes")
        given = retarget(syn.recording, rig, tpose=syn.tpose_window, heading=200.0, pose=pose)
        assert _angle_deg(a.local, given.local) == 0.0
        out[pose] = (a, syn.offset)
    t, off = out["t"]
    k = int(round(off * t.fps))
    for pose in "na":
        assert _angle_deg(t.local[k:], out[pose][0].local[k:]) < 1e-6


def test_no_arm_sensor_means_no_pose():
    anim = synth.load_clip(shared("assets", "motions", CLIPS[0]))
    syn = synth.synthesize(anim, "hips,leftUpperLeg,leftLowerLeg,rightUpperLeg,rightLowerLeg",
                           seed=2, heading_deg=10.0, pose="n")
    a = retarget(syn.recording, builtin_rig("a"), tpose=syn.tpose_window)
    assert a.report.calibration_pose is None


def test_straight_elbows_leave_the_tpose_assumed_and_say_why():
    t, truth = synth.arm_circles(rate=30.0)
    straight = {b: q for b, q in truth.items() if b != "rightLowerArm"}
    straight["rightLowerArm"] = truth["rightUpperArm"]  # the elbow never bends
    rec = synth.virtual_recording(t, straight, seed=3)
    a = retarget(rec, builtin_rig("a"), heading=0.0)
    assert a.report.calibration_pose.startswith("T-pose (assumed: no elbow with an upper- and "
                                                "a lower-arm sensor bent more than 15° about "
                                                "one axis")


def test_cli_pose_flag(tmp_path):
    syn_out = tmp_path / "n.csv"
    r = imurig_cli("synth", shared("assets", "motions", CLIPS[0]), "--pose", "n",
                   "--heading", "30", "-o", syn_out)
    assert r.returncode == 0, r.stderr
    r = imurig_cli("retarget", syn_out, "--rig", "a", "--tpose", "0:1", "-o",
                   tmp_path / "n.bvh")
    assert r.returncode == 0, r.stderr
    assert "calibration pose: N-pose (from elbow axes" in r.stdout
    r = imurig_cli("retarget", syn_out, "--rig", "a", "--pose", "x", "-o", tmp_path / "x.bvh")
    assert r.returncode == 2 and "--pose" in r.stderr and "Traceback" not in r.stderr


def test_live_capture_in_the_n_pose_matches_the_offline_mapping():
    """The live T-pose capture takes the same poses: an N-pose lead captured live maps as the
    offline --pose n does; auto, which needs motion, is refused with the fix."""
    from imurig.errors import ImuRigError
    from imurig.live.online import OnlineMapper

    anim = synth.load_clip(shared("assets", "motions", CLIPS[0]))
    syn = synth.synthesize(anim, "full", seed=4, heading_deg=80.0, pose="n", tpose_seconds=1.0)
    rec = syn.recording
    rig = builtin_rig("b")
    offline = retarget(rec, rig, heading=80.0, pose="n", free_limbs="relaxed")
    m = OnlineMapper(rig, dict(rec.bones), rec.frame, heading=80.0, pose="n")
    m.update([(float(rec.times[0]), s, tuple(rec.q_GS[0, k]), 0.0)
              for k, s in enumerate(rec.sensors)], 0.0)
    m.capture_tpose(0.0)
    for i in (150, 400, 700):
        now = float(rec.times[i])
        m.update([(now, s, tuple(rec.q_GS[i, k]), now) for k, s in enumerate(rec.sensors)],
                 now)
        assert _angle_deg(m.local(), offline.local[i]) < 1e-9
    with pytest.raises(ImuRigError) as e:
        OnlineMapper(rig, dict(rec.bones), rec.frame, heading=80.0, pose="auto")
    assert "cannot tell the pose from the motion" in e.value.message
    assert "--pose n" in e.value.fix
