"""--heading auto: the subject's facing read from the knees (else the hips), with a
confidence, and an explicit pelvis axis refused when the motion contradicts it.

The synthetic legs are built with scipy: flexion of a knee swings the shank's lower end
backwards, of a hip the thigh's forwards (x forward, y left, z up)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import frames as fr
from imurig import heading_auto, synth
from imurig.errors import MappingError
from imurig.mapping import retarget
from imurig.rigs import builtin_rig

from .conftest import seed, shared


def _q(rot: Rotation) -> np.ndarray:
    return rot.as_quat(scalar_first=True)


def legs(n=600, rate=60.0, knees=True, bend=1.0):
    """Truth ``D_R`` of a stepping-on-the-spot motion: hips flex forward to 30° and extend to
    10°, knees bend to 60° (``bend`` scales both); the pelvis turns ±5°."""
    t = np.arange(n) / rate
    ph = 2 * np.pi * t / 1.2
    pelvis = Rotation.from_rotvec(np.outer(np.deg2rad(5) * np.sin(ph), [0, 0, 1]))
    truth = {"hips": _q(pelvis)}
    for side, shift in (("left", 0.0), ("right", np.pi)):
        hip = np.deg2rad(10 + 20 * np.sin(ph + shift)) * bend  # +30 flexion .. -10 extension
        knee = np.deg2rad(30 - 30 * np.cos(ph + shift + 0.6)) * bend  # 0 .. 60, never back
        thigh = pelvis * Rotation.from_rotvec(np.outer(-hip, [0, 1, 0]))  # flexion: about -y
        truth[f"{side}UpperLeg"] = _q(thigh)
        if knees:
            shank = thigh * Rotation.from_rotvec(np.outer(knee, [0, 1, 0]))
            truth[f"{side}LowerLeg"] = _q(shank)
    # a still calibration first: the truth is the T-pose at t = 0
    for q in truth.values():
        q[: int(rate)] = [1, 0, 0, 0]
    return t, truth


def estimate(rec):
    F = fr.get(rec.frame)
    bones = [rec.bones[s] for s in rec.sensors]
    return heading_auto.facing_from_motion(rec.q_GS, rec.q_GS[0], bones, F.up, F.forward)


def azimuth(rec, est):
    F = fr.get(rec.frame)
    return heading_auto.azimuth(est.facing_G, F.up, F.forward)


def off(a, b):
    return abs((a - b + 180) % 360 - 180)


@pytest.mark.parametrize("frame", ["xsens-nwu", "enu", "ned"])
def test_knees_give_the_facing_whatever_the_mountings(frame):
    rng = np.random.default_rng(seed("knees", frame))
    t, truth = legs()
    for _ in range(5):
        h = float(rng.uniform(0, 360))
        rec = synth.virtual_recording(t, truth, frame=frame, heading_deg=h,
                                      seed=int(rng.integers(1 << 30)))
        est = estimate(rec)
        assert est.method == "knees"
        assert off(azimuth(rec, est), h) < 1e-6
        assert est.confidence > 0.99


def test_hips_alone_give_the_facing_from_their_range():
    """Without shank sensors the hips' flexion (further than extension) tells front from
    back: the estimate is not 180° off."""
    t, truth = legs(knees=False)
    rec = synth.virtual_recording(t, truth, heading_deg=200.0, seed=4)
    est = estimate(rec)
    assert est.method == "hips"
    assert off(azimuth(rec, est), 200.0) < 1e-6


def test_straight_legs_give_no_estimate():
    t, truth = legs(bend=0.2)  # knees to 12°, hips to 6°: below the bend that counts
    rec = synth.virtual_recording(t, truth, seed=1)
    assert estimate(rec) is None


def _rig_and_rec(h=70.0, bend=1.0, **kw):
    t, truth = legs(bend=bend, **kw)
    return builtin_rig("a"), synth.virtual_recording(t, truth, heading_deg=h, seed=9)


def test_auto_is_the_default_and_equals_the_true_heading():
    rig, rec = _rig_and_rec(h=70.0)
    auto = retarget(rec, rig)
    given = retarget(rec, rig, heading=70.0)
    assert "the motion (knees" in auto.report.heading.heading_from
    assert "confidence 1.00" in auto.report.heading.heading_from
    ang = Rotation.from_quat(auto.local.reshape(-1, 4), scalar_first=True).inv() \
        * Rotation.from_quat(given.local.reshape(-1, 4), scalar_first=True)
    assert np.degrees(ang.magnitude()).max() < 1e-6


def test_auto_without_motion_falls_back_to_the_pelvis_and_says_so():
    rig, rec = _rig_and_rec(bend=0.2)
    anim = retarget(rec, rig)
    assert anim.report.heading.heading_from.startswith(
        "hips sensor axis [1.0, 0.0, 0.0] (assumed: ")
    assert "no knee or hip bent more than 15°" in anim.report.heading.heading_from


def test_auto_without_motion_or_pelvis_is_refused():
    rig, rec = _rig_and_rec(bend=0.2)
    keep = [s for s in rec.sensors if s != "hips"]
    rec = type(rec)(times=rec.times, sensors=keep,
                    q_GS=rec.q_GS[:, [rec.sensors.index(s) for s in keep]], frame=rec.frame,
                    bones={s: s for s in keep})
    with pytest.raises(MappingError) as e:
        retarget(rec, rig)
    assert "--heading auto cannot find the facing" in e.value.message
    assert "there is no pelvis sensor" in e.value.message
    assert "--heading DEG" in e.value.fix


def test_a_pelvis_axis_against_the_knees_is_refused_naming_the_one_that_fits():
    rig, rec = _rig_and_rec(h=30.0)
    ax = synth.forward_axis(rec, "hips")  # the pelvis sensor's axis pointing forward
    ok = retarget(rec, rig, heading="pelvis:" + ",".join(map(repr, ax.tolist())))
    assert ok.report.heading.facing_azimuth_deg == pytest.approx(30.0, abs=1e-6)
    with pytest.raises(MappingError) as e:
        retarget(rec, rig, heading="pelvis:" + ",".join(map(repr, (-ax).tolist())))
    assert "points 180° away from the facing the knees show" in e.value.message
    assert "the knees would bend backwards" in e.value.message
    fits = e.value.fix.split()[2]  # "use --heading hips:+y, ..."
    assert fits.startswith("hips:") and fits.rstrip(",") in e.value.expected
    # the named axis is the signed unit axis nearest to the true forward axis
    k = int(np.argmax(np.abs(ax)))
    assert fits.rstrip(",") == "hips:" + ("+" if ax[k] > 0 else "-") + "xyz"[k]


CLIPS = ["cmu_131_01_walk_3dsmax.bvh", "cmu_01_01_playground.bvh",
         "cmu_13_29_jumpingjacks.bvh", "bandai2_walk_normal_001.bvh"]


@pytest.mark.parametrize("clip", CLIPS)
def test_clips_facing_within_tolerance(clip):
    """CMU's knees are hinges (exact to the BVH text's digits); Bandai's walk toes its knee
    axes out by -4.5° and +13.3° from the hip line, and the direction of travel brings it
    within 3° (docs/accuracy.md)."""
    anim = synth.load_clip(shared("assets", "motions", clip))
    rng = np.random.default_rng(seed("clip-heading", clip))
    h = float(rng.uniform(0, 360))
    syn = synth.synthesize(anim, "full", seed=int(rng.integers(1 << 30)), heading_deg=h)
    est = estimate(syn.recording)
    tol = 3.0 if clip.startswith("bandai") else 1e-3  # BVH text: 6 digits
    assert off(azimuth(syn.recording, est), h) < tol
    assert est.confidence > 0.9


def test_bandai_walk_facing_needs_the_direction_of_travel():
    """Bandai's knees alone (no pelvis sensor: no gait cue) leave the facing more than 3°
    off; with the pelvis the shanks' swing line, whose two sides agree better than the
    knees' axes, outweighs them and brings it within 3°."""
    anim = synth.load_clip(shared("assets", "motions", "bandai2_walk_normal_001.bvh"))
    h = 251.0
    rec = synth.synthesize(anim, "full", seed=7, heading_deg=h).recording
    F = fr.get(rec.frame)
    bones = [rec.bones[s] for s in rec.sensors]
    with_gait = heading_auto.facing_from_motion(rec.q_GS, rec.q_GS[0], bones, F.up, F.forward)
    knees = heading_auto.facing_from_motion(
        rec.q_GS, rec.q_GS[0], [b if b != "hips" else "none" for b in bones], F.up, F.forward)
    assert knees.gait is None and off(azimuth(rec, knees), h) > 3.0
    assert with_gait.gait is not None and with_gait.gait["weight"] > 0.5
    assert with_gait.gait["sides_deg"] < with_gait.spread_deg
    assert off(azimuth(rec, with_gait), h) < 3.0


def test_walking_trial_facing_from_the_knees():
    """The real 8-sensor trial: both knees agree within 5°, and the facing is within 15° of
    the pelvis sensor's +z (OpenSense's base heading axis for this trial); +x, tilted 73°
    from horizontal, is refused naming +z."""
    from imurig.recording import read_recording

    walk = shared("data", "opensense_walking_xsens8")
    rec = read_recording(walk / "IMUData", sensor_map=walk / "myIMUMappings.xml")
    est = estimate(rec)
    az = [v["facing_azimuth_deg"] for v in est.joints.values()]
    assert len(az) == 2 and off(*az) < 5
    rig = builtin_rig("a")
    z = retarget(rec, rig, heading="pelvis:+z")
    assert off(azimuth(rec, est), z.report.heading.facing_azimuth_deg) < 15
    with pytest.raises(MappingError) as e:
        retarget(rec, rig, heading="pelvis:+x")
    assert "hips:+z fits" in e.value.expected
