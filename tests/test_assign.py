"""Sensor-to-segment assignment from the motion (``--map auto``, ``imurig assign``).

Synthesised trials: virtual sensors on motion clips with opaque Xsens-style ids in shuffled
columns, every mounting random (the pelvis's too), a random heading; the found map must be
the true one or a refusal, never a wrong map. The real 8-sensor walking trial without its
myIMUMappings.xml: the map found is the XML's and the joint rotations are the XML run's.

The full sweep (4 clips x 3 sensor sets x seeds) is marked slow; its numbers are in
docs/accuracy.md: ``python -m pytest tests/test_assign.py -m slow -s``.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import synth
from imurig.assign import AssignmentError, assign
from imurig.mapping import retarget
from imurig.recording import Recording, read_recording
from imurig.rigs import builtin_rig

from .conftest import imurig_cli, seed, shared

#: The sensor sets of the proof: a lower-body suit as OpenSense's (8), lower body and arms
#: without feet (10), with the hands (12), a full Xsens suit (17).
SETS = {8: "hips,chest,leftUpperLeg,leftLowerLeg,leftFoot,rightUpperLeg,rightLowerLeg,"
           "rightFoot",
        10: "hips,upperChest,leftUpperArm,leftLowerArm,rightUpperArm,rightLowerArm,"
            "leftUpperLeg,leftLowerLeg,rightUpperLeg,rightLowerLeg",
        12: "hips,upperChest,leftUpperArm,leftLowerArm,leftHand,rightUpperArm,rightLowerArm,"
            "rightHand,leftUpperLeg,leftLowerLeg,rightUpperLeg,rightLowerLeg",
        17: "full"}
CLIPS = ["cmu_131_01_walk_3dsmax.bvh", "bandai2_walk_normal_001.bvh",
         "cmu_01_01_playground.bvh", "cmu_13_29_jumpingjacks.bvh"]
WALK = ("data", "opensense_walking_xsens8")


def opaque(rec: Recording, rng) -> tuple[Recording, dict[str, str]]:
    """``rec`` with Xsens-style serials for ids, columns shuffled; returns it and id -> the
    bone the sensor is on."""
    S = len(rec.sensors)
    perm = rng.permutation(S)
    ids = []
    while len(ids) < S:
        i = f"00B4{int(rng.integers(0, 1 << 16)):04X}"
        if i not in ids:
            ids.append(i)
    truth = {ids[n]: rec.sensors[perm[n]] for n in range(S)}
    return Recording(times=rec.times, sensors=ids, q_GS=rec.q_GS[:, perm], frame=rec.frame,
                     bones={}), truth


_CLIP_CACHE = {}


def trial(clip: str, n: int, k: int):
    """Synthesised trial ``k`` of ``clip`` with sensor set ``n``: (recording with opaque ids,
    truth id -> bone, heading in degrees, calibration window, clip skeleton)."""
    if clip not in _CLIP_CACHE:
        _CLIP_CACHE[clip] = synth.load_clip(shared("assets", "motions", clip))
    anim = _CLIP_CACHE[clip]
    rng = np.random.default_rng(seed("assign", clip, n, k))
    h = float(rng.uniform(0, 360))
    syn = synth.synthesize(anim, SETS[n], seed=int(rng.integers(1 << 30)), heading_deg=h)
    rec, truth = opaque(syn.recording, rng)
    return rec, truth, h, syn.tpose_window, anim.skeleton


def placed(found: dict[str, str], skeleton) -> dict[str, str]:
    """The bones found, moved as synth moves a sensor whose bone the clip lacks (T8 onto
    the chest of a clip without an upper chest)."""
    return {s: synth.sensor_bones([b], skeleton)[0][0] for s, b in found.items()}


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    ra = Rotation.from_quat(a.reshape(-1, 4), scalar_first=True)
    rb = Rotation.from_quat(b.reshape(-1, 4), scalar_first=True)
    return float(np.degrees((ra.inv() * rb).magnitude()).max())


def off(a, b):
    return abs((a - b + 180) % 360 - 180)


def check_trial(clip, n, k):
    """'ok' (every sensor right, heading within 3°, the retarget equal to
    the true map's, both with --heading auto, to 1e-6°), 'refused' (with its message) or
    raises on a wrong map."""
    rec, truth, h, tw, sk = trial(clip, n, k)
    try:
        found = assign(rec.q_GS, rec.times, rec.sensors, rec.frame, tpose=tw)
    except AssignmentError as e:
        assert e.expected and "about 10 s of ordinary movement" in e.expected
        return "refused", e.message
    wrong = {truth[s]: b for s, b in placed(found.bones, sk).items() if b != truth[s]}
    assert not wrong, f"{clip} set {n} trial {k}: silent wrong assignment {wrong}"
    assert set(found.bones) == set(truth)
    assert off(found.facing_azimuth_deg, h) < 3.0
    rig = builtin_rig("a")
    auto = retarget(rec, rig, tpose=tw)  # no map, no heading: both from the motion
    # the true map in the names synth was asked for (T8 is upperChest even where the clip
    # carried it on its chest), the heading found the same way from the same knees
    asked = {s: found.bones[s] if placed({s: found.bones[s]}, sk)[s] == b else b
             for s, b in truth.items()}
    named = Recording(times=rec.times, sensors=[asked[s] for s in rec.sensors],
                      q_GS=rec.q_GS, frame=rec.frame, bones={b: b for b in asked.values()})
    given = retarget(named, rig, tpose=tw)
    assert angle_deg(auto.local, given.local) < 1e-6
    return "ok", ""


@pytest.mark.parametrize("clip", CLIPS[:2])
@pytest.mark.parametrize("n", [8, 10])
def test_walks_are_assigned_correctly(clip, n):
    """The fast subset: both walks, the 8 and 10 sensor sets, two trials each."""
    for k in range(2):
        got, why = check_trial(clip, n, k)
        assert got == "ok", why


def test_rigid_knees_are_refused_naming_the_movement():
    """CMU's jumping jacks keep the knees at one angle: thigh and shank move as one body,
    and the motion cannot tell them apart."""
    rec, truth, h, tw, _ = trial("cmu_13_29_jumpingjacks.bvh", 8, 0)
    with pytest.raises(AssignmentError) as e:
        assign(rec.q_GS, rec.times, rec.sensors, rec.frame, tpose=tw)
    assert "thighs and shanks move alike" in e.value.message
    assert "walking a few steps" in e.value.fix
    assert all(s in rec.sensors for s in e.value.message.split(": ")[-1].split(", "))


def test_shoulders_rigid_with_the_trunk_are_refused():
    """On CMU's walk the clavicles never move against the upper chest."""
    spec = ("hips,upperChest,leftShoulder,leftUpperArm,leftLowerArm,rightShoulder,"
            "rightUpperArm,rightLowerArm,leftUpperLeg,leftLowerLeg,rightUpperLeg,rightLowerLeg")
    rec, tw = _synth_walk(spec, lambda ids, q: (ids, q))
    e = _refusal(rec, tpose=tw)
    assert "equally like the torso" in e.message
    named = e.message.split(": ")[-1].split(", ")
    assert set(named) <= {"upperChest", "leftShoulder", "rightShoulder"}
    assert "shrugging" in e.fix


def test_a_tpose_only_clip_is_refused():
    """3 s and 10 s of standing in the T-pose: nothing bends, nothing is guessed."""
    anim = synth.load_clip(shared("assets", "motions", "cmu_131_01_walk_3dsmax.bvh"))
    for still, msg in ((3.0, "too short"), (10.0, "no pair of sensors bends like a knee")):
        syn = synth.synthesize(anim, SETS[8], seed=3, heading_deg=40.0, tpose_seconds=still)
        r = syn.recording
        keep = r.times < still - 1e-9
        rec, _ = opaque(Recording(times=r.times[keep], sensors=r.sensors,
                                  q_GS=r.q_GS[keep], frame=r.frame), np.random.default_rng(1))
        with pytest.raises(AssignmentError) as e:
            assign(rec.q_GS, rec.times, rec.sensors, rec.frame)
        assert msg in e.value.message
        assert "walking a few steps" in e.value.fix or "walking" in e.value.expected


def test_named_sensors_are_kept_and_the_rest_found():
    rec, truth, h, tw, sk = trial("bandai2_walk_normal_001.bvh", 8, 0)
    pelvis = next(s for s, b in truth.items() if b == "hips")
    found = assign(rec.q_GS, rec.times, rec.sensors, rec.frame, tpose=tw,
                   known={pelvis: "hips"})
    assert found.how[pelvis] == "named" and found.bones[pelvis] == "hips"
    assert placed(found.bones, sk) == truth


def test_walking_trial_map_equals_the_xml_and_so_do_the_angles():
    """The real trial with no myIMUMappings.xml and no --heading."""
    walk = shared(*WALK)
    with_xml = read_recording(walk / "IMUData", sensor_map=walk / "myIMUMappings.xml")
    bare = read_recording(walk / "IMUData")
    assert bare.bones == {}
    found = assign(bare.q_GS, bare.times, bare.sensors, bare.frame)
    assert found.bones == with_xml.bones
    rig = builtin_rig("a")
    auto = retarget(bare, rig)
    xml = retarget(with_xml, rig)
    assert angle_deg(auto.local, xml.local) < 1e-9
    assert auto.report.assignment["00B42279"]["bone"] == "hips"


def test_assign_command_writes_a_map_that_retarget_reads(tmp_path):
    walk = shared(*WALK)
    out = tmp_path / "map.toml"
    r = imurig_cli("assign", walk / "IMUData", "-o", out)
    assert r.returncode == 0, r.stderr
    assert "8 sensors placed from the motion" in r.stdout
    from imurig.recording import read_sensor_map

    ids, frame = read_sensor_map(out)
    xml, _ = read_sensor_map(walk / "myIMUMappings.xml")
    from imurig.recording import resolve_bones

    assert resolve_bones(list(ids), ids) == resolve_bones(list(xml), xml) and frame
    info = imurig_cli("info", walk / "IMUData", "--json")
    assert info.returncode == 0, info.stderr
    import json

    shown = json.loads(info.stdout)["assignment"]
    assert shown["00B42279"].startswith("hips (confidence")
    r = imurig_cli("retarget", walk / "IMUData", "--rig", "a", "-o", tmp_path / "w.bvh")
    assert r.returncode == 0, r.stderr
    assert "segments found from the motion" in r.stdout
    assert "heading from the motion (knees" in r.stdout


def test_assign_command_refusal_names_the_sensors(tmp_path):
    """A recording too short to decide: exit 2, the sensors and the movement named."""
    walk = shared(*WALK)
    rec = read_recording(walk / "IMUData")
    from imurig.io.csv import write_recording_csv

    short = Recording(times=rec.times[:200], sensors=rec.sensors, q_GS=rec.q_GS[:200],
                      frame=rec.frame)
    path = write_recording_csv(short, tmp_path / "short.csv")
    r = imurig_cli("assign", path, "-o", tmp_path / "m.toml")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "too short to tell the sensors apart" in r.stderr and "00B42279" in r.stderr
    assert "walking a few steps" in r.stderr
    assert not (tmp_path / "m.toml").exists()


@pytest.mark.slow
def test_sweep_never_assigns_wrongly():
    """Every clip and set, ten trials each: correct or refused, never wrong (the table of
    docs/accuracy.md)."""
    rows, headings = [], {}
    for clip in CLIPS:
        for n in SETS:
            ok = refused = 0
            reasons = set()
            for k in range(10):
                got, why = check_trial(clip, n, k)
                ok += got == "ok"
                refused += got == "refused"
                if why:
                    reasons.add(why.split(":")[0])
                headings.setdefault(clip, []).append(heading_off(clip, n, k))
            rows.append((clip, n, ok, refused, "; ".join(sorted(reasons))))
    print("\n| clip | sensors | correct | refused | wrong | refusals |\n|---|---|---|---|---|---|")
    for clip, n, ok, refused, why in rows:
        print(f"| {clip} | {n} | {ok} | {refused} | 0 | {why} |")
    print("\n| clip | trials | heading error ° (median) | (largest) |\n|---|---|---|---|")
    for clip, errs in headings.items():
        print(f"| {clip} | {len(errs)} | {np.median(errs):.2g} | {max(errs):.2g} |")
    assert max(max(e) for e in headings.values()) < 3.0


def heading_off(clip, n, k):
    """How far (°) ``--heading auto`` puts the facing of trial ``k`` from the synthesised one,
    with the true map (a refused assignment still has a heading to check)."""
    rec, truth, h, tw, _ = trial(clip, n, k)
    named = Recording(times=rec.times, sensors=[truth[s] for s in rec.sensors],
                      q_GS=rec.q_GS, frame=rec.frame, bones={b: b for b in truth.values()})
    return off(retarget(named, builtin_rig("a"), tpose=tw).report.heading.facing_azimuth_deg, h)


def _walk_with(change):
    """The real walking trial (no map) changed by ``change(ids, q) -> (ids, q)``."""
    rec = read_recording(shared(*WALK) / "IMUData")
    ids, q = change(list(rec.sensors), np.array(rec.q_GS))
    return Recording(times=rec.times, sensors=ids, q_GS=q, frame=rec.frame)


def _refusal(rec, **kw):
    with pytest.raises(AssignmentError) as e:
        assign(rec.q_GS, rec.times, rec.sensors, rec.frame, **kw)
    return e.value


PELVIS, TIBIA_R, CALCN_L = "00B42279", "00B4227D", "00B421E6"


def _drop(*gone):
    return lambda ids, q: ([i for i in ids if i not in gone],
                           q[:, [k for k, i in enumerate(ids) if i not in gone]])


def _copy(src, new):
    return lambda ids, q: (ids + [new], np.concatenate((q, q[:, [ids.index(src)]]), axis=1))


def test_one_knee_only_is_refused():
    e = _refusal(_walk_with(_drop(TIBIA_R, "00B421EF")))
    assert e.message.startswith("only one pair of sensors bends like a knee: ")
    assert "both knees bending" in e.fix


def test_a_thigh_and_a_foot_are_not_taken_for_a_knee():
    """Without the right shank's sensor the right thigh and foot bend like a knee too; their
    far end moves twice as much as the near one where the left knee's shank moves 1.6 times
    as much: refused, never a foot driving a shank."""
    e = _refusal(_walk_with(_drop(TIBIA_R)))
    assert e.message.startswith("the two knees differ (the far segment moves 1.56 and 2.06")
    assert "one pair may be a thigh and a foot" in e.message
    assert "a sensor on each shank" in e.fix


def test_no_sensor_left_for_the_pelvis_is_refused():
    e = _refusal(_walk_with(_drop(PELVIS, "00B42268", CALCN_L, "00B421EF")))
    assert e.message.startswith("there is no sensor left for the pelvis")


def test_two_sensors_moving_as_one_pelvis_are_refused():
    """A second sensor strapped on the pelvis beside the first: the motion cannot say which
    one is the pelvis, and says so."""
    e = _refusal(_walk_with(_copy(PELVIS, "00B4FFFF")))
    assert "equally little, like a pelvis" in e.message
    assert PELVIS in e.message and "00B4FFFF" in e.message


def test_two_sensors_moving_as_one_foot_are_refused():
    e = _refusal(_walk_with(_copy(CALCN_L, "00B4FFFE")))
    assert "equally little, like a foot" in e.message
    assert CALCN_L in e.message and "00B4FFFE" in e.message


def test_a_sensor_the_motion_places_nowhere_is_refused():
    """A sensor lying still on a table beside the subject."""
    def still(ids, q):
        one = np.zeros((q.shape[0], 1, 4))
        one[..., 0] = 1.0
        return ids + ["table"], np.concatenate((q, one), axis=1)

    e = _refusal(_walk_with(still))
    assert e.message.startswith("the motion does not say where these sensors are: ")
    assert "table" in e.message


def test_a_found_segment_a_named_sensor_drives_is_refused():
    rec = _walk_with(lambda ids, q: (ids, q))
    e = _refusal(rec, known={PELVIS: "leftFoot"})
    assert "which a named sensor drives" in e.message and CALCN_L in e.message


def _synth_walk(spec: str, change):
    """CMU's walk with the sensors of ``spec`` named by bone, changed by ``change``."""
    anim = synth.load_clip(shared("assets", "motions", CLIPS[0]))
    syn = synth.synthesize(anim, spec, seed=21, heading_deg=130.0)
    r = syn.recording
    ids, q = change(list(r.sensors), np.array(r.q_GS))
    return Recording(times=r.times, sensors=ids, q_GS=q, frame=r.frame), syn.tpose_window


ARMS_AND_LEGS = SETS[12]


def _as(pairs):
    """Replace the columns ``new <- old`` by copies of ``old``."""
    def change(ids, q):
        q = q.copy()
        for new, old in pairs:
            q[:, ids.index(new)] = q[:, ids.index(old)]
        return ids, q
    return change


def test_the_same_way_for_both_legs_is_refused():
    """Both legs doing the same thing (the right leg's sensors reading the left's): no side
    can be told."""
    rec, tw = _synth_walk(ARMS_AND_LEGS, _as([("rightUpperLeg", "leftUpperLeg"),
                                              ("rightLowerLeg", "leftLowerLeg")]))
    e = _refusal(rec, tpose=tw)
    assert e.message.startswith("the legs' left and right cannot be told (thigh abduction "
                                "differs by +0.0°")
    assert "jumping jacks or side steps" in e.fix


def test_both_elbows_bending_the_same_way_are_refused():
    rec, tw = _synth_walk(ARMS_AND_LEGS, _as([("rightUpperArm", "leftUpperArm"),
                                              ("rightLowerArm", "leftLowerArm"),
                                              ("rightHand", "leftHand")]))
    e = _refusal(rec, tpose=tw)
    assert e.message.startswith("both elbows bend the same way")
    assert "swinging the arms with the elbows bending" in e.fix


def test_two_sensors_moving_as_one_hand_are_refused():
    rec, tw = _synth_walk(ARMS_AND_LEGS, _copy("leftHand", "extra"))
    e = _refusal(rec, tpose=tw)
    assert "equally little, like a hand" in e.message
    assert "leftHand" in e.message and "extra" in e.message and "wrists" in e.fix


def test_a_hand_is_never_taken_for_a_shoulder(monkeypatch):
    """CMU's right hand turns against its forearm at 3.2 times the elbow's rate; with the
    wrist rule held to 2.5 times it is not placed as a hand, and then refused as placed
    nowhere, not read as a shoulder (which moves less than the upper arm, and less against
    the trunk). With the rule's own 3.5 it is the right hand."""
    from imurig import assign as A

    rec, tw = _synth_walk(ARMS_AND_LEGS, lambda ids, q: (ids, q))
    assert assign(rec.q_GS, rec.times, rec.sensors, rec.frame,
                  tpose=tw).bones["rightHand"] == "rightHand"
    monkeypatch.setattr(A, "HAND_MAX", 2.5)
    e = _refusal(rec, tpose=tw)
    assert e.message == "the motion does not say where these sensors are: rightHand"


def test_a_long_take_is_read_evenly_spaced_and_gives_the_same_map():
    """Twenty walking trials end to end (48,640 samples, over MAX_SAMPLES): the same map."""
    from imurig import assign as A

    walk = shared(*WALK)
    rec = read_recording(walk / "IMUData", sensor_map=walk / "myIMUMappings.xml")
    q = np.concatenate([rec.q_GS] * 20)
    assert len(q) > A.MAX_SAMPLES
    found = assign(q, np.arange(len(q)) / rec.rate, rec.sensors, rec.frame)
    assert found.bones == rec.bones


def _bent_slowly(upper, lower, deg=60.0):
    """``upper`` made to read ``lower``'s motion with a slow bend about up between them (one
    cycle over the take, up to ``deg``): an elbow-like hinge whose two sides turn alike."""
    def change(ids, q):
        q = q.copy()
        lo = q[:, ids.index(lower)]
        n = len(q)
        angle = np.deg2rad(deg) * (1 - np.cos(2 * np.pi * np.arange(n) / n)) / 2
        up_S = Rotation.from_quat(lo[0], scalar_first=True).inv().apply([0.0, 0.0, 1.0])
        bend = Rotation.from_rotvec(np.outer(-angle, up_S))  # in the lower sensor's frame
        q[:, ids.index(upper)] = (Rotation.from_quat(lo, scalar_first=True) * bend
                                  ).as_quat(scalar_first=True)
        return ids, q
    return change


def test_an_upper_and_a_lower_arm_moving_alike_are_refused():
    """An elbow that bends (a hinge) while its two segments turn at the same rate: which is
    the upper arm cannot be told from the activity."""
    rec, tw = _synth_walk(ARMS_AND_LEGS, _bent_slowly("leftUpperArm", "leftLowerArm"))
    e = _refusal(rec, tpose=tw)
    assert e.message.startswith("an upper and a lower arm move alike (activity ratio 1.0")
    assert "leftUpperArm" in e.message and "leftLowerArm" in e.message
    assert "swinging the arms with the elbows bending" in e.expected


def test_a_sensor_moving_equally_with_both_upper_arms_is_refused():
    """A sensor on the trunk rocking ±5° about the forward axis twice a second (no shoulder,
    no head, not the torso: it moves more against the pelvis): on Bandai's walk, whose arms
    swing alike, it moves less than either upper arm and as far from each (1.20 and 1.24
    rad RMS for the chest), so it cannot be given a side."""
    anim = synth.load_clip(shared("assets", "motions", CLIPS[1]))
    syn = synth.synthesize(anim, ARMS_AND_LEGS, seed=21, heading_deg=130.0)
    r = syn.recording
    ids = list(r.sensors)
    chest = Rotation.from_quat(r.q_GS[:, ids.index("chest")], scalar_first=True)
    roll = np.deg2rad(5.0) * np.sin(2 * np.pi * r.times / 0.5)
    extra = (Rotation.from_rotvec(np.outer(roll, [1.0, 0.0, 0.0])) * chest
             ).as_quat(scalar_first=True)
    extra *= np.where(np.sum(extra * r.q_GS[:, ids.index("chest")], axis=-1) < 0, -1, 1)[:, None]
    rec = Recording(times=r.times, sensors=ids + ["extra"], frame=r.frame,
                    q_GS=np.concatenate((r.q_GS, extra[:, None]), axis=1))
    e = _refusal(rec, tpose=syn.tpose_window)
    assert e.message == "a sensor moves equally with both upper arms: extra"
    assert "lifting one arm after the other" in e.expected
