"""Joint angles on OpenSense's real 8-sensor walking trial: heel strikes against the feet's
angular rate, the .mot in OpenSim 4.6, and the coordinates against OpenSense's IK."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import angles as A
from imurig.io.mot import write_mot
from imurig.mapping import retarget
from imurig.recording import read_recording
from imurig.rigs import builtin_rig

from .conftest import needs, shared

WALK = ("data", "opensense_walking_xsens8")
PEER = Path(__file__).resolve().parents[1] / "bench" / "peers" / "opensense_peer.py"
HEADING = "pelvis:+z"  # the pelvis sensor's z points forward (OpenSense's base heading axis)


@pytest.fixture(scope="module")
def walk():
    rec = read_recording(shared(*WALK, "IMUData"), sensor_map=shared(*WALK, "myIMUMappings.xml"))
    anim = retarget(rec, builtin_rig("a"), heading=HEADING)
    return rec, anim, A.segments_from_animation(anim)


def test_heel_strikes_match_the_feet_angular_rate(walk):
    """Each heel strike found from a shank lies at the moment its foot's sagittal angular
    rate, computed with scipy from the foot sensor's own samples, turns from the swing's
    forward rotation to the strike's backward one (within 90 ms), one foot event per strike."""
    rec, anim, seg = walk
    t = anim.times
    sensor = {b: s for s, b in rec.bones.items()}
    pelvis = Rotation.from_quat(rec.q_GS[0, rec.sensors.index(sensor["hips"])],
                                scalar_first=True)
    fwd = pelvis.apply([0.0, 0.0, 1.0])
    fwd[2] = 0.0  # the earth frame is NWU: z up
    right = np.cross(fwd / np.linalg.norm(fwd), [0.0, 0.0, 1.0])
    for side in ("right", "left"):
        strikes = A.heel_strikes(t, A.sagittal_rate(t, seg[side + "LowerLeg"]))
        assert len(strikes) >= 10, side  # 24 s of walking, about 1.4 s per stride
        foot = Rotation.from_quat(rec.q_GS[:, rec.sensors.index(sensor[side + "Foot"])],
                                  scalar_first=True)
        axis_S = foot[0].inv().apply(right)  # the mediolateral axis, standing
        w = ((foot[:-1].inv() * foot[1:]).as_rotvec() / np.diff(t)[:, None]) @ axis_S
        tm = 0.5 * (t[1:] + t[:-1])
        turns = tm[1:][(w[:-1] > 0) & (w[1:] <= 0)]
        after_swing = np.array([c for c in turns if np.any(w[(tm > c - 0.3) & (tm < c)] > 2)])
        nearest = np.array([after_swing[np.argmin(np.abs(after_swing - h))] for h in strikes])
        assert np.abs(nearest - strikes).max() <= 0.09, (side, nearest - strikes)
        assert len(set(nearest)) == len(strikes), side


def test_gait_cycles_of_the_walk(walk):
    """Knee flexion over the cycle: the loading bump early in stance, the swing peak of
    55-75° after 60 %, nearly straight at the strike; strides consistent (small SD)."""
    rec, anim, seg = walk
    t = anim.times
    strikes = {s: A.heel_strikes(t, A.sagittal_rate(t, seg[f"{side}LowerLeg"]))
               for s, side in (("r", "right"), ("l", "left"))}
    cyc = A.gait_cycles(t, A.isb_angles(seg), strikes, skip=1.0)
    for s in "rl":
        k = cyc.mean[f"knee_flexion_{s}"]
        assert cyc.count[f"knee_flexion_{s}"] >= 8
        peak = int(np.argmax(k))
        assert 60 <= cyc.percent[peak] <= 85 and 55 <= k[peak] <= 75, (s, peak, k[peak])
        assert abs(k[0]) < 15
        assert np.median(cyc.sd[f"knee_flexion_{s}"]) < 6
        h = cyc.mean[f"hip_flexion_{s}"]
        assert h[0] > 15 and h.min() < 0  # flexed at the strike, extended in late stance


