"""Joint angles: model coordinates, ISB angles against scipy, gait cycles, the .mot file."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import angles as A
from imurig import quat as Q
from imurig.errors import FormatError
from imurig.io.osim import read_osim

from .conftest import needs, seed, shared

WALK = ("data", "opensense_walking_xsens8")
MODEL = (*WALK, "model", "Rajagopal_2015.osim")


def sp(q):
    """scipy Rotation of w-first quaternions."""
    return Rotation.from_quat(np.asarray(q), scalar_first=True)


def q_of(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def random_coordinates(model, n, rng):
    vals = {c: rng.uniform(-0.6, 0.6, n) for c in model.coordinates}
    for c in model.coordinates:
        if c.startswith("knee_angle"):
            vals[c] = rng.uniform(0.0, 1.8, n)
    return vals


def test_builtin_rajagopal_is_the_model_file():
    """The built-in conventions drive every body of the Rajagopal 2015 .osim identically."""
    m = read_osim(shared(*MODEL))
    rng = np.random.default_rng(seed("rajagopal"))
    vals = random_coordinates(m, 40, rng)
    fa, fb = A.set_coordinates(m, vals, 40), A.set_coordinates(A.RAJAGOPAL, vals, 40)
    assert set(fa) - set(fb) == {"patella_r", "patella_l"}  # no coordinate of ours moves them
    for body, q in fb.items():
        assert np.degrees(Q.angle(Q.mul(Q.conj(fa[body]), q)).max()) < 1e-4, body
    assert set(A.RAJAGOPAL.coordinates) <= set(m.coordinates)
    # the angles (written in degrees) and the translations (metres) told apart alike
    assert A.RAJAGOPAL.rotational == m.rotational & set(A.RAJAGOPAL.coordinates)
    assert {"pelvis_tilt", "knee_angle_r"} <= m.rotational and "pelvis_tx" not in m.rotational
    assert {"subtalar_angle_r", "subtalar_angle_l", "mtp_angle_r", "mtp_angle_l"} <= m.locked
    assert not m.locked & {"knee_angle_r", "ankle_angle_l", "hip_rotation_r"}


def test_a_locked_coordinate_is_held_at_zero():
    """The model file locks the subtalar joints: they stay zero and are not written, the
    ankle then takes the foot's motion alone; with them at zero the truth is recovered."""
    m = read_osim(shared(*MODEL))
    rng = np.random.default_rng(seed("locked"))
    vals = random_coordinates(m, 30, rng)
    vals["subtalar_angle_r"] = vals["subtalar_angle_l"] = np.zeros(30)
    fk = A.set_coordinates(m, vals, 30)
    c = A.coordinates(m, {b: fk[b] for b in ("pelvis", "femur_r", "tibia_r", "calcn_r")})
    assert "subtalar_angle_r" not in c.names and "subtalar_angle_r" in c.locked
    assert "subtalar_angle_r" not in c.undetermined
    i = c.names.index("ankle_angle_r")
    assert np.degrees(np.abs(c.values[:, i] - vals["ankle_angle_r"])).max() < 1e-6


def test_hip_and_pelvis_are_intrinsic_zxy_as_scipy_says():
    """pelvis in ground and femur in pelvis: scipy's intrinsic ZXY of the coordinates (the
    left hip's adduction and rotation mirrored)."""
    rng = np.random.default_rng(seed("hip zxy"))
    vals = random_coordinates(A.RAJAGOPAL, 30, rng)
    fk = A.set_coordinates(A.RAJAGOPAL, vals, 30)
    pel = Rotation.from_euler("ZXY", np.column_stack(
        [vals["pelvis_tilt"], vals["pelvis_list"], vals["pelvis_rotation"]]))
    assert np.allclose((sp(fk["pelvis"]).inv() * pel).magnitude(), 0, atol=1e-9)
    for s, m in (("r", 1), ("l", -1)):
        hip = Rotation.from_euler("ZXY", np.column_stack(
            [vals[f"hip_flexion_{s}"], m * vals[f"hip_adduction_{s}"],
             m * vals[f"hip_rotation_{s}"]]))
        rel = sp(fk["pelvis"]).inv() * sp(fk[f"femur_{s}"])
        assert np.allclose((rel.inv() * hip).magnitude(), 0, atol=1e-9)


