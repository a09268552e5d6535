"""BROAD trials: reading, the paper's metric, and imurig's fusion against vqf called directly."""

import sys

import numpy as np
import pytest
import vqf
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError, ImuRigError
from imurig.fusion import fuse
from imurig.io.broad import errors, heading_offset, load_broad, read_broad
from imurig.raw import is_raw, read_raw

from .conftest import optional, shared

h5py = optional("h5py")

TRIALS = ["02_undisturbed_slow_rotation_B", "07_undisturbed_fast_rotation_B",
          "15_undisturbed_fast_translation_A", "30_disturbed_stationary_magnet_C",
          "32_disturbed_attached_magnet_1cm"]


def trial(name):
    return load_broad(shared("data", "broad", name + ".hdf5"))


def test_metric_separates_heading_and_inclination():
    rng = Rotation.random(200, random_state=0)
    ref = rng.as_quat(scalar_first=True)
    mov = np.ones(200, bool)
    yaw = (Rotation.from_euler("z", 10, degrees=True) * rng).as_quat(scalar_first=True)
    e = errors(yaw, ref, mov)
    assert e["total"] == pytest.approx(10) and e["heading"] == pytest.approx(10)
    assert e["inclination"] == pytest.approx(0, abs=1e-6)
    tilt = (Rotation.from_euler("x", 5, degrees=True) * rng).as_quat(scalar_first=True)
    e = errors(tilt, ref, mov)
    assert e["heading"] == pytest.approx(0, abs=1e-6) and e["inclination"] == pytest.approx(5)
    # an error in the sensor frame is no pure heading error (the metric is in the earth frame)
    body = (rng * Rotation.from_euler("z", 10, degrees=True)).as_quat(scalar_first=True)
    assert errors(body, ref, mov)["inclination"] > 1
    # only movement samples count, NaN references are skipped, q and -q are the same
    mask = np.arange(200) < 100
    big = yaw.copy()
    big[100:] = tilt[100:]
    ref_nan = ref.copy()
    ref_nan[:10] = np.nan
    e = errors(-big, ref_nan, mask)
    assert e["heading"] == pytest.approx(10) and e["inclination"] == pytest.approx(0, abs=1e-6)


def test_heading_offset_is_recovered():
    rng = Rotation.random(300, random_state=1)
    ref = rng.as_quat(scalar_first=True)
    est = (Rotation.from_euler("z", -73, degrees=True) * rng).as_quat(scalar_first=True)
    psi = heading_offset(est, ref, np.ones(300, bool))
    assert np.rad2deg(psi) == pytest.approx(73)


def test_reading_a_trial():
    t = trial(TRIALS[0])
    raw = t.raw
    assert list(raw.sensors) == ["imu"]
    assert raw.units == {"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}
    assert raw.rate == pytest.approx(2000 / 7) and raw.n_frames == t.q_ref.shape[0]
    assert 0.3 < t.movement.mean() < 0.8
    # at rest the reference maps the specific force on +up (w-first, sensor -> ENU)
    ok = np.isfinite(t.q_ref[:2000]).all(axis=1)
    assert ok.sum() > 500
    q = Rotation.from_quat(t.q_ref[:2000][ok], scalar_first=True)
    up = q.apply(raw.acc[:2000, 0][ok])
    assert np.median(up[:, 2]) > 9.7 and np.abs(np.median(up[:, :2], axis=0)).max() < 0.3
    f = shared("data", "broad", TRIALS[0] + ".hdf5")
    assert is_raw(f) and read_raw(f).n_frames == raw.n_frames
    assert list(read_broad(f).sensors) == ["imu"]


@pytest.fixture(scope="module")
def results():
    out = {}
    for name in TRIALS:
        t = trial(name)
        raw = t.raw
        g, a, m = (np.ascontiguousarray(getattr(raw, k)[:, 0]) for k in ("gyr", "acc", "mag"))
        Ts = 1 / raw.report.rate_hz
        init = np.arange(raw.n_frames) < np.argmax(t.movement)

        def six(q, t=t, init=init):
            psi = heading_offset(q, t.q_ref, init)
            return (Rotation.from_euler("z", psi) * Rotation.from_quat(
                q, scalar_first=True)).as_quat(scalar_first=True)

        est = {"ours9": fuse(raw).q_GS[:, 0], "vqf9": vqf.offlineVQF(g, a, m, Ts)["quat9D"],
               "ours6": six(fuse(raw, mag=False).q_GS[:, 0]),
               "vqf6": six(vqf.offlineVQF(g, a, None, Ts)["quat6D"]),
               "norej9": vqf.offlineVQF(g, a, m, Ts, {"magDistRejectionEnabled": False})[
                   "quat9D"]}
        out[name] = {k: errors(q, t.q_ref, t.movement) for k, q in est.items()}
    return out


@pytest.mark.parametrize("name", TRIALS)
def test_the_wrapper_adds_no_error(results, name):
    r = results[name]
    for ours, ref in (("ours9", "vqf9"), ("ours6", "vqf6")):
        for k in ("total", "heading", "inclination"):
            assert r[ours][k] <= 1.10 * r[ref][k] + 1e-9
    assert r["ours9"]["total"] < 5.0 and r["ours9"]["inclination"] < 1.5


def test_disturbed_magnet_trials(results):
    """What the numbers say about 6-axis mode on the magnetically disturbed trials."""
    attached = results["32_disturbed_attached_magnet_1cm"]
    stationary = results["30_disturbed_stationary_magnet_C"]
    # a magnet riding on the sensor ruins a 9-axis filter that trusts the magnetometer;
    # 6-axis mode does not care
    assert attached["ours6"]["heading"] < attached["norej9"]["heading"]
    # VQF's magnetic disturbance rejection beats both on these 3-minute trials: the 6-axis
    # heading drifts with the gyroscope (docs/fusion.md), the rejection holds the 9-axis one
    for r in (attached, stationary):
        assert r["ours9"]["heading"] < r["ours6"]["heading"]
    # undisturbed: 6-axis within a degree of 9-axis
    for name in TRIALS[:3]:
        r = results[name]
        assert abs(r["ours6"]["heading"] - r["ours9"]["heading"]) < 1.0


def test_missing_h5py_is_explained(monkeypatch):
    monkeypatch.setitem(sys.modules, "h5py", None)
    with pytest.raises(ImuRigError, match="needs the h5py package") as e:
        load_broad(shared("data", "broad", TRIALS[0] + ".hdf5"))
    assert "pip install 'imurig[hdf5]'" in e.value.fix


def test_other_hdf5_files_are_refused(tmp_path):
    p = tmp_path / "x.hdf5"
    with h5py.File(p, "w") as f:
        f["imu_gyr"] = np.zeros((3, 3))
    with pytest.raises(FormatError, match="not a BROAD trial: dataset"):
        load_broad(p)
    q = tmp_path / "y.hdf5"
    q.write_text("not hdf5")
    with pytest.raises(FormatError, match="not an HDF5 file"):
        load_broad(q)
