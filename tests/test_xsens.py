"""Xsens MT Manager exports: every real variant, rates, frames, alignment of unequal files."""

import glob
import io
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import quat as Q
from imurig.errors import FormatError
from imurig.io.opensense import read_sto
from imurig.io.xsens import read_xsens, read_xsens_file
from imurig.recording import read_recording
from imurig.validate import ImuRigWarning, captured

from .conftest import shared

FIX = ("data", "opensim_reader_fixtures", "Xsens")
WALK = ("data", "opensense_walking_xsens8")
WITH_RATE = ["MT46_01-000_00B42D4D.txt", "MT46_01-000_00B42D4E.txt", "test1_00B421E6.txt",
             "MT_012005D6-000_sit_to_stand-000_00B421ED.txt",
             "MT_012005D6_031-000_00B421AF.txt", "MT_012005D6_031-000_00B4227B.txt"]
NO_RATE = ["MT2022_ACC_GYRO_ROT_ALL_TAB_NAN_00B42D4B.txt",
           "MT2022_ACC_GYRO_ROT_EULER_TAB_00B42D4F.txt",
           "MT2022_ACC_GYRO_ROT_MAT_COMMA_00B42D4B.txt",
           "MT2022_ACC_GYRO_ROT_MAT_SEMICOLON_00B42D4B.txt",
           "MT2022_ACC_GYRO_ROT_MAT_SPACE_00B42D4B.txt",
           "MT_01200312-002-000_00B474BA.txt", "MT_01200454_000-000_00B40DE4.txt"]


def raw_table(path, sep=None):
    """An export's header cells and numbers, read independently of imurig (NaN for empty)."""
    lines = open(path, encoding="utf-8").read().splitlines()
    h = next(i for i, ln in enumerate(lines) if not ln.startswith("//"))
    sep = sep or next(d for d in "\t,;| " if d in lines[h])
    cols = lines[h].split(sep)
    rows = [[float(c) if c.strip() else np.nan for c in ln.split(sep)] for ln in lines[h + 1:]
            if ln.strip()]
    return cols, np.array(rows)


def test_fixture_list_is_complete():
    names = {p.rsplit("/", 1)[-1] for p in glob.glob(str(shared(*FIX) / "*.txt"))}
    assert names == set(WITH_RATE) | set(NO_RATE) | {"MT2022_ACC_00B42D4B.txt"}


@pytest.mark.parametrize("name", WITH_RATE)
def test_fixtures_with_update_rate_load(name):
    rec = read_recording(shared(*FIX, name))
    cols, data = raw_table(shared(*FIX, name))
    assert rec.n_frames == data.shape[0] and rec.valid.all()
    assert "Update Rate" in rec.report.rate_source
    # the time follows the packet counter: steps of 1/rate, 2/rate where a packet is lost
    text = open(shared(*FIX, name)).read()
    rate = float(re.search(r"Update Rate: ([\d.]+)Hz", text).group(1))
    pc = data[:, cols.index("PacketCounter")]
    np.testing.assert_allclose(rec.times, (pc - pc[0]) / rate, atol=1e-9)


@pytest.mark.parametrize("name", NO_RATE)
def test_fixtures_without_a_rate_need_one(name):
    with pytest.raises(FormatError, match="no sample rate") as e:
        read_recording(shared(*FIX, name))
    assert "--rate" in e.value.fix and e.value.file.endswith(name)
    with captured():
        rec = read_recording(shared(*FIX, name), rate=100)
    assert rec.rate == pytest.approx(100) and rec.report.rate_source.startswith("100 Hz given")
    assert rec.frame == "enu" and "Coordinate system: ENU" in rec.report.frame_source


def test_file_without_orientation_fails_clearly():
    with pytest.raises(FormatError, match="no orientation columns") as e:
        read_recording(shared(*FIX, "MT2022_ACC_00B42D4B.txt"), rate=100)
    assert e.value.line == 13 and "Quat_q0" in e.value.expected


def test_old_exports_are_nwu_and_agree_with_their_magnetometer():
    rec = read_recording(shared(*FIX, "MT_012005D6_031-000_00B421AF.txt"))
    assert rec.frame == "xsens-nwu" and rec.report.frame_source.startswith("assumed NWU")
    assert not rec.report.warnings
    assert abs(rec.report.magnetic_north_deg["00B421AF"]) < 10
    # independently: Mat (R_GS, column-major) turns Mag into a field pointing north (+x), down
    cols, d = raw_table(shared(*FIX, "MT_012005D6_031-000_00B421AF.txt"))
    R = np.stack([[d[:, cols.index(f"Mat[{r}][{c}]")] for c in (1, 2, 3)] for r in (1, 2, 3)])
    m = np.einsum("ijn,nj->ni", R, d[:, [cols.index(f"Mag_{a}") for a in "XYZ"]]).mean(0)
    assert m[0] > 0 and abs(m[1]) < 0.1 * m[0] and m[2] < 0


