"""Raw values no sensor can read (1e300, inf, a dead or stuck magnetometer) are masked with a
warning naming the file, sensor and sample, or refused; never fused into a plausible
orientation. Checked against the truth the signals were made from (scipy)."""

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import ImuRigError
from imurig.fusion import OnlineFusion, fuse
from imurig.io.raw_csv import write_raw_csv
from imurig.raw import IMPOSSIBLE, read_raw
from imurig.recording import read_recording
from imurig.validate import ImuRigWarning

from ..test_fusion import raw_from, smooth_motion


def _raw(seed=0, sensors=2, mag=True):
    t, R = smooth_motion(seed, sensors, 100.0, rest_s=1.0, move_s=4.0)
    return raw_from(t, R, sensors, mag=mag), R


def _set(raw, signal, i, k, value):
    out = getattr(raw, signal).copy()
    out[i, k] = value
    return out


@pytest.mark.parametrize("signal,value", [("gyr", 1e300), ("acc", -1e300), ("gyr", np.inf),
                                          ("acc", 5e4)])
def test_impossible_motion_sample_is_masked_not_fused(tmp_path, signal, value):
    raw, R = _raw()
    i, k = 250, 1
    bad = replace(raw.__class__(raw.times, raw.sensors, raw.acc, raw.gyr, raw.mag,
                                units=raw.units), **{signal: _set(raw, signal, i, k, value)})
    path = write_raw_csv(bad, tmp_path / "bad.csv")
    with pytest.warns(ImuRigWarning) as seen:
        rec = read_recording(path)
    text = " ".join(str(w.message) for w in seen)
    assert str(path) in text and "'s1'" in text and "sample 250" in text and "fix:" in text
    assert np.all(np.isnan(rec.q_GS[i, k])), "the broken sample must come out missing"
    # the rest is what a file with that sample missing gives: the value changed nothing else
    hole = raw.__class__(raw.times, raw.sensors, _set(raw, "acc", i, k, np.nan),
                         _set(raw, "gyr", i, k, np.nan), raw.mag, units=raw.units)
    ref = read_recording(write_raw_csv(hole, tmp_path / "hole.csv"))
    ok = np.all(np.isfinite(ref.q_GS), axis=-1)
    np.testing.assert_allclose(rec.q_GS[ok], ref.q_GS[ok], atol=1e-9)


def test_fused_orientation_stays_true_around_a_1e300_sample():
    raw, R = _raw(seed=3, sensors=1)
    gyr = _set(raw, "gyr", 300, 0, 1e300)
    bad = raw.__class__(raw.times, raw.sensors, raw.acc, gyr, raw.mag, units=raw.units)
    with pytest.warns(ImuRigWarning, match="gyroscope"):
        rec = fuse(bad)
    est = Rotation.from_quat(rec.q_GS[301:, 0], scalar_first=True)
    err = np.rad2deg((est * R[301:].inv()).magnitude())
    assert err.max() < 2.0, f"the estimate left the truth by {err.max():.2f}°"


def test_mostly_broken_column_is_refused_with_the_unit_fix(tmp_path):
    raw, _ = _raw(sensors=1)
    gyr = raw.gyr.copy()
    gyr[::5, 0, 0] = 2 * IMPOSSIBLE["gyr"]  # 20 %
    bad = raw.__class__(raw.times, raw.sensors, raw.acc, gyr, raw.mag, units=raw.units)
    path = write_raw_csv(bad, tmp_path / "broken.csv")
    with pytest.raises(ImuRigError) as e:
        read_raw(path)
    assert e.value.file == str(path) and "'s0'" in e.value.message
    assert "--gyr-unit deg/s" in e.value.fix


@pytest.mark.parametrize("dead", ["zero", "stuck"])
def test_dead_magnetometer_is_not_used_as_nine_axis(tmp_path, dead):
    raw, R = _raw(sensors=2)
    mag = raw.mag.copy()
    mag[:, 0] = 0.0 if dead == "zero" else mag[0, 0]
    bad = raw.__class__(raw.times, raw.sensors, raw.acc, raw.gyr, mag, units=raw.units)
    path = write_raw_csv(bad, tmp_path / "mag.csv")
    with pytest.warns(ImuRigWarning, match="6-axis") as seen:
        rec = read_recording(path)
    assert any("'s0'" in str(w.message) and "--no-mag" in str(w.message) for w in seen)
    assert rec.report.fusion["mode"] == {"s0": "6D", "s1": "9D"}
    # 9-axis demanded: refused with the fix
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ImuRigWarning)
        with pytest.raises(ImuRigError) as e:
            fuse(read_raw(path), mag=True)
    assert "--no-mag" in e.value.fix and "s0" in e.value.message


def test_zero_field_samples_are_masked_in_a_working_magnetometer():
    raw, _ = _raw(sensors=1)
    mag = _set(raw, "mag", 200, 0, 0.0)
    bad = raw.__class__(raw.times, raw.sensors, raw.acc, raw.gyr, mag, units=raw.units)
    with pytest.warns(ImuRigWarning, match="exactly zero in 1 of"):
        rec = fuse(bad)
    assert rec.report.fusion["mode"] == {"s0": "9D"}


@pytest.mark.parametrize("value", [1e300, np.inf, np.nan])
def test_live_fusion_skips_an_impossible_sample(value):
    raw, _ = _raw(sensors=1, mag=False)
    g, a = raw.gyr[:, 0], raw.acc[:, 0]
    clean, hit = OnlineFusion(100.0), OnlineFusion(100.0)
    i = 250
    q_clean = np.concatenate([clean.update_batch("s", g[:i], a[:i]),
                              clean.update_batch("s", g[i + 1:], a[i + 1:])])
    gb = g.copy()
    gb[i, 2] = value
    q_hit = hit.update_batch("s", gb, a)
    assert hit.rejected == {"s": 1}
    np.testing.assert_allclose(q_hit[i], q_hit[i - 1])  # the pose holds over the bad sample
    np.testing.assert_allclose(np.delete(q_hit, i, axis=0), q_clean, atol=1e-12)


def test_live_fusion_first_sample_broken_has_no_orientation():
    f = OnlineFusion(100.0)
    q = f.update_batch("s", [[1e300, 0, 0], [0, 0, 0]], [[0, 0, 9.8], [0, 0, 9.8]])
    assert np.all(np.isnan(q[0])) and np.all(np.isfinite(q[1]))