@needs("opensim")
def test_mot_drives_the_rajagopal_model_in_opensim(walk, tmp_path, run_cli):
    """``imurig retarget REC -o walk.mot``, no rig: OpenSim 4.6 reads the file (its columns,
    degrees, the undetermined coordinates), and the model set to its coordinates reproduces
    our segments' hip and knee flexion (≤ 1°, every 25th frame of the trial), each measured
    about the joint's own flexion axis."""
    import opensim as osim

    rec, anim, seg = walk
    mot = tmp_path / "walk.mot"
    r = run_cli("retarget", shared(*WALK, "IMUData"), "--map",
                shared(*WALK, "myIMUMappings.xml"), "--heading", HEADING, "-o", mot, "-q")
    assert r.returncode == 0, r.stderr
    table = osim.TimeSeriesTable(str(mot))
    labels = list(table.getColumnLabels())
    assert labels[:3] == ["pelvis_tilt", "pelvis_list", "pelvis_rotation"]
    assert "pelvis_tx" not in labels and "knee_angle_r" in labels
    assert table.getNumRows() == anim.n_frames
    lib = write_mot(anim, tmp_path / "lib.mot")  # the library writes the same numbers
    assert np.allclose(table_of(lib), table_of(mot), atol=1e-6)
    assert table.getTableMetaDataAsString("inDegrees") == "yes"
    undetermined = table.getTableMetaDataAsString("undetermined_coordinates").split(",")
    assert {"pelvis_tx", "mtp_angle_r", "arm_flex_r"} <= set(undetermined)

    model_path = tmp_path / "Rajagopal_2015.osim"
    shutil.copy(shared(*WALK, "model", "Rajagopal_2015.osim"), model_path)
    osim.Logger.setLevelString("Error")
    model = osim.Model(str(model_path))
    state = model.initSystem()
    coords = model.getCoordinateSet()
    bodies = model.getBodySet()

    def rot(name):
        R = bodies.get(name).getTransformInGround(state).R()
        return Rotation.from_matrix([[R.get(i, j) for j in range(3)] for i in range(3)])

    rows = range(0, anim.n_frames, 25)
    got = {k: [] for k in ("hip_r", "hip_l", "knee_r", "knee_l")}
    coordinates = A.coordinates(A.RAJAGOPAL, A.bodies_of(seg, A.RAJAGOPAL))
    fk = A.set_coordinates(A.RAJAGOPAL, dict(zip(coordinates.names, coordinates.values.T,
                                                  strict=True)), anim.n_frames)
    for i in rows:
        row = table.getRowAtIndex(i)
        for k, name in enumerate(labels):
            c = coords.get(name)
            c.setLocked(state, False)
            c.setClamped(state, False)  # our knee may hyperextend a little; OpenSim clamps at 0
            c.setValue(state, np.radians(row[k]), False)
        model.realizePosition(state)
        for body in ("pelvis", "torso", "femur_r", "tibia_l", "calcn_r", "calcn_l"):
            # every body where imurig's own model puts it: the file's angles, units, order,
            # the knee's coupled spline turns (extrapolated when the knee hyperextends)
            assert (rot(body).inv() * sp(fk[body][i])).magnitude() < np.radians(1e-3), body
        for s in "rl":
            got[f"hip_{s}"].append(rot("pelvis").inv() * rot(f"femur_{s}"))
            got[f"knee_{s}"].append(rot(f"femur_{s}").inv() * rot(f"tibia_{s}"))
    idx = np.array(list(rows))

    def hip_flexion(r):  # the hip's first turn: about the pelvis's z (intrinsic ZXY)
        return np.degrees(r.as_euler("ZXY")[:, 0])

    def knee_flexion(r, m):
        """About the knee's axis: x of the walker knee's frame, which the model orients in
        femur and tibia alike by body-fixed x-y-z angles; the knee then turns about x, z, y."""
        o = Rotation.from_euler("XYZ", [-1.64157 * m, 1.44618 * m, 1.5708])
        return m * np.degrees((o.inv() * r * o).as_euler("XZY")[:, 0])

    def ours(p, c):
        return sp(seg[p][idx]).inv() * sp(seg[c][idx])

    for s, side, m in (("r", "right", 1), ("l", "left", -1)):
        hip = hip_flexion(Rotation.concatenate(got[f"hip_{s}"])) - hip_flexion(
            ours("hips", side + "UpperLeg"))
        knee = knee_flexion(Rotation.concatenate(got[f"knee_{s}"]), m) - knee_flexion(
            ours(side + "UpperLeg", side + "LowerLeg"), m)
        assert np.abs(hip).max() <= 1.0, (s, np.abs(hip).max())
        assert np.abs(knee).max() <= 1.0, (s, np.abs(knee).max())
        assert np.ptp(knee_flexion(Rotation.concatenate(got[f"knee_{s}"]), m)) > 50


