"""Large or sparse inputs: no allocation is sized by a gap or a declared length; what a big
input needs is bounded by its size (measured as the peak resident memory of a subprocess)."""

from __future__ import annotations

import numpy as np

from imurig.fusion import fuse
from imurig.io.raw_csv import read_raw_csv, write_raw_csv

from ..test_fusion import raw_from, smooth_motion
from .harness import isolated


def read_fused(path):
    """The raw CSV read and fused, as ``imurig fuse`` / ``retarget`` do."""
    return fuse(read_raw_csv(path))


def test_raw_csv_with_a_huge_time_gap_is_refused_naming_it(tmp_path):
    t, R = smooth_motion(0, 2, 100.0, rest_s=1.0, move_s=2.0)
    raw = raw_from(t, R, 2)
    times = raw.times.copy()
    times[150:] += 1e6  # one gap of 10^6 s: 10^8 samples of nothing at 100 Hz
    gap = raw.__class__(times, raw.sensors, raw.acc, raw.gyr, raw.mag, units=raw.units)
    path = write_raw_csv(gap, tmp_path / "gap.csv")
    out = isolated(read_fused, path, memory=1 << 30, timeout=120)
    assert out.kind == "error", out.detail
    assert str(path) in out.detail and "gap of 1e+06 s after sample 149" in out.detail
    assert "fix: split the recording" in out.detail


def test_moderate_gap_is_still_fused(tmp_path):
    t, R = smooth_motion(1, 1, 100.0, rest_s=1.0, move_s=2.0)
    raw = raw_from(t, R, 1)
    times = raw.times.copy()
    times[150:] += 30.0  # a pause of half a minute: fused over the grid, as before
    gap = raw.__class__(times, raw.sensors, raw.acc, raw.gyr, raw.mag, units=raw.units)
    rec = read_fused(write_raw_csv(gap, tmp_path / "pause.csv"))
    assert rec.meta["fusion"]["resampled"] and np.isfinite(rec.q_GS).all()
