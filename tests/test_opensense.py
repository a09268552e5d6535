"""OpenSense: .sto orientation tables, the IMU mapping XML, calibration facing +X and -X."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import frames as fr
from imurig import quat as Q
from imurig.errors import FormatError, MappingError
from imurig.io.opensense import (
    BODY_TO_BONE,
    read_imu_mappings,
    read_sto,
    sensor_map_from_xml,
    write_sto,
)
from imurig.mapping import retarget
from imurig.recording import Recording, read_recording, read_sensor_map
from imurig.rigs import builtin_rig
from imurig.validate import ImuRigWarning

from .conftest import shared

STO = ("data", "opensense_tests_sto")
WALK = ("data", "opensense_walking_xsens8")
LABELS = ["torso_imu", "pelvis_imu", "tibia_r_imu", "femur_r_imu", "tibia_l_imu",
          "femur_l_imu", "calcn_r_imu", "calcn_l_imu"]


@pytest.mark.parametrize("name,rows", [
    ("MT_012005D6_009-quaternions_RHJCSwinger.sto", 1401),
    ("MT_012005D6_009-quaternions_calibration_trial_Facing_X.sto", 2001),
    ("MT_012005D6_009-quaternions_calibration_trial_Facing_negX.sto", 401),
    ("imuOrientations.sto", 2), ("myComplexTasksTrial_orientations.sto", 6)])
def test_every_table_loads(name, rows):
    rec = read_recording(shared(*STO, name))
    assert rec.n_frames == rows and rec.valid.all() and rec.report.format == "opensense-sto"
    assert rec.rate == pytest.approx(100.0) and rec.frame == "xsens-nwu"
    assert all(rec.bones[s] == BODY_TO_BONE[s.removesuffix("_imu")] for s in rec.sensors)


def test_walking_table_labels_bones_and_is_z_up():
    rec = read_sto(shared(*WALK, "walking_orientations.sto"))
    assert list(rec.sensors) == LABELS and "DataRate=100.000000 agrees" in rec.report.rate_source
    assert rec.bones == {"torso_imu": "chest", "pelvis_imu": "hips",
                         "tibia_r_imu": "rightLowerLeg", "femur_r_imu": "rightUpperLeg",
                         "tibia_l_imu": "leftLowerLeg", "femur_l_imu": "leftUpperLeg",
                         "calcn_r_imu": "rightFoot", "calcn_l_imu": "leftFoot"}
    # standing at t=0: the thigh and shank sensors' x axes (along the segment) are vertical
    # in the table's frame along z, so the table is the unrotated, z-up Xsens frame
    for lab in ("tibia_r_imu", "femur_r_imu", "tibia_l_imu", "femur_l_imu"):
        x_G = Rotation.from_quat(rec.q_GS[0, rec.sensors.index(lab)], scalar_first=True).apply(
            [1, 0, 0])
        assert abs(x_G[2]) > 0.95 and abs(x_G[1]) < 0.3


def test_write_and_read_back(tmp_path):
    q = Rotation.random(40, random_state=3).as_quat(scalar_first=True).reshape(10, 4, 4)
    q[3, 1] = np.nan
    rec = Recording(np.arange(10) / 60, ["a", "b", "c", "d"], q, frame="enu",
                    bones={"a": "hips", "b": "rightUpperLeg", "c": "leftFoot"})
    p = write_sto(rec, tmp_path / "o.sto")
    text = p.read_text()
    assert "DataType=Quaternion" in text and "imurig_frame=enu" in text
    assert text.splitlines()[6].split("\t") == ["time", "pelvis_imu", "femur_r_imu",
                                                "calcn_l_imu", "d"]
    back = read_sto(p)
    assert back.frame == "enu" and back.bones == {"pelvis_imu": "hips",
                                                  "femur_r_imu": "rightUpperLeg",
                                                  "calcn_l_imu": "leftFoot"}
    np.testing.assert_allclose(back.q_GS, q, atol=1e-15)
    np.testing.assert_allclose(back.times, rec.times, atol=1e-9)
    assert read_sto(p, frame="opensim").frame == "opensim"


def sto(tmp_path, body, head="DataRate=100\nDataType=Quaternion\nendheader\n"):
    p = tmp_path / "t.sto"
    p.write_text(head + body)
    return p


def test_empty_cells_are_missing_and_errors_name_lines(tmp_path):
    rec = read_sto(sto(tmp_path, "time\ta_imu\tb_imu\n0\t1,0,0,0\t\n0.01\t\t0,1,0,0\n"))
    assert rec.valid.tolist() == [[True, False], [False, True]]
    with pytest.raises(FormatError, match="no orientations"):
        read_sto(sto(tmp_path, "time\ta\n0\t1,2,3\n", "DataType=Vec3\nendheader\n"))
    with pytest.raises(FormatError, match="endheader"):
        read_sto(sto(tmp_path, "", "DataRate=100\n"))
    with pytest.raises(FormatError, match="appears twice") as e:
        read_sto(sto(tmp_path, "time\ta\ta\n0\t1,0,0,0\t1,0,0,0\n"))
    assert e.value.line == 4
    with pytest.raises(FormatError, match="does not increase") as e:
        read_sto(sto(tmp_path, "time\ta\n0\t1,0,0,0\n0.01\t1,0,0,0\n0.01\t1,0,0,0\n"))
    assert e.value.line == 7
    with pytest.raises(FormatError) as e:
        read_sto(sto(tmp_path, "time\ta\n0\t1,0,0,0\n0.01\t1,0,0\n"))
    assert e.value.line == 6
    with pytest.warns(ImuRigWarning, match="DataRate=100 but"):
        read_sto(sto(tmp_path, "time\ta\n0\t1,0,0,0\n0.5\t1,0,0,0\n"))


def test_mapping_xml():
    ids, prefix = read_imu_mappings(shared(*WALK, "myIMUMappings.xml"))
    assert prefix == "MT_012005D6_009-001" and ids["00B42279"] == "pelvis_imu"
    bones, frame = read_sensor_map(shared(*WALK, "myIMUMappings.xml"))
    assert frame is None and bones["00B42268"] == "chest" and len(bones) == 8
    assert sensor_map_from_xml(shared(*WALK, "myIMUMappings.xml"))[0] == bones


def test_mapping_xml_errors(tmp_path):
    p = tmp_path / "m.xml"
    p.write_text("<OpenSimDocument>\n<XsensDataReaderSettings>\n<ExperimentalSensors>\n"
                 '<ExperimentalSensor name="_0001">\n<name_in_model>scapula_r_imu'
                 "</name_in_model>\n</ExperimentalSensor>\n</ExperimentalSensors>\n"
                 "</XsensDataReaderSettings>\n</OpenSimDocument>\n")
    with pytest.raises(MappingError, match="scapula_r_imu") as e:
        read_sensor_map(p)
    assert e.value.line == 5
    p.write_text("<OpenSimDocument>\n<XsensDataReaderSettings>\n</Xsens>")
    with pytest.raises(FormatError, match="not valid XML") as e:
        read_sensor_map(p)
    assert e.value.line == 3


def test_folder_with_xml_map_uses_its_trial_prefix(tmp_path):
    src = shared(*WALK, "IMUData")
    for f in sorted(src.iterdir())[:3]:
        (tmp_path / f.name).write_bytes(f.read_bytes())
        (tmp_path / f.name.replace("009-001", "010-001")).write_bytes(f.read_bytes())
    rec = read_recording(tmp_path, sensor_map=shared(*WALK, "myIMUMappings.xml"))
    assert len(rec.sensors) == 3 and all(s in rec.bones for s in rec.sensors)
    assert len(rec.report.map_ids_not_in_recording) == 5


def joint_rms(a, b, names):
    """RMS over time (degrees) of the angle between two animations' local rotations; the root
    is compared relative to its first frame (its heading is the calibration's, by design)."""
    sk = a.skeleton
    out = {}
    for n in names:
        j = sk.index(n)
        qa, qb = a.local[:, j], b.local[:, j]
        if sk.parents[j] < 0:
            qa, qb = Q.mul(Q.conj(qa[:1]), qa), Q.mul(Q.conj(qb[:1]), qb)
        out[n] = float(np.sqrt(np.mean(np.degrees(Q.angle_between(qa, qb)) ** 2)))
    return out


SENSORED = ["hips", "chest", "leftUpperLeg", "leftLowerLeg", "leftFoot", "rightUpperLeg",
            "rightLowerLeg", "rightFoot"]


@pytest.fixture(scope="module")
def swinger():
    names = ("RHJCSwinger", "calibration_trial_Facing_X", "calibration_trial_Facing_negX")
    return [read_sto(shared(*STO, f"MT_012005D6_009-quaternions_{n}.sto")) for n in names]


def test_calibration_heading_does_not_change_joint_rotations(swinger):
    """The subject facing the opposite way at calibration (the +X standing trial turned 180°
    about up, a consistent magnetic heading) gives the same joint rotations to 1e-9°; only
    the root's heading, which refers to the calibration's facing, turns by 180°."""
    trial, cal_x, _ = swinger
    turn = Q.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.pi)
    cal_back = Recording(cal_x.times, cal_x.sensors, Q.mul(turn, cal_x.q_GS), frame=cal_x.frame,
                         bones=cal_x.bones)
    rig = builtin_rig("b")
    a = retarget(trial, rig, tpose=cal_x, heading="pelvis:+z")
    b = retarget(trial, rig, tpose=cal_back, heading="pelvis:+z")
    assert (b.report.heading.facing_azimuth_deg - a.report.heading.facing_azimuth_deg) % 360 == \
        pytest.approx(180.0)
    assert max(joint_rms(a, b, SENSORED).values()) < 1e-9
    root = a.skeleton.index("hips")
    yaw = np.degrees(Q.angle_between(a.local[:, root], b.local[:, root]))
    np.testing.assert_allclose(yaw, 180.0, atol=1e-6)


