"""x-IMU3 GUI log folders: fixtures written from the documented layout (one folder per
device, Command.json, Quaternion.csv, Inertial.csv, Magnetometer.csv), read and retargeted;
x-io's own ximu3csv package, when installed, reads the same fixtures as an independent check."""

from __future__ import annotations

import json

import numpy as np
import pytest

from imurig.errors import FormatError
from imurig.mapping import retarget
from imurig.raw import read_raw
from imurig.recording import Recording, read_recording
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import have, imurig_cli
from .test_slimevr import angle_deg, read_frames, write_map

SERIALS = ["65577B49", "0A1B2C3D", "11223344", "DEADBEEF"]


def write_log(root, rec: Recording, *, rate_us: int = 10_000, mag_every: int = 4):
    """A log folder as the x-IMU3 GUI writes it, one device folder per sensor of ``rec``."""
    root.mkdir(parents=True, exist_ok=True)
    t_us = np.round(rec.times * 1e6).astype(np.int64) + 123_000_000
    rng = np.random.default_rng(3)
    for k, sn in enumerate(SERIALS[:len(rec.sensors)]):
        d = root / f"x-IMU3 ({sn})"
        d.mkdir()
        (d / "Command.json").write_text(json.dumps([
            {"ping": {"interface": "USB", "name": "x-IMU3", "sn": sn}},
            {"time": "2024-05-01 10:00:00"}]))
        q = rec.q_GS[:, k]
        (d / "Quaternion.csv").write_text("Timestamp (us),W,X,Y,Z\n" + "".join(
            f"{t},{w:.6f},{x:.6f},{y:.6f},{z:.6f}\n"
            for t, (w, x, y, z) in zip(t_us, q, strict=True)))
        gyr = rng.normal(0, 30, (len(t_us), 3))
        acc = rng.normal(0, 0.1, (len(t_us), 3)) + [0, 0, 1]
        (d / "Inertial.csv").write_text(
            "Timestamp (us),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),"
            "Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)\n" + "".join(
                f"{t}," + ",".join(f"{v:.4f}" for v in (*g, *a)) + "\n"
                for t, g, a in zip(t_us, gyr, acc, strict=True)))
        mag = rng.normal([0.4, 0.0, -0.9], 0.05, (len(t_us[::mag_every]), 3))
        (d / "Magnetometer.csv").write_text(
            "Timestamp (us),X (a.u.),Y (a.u.),Z (a.u.)\n" + "".join(
                f"{t}," + ",".join(f"{v:.4f}" for v in m) + "\n"
                for t, m in zip(t_us[::mag_every], mag, strict=True)))
    return root


@pytest.fixture(scope="module")
def scene():
    t, truth = arm_circles(rate=100.0, hold=0.5)
    truth = {b: q[:400] for b, q in truth.items()}
    return virtual_recording(t[:400], truth, frame="xsens-nwu", heading_deg=15.0, seed=4)


def test_log_folder_read_and_retargeted(scene, tmp_path):
    rec = scene
    log = write_log(tmp_path / "Logged Data", rec)
    got = read_recording(log)
    names = [f"x-IMU3 {sn}" for sn in SERIALS]  # device k carries rec's sensor k
    assert sorted(got.sensors) == sorted(names) and got.frame == "xsens-nwu"  # folder order
    order = [list(got.sensors).index(n) for n in names]
    assert np.allclose(got.times - got.times[0], rec.times - rec.times[0], atol=1e-9)
    assert angle_deg(got.q_GS[:, order], rec.q_GS).max() < 1e-3  # 6 decimals in the file
    assert got.report.format == "ximu3"
    # one device folder alone, and a list of two
    one = read_recording(log / "x-IMU3 (0A1B2C3D)")
    assert list(one.sensors) == ["x-IMU3 0A1B2C3D"]
    two = read_recording([log / "x-IMU3 (65577B49)", log / "x-IMU3 (11223344)"])
    assert list(two.sensors) == ["x-IMU3 65577B49", "x-IMU3 11223344"]
    # imurig retarget of the folder equals retarget of what was written
    m = write_map(tmp_path / "ximu3.toml", names, list(rec.sensors))
    out = tmp_path / "out.csv"
    r = imurig_cli("retarget", log, "--map", m, "--rig", "a", "-o", out)
    assert r.returncode == 0, r.stderr
    _, _, local = read_frames(out)
    off = retarget(rec, load_rig("a"), heading="pelvis:+x")
    assert angle_deg(local, off.local).max() < 0.01


def test_raw_signals_in_logged_units(scene, tmp_path):
    log = write_log(tmp_path / "log", scene)
    raw = read_raw(log)
    assert raw.units == {"acc": "g", "gyr": "deg/s", "mag": "a.u."}
    k = list(raw.sensors).index("x-IMU3 65577B49")
    d = log / "x-IMU3 (65577B49)"
    ine = np.loadtxt(d / "Inertial.csv", delimiter=",", skiprows=1)
    assert np.allclose(raw.gyr[:, k], ine[:, 1:4]) and np.allclose(raw.acc[:, k], ine[:, 4:7])
    assert np.allclose(raw.to_si().gyr[:, k], np.deg2rad(ine[:, 1:4]))
    assert np.allclose(raw.to_si().acc[:, k], ine[:, 4:7] * 9.80665)
    # the magnetometer, logged every fourth sample, is interpolated onto the inertial times
    mag = np.loadtxt(d / "Magnetometer.csv", delimiter=",", skiprows=1)
    inside = ine[:, 0] <= mag[-1, 0]
    want = np.stack([np.interp(ine[inside, 0], mag[:, 0], mag[:, c]) for c in (1, 2, 3)], 1)
    assert np.allclose(raw.mag[inside, k], want)
    assert np.isnan(raw.mag[~inside, k]).all()  # after its last sample: none
    fused = read_recording(log, fuse=True, mag=False)
    assert fused.valid[-1].all()


def test_broken_logs_are_refused_with_the_fix(tmp_path):
    d = tmp_path / "log" / "dev"
    d.mkdir(parents=True)
    (d / "Quaternion.csv").write_text("Timestamp (us),W,X,Y\n1,1,0,0\n")
    with pytest.raises(FormatError, match="no Z column"):
        read_recording(tmp_path / "log")
    (d / "Quaternion.csv").write_text("Timestamp (us),W,X,Y,Z\n2,1,0,0,0\n1,1,0,0,0\n")
    with pytest.raises(FormatError, match="timestamp"):
        read_recording(tmp_path / "log")
    r = imurig_cli("info", tmp_path / "log")
    assert r.returncode == 2 and "Traceback" not in r.stderr


@pytest.mark.skipif(not have("ximu3csv"), reason="optional dependency ximu3csv not installed")
def test_ximu3csv_reads_the_same_fixtures(scene, tmp_path):
    import ximu3csv

    log = write_log(tmp_path / "log", scene)
    ours = read_recording(log)
    devices = sorted(ximu3csv.read(log.resolve()), key=lambda d: d.serial_number)
    by_sn = {d.serial_number: d for d in devices}
    for k, name in enumerate(ours.sensors):
        d = by_sn[name.split()[-1]]
        assert d.device_name == "x-IMU3"
        assert np.allclose(d.quaternion.quaternion.wxyz, ours.q_GS[:, k], atol=1e-9)
        assert np.allclose(d.quaternion.timestamp * 1e-6, ours.times, atol=1e-9)
