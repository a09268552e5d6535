"""RepoIMU files: reading, and the pendulum's joint angles from raw IMUs against Vicon."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.animation import sample_rotations
from imurig.errors import FormatError, ImuRigError
from imurig.evaluate import estimate_constant_rotations, estimate_time_offset
from imurig.fusion import fuse
from imurig.io.repoimu import load_repoimu, read_repoimu, reference_gaps, sensor_name
from imurig.raw import raw_kind, read_raw

from .conftest import shared

PEND = ("data", "repoimu_subset", "Pendulum")
SEGMENTS = [f"Pendulum_Test03_Trial1_Segment_{k}.csv" for k in (1, 2, 3)]


@pytest.fixture(scope="module")
def pendulum():
    return load_repoimu([shared(*PEND, f) for f in SEGMENTS])


@pytest.fixture(scope="module")
def pendulum_held():
    return load_repoimu([shared(*PEND, f) for f in SEGMENTS], hold=True)


def test_reading_the_pendulum(pendulum):
    raw = pendulum.raw
    assert list(raw.sensors) == ["Segment_1", "Segment_2", "Segment_3"]
    assert raw.units == {"acc": "m/s2", "gyr": "rad/s", "mag": "a.u."}
    assert 160 < raw.rate < 166 and raw.has_mag.all()
    # segment 3's file starts three rows earlier: the others are missing there
    assert list((~raw.valid).sum(axis=0)) == [3, 3, 0]
    # Vicon starts at identity; the accelerometer reads g at rest
    q0 = pendulum.q_ref[3]
    np.testing.assert_allclose(np.abs(q0[:, 0]), 1, atol=1e-6)
    assert np.linalg.norm(raw.acc[5], axis=-1) == pytest.approx([9.83, 9.89, 10.0], abs=0.2)
    assert raw.report.held_fraction["Segment_1"] > 0.6
    assert sensor_name("TStick_Test02_Trial1.csv") == "TStick_Test02_Trial1"
    f = shared(*PEND, SEGMENTS[0])
    assert raw_kind(f) == "repoimu" and list(read_raw(f).sensors) == ["Segment_1"]
    rates = raw.report.imu_rate_hz["Segment_2"]
    assert rates["gyr"] == pytest.approx(50, abs=1) and rates["acc"] == pytest.approx(25, abs=2)


def test_the_imu_samples_are_recovered_from_the_held_rows(pendulum, pendulum_held):
    held, rec = pendulum_held.raw.gyr[:, 1], pendulum.raw.gyr[:, 1]
    ok = np.isfinite(held).all(axis=-1)
    h, r, t = held[ok], rec[ok], pendulum.raw.times[ok]
    new = np.r_[True, np.any(h[1:] != h[:-1], axis=-1)]
    assert 0.25 < new.mean() < 0.4                    # 50 Hz samples on 163 Hz rows
    # the file's values where a sample first appears; straight lines over the repeats
    np.testing.assert_array_equal(r[new], h[new])
    i = np.nonzero(new)[0]
    a, b = i[200], i[201]
    assert b - a >= 2
    mid = a + 1
    f = (t[mid] - t[a]) / (t[b] - t[a])
    np.testing.assert_allclose(r[mid], (1 - f) * h[a] + f * h[b], atol=1e-12)
    assert not np.allclose(r[mid], h[mid])
    assert pendulum_held.raw.report.imu_samples.startswith("held")
    # rows that are all new samples (the T-stick, 100 Hz) are read unchanged
    ts = shared("data", "repoimu_subset", "TStick", "TStick_Test02_Trial1.csv")
    np.testing.assert_array_equal(read_repoimu(ts).gyr, read_repoimu(ts, hold=True).gyr)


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
    assert rec.report.fusion["resampled"]          # jittered stamps, one 64 ms gap
    clean, consts = relative_rms(rec, pendulum, exclude=True)
    assert max(clean) <= 2.75                       # measured 2.70° / 2.70°
    every, _ = relative_rms(rec, pendulum, exclude=False)
    # over every row 2.80° / 3.20°: segment 2 - segment 3 is NOT within 3° (docs/fusion.md:
    # the excess is in rows where Vicon itself is wrong: gap fills, the lift by hand)
    assert max(every) < 3.25 and every[1] > clean[1]   # the filled stretches cost accuracy
    # the IMU boxes sit square on the marker clusters: the IMU -> marker rotations are small
    for _, B in consts.values():
        assert np.rad2deg(Rotation.from_quat(B, scalar_first=True).magnitude()) < 12


def test_recovering_the_samples_and_the_rest_bias_matter_on_the_pendulum(pendulum,
                                                                          pendulum_held):
    base = relative_rms(fuse(pendulum.raw), pendulum, True)[0]
    held = relative_rms(fuse(pendulum_held.raw), pendulum_held, True)[0]
    without = relative_rms(fuse(pendulum.raw, rest_bias=False), pendulum, True)[0]
    assert max(base) + 0.2 < max(held)          # 2.70° against 2.96°: the staircase lags
    assert max(base) + 0.4 < max(without)       # 2.70° against 3.28°


def test_pendulum_time_offset_is_small_and_not_the_error(pendulum, pendulum_held):
    """The IMU and Vicon streams agree in time once the IMU samples are recovered: the
    offset found from the angular rates is a few ms, and shifting the IMU by it moves the
    joint errors by less than 0.1°. The held rows lag by part of their 20 ms interval."""
    t = pendulum.raw.times
    gaps = reference_gaps(t, pendulum.q_ref)
    off = estimate_time_offset(t, pendulum.raw.gyr, t, pendulum.q_ref, mask_ref=gaps)
    held = estimate_time_offset(t, pendulum_held.raw.gyr, t, pendulum.q_ref, mask_ref=gaps)
    assert abs(off.offset_s) < 0.010 and off.score > 0.9     # +5.2 ms, 0.954
    assert held.offset_s > off.offset_s + 0.003               # +11.8 ms
    # one peak, broad (a 1.3 Hz swing): 50 ms away the score is 0.03 lower, 100 ms 0.12
    k = int(np.argmin(np.abs(off.lags_s - off.offset_s)))
    assert max(off.scores[k - 50], off.scores[k + 50]) < off.score - 0.02
    assert max(off.scores[k - 100], off.scores[k + 100]) < off.score - 0.1
    rec = fuse(pendulum.raw)
    before = relative_rms(rec, pendulum, exclude=False)[0]
    q = rec.q_GS.copy()
    for j in range(q.shape[1]):
        ok = np.isfinite(q[:, j]).all(axis=-1)
        q[ok, j] = sample_rotations(t[ok], q[ok, j], t[ok] + off.offset_s)
    rec = rec.with_q_GS(q)
    after = relative_rms(rec, pendulum, exclude=False)[0]
    assert np.max(np.abs(np.subtract(after, before))) < 0.1


def _motion(seed):
    """A smooth 3-D motion: ``at(t)`` (scipy Rotation, marker -> world) with body rates of
    1-3 rad/s (sums of sines on the rotation vector)."""
    rng = np.random.default_rng(seed)
    f, a, ph = (rng.uniform(0.3, 1.2, (3, 3)), rng.uniform(0.3, 0.8, (3, 3)),
                rng.uniform(0, 2 * np.pi, (3, 3)))

    def at(t):
        t = np.asarray(t, float)[:, None]
        return Rotation.from_rotvec(sum(a[i] * np.sin(2 * np.pi * f[i] * t + ph[i])
                                        for i in range(3)))
    return at


def _gyro(at, times, R_SM, h=1e-4):
    """What a gyroscope on the body reads at ``times``: the body rate (marker axes, central
    difference) turned into the sensor's axes by the constant rotation ``R_SM``."""
    w_M = (at(times - h).inv() * at(times + h)).as_rotvec() / (2 * h)
    return R_SM.apply(w_M)