def _tilt_and_heading(a, b):
    """Per sensor: tilt (degrees, heading-free: the angle between the sensors' up directions)
    and heading (degrees about up) between orientations ``a`` and ``b`` (S, 4), with scipy."""
    ra, rb = (Rotation.from_quat(q, scalar_first=True) for q in (a, b))
    up = np.array([0.0, 0.0, 1.0])  # xsens-nwu
    tilt = np.degrees(np.arccos(np.clip(np.sum(ra.inv().apply(up) * rb.inv().apply(up), -1),
                                        -1, 1)))
    d = (ra * rb.inv()).as_quat(scalar_first=True)
    heading = np.degrees(2 * np.arctan2(d[:, 3], d[:, 0]))
    return tilt, (heading + 180) % 360 - 180


def test_calibration_facing_x_and_negx(swinger):
    """The real standing trials facing +X and -X, each the T-pose of the hip-circumduction
    trial (heading pelvis:+z, the imuPlacer XMLs' base_heading_axis).

    As recorded, the joints differ by 7-23° RMS: the two standing trials' sensors agree in
    tilt within 6.5° but their headings differ per sensor by -10° to +14° (a turn of the
    subject would turn all by one angle): per-session magnetic headings. With the headings
    re-aligned at the trial's first 0.3 s of standing (``align``), every leg joint agrees
    within 1.9° and the pelvis within 0.8°. The chest keeps 9.2°: the trunk's inclination
    (fixed by gravity, free of heading) differs by 6.5° between the two standing trials
    against the pelvis's 2.8°, a posture difference; taking the torso's calibration from the
    other trial brings the chest to 2.8°.
    """
    trial, cal_x, cal_nx = swinger
    rig = builtin_rig("a")
    a = retarget(trial, rig, tpose=cal_x, heading="pelvis:+z")
    b = retarget(trial, rig, tpose=cal_nx, heading="pelvis:+z")
    raw = joint_rms(a, b, SENSORED)
    tilt, heading = _tilt_and_heading(cal_x.q_GS[0], cal_nx.q_GS[0])
    heading -= heading[trial.sensors.index("pelvis_imu")]
    assert tilt.max() < 7 and np.ptp(heading) > 20  # the trials differ in heading, per sensor
    assert max(raw.values()) > 15

    window = (trial.times[0], trial.times[0] + 0.3)
    a = retarget(trial, rig, tpose=cal_x, heading="pelvis:+z", align=window)
    b = retarget(trial, rig, tpose=cal_nx, heading="pelvis:+z", align=window)
    aligned = joint_rms(a, b, SENSORED)
    for n in SENSORED:
        if n != "chest":
            assert aligned[n] < 2.0, (n, aligned[n], raw[n])
    assert 5.0 < aligned["chest"] < raw["chest"]
    torso = trial.sensors.index("torso_imu")
    pelvis = trial.sensors.index("pelvis_imu")
    assert tilt[torso] - tilt[pelvis] > 3.5  # the trunk stood differently, by gravity alone
    # the chest's difference is the torso's calibration: the same torso sample in both
    swap = cal_nx.q_GS[:1].copy()
    swap[0, torso] = cal_x.q_GS[0, torso]
    c = retarget(trial, rig, tpose=Recording(cal_nx.times[:1], cal_nx.sensors, swap,
                                             frame=cal_nx.frame, bones=cal_nx.bones),
                 heading="pelvis:+z", align=window)
    assert joint_rms(a, c, ["chest"])["chest"] < 3.0
    # the report says what alignment did, per sensor
    rep = b.report.align
    assert set(rep.heading_change_deg) == set(trial.sensors)
    assert rep.tilt_mismatch_deg["tibia_l_imu"] > 3  # the trial starts with knees bent