@pytest.mark.parametrize("joint", [True, False])
def test_coordinates_recovered_from_segment_orientations(joint):
    """Orientations of the eight bodies of OpenSense's lower-body set made from known
    coordinates give those coordinates back; the others are reported as undetermined."""
    rng = np.random.default_rng(seed("recover", joint))
    n = 60
    vals = random_coordinates(A.RAJAGOPAL, n, rng)
    fk = A.set_coordinates(A.RAJAGOPAL, vals, n)
    known = {b: fk[b] for b in ("pelvis", "torso", "femur_r", "femur_l", "tibia_r", "tibia_l",
                                "calcn_r", "calcn_l")}
    c = A.coordinates(A.RAJAGOPAL, known, joint=joint)
    for i, name in enumerate(c.names):
        assert np.degrees(np.abs(c.values[:, i] - vals[name])).max() < 1e-6, name
    assert set(c.names) == {f"{j}_{s}" for j in ("hip_flexion", "hip_adduction",
                                                  "hip_rotation", "knee_angle", "ankle_angle",
                                                  "subtalar_angle") for s in "rl"} | {
        "pelvis_tilt", "pelvis_list", "pelvis_rotation", "lumbar_extension",
        "lumbar_bending", "lumbar_rotation"}
    assert {"pelvis_tx", "mtp_angle_r", "arm_flex_r", "elbow_flex_l", "pro_sup_r",
            "wrist_dev_l"} <= set(c.undetermined)
    assert max(c.residual_deg.values()) < 1e-6


def test_arm_sensors_determine_the_arm_coordinates():
    rng = np.random.default_rng(seed("arm"))
    n = 40
    vals = random_coordinates(A.RAJAGOPAL, n, rng)
    fk = A.set_coordinates(A.RAJAGOPAL, vals, n)
    known = {b: fk[b] for b in ("pelvis", "torso", "humerus_r", "radius_r", "hand_r")}
    c = A.coordinates(A.RAJAGOPAL, known)
    for name in ("arm_flex_r", "arm_add_r", "arm_rot_r", "elbow_flex_r", "pro_sup_r",
                 "wrist_flex_r", "wrist_dev_r"):
        i = c.names.index(name)
        assert np.degrees(np.abs(c.values[:, i] - vals[name])).max() < 1e-6, name
    assert "arm_flex_l" in c.undetermined


def test_a_thigh_without_pelvis_sensor_determines_nothing():
    fk = A.set_coordinates(A.RAJAGOPAL, {}, 5)
    c = A.coordinates(A.RAJAGOPAL, {"femur_r": fk["femur_r"]})
    assert c.names == () and "hip_flexion_r" in c.undetermined


def _isb_synth(rng, n):
    """Segments from known ISB angles, built with scipy alone (the definitions: intrinsic
    ZXY, YXY for the shoulder, the signs of Wu et al. for the right side, mirrored left)."""
    truth, seg = {}, {}

    def angles(names, lo=-50, hi=50):
        out = []
        for nm in names:
            truth[nm] = rng.uniform(lo, hi, n)
            out.append(truth[nm])
        return out

    tilt, obl, rot = angles(("pelvis_tilt", "pelvis_obliquity", "pelvis_rotation"))
    pelvis = Rotation.from_euler("YXZ", np.column_stack([rot, -obl, -tilt]), degrees=True)
    seg["hips"] = pelvis
    fl, lat, ax = angles(("trunk_flexion", "trunk_lateral_bending", "trunk_axial_rotation"))
    seg["chest"] = pelvis * Rotation.from_euler("ZXY", np.column_stack([-fl, lat, ax]),
                                                degrees=True)
    for s, side, m in (("r", "right", 1), ("l", "left", -1)):
        f, ad, ir = angles((f"hip_flexion_{s}", f"hip_adduction_{s}",
                            f"hip_internal_rotation_{s}"))
        femur = pelvis * Rotation.from_euler("ZXY", np.column_stack([f, m * ad, m * ir]),
                                             degrees=True)
        f, ad, ir = angles((f"knee_flexion_{s}", f"knee_adduction_{s}",
                            f"knee_internal_rotation_{s}"))
        tibia = femur * Rotation.from_euler("ZXY", np.column_stack([-f, m * ad, m * ir]),
                                            degrees=True)
        f, inv, ir = angles((f"ankle_dorsiflexion_{s}", f"ankle_inversion_{s}",
                             f"ankle_internal_rotation_{s}"))
        foot = tibia * Rotation.from_euler("ZXY", np.column_stack([f, m * inv, m * ir]),
                                           degrees=True)
        truth[f"shoulder_plane_of_elevation_{s}"] = pl = rng.uniform(-80, 80, n)
        truth[f"shoulder_elevation_{s}"] = el = rng.uniform(20, 160, n)
        truth[f"shoulder_internal_rotation_{s}"] = ir = rng.uniform(-80, 80, n)
        humerus = seg["chest"] * Rotation.from_euler(
            "YXY", np.column_stack([m * pl, -m * el, m * ir]), degrees=True)
        f, ad, pr = angles((f"elbow_flexion_{s}", f"elbow_adduction_{s}",
                            f"forearm_pronation_{s}"))
        radius = humerus * Rotation.from_euler("ZXY", np.column_stack([f, m * ad, m * pr]),
                                               degrees=True)
        f, dev, r = angles((f"wrist_flexion_{s}", f"wrist_ulnar_deviation_{s}",
                            f"wrist_internal_rotation_{s}"))
        hand = radius * Rotation.from_euler("ZXY", np.column_stack([f, m * dev, m * r]),
                                            degrees=True)
        seg |= {f"{side}UpperLeg": femur, f"{side}LowerLeg": tibia, f"{side}Foot": foot,
                f"{side}UpperArm": humerus, f"{side}LowerArm": radius, f"{side}Hand": hand}
    return truth, {b: q_of(r) for b, r in seg.items()}