@pytest.mark.parametrize("delay", [0.037, -0.0123, 0.0])
def test_time_offset_recovers_a_known_delay(delay):
    at = _motion(5)
    t_ref = np.arange(0.0, 20.0, 1 / 160.0)
    q_ref = at(t_ref).as_quat(scalar_first=True)              # marker -> world, w first
    R_SM = Rotation.random(random_state=11)                   # an unknown mounting
    t_imu = np.arange(0.05, 19.95, 1 / 100.0)                 # another rate and start
    # the IMU stamps each sample `delay` late: the sample stamped t measured the body at
    # t - delay
    gyr = _gyro(at, t_imu - delay, R_SM)
    gyr += np.random.default_rng(1).normal(0, 0.02, gyr.shape)    # 1.1 °/s noise
    off = estimate_time_offset(t_imu, gyr, t_ref, q_ref, max_offset_s=0.1)
    assert off.offset_s == pytest.approx(delay, abs=0.001)
    assert off.score > 0.99
    # shifting the IMU stamps by the estimate puts the two on one clock
    again = estimate_time_offset(t_imu - off.offset_s, gyr, t_ref, q_ref, max_offset_s=0.1)
    assert abs(again.offset_s) < 0.0005
    # a mirrored gyroscope is no rotation of the reference's rates: the score drops
    wrong = estimate_time_offset(t_imu, -gyr, t_ref, q_ref, max_offset_s=0.1)
    assert wrong.score < off.score - 0.2                      # 0.74


