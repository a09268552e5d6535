"""APDM CSV exports: the old layout and Format=7."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.io.apdm import read_apdm
from imurig.recording import read_recording

from .conftest import shared

FIX = ("data", "opensim_reader_fixtures", "APDM")


def raw(path, skip):
    lines = open(path).read().splitlines()
    return [[float(c) if c.strip() else np.nan for c in ln.split(",")] for ln in lines[skip:]]


def test_old_layout():
    path = shared(*FIX, "imuData01.csv")
    rec = read_recording(path)
    assert list(rec.sensors) == ["Static", "Upper", "Middle", "Lower"]
    assert rec.report.format == "apdm"
    assert rec.n_frames == 1024 and rec.rate == pytest.approx(128.0, rel=1e-4)
    assert "Sample Rate: 128 Hz' agrees" in rec.report.rate_source and rec.valid.all()
    cols = open(path).read().splitlines()[2].split(",")
    rows = raw(path, 4)
    n = min(len(r) for r in rows)
    d = np.array([r[:n] for r in rows])
    np.testing.assert_allclose(rec.times, d[:, 0])
    for s in rec.sensors:
        q = d[:, [cols.index(f"{s}/Orientation/{c}") for c in ("Scalar", "X", "Y", "Z")]]
        got = Rotation.from_quat(rec.q_GS[:, rec.sensors.index(s)], scalar_first=True)
        assert (got * Rotation.from_quat(q, scalar_first=True).inv()).magnitude().max() < 1e-8
        # the earth frame is x north, y west, z up: gravity up, the field north and down
        R = Rotation.from_quat(q, scalar_first=True)
        acc = R.apply(d[:, [cols.index(f"{s}/Acceleration/{a}") for a in "XYZ"]]).mean(0)
        mag = R.apply(d[:, [cols.index(f"{s}/Magnetic Field/{a}") for a in "XYZ"]]).mean(0)
        assert acc[2] > 9.5 and mag[0] > 0 and abs(mag[1]) < 0.1 * mag[0] and mag[2] < 0
    assert rec.frame == "xsens-nwu" and "magnetic north" in rec.report.magnetic_check
    assert not rec.report.warnings


def test_format7():
    path = shared(*FIX, "apdm_format7.csv")
    rec = read_recording(path)
    assert list(rec.sensors) == ["Lumbar", "Right Ankle", "Left Ankle", "Left Foot", "Chest",
                           "Right Foot"]
    assert rec.bones == {"Lumbar": "hips", "Right Ankle": "rightLowerLeg",
                         "Left Ankle": "leftLowerLeg", "Left Foot": "leftFoot",
                         "Chest": "chest", "Right Foot": "rightFoot"}
    d = np.array(raw(path, 3))
    np.testing.assert_allclose(rec.times, (d[:, 0] - d[0, 0]) * 1e-6)
    assert rec.report.time_origin_us == d[0, 0] and rec.rate == pytest.approx(128, rel=1e-3)
    # Lumbar's orientation S,X,Y,Z sits after 3+3+3+1 columns of its group
    q = d[:, 11:15]
    got = Rotation.from_quat(rec.q_GS[:, 0], scalar_first=True)
    assert (got * Rotation.from_quat(q, scalar_first=True).inv()).magnitude().max() < 1e-8
    # these magnetometers disagree among themselves (a disturbed field): no frame warning
    assert "disturbed" in rec.report.magnetic_check and not rec.report.warnings


def test_apdm_errors_name_the_line(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("Test Name:,x\nSample Rate:,128,Hz\nTime,S/Orientation/Scalar,"
                 "S/Orientation/X,S/Orientation/Y,S/Orientation/Z\ns,,,,\n0,1,0,0,0\n"
                 "0.1,1,0,0,0\n0.05,1,0,0,0\n")
    with pytest.raises(FormatError, match="does not increase") as e:
        read_apdm(p)
    assert e.value.line == 7
    p.write_text("Test Name:,x\nTime,S/Acceleration/X,S/Acceleration/Y,S/Acceleration/Z\n"
                 "0,1,0,0\n")
    with pytest.raises(FormatError, match="no orientation columns") as e:
        read_apdm(p)
    assert e.value.line == 2
