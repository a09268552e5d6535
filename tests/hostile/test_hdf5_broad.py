"""BROAD HDF5 under hostile files: every malformed trial ends in a FormatError naming the file,
the dataset and the fix; nothing reads another file, allocates from a declared shape, hangs or
crashes. Seeds are the real trials of ../shared/data/broad, cut short and rebuilt with h5py;
the fuzz mutates their structure (types, shapes, attributes, links, groups, sizes) and runs
each case in a forked child under a memory cap and a deadline (tests/hostile/harness.py)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imurig.errors import FormatError
from imurig.fusion import fuse
from imurig.io.broad import REQUIRED, load_broad
from imurig.raw import read_raw

from ..conftest import optional, shared
from .harness import Tally, isolated

h5py = optional("h5py")

QUICK = 150
LONG = 10_000
ROWS = 400
TRIALS = ("02_undisturbed_slow_rotation_B", "30_disturbed_stationary_magnet_C")
MEMORY = 1 << 30  # a 400-row trial needs a few MB: a blow-up hits this long before the machine


def seed_data(name: str) -> tuple[dict, dict]:
    """The first ROWS samples of a real trial: datasets and root attributes."""
    with h5py.File(shared("data", "broad", name + ".hdf5"), "r") as f:
        data = {k: f[k][:ROWS] for k in f}
        attrs = dict(f.attrs)
    return data, attrs


def write(path: Path, data: dict, attrs: dict) -> Path:
    with h5py.File(path, "w") as f:
        for k, v in data.items():
            if callable(v):
                v(f, k)  # a mutation that builds the member itself
            else:
                f.create_dataset(k, data=v)
        for k, v in attrs.items():
            f.attrs[k] = v
    return path


def read_checked(path):
    """What a user's run does with the file: read it and fuse it; an ``ok`` result must be a
    consistent trial."""
    trial = load_broad(path)
    raw = trial.raw
    N = raw.n_frames
    assert raw.acc.shape == raw.gyr.shape == raw.mag.shape == (N, 1, 3)
    assert trial.q_ref.shape == (N, 4) and trial.movement.shape == (N,)
    assert np.all(np.diff(raw.times) > 0) and (N < 2 or raw.rate > 0)
    rec = fuse(read_raw(path))
    q = rec.q_GS[rec.valid]
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0)
    return rec


# --------------------------------------------------------------------------------------------
# the hostile files of the issue, one by one


def _group(f, k):
    f.create_group(k).create_dataset("x", data=np.zeros((3, 3)))


def _huge(rows):
    def make(f, k):
        f.create_dataset(k, shape=(rows, 3), maxshape=(None, 3), chunks=(1024, 3),
                         dtype="f8")
    return make


def _link(kind):
    def make(f, k):
        if kind == "soft":
            f[k] = h5py.SoftLink("/nowhere")
        elif kind == "external":
            f[k] = h5py.ExternalLink("/etc/passwd", "/x")
        else:  # raw storage in another file: the bytes of /etc/hostname as float64
            f.create_dataset(k, shape=(1, 3), dtype="f8", external=[("/etc/hostname", 0, 24)])
    return make


CASES = {
    "string dtype": ("imu_gyr", lambda d: np.array(["a,b,c"] * d.shape[0], dtype="S5")),
    "vlen string": ("imu_acc", lambda d: np.array(["x"] * d.shape[0], dtype=h5py.string_dtype())),
    "compound dtype": ("imu_gyr", lambda d: np.zeros(d.shape[0], dtype=[("a", "f8"), ("b", "i4")])),
    "complex dtype": ("imu_mag", lambda d: d.astype(np.complex128)),
    "empty dataset": ("imu_acc", lambda d: np.zeros((0, 3))),
    "scalar dataset": ("imu_acc", lambda d: np.float64(1.0)),
    "null dataspace": ("imu_gyr", lambda d: h5py.Empty("f8")),
    "group for dataset": ("imu_mag", lambda d: _group),
    "N x 2": ("imu_gyr", lambda d: d[:, :2]),
    "3 x N": ("imu_gyr", lambda d: d.T.copy()),
    "N x 3 x 1": ("opt_quat", lambda d: d[:, :3, None]),
    "shorter": ("imu_mag", lambda d: d[:-7]),
    "declared 1e11 rows": ("imu_acc", lambda d: _huge(10 ** 11)),
    "dangling soft link": ("imu_gyr", lambda d: _link("soft")),
    "external link": ("imu_gyr", lambda d: _link("external")),
    "external storage": ("imu_gyr", lambda d: _link("storage")),
}
RATES = {"zero": 0.0, "negative": -100.0, "nan": np.nan, "inf": np.inf, "string": "fast",
         "bytes": b"100", "array": np.array([100.0, 200.0]), "empty array": np.zeros(0),
         "huge": 1e300}


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_dataset_is_a_format_error_naming_it(tmp_path, case):
    key, change = CASES[case]
    data, attrs = seed_data(TRIALS[0])
    data[key] = change(data[key])
    path = write(tmp_path / "trial.hdf5", data, attrs)
    out = isolated(read_checked, path, memory=MEMORY, timeout=60)
    assert out.kind == "error", f"{case}: {out.kind}\n{out.detail}"
    assert str(path) in out.detail and f"/{key}" in out.detail and "fix:" in out.detail


@pytest.mark.parametrize("case", list(RATES))
def test_bad_sampling_rate_is_a_format_error(tmp_path, case):
    data, attrs = seed_data(TRIALS[0])
    attrs["sampling_rate"] = RATES[case]
    path = write(tmp_path / "trial.hdf5", data, attrs)
    with pytest.raises(FormatError) as e:
        load_broad(path)
    assert e.value.file == str(path) and "sampling_rate" in e.value.message and e.value.fix


def test_missing_member_and_attribute_are_named(tmp_path):
    data, attrs = seed_data(TRIALS[0])
    del data["movement"]
    with pytest.raises(FormatError, match="movement"):
        load_broad(write(tmp_path / "a.hdf5", data, attrs))
    data, attrs = seed_data(TRIALS[0])
    del attrs["sampling_rate"]
    with pytest.raises(FormatError, match="sampling_rate"):
        load_broad(write(tmp_path / "b.hdf5", data, attrs))


def test_unmodified_seed_reads_and_fuses(tmp_path):
    data, attrs = seed_data(TRIALS[0])
    path = write(tmp_path / "trial.hdf5", data, attrs)
    rec = read_checked(path)
    np.testing.assert_allclose(rec.times, np.arange(ROWS) / attrs["sampling_rate"])


# --------------------------------------------------------------------------------------------
# structure-aware fuzz

DTYPES = ["S8", "i2", "u1", "f2", "f4", "c16", "bool", "compound", "vlen", "i8"]
SHAPES = ["Nx2", "Nx4", "N", "3xN", "Nx3x1", "scalar", "0x3", "1x3", "Nx1"]
ATTR_VALUES = [0.0, -1.0, np.nan, np.inf, "abc", b"100", [1.0, 2.0], [], 1e300, 1e-300,
               100, np.int8(-3), True]
VALUES = [np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0, 1e-320]
KEYS = list(REQUIRED) + ["opt_pos"]


def _retype(v, dt):
    if dt == "compound":
        return np.zeros(v.shape[:1], dtype=[("a", "f8"), ("b", "i4")])
    if dt == "vlen":
        return np.array([str(x) for x in v.reshape(-1)[:5]], dtype=h5py.string_dtype())
    if dt == "S8":
        return v.astype("S8")
    with np.errstate(all="ignore"):
        return v.astype(dt)


def _reshape(v, shape):
    v = np.atleast_2d(v.T).T if v.ndim == 1 else v
    n = v.shape[0]
    return {"Nx2": lambda: v[:, :2], "Nx4": lambda: np.concatenate([v, v], 1)[:, :4],
            "N": lambda: v[:, 0], "3xN": lambda: v.T.copy(), "Nx3x1": lambda: v[..., None],
            "scalar": lambda: np.float64(v.flat[0]) if v.size else np.float64(0),
            "0x3": lambda: np.zeros((0, 3)), "1x3": lambda: np.zeros((1, 3)),
            "Nx1": lambda: v[:, :1]}[shape]() if n else v


MUTATION = st.one_of(
    st.tuples(st.just("cut"), st.integers(0, ROWS)),
    st.tuples(st.just("cut_one"), st.sampled_from(KEYS), st.integers(0, ROWS)),
    st.tuples(st.just("dtype"), st.sampled_from(KEYS), st.sampled_from(DTYPES)),
    st.tuples(st.just("shape"), st.sampled_from(KEYS), st.sampled_from(SHAPES)),
    st.tuples(st.just("attr"), st.sampled_from(["sampling_rate", "info"]),
              st.sampled_from(range(len(ATTR_VALUES)))),
    st.tuples(st.just("del_attr"), st.sampled_from(["sampling_rate", "info"])),
    st.tuples(st.just("group"), st.sampled_from(KEYS)),
    st.tuples(st.just("delete"), st.sampled_from(KEYS)),
    st.tuples(st.just("rename"), st.sampled_from(KEYS), st.sampled_from(KEYS + ["x", "IMU_GYR"])),
    st.tuples(st.just("huge"), st.sampled_from(KEYS),
              st.sampled_from([10 ** 11, 10 ** 9, 2 * 10 ** 7 + 1, 10 ** 18])),
    st.tuples(st.just("link"), st.sampled_from(KEYS), st.sampled_from(["soft", "external",
                                                                       "storage"])),
    st.tuples(st.just("values"), st.sampled_from(KEYS), st.sampled_from(range(len(VALUES))),
              st.floats(0, 1, exclude_max=True), st.integers(1, 50)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.floats(0, 1, exclude_max=True),
                                                  st.integers(0, 255)), min_size=1,
                                        max_size=4)),
)


def apply(data: dict, attrs: dict, m) -> list:
    """Change ``data``/``attrs`` in place by the mutation ``m``; returns byte flips to make
    to the written file (a list of (position, byte))."""
    kind = m[0]
    arrays = {k: v for k, v in data.items() if isinstance(v, np.ndarray)}
    if kind == "cut":
        for k, v in arrays.items():
            if v.ndim:
                data[k] = v[:m[1]]
    elif kind == "cut_one" and m[1] in arrays and arrays[m[1]].ndim:
        data[m[1]] = arrays[m[1]][:m[2]]
    elif kind == "dtype" and m[1] in arrays:
        data[m[1]] = _retype(arrays[m[1]], m[2])
    elif kind == "shape" and m[1] in arrays and arrays[m[1]].dtype.kind in "fiub":
        data[m[1]] = _reshape(arrays[m[1]], m[2])
    elif kind == "attr":
        attrs[m[1]] = ATTR_VALUES[m[2]]
    elif kind == "del_attr":
        attrs.pop(m[1], None)
    elif kind == "group":
        data[m[1]] = _group
    elif kind == "delete":
        data.pop(m[1], None)
    elif kind == "rename" and m[1] in data:
        data[m[2]] = data.pop(m[1])
    elif kind == "huge":
        data[m[1]] = _huge(m[2])
    elif kind == "link":
        data[m[1]] = _link(m[2])
    elif kind == "values" and m[1] in arrays and arrays[m[1]].dtype.kind == "f" \
            and arrays[m[1]].size:
        v = arrays[m[1]].copy()
        flat = v.reshape(-1)
        i = int(m[3] * flat.size)
        flat[i:i + m[4]] = VALUES[m[2]]
        data[m[1]] = v
    elif kind == "flip":
        return list(m[1])
    return []


def run(n: int, tally: Tally) -> None:
    seeds = [seed_data(t) for t in TRIALS]
    folder = tempfile.TemporaryDirectory()

    @settings(max_examples=n, deadline=None, database=None, derandomize=n <= QUICK,
              suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(range(len(seeds))), st.lists(MUTATION, min_size=1, max_size=3))
    def case(i, mutations):
        data, attrs = dict(seeds[i][0]), dict(seeds[i][1])
        flips = []
        try:
            for m in mutations:
                flips += apply(data, attrs, m)
        except (TypeError, ValueError):  # numpy cannot make this mutation (e.g. "0.1" as i2)
            return
        path = Path(folder.name) / "trial.hdf5"
        try:
            write(path, data, attrs)
        except (TypeError, ValueError, OSError):  # h5py cannot store this mutation: no case
            return
        if flips:
            b = bytearray(path.read_bytes())
            for p, v in flips:
                b[int(p * len(b))] = v
            path.write_bytes(bytes(b))
        tally.add(isolated(read_checked, path, memory=MEMORY, timeout=60), repr(mutations))

    try:
        case()
    finally:
        folder.cleanup()


def test_fuzz_broad_quick():
    tally = Tally("broad hdf5")
    run(QUICK, tally)
    assert tally.cases >= QUICK // 2
    tally.assert_clean()


@pytest.mark.fuzz
def test_fuzz_broad_long(capsys):
    tally = Tally("broad hdf5")
    run(LONG, tally)
    with capsys.disabled():
        print("\n" + tally.line())
    assert tally.cases >= LONG // 2
    tally.assert_clean()


@pytest.mark.parametrize("how", ["external storage", "external link", "virtual dataset"])
def test_a_trial_cannot_read_another_file(tmp_path, how):
    """A dataset whose bytes live in another file (raw external storage, an external link, a
    virtual dataset) would put that file's contents into the recording: refused."""
    data, attrs = seed_data(TRIALS[0])
    other = tmp_path / "elsewhere"
    other.mkdir()
    secret = np.arange(ROWS * 3, dtype="f8").reshape(ROWS, 3)
    (other / "secret.bin").write_bytes(secret.tobytes())
    with h5py.File(other / "other.h5", "w") as g:
        g.create_dataset("x", data=secret)

    def make(f, k):
        if how == "external storage":
            f.create_dataset(k, shape=(ROWS, 3), dtype="f8",
                             external=[(str(other / "secret.bin"), 0, secret.nbytes)])
        elif how == "external link":
            f[k] = h5py.ExternalLink(str(other / "other.h5"), "/x")
        else:
            layout = h5py.VirtualLayout(shape=(ROWS, 3), dtype="f8")
            layout[:] = h5py.VirtualSource(str(other / "other.h5"), "x", shape=(ROWS, 3))
            f.create_virtual_dataset(k, layout)

    data["imu_gyr"] = make
    folder = tmp_path / "trial"
    folder.mkdir()
    path = write(folder / "trial.hdf5", data, attrs)
    with h5py.File(path, "r") as f:  # the file does hand out the other file's numbers
        np.testing.assert_array_equal(f["imu_gyr"][()], secret)
    with pytest.raises(FormatError) as e:
        load_broad(path)
    assert "/imu_gyr" in e.value.message and e.value.file == str(path)
