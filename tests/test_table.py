"""Generic CSV/TSV tables: column spellings, delimiters, time units, errors with lines."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.io.csv import read_recording_csv
from imurig.io.table import read_table, sniff_delimiter, split_component
from imurig.recording import read_recording
from imurig.validate import ImuRigWarning

N = 6
Q = Rotation.random(2 * N, random_state=7).as_quat(scalar_first=True).reshape(N, 2, 4)
T = np.arange(N) * 0.01


def table(tmp_path, cols, rows, *, sep=",", head="# frame: enu\n", name="t.csv"):
    p = tmp_path / name
    body = "\n".join(sep.join(f"{v:.12g}" if isinstance(v, float) else str(v) for v in r)
                     for r in rows)
    p.write_text(head + sep.join(cols) + "\n" + body + "\n", encoding="utf-8")
    return p


def rows_for(order, with_time=True):
    """Rows with the time and both sensors' components in ``order`` (a string of wxyz)."""
    idx = ["wxyz".index(c) for c in order]
    return [([T[i]] if with_time else []) + [float(Q[i, s, k]) for s in range(2) for k in idx]
            for i in range(N)]


def same_rotations(rec, sensors=("hips", "rightHand")):
    assert list(rec.sensors) == list(sensors)
    got = Rotation.from_quat(rec.q_GS.reshape(-1, 4), scalar_first=True)
    want = Rotation.from_quat(Q.reshape(-1, 4), scalar_first=True)
    assert np.all((got * want.inv()).magnitude() < 1e-9)


@pytest.mark.parametrize("pattern", ["{s}.{c}", "{s}_q{c}", "{s}/Orientation/{C}",
                                     "{s} quat {c}", "{s}:{c}", "{s}_quaternion_{C}"])
def test_spellings_of_components(tmp_path, pattern):
    order = "xyzw"  # column order does not matter when the components are named
    cols = ["time"] + [pattern.format(s=s, c=c, C=c.upper()) for s in ("hips", "rightHand")
                       for c in order]
    rec = read_recording(table(tmp_path, cols, rows_for(order)))
    same_rotations(rec)
    assert rec.frame == "enu" and rec.report.format in ("table", "imurig-csv")


def test_scalar_spelling_and_bare_columns_name_the_sensor_after_the_file(tmp_path):
    cols = ["t", "qx", "qy", "qz", "qw"]
    rows = [[T[i]] + [float(Q[i, 0, "wxyz".index(c)]) for c in "xyzw"] for i in range(N)]
    rec = read_table(table(tmp_path, cols, rows, name="hips.csv"))
    assert list(rec.sensors) == ["hips"] and rec.bones == {}
    cols = ["time"] + [f"{s}/Orientation/{c}" for s in ("hips", "rightHand")
                       for c in ("Scalar", "X", "Y", "Z")]
    same_rotations(read_table(table(tmp_path, cols, rows_for("wxyz"))))


@pytest.mark.parametrize("order", ["wxyz", "xyzw"])
def test_numbered_components_need_the_order(tmp_path, order):
    cols = ["time"] + [f"{s}_q{k}" for s in ("hips", "rightHand") for k in range(4)]
    p = table(tmp_path, cols, rows_for(order))
    with pytest.raises(FormatError, match="do not say which one is w") as e:
        read_table(p)
    assert "--quat-order" in e.value.fix and e.value.line == 2
    same_rotations(read_table(p, quat_order=order))
    p2 = table(tmp_path, cols, rows_for(order), head=f"# frame: enu\n# quat_order: {order}\n")
    same_rotations(read_table(p2))


@pytest.mark.parametrize("sep", ["\t", ",", ";", "|", " "])
def test_delimiters(tmp_path, sep):
    cols = ["time"] + [f"{s}.{c}" for s in ("hips", "rightHand") for c in "wxyz"]
    same_rotations(read_recording(table(tmp_path, cols, rows_for("wxyz"), sep=sep,
                                        name="t.tsv")))


