"""RepoIMU files: reading, and the pendulum's joint angles from raw IMUs against Vicon."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.fusion import estimate_constant_rotations, fuse
from imurig.io.repoimu import load_repoimu, read_repoimu, reference_gaps, sensor_name
from imurig.raw import raw_kind, read_raw

from .conftest import shared

pytest.importorskip("vqf")

PEND = ("data", "repoimu_subset", "Pendulum")
SEGMENTS = [f"Pendulum_Test03_Trial1_Segment_{k}.csv" for k in (1, 2, 3)]


@pytest.fixture(scope="module")
def pendulum():
    return load_repoimu([shared(*PEND, f) for f in SEGMENTS])


def test_reading_the_pendulum(pendulum):
    raw = pendulum.raw
    assert raw.sensors == ["Segment_1", "Segment_2", "Segment_3"]
    assert raw.units == {"acc": "m/s2", "gyr": "rad/s", "mag": "a.u."}
    assert 160 < raw.rate < 166 and raw.has_mag.all()
    # segment 3's file starts three rows earlier: the others are missing there
    assert list((~raw.valid).sum(axis=0)) == [3, 3, 0]
    # Vicon starts at identity; the accelerometer reads g at rest
    q0 = pendulum.q_ref[3]
    np.testing.assert_allclose(np.abs(q0[:, 0]), 1, atol=1e-6)
    assert np.linalg.norm(raw.acc[5], axis=-1) == pytest.approx([9.83, 9.89, 10.0], abs=0.2)
    assert raw.meta["held_fraction"]["Segment_1"] > 0.6
    assert sensor_name("TStick_Test02_Trial1.csv") == "TStick_Test02_Trial1"
    f = shared(*PEND, SEGMENTS[0])
    assert raw_kind(f) == "repoimu" and read_raw(f).sensors == ["Segment_1"]


def relative_rms(rec, trial, exclude):
    """RMS (deg) of the relative orientation of adjacent segments vs Vicon, after the constant
    rotations of each segment (IMU -> marker, IMU earth -> Vicon start) are estimated."""
    gaps = reference_gaps(trial.raw.times, trial.q_ref)
    out, consts = [], {}
    for k in range(2):
        bad = (gaps[:, k] | gaps[:, k + 1]) if exclude else np.zeros(rec.n_frames, bool)
        est = []
        for j in (k, k + 1):
            E, B, _ = estimate_constant_rotations(rec.q_GS[:, j], trial.q_ref[:, j], ~bad)
            consts[j] = (E, B)
            r = Rotation.from_quat(E, scalar_first=True) * Rotation.from_quat(
                np.nan_to_num(rec.q_GS[:, j], nan=0.5), scalar_first=True) * \
                Rotation.from_quat(B, scalar_first=True)
            est.append(r)
        ref = [Rotation.from_quat(np.nan_to_num(trial.q_ref[:, j], nan=0.5), scalar_first=True)
               for j in (k, k + 1)]
        e = np.rad2deg(((est[0].inv() * est[1]).inv() * (ref[0].inv() * ref[1])).magnitude())
        ok = ~bad & rec.valid[:, k] & rec.valid[:, k + 1] & \
            np.isfinite(trial.q_ref[:, k:k + 2]).all(axis=(1, 2))
        out.append(float(np.sqrt(np.mean(e[ok] ** 2))))
    return out, consts


def test_pendulum_joint_angles_within_3_degrees_of_vicon(pendulum):
    rec = fuse(pendulum.raw)
    assert rec.meta["fusion"]["resampled"]          # jittered stamps, one 64 ms gap
    clean, consts = relative_rms(rec, pendulum, exclude=True)
    assert max(clean) <= 3.0
    every, _ = relative_rms(rec, pendulum, exclude=False)
    assert max(every) < 3.5 and every[1] > clean[1]   # the filled stretches cost accuracy
    # the IMU boxes sit square on the marker clusters: the IMU -> marker rotations are small
    for _, B in consts.values():
        assert np.rad2deg(Rotation.from_quat(B, scalar_first=True).magnitude()) < 12


def test_rest_bias_matters_on_the_pendulum(pendulum):
    with_bias = relative_rms(fuse(pendulum.raw), pendulum, True)[0]
    without = relative_rms(fuse(pendulum.raw, rest_bias=False), pendulum, True)[0]
    assert max(with_bias) < max(without)


def test_reference_gaps_are_found_from_the_reference_alone():
    t = np.arange(400) / 160.0
    ang = 0.6 * np.sin(2 * np.pi * 1.1 * t)
    q = Rotation.from_rotvec(ang[:, None] * [0, 0, 1.0]).as_quat(scalar_first=True)
    assert not reference_gaps(t, q[:, None]).any()
    # a gap-filled stretch: the orientation interpolated linearly from row 100 to row 140
    filled = q.copy()
    a = ang.copy()
    a[100:141] = np.linspace(ang[100], ang[140], 41)
    filled = Rotation.from_rotvec(a[:, None] * [0, 0, 1.0]).as_quat(scalar_first=True)
    g = reference_gaps(t, filled[:, None])[:, 0]
    assert g[100:141].all() and not g[:95].any() and not g[146:].any()


def test_tstick_absolute_orientation(tmp_path):
    tr = load_repoimu(shared("data", "repoimu_subset", "TStick", "TStick_Test02_Trial1.csv"))
    rec = fuse(tr.raw)
    assert not rec.meta["fusion"]["resampled"] and rec.meta["fusion"]["rate_hz"] == \
        pytest.approx(100)
    E, B, _ = estimate_constant_rotations(rec.q_GS[:, 0], tr.q_ref[:, 0])
    est = Rotation.from_quat(E, scalar_first=True) * Rotation.from_quat(
        rec.q_GS[:, 0], scalar_first=True) * Rotation.from_quat(B, scalar_first=True)
    err = (est.inv() * Rotation.from_quat(tr.q_ref[:, 0], scalar_first=True)).magnitude()
    assert np.rad2deg(np.sqrt(np.mean(err ** 2))) < 1.5


def test_static_file_has_no_reference_and_bad_files_are_refused(tmp_path):
    tr = load_repoimu(shared(*PEND, "Pendulum_Test01a_Static_Segment_1.csv"))
    assert not np.isfinite(tr.q_ref).any() and "none" in tr.raw.meta["reference"]
    assert read_repoimu(shared(*PEND, "Pendulum_Test01a_Static_Segment_1.csv")).n_frames > 1000
    p = tmp_path / "x.csv"
    p.write_text("Time;a;b\n1;2;3\n")
    with pytest.raises(FormatError, match="not a RepoIMU file") as e:
        load_repoimu(p)
    assert e.value.line == 1
    p.write_text("Time (s);Vicon Orientation;;;;IMU Acceleration;;;IMU Gyroscope;;;IMU "
                 "Magnetometer;;;\n;W;X;Y;Z;X;Y;Z;X;Y;Z;X;Y;Z;\n0;1;0;0;0;0;0;9.8;0;0;0;1;0;0\n"
                 "0;1;0;0;0;0;0;9.8;0;0;0;1;0;0\n")
    with pytest.raises(FormatError, match="does not increase") as e:
        load_repoimu(p)
    assert e.value.line == 4