def sp(q):
    return Rotation.from_quat(q, scalar_first=True)


def table_of(path) -> np.ndarray:
    """The numbers of a .mot (below its column labels)."""
    lines = path.read_text().splitlines()
    return np.loadtxt(lines[lines.index("endheader") + 2:])


@needs("opensim")
def test_coordinates_agree_with_opensense_ik(walk, tmp_path):
    """OpenSense's IMUPlacer and IMU IK on the trial, as its tutorial sets them up
    (``bench/peers/opensense_peer.py``, run in this process), beside ours on the same frames
    (7.25-10 s, walking): hip and knee flexion within 3° RMS, ankle angle, hip adduction and
    rotation within 6°."""
    import opensim as osim

    rec, anim, seg = walk
    spec = importlib.util.spec_from_file_location("opensense_peer", PEER)
    peer = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(peer)  # the bench's own peer: IMUPlacer, then IMU IK
    peer.main(str(shared(*WALK)), str(tmp_path), 7.25, 10.0)
    theirs = osim.TimeSeriesTable(str(tmp_path / "ik_walking_orientations.mot"))
    t_ik = np.array(theirs.getIndependentColumn())
    c = A.coordinates(A.RAJAGOPAL, A.bodies_of(seg, A.RAJAGOPAL))
    deg = A.coordinates_deg(c, A.RAJAGOPAL)
    idx = np.searchsorted(anim.times, t_ik - 1e-6)
    limits = {"hip_flexion": 3, "knee_angle": 3, "ankle_angle": 6, "hip_adduction": 6,
              "hip_rotation": 6}
    for name, limit in limits.items():
        for s in "rl":
            col = f"{name}_{s}"
            d = deg[col][idx] - theirs.getDependentColumn(col).to_numpy()
            rms = float(np.sqrt(np.mean(d ** 2)))
            assert rms <= limit, (col, rms)


def test_angles_command_writes_angles_cycles_and_plot(run_cli, tmp_path):
    walk = shared(*WALK)
    out, cyc, png = tmp_path / "angles.csv", tmp_path / "cycles.csv", tmp_path / "gait.png"
    r = run_cli("angles", walk / "IMUData", "--map", walk / "myIMUMappings.xml", "--heading",
                HEADING, "-o", out, "--cycles", cyc, "--plot", png, "-q")
    assert r.returncode == 0, r.stderr
    head = out.read_text().splitlines()[0].split(",")
    assert head[0] == "time" and {"knee_flexion_r", "hip_flexion_l", "ankle_dorsiflexion_r",
                                  "pelvis_tilt", "trunk_flexion"} <= set(head)
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (2432, len(head))
    k = data[:, head.index("knee_flexion_r")]
    assert 55 < k.max() < 80 and k[0] == 0  # the standing start is the neutral pose
    chead = cyc.read_text().splitlines()[0].split(",")
    assert chead[0] == "percent" and {"pelvis_tilt_mean", "knee_flexion_l_sd"} <= set(chead)
    assert np.loadtxt(cyc, delimiter=",", skiprows=1).shape == (101, len(chead))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "strides used" in r.stdout and "gait curves" in r.stdout


def test_angles_command_opensim_convention(run_cli, tmp_path):
    walk = shared(*WALK)
    out = tmp_path / "coords.csv"
    r = run_cli("angles", walk / "IMUData", "--map", walk / "myIMUMappings.xml", "--heading",
                HEADING, "-o", out, "--convention", "opensim", "--model",
                walk / "model" / "Rajagopal_2015.osim", "-q")
    assert r.returncode == 0, r.stderr
    head = out.read_text().splitlines()[0].split(",")
    assert "knee_angle_r" in head and "pelvis_tx" not in head
    assert "not determined by these sensors: pelvis_tx" in r.stdout