def test_isb_angles_against_scipy():
    """Every ISB angle of synthesised motion with known joint rotations, to 1e-6°."""
    rng = np.random.default_rng(seed("isb"))
    truth, seg = _isb_synth(rng, 200)
    got = A.isb_angles(seg)
    assert set(got) == set(truth)
    for name, want in truth.items():
        err = np.abs((got[name] - want + 180) % 360 - 180)
        assert err.max() < 1e-6, (name, err.max())
    # a full suit's trunk sensor sits on the upper chest (T8): the thorax all the same
    t8 = {("upperChest" if b == "chest" else b): q for b, q in seg.items()}
    assert A.isb_angles(t8).keys() == got.keys()


def test_isb_knee_is_grood_suntay():
    """The knee's angles built as Grood & Suntay do, from the axes alone: e1 the femur's
    mediolateral axis, e3 the tibia's long axis, e2 = e3 x e1 the floating axis; flexion the
    turn of the femur's x onto e2 about e1 (knee flexion positive: the other way), adduction
    asin(e1 . e3), internal rotation the turn of e2 onto the tibia's x about e3."""
    rng = np.random.default_rng(seed("grood suntay"))
    n = 100
    femur = Rotation.random(n, random_state=rng)
    tibia = femur * Rotation.from_euler("ZXY", rng.uniform(-40, 40, (n, 3)), degrees=True)
    got = A.isb_angles({"rightUpperLeg": q_of(femur), "rightLowerLeg": q_of(tibia)})
    e1, e3 = femur.apply([0, 0, 1]), tibia.apply([0, 1, 0])
    e2 = np.cross(e3, e1)
    e2 /= np.linalg.norm(e2, axis=1, keepdims=True)
    fx, tx = femur.apply([1, 0, 0]), tibia.apply([1, 0, 0])

    def dot(a, b):
        return np.einsum("ij,ij->i", a, b)

    flex = -np.degrees(np.arctan2(dot(np.cross(fx, e2), e1), dot(fx, e2)))
    add = np.degrees(np.arcsin(dot(e1, e3)))
    rot = np.degrees(np.arctan2(dot(np.cross(e2, tx), e3), dot(e2, tx)))
    assert np.abs(got["knee_flexion_r"] - flex).max() < 1e-6
    assert np.abs(got["knee_adduction_r"] - add).max() < 1e-6
    assert np.abs(got["knee_internal_rotation_r"] - rot).max() < 1e-6


def test_heel_strikes_of_a_synthetic_gait():
    """Swing peaks then the strike's minimum: every known strike found within a sample."""
    rate_hz = 100.0
    t = np.arange(0, 12, 1 / rate_hz)
    w = np.zeros_like(t)
    strikes = np.arange(1.3, 11.0, 1.1)
    for s in strikes:  # a swing peak 0.2 s before each strike, a dip at the strike
        w += 4.0 * np.exp(-((t - (s - 0.2)) / 0.06) ** 2)
        w -= 2.0 * np.exp(-((t - s) / 0.03) ** 2)
    got = A.heel_strikes(t, w)
    assert len(got) == len(strikes)
    assert np.abs(got - strikes).max() <= 1.0 / rate_hz + 1e-9


def test_gait_cycles_of_a_known_curve():
    """A curve that repeats every stride: the mean is that curve, the SD zero."""
    t = np.arange(0, 10, 0.01)
    strikes = np.arange(0.5, 9.6, 1.0)
    y = 30 * np.sin(2 * np.pi * (t - 0.5))
    cyc = A.gait_cycles(t, {"knee_flexion_r": y}, {"r": strikes})
    want = 30 * np.sin(2 * np.pi * cyc.percent / 100)
    assert np.abs(cyc.mean["knee_flexion_r"] - want).max() < 0.05
    assert cyc.sd["knee_flexion_r"].max() < 0.05
    assert cyc.count["knee_flexion_r"] == len(strikes) - 1


