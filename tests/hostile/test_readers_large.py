"""Large or sparse inputs: no allocation is sized by a gap or a declared length; what a big
input needs is bounded by its size (measured as the peak resident memory of a subprocess)."""

from __future__ import annotations

import numpy as np
import pytest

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
    assert rec.report.fusion["resampled"] and np.isfinite(rec.q_GS).all()


SENSORS = ["hips", "spine", "head", "leftUpperArm", "leftLowerArm", "rightUpperArm",
           "rightLowerArm", "leftUpperLeg", "rightUpperLeg"]
PEAK = """
import sys
from imurig.cli import main
rc = main(sys.argv[1:])
hwm = next(ln for ln in open("/proc/self/status") if ln.startswith("VmHWM"))
print("VmHWM", rc, int(hwm.split()[1]) * 1024)
"""


def _big_csv(path, rows: int):
    """A valid orientation CSV of nine sensors (random unit quaternions, 100 Hz)."""
    rng = np.random.default_rng(0)
    q = rng.normal(size=(rows, len(SENSORS), 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    cols = ["time"] + [f"{s}.{c}" for s in SENSORS for c in "wxyz"]
    data = np.concatenate([np.arange(rows)[:, None] / 100.0, q.reshape(rows, -1)], axis=1)
    with open(path, "w") as f:
        f.write("# frame: xsens-nwu\n" + ",".join(cols) + "\n")
        np.savetxt(f, data, fmt="%.6f", delimiter=",")
    return path


def _peak(*argv) -> int:
    """Peak resident memory (bytes, VmHWM) of ``imurig ARGV`` in a fresh interpreter."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", PEAK, *map(str, argv)], capture_output=True,
                         text=True, timeout=600)
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("VmHWM"))
    _, rc, peak = line.split()
    assert rc == "0", out.stderr
    return int(peak)


def test_reading_a_large_csv_needs_memory_proportional_to_its_size(tmp_path):
    """The text, the parsed numbers and the recording, not copies of the text per parse
    step: the peak above the interpreter's stays under 5x the file (measured 3.2x; 6.8x
    when the parser took the whole text at once)."""
    small = _big_csv(tmp_path / "small.csv", 100)
    big = _big_csv(tmp_path / "big.csv", 150_000)
    size = big.stat().st_size
    extra = _peak("info", big) - _peak("info", small)
    assert extra < 5 * size, f"{extra / 1e6:.0f} MB for a {size / 1e6:.0f} MB file"


def test_a_table_larger_than_the_memory_left_is_refused_up_front(tmp_path, monkeypatch):
    from imurig import validate
    from imurig.errors import FormatError
    from imurig.io.table import TEXT_MEMORY_FACTOR, read_table

    path = _big_csv(tmp_path / "rec.csv", 1000)
    size = path.stat().st_size
    monkeypatch.setattr(validate, "available_memory", lambda: TEXT_MEMORY_FACTOR * size - 1)
    with pytest.raises(FormatError) as e:
        read_table(path)
    assert e.value.file == str(path) and "GB of memory" in e.value.message
    assert "split the recording" in e.value.fix
    monkeypatch.setattr(validate, "available_memory", lambda: TEXT_MEMORY_FACTOR * size)
    assert read_table(path).n_frames == 1000
