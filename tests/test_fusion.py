"""Fusion of raw signals: against orientations the signals were made from (scipy), against vqf
called directly, and on real exports (Xsens) against the sensor's own filter."""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import vqf
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError, ImuRigError
from imurig.evaluate import estimate_constant_rotations
from imurig.fusion import OnlineFusion, estimate_gyro_bias, fuse, time_base
from imurig.io.raw_csv import read_raw_csv, write_raw_csv
from imurig.raw import G0, RawRecording, is_raw, parse_unit, read_raw
from imurig.recording import read_recording

from .conftest import imurig_cli as imurig
from .conftest import shared

MAG_ENU = np.array([0.0, 18.0, -42.0])  # µT: north and down, inclination ~67°


def smooth_motion(seed: int, n_sensors: int, rate: float, rest_s: float = 2.0,
                  move_s: float = 10.0) -> tuple[np.ndarray, Rotation]:
    """Times (N,) and orientations (N*S) sensor -> ENU: still for ``rest_s``, then a smooth
    motion (sums of sines on the rotation vector) easing in over 1 s."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, rest_s + move_s, 1.0 / rate)
    u = np.clip(t - rest_s, 0, None)
    env = np.clip(u, 0, 1) ** 2 * (3 - 2 * np.clip(u, 0, 1))
    start = Rotation.random(n_sensors, random_state=rng)
    rots = []
    for k in range(n_sensors):
        f = rng.uniform(0.2, 1.0, size=(3, 3))
        a = rng.uniform(0.15, 0.6, size=(3, 3))
        ph = rng.uniform(0, 2 * np.pi, size=(3, 3))
        rv = sum(a[i] * np.sin(2 * np.pi * f[i] * u[:, None] + ph[i]) - a[i] * np.sin(ph[i])
                 for i in range(3))
        rots.append(Rotation.from_rotvec(env[:, None] * rv) * start[k])
    q = np.stack([r.as_quat() for r in rots], axis=1).reshape(-1, 4)
    return t, Rotation.from_quat(q)


def raw_from(t, R: Rotation, n_sensors: int, *, bias_deg=None, mag=True) -> RawRecording:
    """What ideal sensors on ``R`` (N*S, sensor -> ENU) read: gyro the body rate that takes
    sample k-1 to k (the filter's integration step), acc the specific force at rest
    (+g up), mag the field ``MAG_ENU``, each in sensor axes."""
    N = t.size
    q = R.as_quat().reshape(N, n_sensors, 4)
    gyr = np.zeros((N, n_sensors, 3))
    for k in range(n_sensors):
        r = Rotation.from_quat(q[:, k])
        gyr[1:, k] = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(t)[:, None]
        gyr[0, k] = gyr[1, k] * 0
    if bias_deg is not None:
        gyr = gyr + np.deg2rad(np.asarray(bias_deg))
    inv = R.inv()
    acc = inv.apply(np.tile([0.0, 0.0, G0], (N * n_sensors, 1))).reshape(N, n_sensors, 3)
    m = inv.apply(np.tile(MAG_ENU, (N * n_sensors, 1))).reshape(N, n_sensors, 3)
    return RawRecording(t, [f"s{k}" for k in range(n_sensors)], acc, gyr,
                        m if mag else None, units={"acc": "m/s2", "gyr": "rad/s", "mag": "uT"})


def angles_deg(q_est, R_true: Rotation):
    """(total, inclination) error per sample in degrees, inclination = angle between the
    estimated and true up axis in sensor coordinates (independent of heading)."""
    est = Rotation.from_quat(q_est.reshape(-1, 4), scalar_first=True)
    total = (est * R_true.inv()).magnitude()
    up = np.array([0.0, 0.0, 1.0])
    a, b = est.inv().apply(up), R_true.inv().apply(up)
    incl = np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1))
    return np.rad2deg(total), np.rad2deg(incl)


def test_9d_and_6d_match_the_orientations_the_signals_came_from():
    t, R = smooth_motion(0, 3, 100.0)
    raw = raw_from(t, R, 3)
    rec9 = fuse(raw)
    assert rec9.frame == "enu" and rec9.report.fusion["mode"] == {f"s{k}": "9D"
                                                                   for k in range(3)}
    tot, inc = angles_deg(rec9.q_GS, R)
    assert tot.max() < 0.5 and inc.max() < 0.5
    rec6 = fuse(raw, mag=False)
    tot6, inc6 = angles_deg(rec6.q_GS, R)
    assert inc6.max() < 0.5
    # 6D: heading is off by a constant per sensor (its own heading zero), nothing else
    for k in range(3):
        est = Rotation.from_quat(rec6.q_GS[:, k], scalar_first=True)
        tru = Rotation.from_quat(R.as_quat().reshape(-1, 3, 4)[:, k])
        yaw = (est * tru.inv()).as_rotvec()
        assert np.abs(yaw[:, :2]).max() < np.deg2rad(0.5)
        assert np.ptp(yaw[:, 2]) < np.deg2rad(0.5)
    assert set(rec6.report.heading_zero.values()) == {"arbitrary (6-axis): use imurig.heading6"}


def test_gyro_bias_is_estimated_at_rest_and_removed():
    t, R = smooth_motion(1, 2, 100.0, rest_s=2.0)
    bias = [0.6, -0.9, 1.3]
    raw = raw_from(t, R, 2, bias_deg=bias)
    rec = fuse(raw, mag=False)
    for s in raw.sensors:
        np.testing.assert_allclose(rec.report.fusion["gyro_bias_deg_s"][s], bias, atol=0.01)
        w = rec.report.fusion["rest_window_s"][s]
        assert w[0] == 0.0 and 1.5 < w[1] <= 2.5
    b, win = estimate_gyro_bias(raw.gyr[:, 0], raw.acc[:, 0], 0.01)
    np.testing.assert_allclose(np.rad2deg(b), bias, atol=0.01)
    # without removing it the heading drifts: compare the 6D heading spread
    est = fuse(raw, mag=False, rest_bias=False, params={"restBiasEstEnabled": False,
                                                         "motionBiasEstEnabled": False})
    tru = Rotation.from_quat(R.as_quat().reshape(-1, 2, 4)[:, 0])

    def spread(q):
        yaw = (Rotation.from_quat(q[:, 0], scalar_first=True) * tru.inv()).as_rotvec()[:, 2]
        return np.rad2deg(np.ptp(yaw))

    assert spread(est.q_GS) > 5 * spread(rec.q_GS) and spread(rec.q_GS) < 0.5


def test_units_are_converted():
    t, R = smooth_motion(2, 2, 100.0)
    si = raw_from(t, R, 2)
    other = RawRecording(si.times, si.sensors, si.acc / G0, np.rad2deg(si.gyr), si.mag / 100.0,
                         units={"acc": "g", "gyr": "deg/s", "mag": "gauss"})
    a, b = fuse(si), fuse(other)
    np.testing.assert_allclose(np.abs(np.sum(a.q_GS * b.q_GS, -1)), 1.0, atol=1e-9)
    assert b.report.fusion["units_in"] == {"acc": "g", "gyr": "deg/s", "mag": "gauss"}
    assert parse_unit("gyr", "°/s") == "deg/s" and parse_unit("mag", "µT") == "uT"
    assert parse_unit("acc", "m/s^2") == "m/s2" and parse_unit("mag", "mG") == "mG"
    with pytest.raises(FormatError, match="unknown gyr unit"):
        parse_unit("gyr", "rpm")


def test_implausible_units_are_refused_with_the_likely_one():
    t, R = smooth_motion(3, 1, 100.0)
    si = raw_from(t, R, 1)
    in_g = RawRecording(si.times, si.sensors, si.acc / G0, si.gyr, si.mag)  # says m/s2
    with pytest.raises(ImuRigError, match="look like g: pass --acc-unit g"):
        fuse(in_g)
    in_deg = RawRecording(si.times, si.sensors, si.acc, np.rad2deg(si.gyr) * 10, si.mag)
    with pytest.raises(ImuRigError, match="--gyr-unit deg/s"):
        fuse(in_deg)


def test_the_wrapper_is_vqf():
    t, R = smooth_motion(4, 2, 100.0)
    raw = raw_from(t, R, 2, bias_deg=[0.2, 0.1, -0.3])
    rng = np.random.default_rng(0)
    raw = replace(raw, gyr=raw.gyr + rng.normal(scale=0.01, size=raw.gyr.shape),
                  acc=raw.acc + rng.normal(scale=0.05, size=raw.acc.shape))
    ours = fuse(raw, rest_bias=False)
    ours6 = fuse(raw, mag=False, rest_bias=False)
    live = fuse(raw, rest_bias=False, offline=False)
    for k in range(2):
        g, a, m = (np.ascontiguousarray(x[:, k]) for x in (raw.gyr, raw.acc, raw.mag))
        direct = vqf.offlineVQF(g, a, m, 0.01)
        same = np.abs(np.sum(ours.q_GS[:, k] * direct["quat9D"], -1))
        assert same.min() > 1 - 1e-12
        d6 = vqf.offlineVQF(g, a, None, 0.01)["quat6D"]
        assert np.abs(np.sum(ours6.q_GS[:, k] * d6, -1)).min() > 1 - 1e-12
        online = vqf.VQF(0.01).updateBatch(g, a, m)["quat9D"]
        assert np.abs(np.sum(live.q_GS[:, k] * online, -1)).min() > 1 - 1e-12
        # the causal class, fed one sample at a time through OnlineFusion
        of = OnlineFusion(100.0)
        one = np.stack([of.update("x", g[i], a[i], m[i]) for i in range(0, 300)])
        assert np.abs(np.sum(one * online[:300], -1)).min() > 1 - 1e-12


def test_online_fusion_converts_units_and_frames():
    t, R = smooth_motion(5, 1, 100.0)
    raw = raw_from(t, R, 1)
    of = OnlineFusion(100.0, units={"acc": "g", "gyr": "deg/s", "mag": "uT"}, frame="ned")
    q = of.update_batch("a", np.rad2deg(raw.gyr[:, 0]), raw.acc[:, 0] / G0, raw.mag[:, 0])
    # NED from ENU: x<->y swapped, z flipped (a proper rotation of the axes)
    C = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
    est = Rotation.from_matrix(C.T @ Rotation.from_quat(q, scalar_first=True).as_matrix())
    err = (est * Rotation.from_quat(R.as_quat()).inv()).magnitude()
    assert np.rad2deg(err[200:]).max() < 2.0


def test_gaps_and_jittered_timestamps_are_resampled():
    # truth on a fine grid; the sensor delivers 100 Hz with 15 % of the samples lost
    fine_t, Rf = smooth_motion(6, 1, 1000.0)
    keep = np.arange(0, fine_t.size, 10)
    rng = np.random.default_rng(1)
    keep = np.sort(np.concatenate((keep[:200], rng.choice(keep[200:], int(0.85 * (keep.size -
                                                                                   200)),
                                                          replace=False))))
    t = fine_t[keep]
    r = Rf[keep]
    # the rate an ideal gyroscope reads at each kept instant (central difference on the fine grid)
    i = np.clip(keep, 1, fine_t.size - 2)
    w = (Rf[i - 1].inv() * Rf[i + 1]).as_rotvec() / (fine_t[i + 1] - fine_t[i - 1])[:, None]
    acc = r.inv().apply(np.tile([0, 0, G0], (t.size, 1)))
    raw = RawRecording(t, ["s"], acc[:, None], w[:, None])
    tb = time_base(t)
    assert not tb.uniform and tb.period == pytest.approx(0.01)
    rec = fuse(raw)
    assert rec.report.fusion["resampled"] and rec.times.size == t.size
    tot, inc = angles_deg(rec.q_GS, r)
    assert inc.max() < 2.0
    # fusing the same samples as if they were uniform is far worse
    naive = vqf.offlineVQF(np.ascontiguousarray(w), np.ascontiguousarray(acc), None,
                           float(np.mean(np.diff(t))))["quat6D"]
    _, inc_naive = angles_deg(naive, r)
    assert inc_naive.max() > 5 * inc.max()


def test_missing_samples_come_out_missing():
    t, R = smooth_motion(7, 2, 100.0)
    raw = raw_from(t, R, 2)
    gyr, acc = raw.gyr.copy(), raw.acc.copy()
    gyr[500:520, 0] = np.nan
    acc[800, 1] = np.nan
    raw = replace(raw, gyr=gyr, acc=acc)
    rec = fuse(raw)
    assert np.isnan(rec.q_GS[500:520, 0]).all() and np.isnan(rec.q_GS[800, 1]).all()
    assert rec.valid.sum() == rec.valid.size - 21
    tot, _ = angles_deg(np.where(np.isnan(rec.q_GS), [1, 0, 0, 0], rec.q_GS), R)
    ok = rec.valid.reshape(-1)
    # a 0.2 s hole in the gyroscope is bridged linearly: a couple of degrees, not a tumble
    assert tot[ok].max() < 3.0
    assert rec.report.fusion["bridged_samples"] == {"s0": 20, "s1": 1}


def test_constant_rotations_are_recovered():
    t, R = smooth_motion(8, 1, 50.0)
    E = Rotation.random(random_state=1)
    B = Rotation.random(random_state=2)
    ref = E * R * B
    e, b, it = estimate_constant_rotations(R.as_quat(scalar_first=True),
                                           ref.as_quat(scalar_first=True))
    assert (Rotation.from_quat(e, scalar_first=True) * E.inv()).magnitude() < 1e-6
    assert (Rotation.from_quat(b, scalar_first=True) * B.inv()).magnitude() < 1e-6


# --------------------------------------------------------------------------------------------
# files


def test_raw_csv_round_trip(tmp_path):
    t, R = smooth_motion(9, 2, 100.0, move_s=3.0)
    raw = raw_from(t, R, 2)
    mag, gyr = raw.mag.copy(), raw.gyr.copy()
    mag[:, 1] = np.nan            # a 6-axis sensor
    gyr[10, 0] = np.nan
    raw = replace(raw, mag=mag, gyr=gyr)
    p = write_raw_csv(raw, tmp_path / "raw.csv")
    text = p.read_text()
    assert text.startswith("# acc_unit: m/s2\n# gyr_unit: rad/s\n# mag_unit: uT\ntime,")
    assert "s1.mag_x" not in text and "s0.mag_x" in text
    back = read_raw_csv(p)
    assert back.sensors == raw.sensors and back.units == raw.units
    for k in ("acc", "gyr", "mag"):
        np.testing.assert_allclose(getattr(back, k), getattr(raw, k), rtol=1e-9, atol=1e-12)
    assert list(back.has_mag) == [True, False]
    assert is_raw(p) and read_raw(p).sensors == raw.sensors
    rec = fuse(back)
    assert rec.report.fusion["mode"] == {"s0": "9D", "s1": "6D"}


def test_raw_csv_errors_name_the_line(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("time,h.acc_x,h.acc_y,h.acc_z,h.gyr_x,h.gyr_y,h.gyr_z\n0,0,0,9.8,0,0,0\n")
    with pytest.raises(FormatError, match="the acc unit is not stated") as e:
        read_raw_csv(p)
    assert e.value.line == 1 and "--acc-unit" in e.value.fix
    ok = read_raw_csv(p, acc_unit="m/s2", gyr_unit="deg/s")
    assert ok.units["gyr"] == "deg/s"
    p.write_text("# acc_unit: g\n# gyr_unit: dps\ntime,h.acc_x,h.acc_y,h.gyr_x,h.gyr_y,h.gyr_z"
                 "\n0,0,1,0,0,0\n")
    with pytest.raises(FormatError, match="acc columns incomplete") as e:
        read_raw_csv(p)
    assert e.value.line == 3
    p.write_text("# acc_unit: furlongs\n# gyr_unit: dps\ntime,h.acc_x,h.acc_y,h.acc_z,h.gyr_x,"
                 "h.gyr_y,h.gyr_z\n0,0,0,1,0,0,0\n")
    with pytest.raises(FormatError, match="unknown acc unit 'furlongs'") as e:
        read_raw_csv(p)
    assert e.value.line == 1
    p.write_text("# acc_unit: g\n# gyr_unit: dps\ntime,h.acc_x,h.acc_y,h.acc_z,h.gyr_x,"
                 "h.gyr_y,h.gyr_z\n0,0,0,1,0,0,0\n0,0,0,1,0,0,0\n")
    with pytest.raises(FormatError, match="does not increase") as e:
        read_raw_csv(p)
    assert e.value.line == 5
    q = tmp_path / "orient.csv"
    q.write_text("time,hips.w,hips.x,hips.y,hips.z\n0,1,0,0,0\n")
    assert not is_raw(q)
    with pytest.raises(FormatError, match="no raw accelerometer/gyroscope signals"):
        read_raw(q)


XSENS = ("data", "opensim_reader_fixtures", "Xsens")
PAIR = ("MT_012005D6_031-000_00B421AF.txt", "MT_012005D6_031-000_00B4227B.txt")


def test_xsens_raw_exports_fuse_close_to_the_sensors_own_filter():
    from imurig.io.xsens import read_xsens
    from imurig.io.xsens_raw import read_xsens_raw

    files = [shared(*XSENS, f) for f in PAIR]
    raw = read_xsens_raw(files)
    assert list(raw.sensors) == ["00B421AF", "00B4227B"] and raw.units["gyr"] == "rad/s"
    assert raw.rate == pytest.approx(100.0) and raw.has_mag.all()
    assert 9.0 < np.median(np.linalg.norm(raw.acc, axis=-1)) < 10.5
    own = read_xsens(files)                       # MT Manager's orientation (NWU)
    rec = fuse(raw, frame="xsens-nwu")
    assert rec.frame == own.frame == "xsens-nwu"
    n = min(rec.n_frames, own.n_frames)
    a = Rotation.from_quat(rec.q_GS[:n].reshape(-1, 4), scalar_first=True)
    b = Rotation.from_quat(own.q_GS[:n].reshape(-1, 4), scalar_first=True)
    up = np.array([0.0, 0.0, 1.0])
    incl = np.rad2deg(np.arccos(np.clip(np.sum(a.inv().apply(up) * b.inv().apply(up), -1),
                                        -1, 1)))
    assert np.median(incl) < 2.0
    # relative orientation of the two sensors: heading zeros cancel
    qa = rec.q_GS[:n]
    qb = own.q_GS[:n]
    ra = Rotation.from_quat(qa[:, 0], scalar_first=True).inv() * Rotation.from_quat(
        qa[:, 1], scalar_first=True)
    rb = Rotation.from_quat(qb[:, 0], scalar_first=True).inv() * Rotation.from_quat(
        qb[:, 1], scalar_first=True)
    assert np.median(np.rad2deg((ra.inv() * rb).magnitude())) < 3.0
    # the same through read_raw on the folder-free list, and 6-axis exports without Mag
    assert read_raw(list(files)).sensors == raw.sensors
    f2022 = shared(*XSENS, "MT2022_ACC_GYRO_ROT_MAT_COMMA_00B42D4B.txt")
    with pytest.raises(FormatError, match="no sample rate"):
        read_xsens_raw(f2022)
    six = read_xsens_raw(f2022, rate=100.0)
    assert not six.has_mag.any() and list(six.sensors) == ["00B42D4B"]
    assert fuse(six).report.fusion["mode"] == {"00B42D4B": "6D"}


def test_xsens_export_without_gyroscope_is_refused():
    from imurig.io.xsens_raw import read_xsens_raw

    with pytest.raises(FormatError, match="no Gyr_X/Y/Z columns"):
        read_xsens_raw(shared(*XSENS, "MT2022_ACC_00B42D4B.txt"))


# --------------------------------------------------------------------------------------------
# command line


def test_fuse_command(tmp_path):
    t, R = smooth_motion(10, 2, 100.0, move_s=3.0)
    raw = raw_from(t, R, 2)
    p = write_raw_csv(raw, tmp_path / "raw.csv")
    out = tmp_path / "rec.csv"
    r = imurig("fuse", p, "-o", out)
    assert r.returncode == 0, r.stderr
    assert "s0 9D, s1 9D" in r.stdout and "earth frame enu" in r.stdout
    rec = read_recording(out)
    assert rec.frame == "enu" and list(rec.sensors) == ["s0", "s1"]
    tot, _ = angles_deg(rec.q_GS, R)
    assert tot.max() < 0.5
    r = imurig("fuse", p, "--no-mag", "-o", out)
    assert r.returncode == 0 and "s0 6D" in r.stdout and "--second-pose" in r.stderr
    r = imurig("fuse", p, "-o", tmp_path / "rec.bvh")
    assert r.returncode == 2 and "ending in .csv" in r.stderr
    r = imurig("fuse", p, "-o", p)
    assert r.returncode == 2 and "refusing to overwrite" in r.stderr
    r = imurig("fuse", "--help")
    assert r.returncode == 0 and "example:" in r.stdout and "--no-mag" in r.stdout


def test_fuse_command_states_missing_units(tmp_path):
    p = tmp_path / "raw.csv"
    p.write_text("time,h.acc_x,h.acc_y,h.acc_z,h.gyr_x,h.gyr_y,h.gyr_z\n"
                 + "".join(f"{i / 100},0,0,1,0,0,0\n" for i in range(300)))
    r = imurig("fuse", p, "-o", tmp_path / "o.csv")
    assert r.returncode == 2 and "acc unit is not stated" in r.stderr
    r = imurig("fuse", p, "--acc-unit", "g", "--gyr-unit", "deg/s", "-o", tmp_path / "o.csv")
    assert r.returncode == 0, r.stderr


def test_fuse_command_module_is_light():
    code = "import sys, imurig.commands.fuse; print('numpy' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "False"
