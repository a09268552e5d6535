"""Fuzzing every reader with mutated real files: the only exception that may escape is
ImuRigError, carrying the file (and the line when it is about a row or a cell).

Mutations: truncation, flipped bytes, a dropped column, mixed delimiters, huge or non-finite
numbers, non-UTF-8 bytes, repeated, dropped and swapped lines. The default run tries a quick
budget per reader; ``pytest -m fuzz`` runs 10,000 cases per reader.
"""

import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imurig.errors import ImuRigError
from imurig.io.apdm import read_apdm
from imurig.io.csv import read_recording_csv, write_recording_csv
from imurig.io.opensense import read_imu_mappings, read_sto
from imurig.io.table import read_table
from imurig.io.xsens import read_xsens
from imurig.raw import RawRecording, read_raw
from imurig.recording import Recording, read_recording

from .conftest import shared

QUICK = 150
LONG = 10_000


def _head(path: Path, rows: int) -> bytes:
    """The file's first lines (its header and ``rows`` data rows): small seeds fuzz fast."""
    lines = path.read_bytes().split(b"\n")
    data = [k for k, ln in enumerate(lines) if ln[:1].isdigit() or ln[:1] == b"-"]
    stop = data[min(rows, len(data) - 1)] if data else len(lines)
    return b"\n".join(lines[:stop]) + b"\n"


def _native_seed() -> bytes:
    rec = read_sto(shared("data", "opensense_walking_xsens8", "walking_orientations.sto"))
    small = Recording(rec.times[:25], rec.sensors[:4], rec.q_GS[:25, :4], frame=rec.frame)
    with tempfile.TemporaryDirectory() as d:
        return write_recording_csv(small, Path(d) / "n.csv").read_bytes()


def seeds(kind):
    """(file name, bytes, reader keyword arguments) of real files for a reader."""
    fx = ("data", "opensim_reader_fixtures")
    if kind == "xsens":
        names = ["MT46_01-000_00B42D4D.txt", "MT2022_ACC_GYRO_ROT_ALL_TAB_NAN_00B42D4B.txt",
                 "MT2022_ACC_GYRO_ROT_EULER_TAB_00B42D4F.txt",
                 "MT2022_ACC_GYRO_ROT_MAT_SPACE_00B42D4B.txt",
                 "MT2022_ACC_GYRO_ROT_MAT_SEMICOLON_00B42D4B.txt",
                 "MT_012005D6_031-000_00B421AF.txt", "test1_00B421E6.txt",
                 "MT_01200454_000-000_00B40DE4.txt"]
        out = [(n, _head(shared(*fx, "Xsens", n), 20), {"rate": 100.0}) for n in names]
        walk = shared("data", "opensense_walking_xsens8", "IMUData",
                      "MT_012005D6_009-001_00B42279.txt")
        return out + [(walk.name, _head(walk, 20), {})]
    if kind == "sto":
        names = ["imuOrientations.sto", "myComplexTasksTrial_orientations.sto",
                 "MT_012005D6_009-quaternions_calibration_trial_Facing_negX.sto"]
        return [(n, _head(shared("data", "opensense_tests_sto", n), 15), {}) for n in names]
    if kind == "apdm":
        return [(n, _head(shared(*fx, "APDM", n), 15), {})
                for n in ("apdm_format7.csv", "imuData01.csv")]
    if kind == "table":
        p = shared("data", "repoimu_subset", "TStick", "TStick_Test02_Trial1.csv")
        return [(p.name, _head(p, 20), {}), ("native.csv", _native_seed(), {})]
    if kind == "csv":
        return [("native.csv", _native_seed(), {})]
    if kind == "xml":
        p = shared("data", "opensense_walking_xsens8", "myIMUMappings.xml")
        return [(p.name, p.read_bytes(), {})]
    if kind == "raw":  # raw signals: Xsens exports with Acc/Gyr/Mag, RepoIMU, native raw CSV
        xs = [(n, _head(shared(*fx, "Xsens", n), 40), {"rate": 100.0})
              for n in ("MT_012005D6_031-000_00B421AF.txt", "MT46_01-000_00B42D4D.txt")]
        p = shared("data", "repoimu_subset", "Pendulum", "Pendulum_Test03_Trial1_Segment_1.csv")
        return xs + [(p.name, _head(p, 40), {}), ("raw.csv", _raw_seed(), {})]
    raise KeyError(kind)


def _raw_seed() -> bytes:
    from imurig.io.raw_csv import write_raw_csv

    rng = np.random.default_rng(0)
    n = 40
    raw = RawRecording(np.arange(n) / 100.0, ["hips", "hand"],
                       rng.normal([0, 0, 9.8], 0.1, (n, 2, 3)), rng.normal(0, 0.5, (n, 2, 3)),
                       rng.normal([20, 0, -40], 1.0, (n, 2, 3)))
    with tempfile.TemporaryDirectory() as d:
        return write_raw_csv(raw, Path(d) / "raw.csv").read_bytes()


READERS = {
    "xsens": read_xsens,
    "sto": read_sto,
    "apdm": read_apdm,
    "table": read_table,
    "csv": read_recording_csv,
    "xml": read_imu_mappings,
    "raw": read_raw,  # raw signals, through the checks every raw reader's output passes
    "any": read_recording,  # the dispatcher, over every seed
}

