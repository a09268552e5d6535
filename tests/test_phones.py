"""Phones: Sensor Logger exports (CSV folder and JSON) and phyphox CSV exports, fixtures
written from the apps' documented formats, read, fused and retargeted."""

from __future__ import annotations

import json

import numpy as np
import pytest

from imurig.errors import FormatError
from imurig.io.phyphox import read_phyphox
from imurig.io.sensorlogger import read_sensorlogger, read_sensorlogger_raw
from imurig.mapping import retarget
from imurig.raw import read_raw
from imurig.recording import read_recording
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli
from .test_slimevr import angle_deg, read_frames, write_map

T0_NS = 1_698_501_144_401_773_000  # an epoch time in nanoseconds, as the app logs


def _rows(t_ns, cols: dict) -> list[dict]:
    return [{"time": str(int(t)), "seconds_elapsed": f"{(t - t_ns[0]) * 1e-9:.6f}",
             **{k: f"{v[i]:.9f}" for k, v in cols.items()}} for i, t in enumerate(t_ns)]


def _csv(path, rows: list[dict]) -> None:
    keys = list(rows[0])
    path.write_text(",".join(keys) + "\n" + "".join(",".join(r[k] for k in keys) + "\n"
                                                     for r in rows))


def write_sensorlogger(folder, t, q, *, platform="android", name="Pixel 7", offset_ns=0,
                       raw=None, json_too=False):
    """One phone's unzipped export: Metadata.csv, Orientation.csv (columns in the app's order
    qz, qy, qx, qw, roll, pitch, yaw) and, with ``raw`` (t, acc with gravity, gyr, mag),
    Gyroscope.csv, TotalAcceleration.csv (Android) or Accelerometer.csv + Gravity.csv (iOS, in
    its own sign), Magnetometer.csv."""
    folder.mkdir(parents=True)
    (folder / "Metadata.csv").write_text(
        "version,device name,recording epoch time,platform,appVersion,standardisation\n"
        f"3,{name},{T0_NS // 1_000_000},{platform},1.40.0,false\n")
    t_ns = (T0_NS + offset_ns + np.round(t * 1e9)).astype(np.int64)
    zeros = np.zeros(len(t))
    orient = _rows(t_ns, {"qz": q[:, 3], "qy": q[:, 2], "qx": q[:, 1], "qw": q[:, 0],
                          "roll": zeros, "pitch": zeros, "yaw": zeros})
    _csv(folder / "Orientation.csv", orient)
    records = [{"sensor": "Orientation", **r} for r in orient]
    if raw is not None:
        tr, acc, gyr, mag = raw
        tr_ns = (T0_NS + offset_ns + np.round(tr * 1e9)).astype(np.int64)
        xyz = lambda v: {"z": v[:, 2], "y": v[:, 1], "x": v[:, 0]}  # noqa: E731
        _csv(folder / "Gyroscope.csv", _rows(tr_ns, xyz(gyr)))
        _csv(folder / "Magnetometer.csv", _rows(tr_ns[::2], xyz(mag[::2])))
        if platform == "android":
            _csv(folder / "TotalAcceleration.csv", _rows(tr_ns, xyz(acc)))
        else:  # iOS: user acceleration and gravity, both in the inertial-force sign
            g = np.tile([0.0, 0.0, 9.80665], (len(tr), 1))
            _csv(folder / "Accelerometer.csv", _rows(tr_ns, xyz(-(acc - g))))
            _csv(folder / "Gravity.csv", _rows(tr_ns, xyz(-g)))
    if json_too:
        (folder.parent / f"{folder.name}.json").write_text(json.dumps(
            [{"sensor": "Metadata", "device name": name, "platform": platform}] + records))
    return folder


@pytest.fixture(scope="module")
def scene():
    t, truth = arm_circles(rate=100.0, hold=0.5)
    truth = {b: truth[b][:300] for b in ("hips", "rightUpperArm")}
    return virtual_recording(t[:300], truth, frame="xsens-nwu", heading_deg=-30.0, seed=8)


def test_two_phones_orientation_read_and_retargeted(scene, tmp_path):
    rec = scene
    a = write_sensorlogger(tmp_path / "phones" / "a", rec.times, rec.q_GS[:, 0], name="Pixel 7")
    b = write_sensorlogger(tmp_path / "phones" / "b", rec.times, rec.q_GS[:, 1],
                           name="iPhone 13", platform="ios")
    got = read_recording([a, b])
    assert list(got.sensors) == ["Pixel 7", "iPhone 13"] and got.frame == "xsens-nwu"
    assert np.allclose(got.times, rec.times - rec.times[0], atol=1e-6)
    assert angle_deg(got.q_GS, rec.q_GS).max() < 1e-5
    assert abs(got.report.time_origin_us - (T0_NS + rec.times[0] * 1e9) / 1e3) < 1
    # the Orientation.csv alone, and the JSON export, read the same
    one = read_recording(a / "Orientation.csv")
    assert angle_deg(one.q_GS[:, 0], rec.q_GS[:, 0]).max() < 1e-5
    write_sensorlogger(tmp_path / "j" / "p", rec.times, rec.q_GS[:, 0], json_too=True)
    js = read_recording(tmp_path / "j" / "p.json")
    assert list(js.sensors) == ["Pixel 7"]
    assert angle_deg(js.q_GS[:, 0], rec.q_GS[:, 0]).max() < 1e-5
    # imurig retarget of the two exports equals retarget of what was written
    m = write_map(tmp_path / "phones.toml", ["Pixel 7", "iPhone 13"], list(rec.sensors))
    out = tmp_path / "out.csv"
    # the two exports in one folder: imurig retarget reads each as a phone
    r = imurig_cli("retarget", tmp_path / "phones", "--map", m, "--rig", "a", "-o", out)
    assert r.returncode == 0, r.stderr
    _, _, local = read_frames(out)
    off = retarget(rec, load_rig("a"))
    assert angle_deg(local, off.local).max() < 1e-3