def test_alignment_recovers_per_sensor_heading_errors_exactly():
    """A calibration whose sensors' headings are each off by their own angle (scipy-made),
    re-aligned at the recording's own T-pose, gives the recording's own joint rotations to
    1e-9°; without it, they are off (the test can fail)."""
    from imurig.synth import arm_circles, virtual_recording

    t, truth = arm_circles(rate=30.0)
    rec = virtual_recording(t, truth)
    up = fr.get(rec.frame).up
    rng = np.random.default_rng(7)
    yaw = Rotation.from_rotvec(rng.uniform(-0.4, 0.4, len(rec.sensors))[:, None] * up)
    cal_q = (yaw * Rotation.from_quat(rec.q_GS[0], scalar_first=True)).as_quat(
        scalar_first=True)
    cal = Recording(rec.times[:1], rec.sensors, cal_q[None], frame=rec.frame, bones=rec.bones)
    rig = builtin_rig("b")
    ref = retarget(rec, rig, heading=30.0)
    off = retarget(rec, rig, tpose=cal, heading=30.0)
    fixed = retarget(rec, rig, tpose=cal, heading=30.0, align=0.0)
    assert np.degrees(Q.angle_between(off.local, ref.local)).max() > 5
    assert np.degrees(Q.angle_between(fixed.local, ref.local)).max() < 1e-9
    got = np.array(list(fixed.report.align.heading_change_deg.values()))
    np.testing.assert_allclose(got, -np.degrees(yaw.as_rotvec() @ up), atol=1e-3)