def test_aligned_whitespace_columns(tmp_path):
    cols = ["time"] + [f"{s}.{c}" for s in ("hips", "rightHand") for c in "wxyz"]
    p = table(tmp_path, cols, rows_for("wxyz"), sep="   ")
    same_rotations(read_table(p))


def test_sniff_prefers_real_delimiters_over_spaces_in_names():
    assert sniff_delimiter("Time,Static/Angular Velocity/X,b", ["1,2,3"]) == ","
    assert sniff_delimiter("a b c", ["1 2 3"]) == " "
    assert sniff_delimiter("a;b;c", ["1;2;3;"]) == ";"


@pytest.mark.parametrize("name,scale", [("time_ms", 1e-3), ("Time (us)", 1e-6),
                                        ("timestamp [s]", 1.0), ("time_ns", 1e-9)])
def test_time_units(tmp_path, name, scale):
    cols = [name] + [f"{s}.{c}" for s in ("hips", "rightHand") for c in "wxyz"]
    rows = rows_for("wxyz")
    for r in rows:
        r[0] = r[0] / scale
    rec = read_table(table(tmp_path, cols, rows))
    np.testing.assert_allclose(rec.times, T, atol=1e-12)
    assert rec.rate == pytest.approx(100.0)


def test_rate_instead_of_time_column(tmp_path):
    cols = [f"{s}.{c}" for s in ("hips", "rightHand") for c in "wxyz"]
    p = table(tmp_path, cols, rows_for("wxyz", with_time=False))
    with pytest.raises(FormatError, match="no time column") as e:
        read_table(p)
    assert "--rate" in e.value.fix
    rec = read_table(p, rate=50)
    np.testing.assert_allclose(rec.times, np.arange(N) / 50)
    assert "50 Hz" in rec.report.rate_source
    p2 = table(tmp_path, cols, rows_for("wxyz", with_time=False), head="# rate: 25\n")
    assert read_table(p2).rate == pytest.approx(25)


def test_other_columns_are_ignored_and_the_frame_warned_about(tmp_path):
    cols = ["time", "hips.acc.x", "hips.acc.y", "hips.acc.z", "Temperature/Scalar"] + [
        f"{s}.{c}" for s in ("hips", "rightHand") for c in "wxyz"]
    rows = [r[:1] + [0.1, 0.2, 9.8, 21.0] + r[1:] for r in rows_for("wxyz")]
    with pytest.warns(ImuRigWarning, match="does not state its earth frame"):
        rec = read_table(table(tmp_path, cols, rows, head=""))
    same_rotations(rec)
    assert rec.frame == "xsens-nwu" and not rec.report.frame_stated


def test_empty_cells_and_a_trailing_delimiter(tmp_path):
    cols = ["time"] + [f"{s}.{c}" for s in ("hips", "rightHand") for c in "wxyz"]
    rows = rows_for("wxyz")
    lines = [",".join(f"{v:.12g}" for v in r) for r in rows]
    lines[2] = ",".join([f"{rows[2][0]:.12g}"] + [""] * 4 + [f"{v:.12g}" for v in rows[2][5:]])
    lines[3] += ","  # one row ends with a delimiter
    p = tmp_path / "e.csv"
    p.write_text("# frame: ned\n" + ",".join(cols) + "\n" + "\n".join(lines) + "\n")
    rec = read_table(p)
    assert rec.valid[:, 0].tolist() == [True, True, False, True, True, True]
    assert rec.valid[:, 1].all() and rec.report.masked["hips"]["missing"] == 1


@pytest.mark.parametrize("header,row,match,line", [
    ("time,hips.w,hips.x,hips.y", "0,1,0,0", "lacks the column", 1),
    ("time,hips.w,hips.x,hips_w,hips.y,hips.z", "0,1,0,1,0,0", "appears twice", 1),
    ("time,a.w,a.x,a.y,a.z", "0,1,0,0", "4 cells", 2),
    ("time,a.w,a.x,a.y,a.z", "0,1,0,zero,0", "'zero', not a number", 2),
    ("time,a.w,a.x,a.y,a.z", "0,1,0,0,0,7", "6 cells", 2),
    ("time,acc.x,acc.y,acc.z", "0,1,0,0", "no quaternion columns", 1),
])
def test_errors_name_the_line(tmp_path, header, row, match, line):
    p = tmp_path / "bad.csv"
    p.write_text(header + "\n" + row + "\n")
    with pytest.raises(FormatError, match=match) as e:
        read_table(p)
    assert e.value.line == line and e.value.file == str(p) and e.value.fix