def test_gait_cycles_take_a_heading_about_each_stride():
    """The pelvis rotation of a walk there and back on a curve: ±5° about each stride's
    direction."""
    t = np.arange(0, 8, 0.01)
    strikes = np.array([0.0, 1, 2, 3, 5, 6, 7])  # the turn, 3-5 s, is no stride
    y = 5 * np.sin(2 * np.pi * t) + np.where(t >= 4, 180.0, 0.0) + 3.0 * t  # on a curve
    cyc = A.gait_cycles(t, {"pelvis_rotation": y}, {"r": strikes})
    assert np.abs(cyc.mean["pelvis_rotation"] - 5 * np.sin(2 * np.pi * cyc.percent / 100)
                  ).max() < 0.05


def test_strides_leave_out_turns():
    assert A.strides_of(np.array([0, 1, 2, 3, 5.5, 6.5])) == [(0, 1), (1, 2), (2, 3),
                                                               (5.5, 6.5)]


def test_osim_reader_refuses_entities(tmp_path):
    p = tmp_path / "m.osim"
    p.write_text('<?xml version="1.0"?><!DOCTYPE x [<!ENTITY a "aaaa">]>'
                 '<OpenSimDocument><Model name="m"/></OpenSimDocument>')
    with pytest.raises(FormatError, match="document type"):
        read_osim(p)
    p.write_text('<OpenSimDocument><Model name="m"><BodySet/></Model></OpenSimDocument>')
    with pytest.raises(FormatError, match="JointSet"):
        read_osim(p)
    p.write_text("<OpenSimDocument><Model")
    with pytest.raises(FormatError, match="not valid XML"):
        read_osim(p)


def test_angles_command_refuses_before_reading(run_cli, tmp_path):
    rec = tmp_path / "rec.csv"
    rec.write_text("not read")
    r = run_cli("angles", rec, "-o", tmp_path / "a.csv", "--model", tmp_path / "m.osim")
    assert r.returncode == 2 and "--convention opensim" in r.stderr
    r = run_cli("angles", rec, "-o", tmp_path / "a.csv", "--cycles", tmp_path / "a.csv")
    assert r.returncode == 2 and "another output name with --cycles" in r.stderr
    r = run_cli("angles", rec, "-o", rec)
    assert r.returncode == 2 and "overwrite the input" in r.stderr
    assert "Traceback" not in r.stderr


def _frame(name, parent, orientation):
    return (f'<PhysicalOffsetFrame name="{name}"><socket_parent>{parent}</socket_parent>'
            f"<translation>0 0 0</translation><orientation>{orientation}</orientation>"
            "</PhysicalOffsetFrame>")


def _axis(k, coordinate, axis, function):
    coords = f"<coordinates>{coordinate}</coordinates>" if coordinate else "<coordinates/>"
    return (f'<TransformAxis name="{k}">{coords}<axis>{axis}</axis>{function}'
            "</TransformAxis>")


TOY = f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000"><Model name="toy">
<BodySet name="bodyset"><objects>{"".join(
    f'<Body name="{b}"><mass>1</mass><mass_center>0 0 0</mass_center>'
    f'<inertia>0.1 0.1 0.1 0 0 0</inertia></Body>' for b in "abc")}</objects></BodySet>
<JointSet name="jointset"><objects>
<CustomJoint name="j1"><socket_parent_frame>g_off</socket_parent_frame>
<socket_child_frame>a_off</socket_child_frame>
<coordinates><Coordinate name="q0"/><Coordinate name="q1"/><Coordinate name="q2"/></coordinates>
<frames>{_frame("g_off", "/ground", "0.3 -0.2 0.5")}{_frame("a_off", "/bodyset/a",
                                                            "-0.4 0.1 0.2")}</frames>
<SpatialTransform>
{_axis("rotation1", "q0", "0.2 0.1 1",
       '<LinearFunction name="function"><coefficients>1 0.1</coefficients></LinearFunction>')}
{_axis("rotation2", "q1", "1 0.3 0",
       '<LinearFunction name="function"><coefficients>-2 0</coefficients></LinearFunction>')}
{_axis("rotation3", "q2", "0 1 0.2",
       '<SimmSpline name="function"><x>-2 -1 0 1 2</x><y>-1.2 -0.5 0 0.3 0.9</y></SimmSpline>')}
{"".join(_axis(f"translation{k}", None, ax,
               '<Constant name="function"><value>0</value></Constant>')
         for k, ax in ((1, "1 0 0"), (2, "0 1 0"), (3, "0 0 1")))}