def _still_raw(n=400, rate=100.0):
    """A phone lying flat and still for ``n`` samples: the applied force is +g on z."""
    t = np.arange(n) / rate
    rng = np.random.default_rng(2)
    acc = rng.normal(0, 0.02, (n, 3)) + [0.0, 0.0, 9.80665]
    gyr = rng.normal(0, 0.002, (n, 3))
    mag = rng.normal([20.0, 0.0, -40.0], 0.3, (n, 3))
    return t, acc, gyr, mag


@pytest.mark.parametrize("platform", ["android", "ios"])
def test_raw_signals_in_androids_sign(platform, tmp_path):
    t, acc, gyr, mag = _still_raw()
    q = np.tile([1.0, 0, 0, 0], (len(t), 1))
    f = write_sensorlogger(tmp_path / "p", t, q, platform=platform, raw=(t, acc, gyr, mag))
    raw = read_sensorlogger_raw(f)
    assert raw.units == {"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}
    # flat on a table: +9.81 on z whichever platform logged it (Android's convention)
    assert np.allclose(raw.acc[:, 0], acc, atol=1e-6)
    assert np.allclose(raw.gyr[:, 0], gyr, atol=1e-9)
    inside = np.arange(len(t)) <= 2 * ((len(t) - 1) // 2)
    # epoch nanoseconds as float64 keep about 0.25 us: the interpolation moves by as little
    assert np.allclose(raw.mag[inside, 0], np.stack(
        [np.interp(t[inside], t[::2], mag[::2, c]) for c in range(3)], 1), atol=1e-4)
    # read_raw finds it by the registry; the fused phone lies flat: its z axis is up
    fused = read_recording(f, fuse=True, mag=False)
    from scipy.spatial.transform import Rotation

    R = Rotation.from_quat(fused.q_GS[-1, 0], scalar_first=True)
    assert np.allclose(R.apply([0, 0, 1]), [0, 0, 1], atol=0.02)
    assert read_raw(f).sensors == raw.sensors


def write_phyphox(folder, t, acc, gyr, mag, *, style="comma"):
    """A phyphox CSV export: one file per sensor experiment, as the app writes them."""
    folder.mkdir(parents=True)
    d, dec = {"comma": (",", "."), "tab": ("\t", "."), "semicolon": (";", ",")}[style]

    def write(name, label, unit, values, absolute):
        head = ['"Time (s)"'] + [f'"{label} {a} ({unit})"' for a in "xyz"] + \
            [f'"{absolute} ({unit})"']
        rows = [d.join(f"{v:.9E}".replace(".", dec) for v in
                       (ti, *vi, np.linalg.norm(vi))) for ti, vi in zip(t, values, strict=True)]
        (folder / name).write_text(d.join(head) + "\n" + "\n".join(rows) + "\n")

    write("Accelerometer.csv", "Acceleration", "m/s^2", acc, "Absolute acceleration")
    write("Gyroscope.csv", "Gyroscope", "rad/s", gyr, "Absolute")
    write("Magnetometer.csv", "Magnetic field", "µT", mag, "Absolute field")
    return folder


@pytest.mark.parametrize("style", ["comma", "tab", "semicolon"])
def test_phyphox_export_read_and_fused(style, tmp_path):
    t, acc, gyr, mag = _still_raw()
    f = write_phyphox(tmp_path / "phyphox", t + 0.25, acc, gyr, mag, style=style)
    raw = read_phyphox(f)
    assert raw.units == {"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}
    assert np.allclose(raw.times, t, atol=1e-9)
    assert np.allclose(raw.acc[:, 0], acc) and np.allclose(raw.gyr[:, 0], gyr)
    assert np.allclose(raw.mag[:, 0], mag)
    assert list(read_raw(f).sensors) == ["phyphox"]
    fused = read_recording(f, fuse=True, mag=False)
    assert fused.valid[-1].all()


def test_phone_exports_refused_with_the_fix(tmp_path):
    t, acc, gyr, mag = _still_raw(50)
    f = write_phyphox(tmp_path / "x", t, acc, gyr, mag)
    (f / "Accelerometer.csv").write_text('"Time (s)","Linear Acceleration x (m/s^2)",'
                                         '"Linear Acceleration y (m/s^2)",'
                                         '"Linear Acceleration z (m/s^2)"\n0,0,0,0\n')
    with pytest.raises(FormatError, match="Acceleration with g"):
        read_phyphox(f)
    g = write_sensorlogger(tmp_path / "s", t, np.tile([1.0, 0, 0, 0], (50, 1)))
    (g / "Orientation.csv").write_text("time,seconds_elapsed,qz,qy,qx\n1,0,0,0,0\n")
    with pytest.raises(FormatError, match="qw"):
        read_sensorlogger(g)
    r = imurig_cli("info", g)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "qw" in r.stderr