def test_magnetometer_disagreeing_with_the_stated_frame_warns():
    # this MT Manager 2019 export says ENU, but its field turned into G points along +x
    path = shared(*FIX, "MT_01200454_000-000_00B40DE4.txt")
    cols, d = raw_table(path)
    R = np.stack([[d[:, cols.index(f"Mat[{r}][{c}]")] for c in (1, 2, 3)] for r in (1, 2, 3)])
    m = np.einsum("ijn,nj->ni", R, d[:, [cols.index(f"Mag_{a}") for a in "XYZ"]]).mean(0)
    assert abs(np.degrees(np.arctan2(m[1], m[0]))) < 20  # north along x: not ENU's +y
    with pytest.warns(ImuRigWarning, match="magnetometer puts north"):
        read_recording(path, rate=100)


def test_quaternion_matrix_and_euler_columns_agree_with_scipy():
    """The ALL export holds Quat, Roll/Pitch/Yaw and Mat for the same samples."""
    path = shared(*FIX, "MT2022_ACC_GYRO_ROT_ALL_TAB_NAN_00B42D4B.txt")
    cols, d = raw_table(path)
    quat = Rotation.from_quat(d[:, [cols.index(f"Quat_q{i}") for i in range(4)]],
                              scalar_first=True)
    mat = Rotation.from_matrix(np.stack(
        [[d[:, cols.index(f"Mat[{r}][{c}]")] for c in (1, 2, 3)] for r in (1, 2, 3)]
    ).transpose(2, 0, 1))
    rpy = d[:, [cols.index(n) for n in ("Roll", "Pitch", "Yaw")]]
    eul = Rotation.from_euler("ZYX", rpy[:, ::-1], degrees=True)  # Rz(yaw) Ry(pitch) Rx(roll)
    for other in (mat, eul):
        assert np.degrees((quat * other.inv()).magnitude()).max() < 0.01
    text = open(path).read()
    header = next(ln for ln in text.splitlines() if ln.startswith("PacketCounter"))
    keep = {"quaternion": "Quat_q", "matrix": "Mat[", "euler": ("Roll", "Pitch", "Yaw")}
    for kind, prefix in keep.items():
        idx = [i for i, c in enumerate(header.split("\t"))
               if not (c.startswith(("Quat_q", "Mat[", "Roll", "Pitch", "Yaw")))
               or c.startswith(prefix)]
        out = io.StringIO()
        for ln in text.splitlines():
            cells = ln.split("\t")
            out.write(ln if ln.startswith("//") else "\t".join(cells[i] for i in idx))
            out.write("\n")
        rec = _read_text(out.getvalue(), rate=100)
        assert rec.report.orientation[rec.sensors[0]] == kind
        got = Rotation.from_quat(rec.q_GS[:, 0], scalar_first=True)
        assert np.degrees((quat * got.inv()).magnitude()).max() < 0.01


def _read_text(text, name="MT_TEST-000_00B40001.txt", **kw):
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / name
        p.write_text(text, encoding="utf-8")
        return read_xsens(p, **kw)


def test_delimiter_variants_read_the_same_numbers():
    base = read_recording(shared(*FIX, "MT2022_ACC_GYRO_ROT_MAT_COMMA_00B42D4B.txt"), rate=100)
    for v in ("SEMICOLON", "SPACE"):
        rec = read_recording(shared(*FIX, f"MT2022_ACC_GYRO_ROT_MAT_{v}_00B42D4B.txt"),
                             rate=100)
        np.testing.assert_array_equal(rec.q_GS, base.q_GS)
        np.testing.assert_array_equal(rec.times, base.times)


def export(counters, q, *, rate="100.0Hz", stf=None, extra_header=""):
    head = (f"// Update Rate: {rate}\n" if rate else "") + extra_header
    cols = ["PacketCounter"] + (["SampleTimeFine"] if stf is not None else []) + [
        f"Quat_q{i}" for i in range(4)]
    rows = []
    for k, c in enumerate(counters):
        cells = [f"{c:05d}"] + ([str(stf[k])] if stf is not None else []) + [
            f"{v:.6f}" for v in q[k]]
        rows.append("\t".join(cells))
    return head + "\t".join(cols) + "\n" + "\n".join(rows) + "\n"


QS = Rotation.random(12, random_state=2).as_quat(scalar_first=True)


def test_packet_counter_wraps_and_lost_packets_keep_their_gap():
    counters = [65533, 65534, 65535, 0, 1, 3, 4, 5, 6, 7, 8, 9]
    with pytest.warns(ImuRigWarning, match="1 sample"):
        rec = _read_text(export(counters, QS))
    expect = (np.array([0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 12])) / 100
    np.testing.assert_allclose(rec.times, expect, atol=1e-12)
    assert rec.report.packets_lost == 1


def test_counter_going_back_names_the_line():
    with pytest.raises(FormatError, match="PacketCounter does not increase") as e:
        _read_text(export([10, 11, 12, 11] + list(range(13, 21)), QS))
    assert e.value.line == 6  # column names on line 2, the rows from line 3