def test_time_offset_pools_sensors_and_refuses_bad_input():
    t_ref = np.arange(0.0, 15.0, 1 / 120.0)
    motion, motion2 = _motion(8)(t_ref), _motion(9)(t_ref)
    q_ref = np.stack([motion.as_quat(scalar_first=True), motion2.as_quat(scalar_first=True)],
                     axis=1)
    delay = 0.021
    t_imu = t_ref[::2]                                        # 60 Hz
    gyr = np.zeros((t_imu.size, 2, 3))
    for s, (mo, seed) in enumerate(((motion, 2), (motion2, 4))):
        R_SM = Rotation.random(random_state=seed)
        # body rate of the tabulated reference (consecutive rows), delayed by `delay`
        w = (mo[:-1].inv() * mo[1:]).as_rotvec() * 120.0
        tm = 0.5 * (t_ref[:-1] + t_ref[1:])
        w_at = np.stack([np.interp(t_imu - delay, tm, w[:, c]) for c in range(3)], -1)
        gyr[:, s] = R_SM.apply(w_at)
    gyr[100:140, 0] = np.nan                                  # a dropout
    q_ref[300:320, 1] = np.nan
    off = estimate_time_offset(t_imu, gyr, t_ref, q_ref)
    assert off.offset_s == pytest.approx(delay, abs=0.001)
    mask = np.zeros(q_ref.shape[:2], bool)
    mask[: t_ref.size // 2] = True                            # the first half left out
    half = estimate_time_offset(t_imu, gyr, t_ref, q_ref, mask_ref=mask)
    assert half.offset_s == pytest.approx(delay, abs=0.001)
    assert half.n_samples < 0.6 * off.n_samples
    with pytest.raises(ImuRigError, match="edge of the search") as e:
        estimate_time_offset(t_imu + 0.3, gyr, t_ref, q_ref, max_offset_s=0.1)
    assert "max_offset_s" in e.value.fix
    with pytest.raises(ImuRigError, match="shapes do not match"):
        estimate_time_offset(t_imu, gyr[:, 0], t_ref, q_ref)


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
    assert not rec.report.fusion["resampled"] and rec.report.fusion["rate_hz"] == \
        pytest.approx(100)
    E, B, _ = estimate_constant_rotations(rec.q_GS[:, 0], tr.q_ref[:, 0])
    est = Rotation.from_quat(E, scalar_first=True) * Rotation.from_quat(
        rec.q_GS[:, 0], scalar_first=True) * Rotation.from_quat(B, scalar_first=True)
    err = (est.inv() * Rotation.from_quat(tr.q_ref[:, 0], scalar_first=True)).magnitude()
    assert np.rad2deg(np.sqrt(np.mean(err ** 2))) < 1.5


def test_static_file_has_no_reference_and_bad_files_are_refused(tmp_path):
    tr = load_repoimu(shared(*PEND, "Pendulum_Test01a_Static_Segment_1.csv"))
    assert not np.isfinite(tr.q_ref).any() and "none" in tr.raw.report.reference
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