def test_non_increasing_time_names_the_row(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("time,a.w,a.x,a.y,a.z\n0,1,0,0,0\n\n# comment\n0.2,1,0,0,0\n0.1,1,0,0,0\n")
    with pytest.raises(FormatError, match="does not increase") as e:
        read_table(p)
    assert e.value.line == 6  # blank and comment lines keep their numbers


def test_encodings(tmp_path):
    text = "# frame: enu\n# subject: Jürgen\ntime,a.w,a.x,a.y,a.z\n0,1,0,0,0\n0.1,0,1,0,0\n"
    p = tmp_path / "latin1.csv"
    p.write_bytes(text.encode("latin-1"))
    with pytest.warns(ImuRigWarning, match="not UTF-8"):
        rec = read_table(p)
    assert rec.report.header["subject"] == "Jürgen" and rec.n_frames == 2
    p = tmp_path / "utf16.csv"
    p.write_bytes(text.encode("utf-16"))
    assert read_table(p).n_frames == 2
    p = tmp_path / "crlf.csv"
    p.write_bytes(text.replace("\n", "\r\n").encode())
    assert read_table(p).n_frames == 2


def test_native_layout_keeps_its_strict_rules(tmp_path):
    p = tmp_path / "n.csv"
    p.write_text("time,hips_qw,hips_qx,hips_qy,hips_qz\n0,1,0,0,0\n")
    assert list(read_table(p).sensors) == ["hips"]  # the generic reader knows the spelling
    with pytest.raises(FormatError, match="column 2 is named 'hips_qw'"):
        read_recording_csv(p)                # the native one does not


def test_split_component_refuses_non_quaternion_names():
    for name in ("Acc_X", "Static/Acceleration/X"):
        assert split_component(name)[1] == "x"  # a vector component, grouped and ignored
    for name in ("PacketCounter", "Mat[1][1]", "Roll", "s", "hips.q"):
        assert split_component(name) is None


def test_cli_prints_reader_warnings_one_line_each(tmp_path):
    import subprocess
    import sys

    p = tmp_path / "hips.csv"
    rows = "\n".join(f"{t:.2f},1,0,0,0" for t in np.arange(10) * 0.1)
    p.write_text("time,hips_qw,hips_qx,hips_qy,hips_qz\n" + rows + "\n")
    r = subprocess.run([sys.executable, "-m", "imurig", "retarget", p, "--rig", "a",
                        "--heading", "0", "-o", tmp_path / "o.bvh"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("warning:")]
    assert len(warn) == 1 and "does not state its earth frame" in warn[0]
    assert "Traceback" not in r.stderr and "ImuRigWarning" not in r.stderr
    r = subprocess.run([sys.executable, "-m", "imurig", "info", p, "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and '"warnings"' in r.stdout and not r.stderr


def test_sorted_union_equals_numpy_unique():
    """The readers' fast union of sample indices is np.unique of their concatenation, for
    increasing, overlapping, repeated and empty inputs; one increasing array comes back as
    it is (no copy)."""
    from imurig.io.table import sorted_union

    rng = np.random.default_rng(3)
    a = np.cumsum(rng.integers(1, 4, 1000))
    b = np.cumsum(rng.integers(1, 4, 700)) + 50
    for parts in ([a], [a, b], [b, a, a], [a[:0]], [a[:0], b], [np.array([5, 5, 2])]):
        np.testing.assert_array_equal(sorted_union(parts), np.unique(np.concatenate(parts)))
    assert sorted_union([a]) is a