def test_rate_from_sample_time_fine():
    stf = [5000 + 100 * k for k in range(12)]  # 10 kHz ticks, 100 per sample: 100 Hz
    rec = _read_text(export(list(range(12)), QS, rate=None, stf=stf))
    assert rec.rate == pytest.approx(100.0) and "SampleTimeFine" in rec.report.rate_source
    rec = _read_text(export(list(range(12)), QS, rate=None, stf=[s * 2 for s in stf]))
    assert rec.rate == pytest.approx(50.0)


def test_given_rate_overrides_the_header_with_a_warning():
    with pytest.warns(ImuRigWarning, match="overrides the file's 100 Hz"):
        rec = _read_text(export(list(range(12)), QS), rate=60)
    assert rec.rate == pytest.approx(60.0)


def test_unknown_coordinate_system_names_the_line():
    with pytest.raises(FormatError, match="unknown coordinate system") as e:
        _read_text(export(list(range(12)), QS, extra_header="// Coordinate system: XYZ\n"))
    assert e.value.line == 2


def test_folder_of_unequal_files_is_trimmed_to_the_common_span():
    folder = shared(*WALK, "IMUData")
    rec = read_recording(folder, sensor_map=shared(*WALK, "myIMUMappings.xml"))
    lengths = {}
    for p in folder.iterdir():
        cols, d = raw_table(p)
        lengths[p.stem.rsplit("_", 1)[1]] = (d[0, 0], d[-1, 0], d.shape[0])
    assert len({v[0] for v in lengths.values()}) == 1  # all start at the same packet
    common = min(v[2] for v in lengths.values())
    assert rec.n_frames == common == 2432
    for sid, (_, _, n) in lengths.items():
        cut = rec.report.trimmed.get(sid, {"start": 0, "end": 0})
        assert cut["start"] == 0 and cut["end"] == n - common
    assert rec.bones["00B42279"] == "hips" and rec.bones["00B4227C"] == "rightUpperLeg"
    assert rec.summary()["sensors"]["00B4227D"]["trimmed"]["end_s"] == pytest.approx(
        (lengths["00B4227D"][2] - common) / 100)


def test_files_starting_at_different_packets_are_aligned(tmp_path):
    src = shared(*FIX, "MT_012005D6_031-000_00B421AF.txt")
    lines = open(src).read().splitlines()
    h = next(i for i, ln in enumerate(lines) if not ln.startswith("//"))
    a = tmp_path / "T_00B40001.txt"
    b = tmp_path / "T_00B40002.txt"
    a.write_text("\n".join(lines[:h + 1] + lines[h + 1 + 7:]) + "\n")   # starts 7 later
    b.write_text("\n".join(lines[:h + 1 + 3000]) + "\n")               # ends early
    rec = read_recording(tmp_path)
    assert rec.n_frames == 3000 - 7
    np.testing.assert_array_equal(rec.q_GS[:, 0], rec.q_GS[:, 1])  # the same samples met
    assert rec.report.trimmed["00B40002"] == {"start": 7, "end": 0, "start_s": 0.07,
                                               "end_s": 0.0}
    assert rec.report.trimmed["00B40001"]["end"] == 3369 - 7 - (3000 - 7)
    for pattern in (str(tmp_path / "T_*.txt"), [a, b]):
        assert read_recording(pattern).n_frames == rec.n_frames


def test_duplicate_device_and_mixed_trials_are_refused(tmp_path):
    src = open(shared(*FIX, "MT46_01-000_00B42D4D.txt")).read()
    (tmp_path / "A_00B42D4D.txt").write_text(src)
    (tmp_path / "B_00B42D4D.txt").write_text(src)
    with pytest.raises(FormatError, match="several trials"):
        read_recording(tmp_path)
    with pytest.raises(FormatError, match="appears twice"):
        read_xsens([tmp_path / "A_00B42D4D.txt", tmp_path / "B_00B42D4D.txt"])
    rec = read_xsens(tmp_path, trial_prefix="A")
    assert list(rec.sensors) == ["00B42D4D"]


def test_walking_xsens_files_match_the_opensense_table():
    """OpenSense's walking_orientations.sto is the first 2432 rows of these exports, stored
    unrotated: the same quaternions within the .sto's 16-digit rounding."""
    x = read_recording(shared(*WALK, "IMUData"), sensor_map=shared(*WALK, "myIMUMappings.xml"))
    s = read_sto(shared(*WALK, "walking_orientations.sto"))
    n = min(x.n_frames, s.n_frames)
    assert n == 2432
    np.testing.assert_allclose(x.times[:n], s.times[:n], atol=1e-9)
    for lab in s.sensors:
        sid = next(k for k, b in x.bones.items() if b == s.bones[lab])
        a = x.q_GS[:n, x.sensors.index(sid)]
        b = s.q_GS[:n, s.sensors.index(lab)]
        assert np.max(np.abs(Q.positive_w(a) - Q.positive_w(b))) < 1e-12, lab


def test_single_file_read_reports_its_orientation_source():
    f = read_xsens_file(shared(*FIX, "MT_012005D6-000_sit_to_stand-000_00B421ED.txt"))
    assert f.sensor == "00B421ED" and f.rate == 40.0 and f.index_kind == "PacketCounter"
    assert f.notes.get("orientation") == "matrix"