</SpatialTransform></CustomJoint>
<PinJoint name="j2"><socket_parent_frame>a_off2</socket_parent_frame>
<socket_child_frame>b_off</socket_child_frame><coordinates><Coordinate name="q3"/></coordinates>
<frames>{_frame("a_off2", "/bodyset/a", "0.5 1.2 -0.3")}{_frame("b_off", "/bodyset/b",
                                                              "0.1 0.2 0.3")}</frames>
</PinJoint>
<UniversalJoint name="j3"><socket_parent_frame>b_off2</socket_parent_frame>
<socket_child_frame>c_off</socket_child_frame>
<coordinates><Coordinate name="q4"/><Coordinate name="q5"/></coordinates>
<frames>{_frame("b_off2", "/bodyset/b", "-1 0.4 0.7")}{_frame("c_off", "/bodyset/c",
                                                            "0.2 -0.5 0.9")}</frames>
</UniversalJoint>
</objects></JointSet></Model></OpenSimDocument>
"""


@needs("opensim")
def test_any_model_read_as_opensim_places_its_bodies(tmp_path):
    """A model unlike Rajagopal's (oblique axes, a spline, a negative slope, offset frames on
    both sides, a pin and a universal joint): imurig's reading of the .osim puts every body
    where OpenSim does, and recovers the coordinates from the bodies' orientations."""
    import opensim as osim

    p = tmp_path / "toy.osim"
    p.write_text(TOY)
    m = read_osim(p)
    assert m.coordinates == ("q0", "q1", "q2", "q3", "q4", "q5")
    osim.Logger.setLevelString("Error")
    model = osim.Model(str(p))
    state = model.initSystem()
    rng = np.random.default_rng(seed("toy model"))
    n = 12
    vals = {c: rng.uniform(-0.8, 0.8, n) for c in m.coordinates}
    ours = A.set_coordinates(m, vals, n)
    theirs = {b: [] for b in "abc"}
    for i in range(n):
        for c in m.coordinates:
            model.getCoordinateSet().get(c).setValue(state, vals[c][i], False)
        model.realizePosition(state)
        for b in "abc":
            R = model.getBodySet().get(b).getTransformInGround(state).R()
            theirs[b].append([[R.get(r, k) for k in range(3)] for r in range(3)])
    for b in "abc":
        err = (Rotation.from_matrix(theirs[b]).inv() * sp(ours[b])).magnitude()
        assert np.degrees(err).max() < 1e-9, b
    c = A.coordinates(m, {b: ours[b] for b in "abc"})
    assert c.names == m.coordinates
    # three oblique axes may reach one orientation two ways: either is the joint's; the
    # coordinates found put every body back where it was
    again = A.set_coordinates(m, dict(zip(c.names, c.values.T, strict=True)), n)
    for b in "abc":
        assert np.degrees(Q.angle(Q.mul(Q.conj(again[b]), ours[b]))).max() < 1e-6, b
    same = np.all(np.abs(c.values - np.column_stack([vals[k] for k in c.names])) < 1e-8, axis=1)
    assert same.mean() > 0.8  # mostly the very values that made them


def test_bench_rewrites_only_its_table_in_the_accuracy_report(tmp_path):
    """bench/angles.py --docs replaces the last table under its section, keeps the notes
    above its marker and the sections after it; the section sits after the Fusion one, which
    bench/accuracy.py keeps when it rewrites the report."""
    import sys

    from .conftest import REPO

    sys.path.insert(0, str(REPO))
    from bench.accuracy import KEPT_FROM
    from bench.angles import SECTION, update_section

    p = tmp_path / "accuracy.md"
    p.write_text("# Accuracy\n\n## Fusion\n\nf\n")
    update_section(p, "table 1\n")
    assert p.read_text().endswith(f"{SECTION}\n\n<!-- bench.angles table -->\n\ntable 1\n")
    text = p.read_text().replace("<!-- bench.angles", "notes by hand\n\n<!-- bench.angles")
    p.write_text(text + "\n## Later\n\nkept\n")
    update_section(p, "table 2\n")
    out = p.read_text()
    assert "table 1" not in out and "table 2" in out and "notes by hand" in out
    assert out.endswith("\n## Later\n\nkept\n") and out.startswith("# Accuracy\n\n## Fusion")
    real = (REPO / "docs" / "accuracy.md").read_text()
    assert real.index(KEPT_FROM) < real.index("\n" + SECTION + "\n")