def test_alignment_window_errors(swinger):
    trial, cal_x, _ = swinger
    with pytest.raises(MappingError, match="no samples in the alignment window"):
        retarget(trial, builtin_rig("a"), tpose=cal_x, heading="pelvis:+z", align="1:2")


def test_a_table_rotated_by_opensense_reads_in_the_opensim_frame(tmp_path):
    """IMUPlacer's sensor_to_opensim_rotations (-π/2, 0, 0: space-fixed XYZ Euler) turns the
    Xsens earth frame into OpenSim's y-up one: q_OS = R ⊗ q_GS. Read with frame opensim, the
    rotated table maps onto a rig exactly as the original does."""
    rec = read_sto(shared(*WALK, "walking_orientations.sto"))
    R = Rotation.from_euler("xyz", [-np.pi / 2, 0, 0])
    from imurig import frames as fr

    np.testing.assert_allclose(fr.matrix("opensim", "xsens-nwu"), R.as_matrix(), atol=1e-12)
    rot = Recording(rec.times, rec.sensors, (R * Rotation.from_quat(
        rec.q_GS.reshape(-1, 4), scalar_first=True)).as_quat(scalar_first=True).reshape(
        rec.q_GS.shape), frame="opensim", bones=rec.bones)
    p = write_sto(rot, tmp_path / "rotated.sto", labels="sensors")
    p.write_text(p.read_text().replace("imurig_frame=opensim\n", ""))  # as OpenSense writes
    back = read_sto(p, frame="opensim")
    rig = builtin_rig("b")
    a = retarget(rec, rig, heading="pelvis:+z")
    b = retarget(back, rig, heading="pelvis:+z")
    assert np.degrees(Q.angle_between(a.local, b.local)).max() < 1e-6


def test_cli_align_with_a_calibration_from_another_trial(tmp_path):
    """`imurig retarget --calibration --align` writes the same joint rotations as the API and
    prints each sensor's heading change and the largest tilt mismatch."""
    from .test_cli import imurig

    d = shared(*STO)
    trial = d / "MT_012005D6_009-quaternions_RHJCSwinger.sto"
    cal = d / "MT_012005D6_009-quaternions_calibration_trial_Facing_negX.sto"
    out = tmp_path / "swing.csv"
    r = imurig("retarget", trial, "--calibration", cal, "--align", "417:417.3", "--heading",
               "pelvis:+z", "--rig", "a", "-o", out)
    assert r.returncode == 0, r.stderr
    assert "headings re-aligned at 417.00-417.30 s" in r.stdout
    assert "tilts differ up to" in r.stdout and "tibia_l_imu" in r.stdout
    from imurig.rigs import load_rig  # as the CLI loads it (T-pose normalised)

    api = retarget(read_sto(trial), load_rig("a"), tpose=read_sto(cal), heading="pelvis:+z",
                   align="417:417.3")
    data = np.loadtxt([ln for ln in out.read_text().splitlines() if not ln.startswith("#")][1:],
                      delimiter=",")
    q = data[:, 4:].reshape(len(data), -1, 4)
    assert np.degrees(Q.angle_between(q, api.local)).max() < 1e-5