pos = st.floats(0, 1, allow_nan=False, exclude_max=True)
HUGE = [b"1e308", b"-1e999", b"nan", b"inf", b"9" * 40, b"-0", b"1e-320", b"0x1p3", b"1_0"]
MUTATIONS = st.one_of(
    st.tuples(st.just("truncate"), pos),
    st.tuples(st.just("flip"), st.lists(st.tuples(pos, st.integers(0, 255)), min_size=1,
                                        max_size=8)),
    st.tuples(st.just("drop_column"), st.integers(0, 40)),
    st.tuples(st.just("mix_delimiters"), st.sampled_from([b"\t", b",", b";", b" ", b"|"]),
              st.lists(pos, min_size=1, max_size=6)),
    st.tuples(st.just("huge"), st.lists(st.tuples(pos, st.sampled_from(HUGE)), min_size=1,
                                        max_size=4)),
    st.tuples(st.just("non_utf8"), st.lists(pos, min_size=1, max_size=3),
              st.sampled_from([b"\xff", b"\xc3(", b"\x80\x81", b"\xe9", b"\x00"])),
    st.tuples(st.just("lines"), st.sampled_from(["repeat", "drop", "swap", "blank"]), pos, pos),
)
NUMBER = re.compile(rb"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")


def mutate(data: bytes, m) -> bytes:
    kind = m[0]
    if kind == "truncate":
        return data[:int(m[1] * len(data))]
    if kind == "flip":
        b = bytearray(data)
        for p, v in m[1]:
            if b:
                b[int(p * len(b))] = v
        return bytes(b)
    if kind == "drop_column":
        lines = data.split(b"\n")
        delim = max((b"\t", b",", b";", b" ", b"|"), key=lambda d: data.count(d))
        out = []
        for ln in lines:
            cells = ln.split(delim)
            if len(cells) > 1 and not ln.startswith(b"//"):
                del cells[m[1] % len(cells)]
            out.append(delim.join(cells))
        return b"\n".join(out)
    if kind == "mix_delimiters":
        delim = max((b"\t", b",", b";", b" ", b"|"), key=lambda d: data.count(d))
        at = [k.start() for k in re.finditer(re.escape(delim), data)]
        b = bytearray(data)
        for p in sorted({at[int(p * len(at))] for p in m[2]} if at else (), reverse=True):
            b[p:p + len(delim)] = m[1]
        return bytes(b)
    if kind == "huge":
        spans = [k.span() for k in NUMBER.finditer(data)]
        b = bytearray(data)
        for p, v in sorted({(spans[int(p * len(spans))], v) for p, v in m[1]} if spans else (),
                           reverse=True):
            b[p[0]:p[1]] = v
        return bytes(b)
    if kind == "non_utf8":
        b = bytearray(data)
        for p in sorted(m[1], reverse=True):
            b[int(p * len(b)):int(p * len(b))] = m[2]
        return bytes(b)
    if kind == "lines":
        lines = data.split(b"\n")
        i, j = int(m[2] * len(lines)), int(m[3] * len(lines))
        if m[1] == "repeat":
            lines.insert(i, lines[i])
        elif m[1] == "drop":
            del lines[i]
        elif m[1] == "swap":
            lines[i], lines[j] = lines[j], lines[i]
        else:
            lines.insert(i, b"")
        return b"\n".join(lines)
    raise KeyError(kind)


ROW_WORDS = re.compile(r"\b(row|cell)\b")


def check(reader, path, kw):
    try:
        out = reader(path, **kw)
    except ImuRigError as e:
        assert e.file, f"{type(e).__name__} without a file: {e}"
        if ROW_WORDS.search(e.message):
            assert e.line is not None, f"no line for: {e}"
        return "error"
    if isinstance(out, RawRecording):  # what reaches the fusion: no value a sensor cannot read
        for sig in (out.acc, out.gyr, out.mag):
            assert not np.any(np.isinf(sig)), "an infinite raw value passed the checks"
    if isinstance(out, Recording):
        assert out.q_GS.shape == (out.n_frames, len(out.sensors), 4)
        v = out.valid
        assert np.allclose(np.linalg.norm(out.q_GS[v], axis=-1), 1.0)
        assert np.all(np.isnan(out.q_GS[~v]))
        assert np.all(np.diff(out.times) > 0) and np.all(np.isfinite(out.times))
    return "read"


def run(kind: str, n: int) -> dict:
    pool = [s for k in (READERS if kind == "any" else [kind]) if k not in ("any",)
            for s in seeds(k)] if kind == "any" else seeds(kind)
    reader = READERS[kind]
    count = {"cases": 0, "read": 0, "error": 0}
    folder = tempfile.TemporaryDirectory()

    @settings(max_examples=n, deadline=None, database=None, derandomize=n <= QUICK,
              suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(range(len(pool))), st.lists(MUTATIONS, min_size=1, max_size=3))
    def case(i, mutations):
        name, data, kw = pool[i]
        for m in mutations:
            data = mutate(data, m)
        path = Path(folder.name) / name
        path.write_bytes(data)
        count["cases"] += 1
        count[check(reader, path, {} if reader is read_imu_mappings else kw)] += 1

    try:
        case()
    finally:
        folder.cleanup()
    return count


KINDS = list(READERS)


@pytest.mark.parametrize("kind", KINDS)
def test_fuzz_quick(kind):
    count = run(kind, QUICK)
    assert count["cases"] >= QUICK


@pytest.mark.fuzz
@pytest.mark.parametrize("kind", KINDS)
def test_fuzz_long(kind, capsys):
    count = run(kind, LONG)
    with capsys.disabled():
        print(f"\nfuzz {kind}: {count}")
    assert count["cases"] >= LONG


def test_seeds_read_cleanly():
    """Every seed, unmutated, reads without error (so mutations start from valid files)."""
    with tempfile.TemporaryDirectory() as d:
        for kind in KINDS[:-1]:
            for name, data, kw in seeds(kind):
                p = Path(d) / name
                p.write_bytes(data)
                assert check(READERS[kind], p, {} if kind == "xml" else kw) == "read", name
