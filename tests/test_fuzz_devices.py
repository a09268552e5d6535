"""Fuzzing the device-app readers (Sensor Logger CSV and JSON, phyphox, x-IMU3 log folders)
with mutated fixtures written from the apps' documented formats: the only exception that may
escape is ImuRigError, carrying the file. The mutations and the check are
tests/test_fuzz_readers.py's; a quick budget runs by default, ``pytest -m fuzz`` 10,000 cases
per reader."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imurig.io.phyphox import read_phyphox
from imurig.io.sensorlogger import read_sensorlogger, read_sensorlogger_raw
from imurig.io.ximu3 import read_ximu3, read_ximu3_raw
from imurig.raw import read_raw
from imurig.recording import Recording

from .test_fuzz_readers import LONG, MUTATIONS, QUICK, check, mutate
from .test_phones import _still_raw, write_phyphox, write_sensorlogger
from .test_ximu3 import write_log


def _seed_folders(root: Path) -> dict[str, tuple[Path, list[str]]]:
    """kind -> (the folder read, the files a case mutates)."""
    t, acc, gyr, mag = _still_raw(40)
    q = np.tile([0.9, 0.1, 0.3, -0.3], (40, 1))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    sl = write_sensorlogger(root / "sl", t, q, raw=(t, acc, gyr, mag), json_too=True)
    ph = write_phyphox(root / "ph", t, acc, gyr, mag, style="semicolon")
    rec = Recording(times=t, sensors=["a"], q_GS=q[:, None], frame="xsens-nwu")
    xi = write_log(root / "xi", rec)
    dev = next(xi.iterdir())
    return {
        "sensorlogger": (sl, ["Orientation.csv", "Metadata.csv"]),
        "sensorlogger-json": (root / "sl.json", [""]),
        "sensorlogger-raw": (sl, ["Gyroscope.csv", "TotalAcceleration.csv",
                                  "Magnetometer.csv", "Metadata.csv"]),
        "phyphox": (ph, ["Accelerometer.csv", "Gyroscope.csv", "Magnetometer.csv"]),
        "ximu3": (xi, [f"{dev.name}/Quaternion.csv", f"{dev.name}/Command.json"]),
        "ximu3-raw": (xi, [f"{dev.name}/Inertial.csv", f"{dev.name}/Magnetometer.csv"]),
    }


def _raw(reader):
    """``reader`` as the registry runs it: its output through read_raw's checks (infinite
    and impossible values masked), which every raw reader's output passes."""
    def read(path):
        out = read_raw(path)
        assert out.report.format == reader.__module__.rsplit(".", 1)[-1]  # this reader's
        return out
    return read


READERS = {"sensorlogger": read_sensorlogger, "sensorlogger-json": read_sensorlogger,
           "sensorlogger-raw": _raw(read_sensorlogger_raw), "phyphox": _raw(read_phyphox),
           "ximu3": read_ximu3, "ximu3-raw": _raw(read_ximu3_raw)}


def run(kind: str, n: int) -> dict:
    work = Path(tempfile.mkdtemp(prefix="imurig-fuzz-"))
    try:
        seeds = _seed_folders(work / "seed")
        src, names = seeds[kind]
        reader = READERS[kind]
        count = {"cases": 0, "read": 0, "error": 0}

        @settings(max_examples=n, deadline=None, database=None, derandomize=n <= QUICK,
                  suppress_health_check=list(HealthCheck))
        @given(st.sampled_from(names), st.lists(MUTATIONS, min_size=1, max_size=3))
        def case(name, mutations):
            case_dir = work / "case"
            shutil.rmtree(case_dir, ignore_errors=True)
            if src.is_dir():
                shutil.copytree(src, case_dir)
                target, path = case_dir / name, case_dir
            else:
                case_dir.mkdir()
                target = path = case_dir / src.name
                shutil.copy(src, target)
            data = target.read_bytes()
            for m in mutations:
                data = mutate(data, m)
            target.write_bytes(data)
            count["cases"] += 1
            count[check(reader, path, {})] += 1

        case()
        return count
    finally:
        shutil.rmtree(work, ignore_errors=True)


@pytest.mark.parametrize("kind", list(READERS))
def test_device_readers_fuzz_quick(kind):
    count = run(kind, QUICK)
    assert count["cases"] >= QUICK and count["error"] > 0


@pytest.mark.fuzz
@pytest.mark.parametrize("kind", list(READERS))
def test_device_readers_fuzz_long(kind, capsys):
    count = run(kind, LONG)
    with capsys.disabled():
        print(f"\nfuzz {kind}: {count}")
    assert count["cases"] >= LONG
