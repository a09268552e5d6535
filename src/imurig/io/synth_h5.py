"""Virtual-sensor datasets: one HDF5 file per clip (``imurig batch --synth``), plus an index.

One file holds one synthesised recording and its truth, every array float64:

* ``times`` (N,) seconds; ``q_GS`` (N, S, 4) each sensor's orientation in the earth frame
  ``G`` (root attribute ``frame``), **w first**, NaN rows for missing samples;
* ``sensors`` (S,) the sensor ids, which are the canonical bones they sit on;
* ``mountings`` (S, 4) ``M``, each sensor's rotation on its segment (:mod:`imurig.synth`);
* ``truth_R`` (N, S, 4) ``D_R(t)``, each sensored segment's world rotation relative to the
  T-pose in the body-centred reference frame (x forward, y left, z up);
* ``truth_local`` (N, J, 4) ``q_PJ`` of the clip's skeleton, joint names in ``joints`` (J,);
* root attributes: ``imurig_dataset`` (:data:`KIND`), ``clip`` (the clip's file name),
  ``seed``, ``rate_hz``, ``frame`` and the synthesis parameters (``heading_deg``,
  ``mounting``, ``noise_deg``, drifts, dropouts, ``clip_offset_s``, ``tpose_still_s``).

The file is written atomically, without time stamps, so the same clip and seed give the same
bytes. :func:`read_synth_h5` gives the :class:`~imurig.recording.Recording` back (it is also a
registered reader: ``imurig retarget clip.h5 --rig ...`` reads it); :func:`iter_dataset`
streams a whole dataset through its ``index.csv`` for a training loader::

    from imurig.io.synth_h5 import iter_dataset
    for row, rec in iter_dataset("dataset"):  # one clip at a time, in index order
        x = rec.q_GS  # (N, S, 4)

``h5py`` is imported when a file is read or written: ``pip install 'imurig[hdf5]'``.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import FormatError, ImuRigError
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ReadReport
from .atomic import atomic_path

KIND = "imurig-synth/1"
INDEX = "index.csv"
INDEX_COLUMNS = ("file", "clip", "seed", "frames", "rate_hz", "seconds", "sensors")
#: Largest arrays a file may declare before anything is read (a header cannot make imurig
#: allocate more): 2·10⁷ samples (3 days at 60 Hz), 1,000 sensors or joints.
MAX_SAMPLES = 20_000_000
MAX_SENSORS = 1000
_FIX = "give a file written by imurig batch --synth"
_H5_ERRORS = (OSError, RuntimeError, ValueError, TypeError, KeyError, IndexError,
              AttributeError, NotImplementedError, OverflowError)


def _h5py():
    try:
        import h5py
    except ImportError:
        raise ImuRigError("HDF5 datasets need the h5py package",
                          fix="pip install 'imurig[hdf5]'  (or: pip install h5py)") from None
    return h5py


def write_synth_h5(path, recording: Recording, *, truth_R, mountings, truth=None,
                   attrs: dict | None = None) -> Path:
    """Write one synthesised recording (:class:`imurig.synth.Synthesis`'s ``recording``,
    ``truth_R``, ``mountings`` and ``truth`` Animation) to ``path``; ``attrs`` (numbers and
    strings) go into the root attributes beside the recording's synthesis parameters
    (``report.synthesis``)."""
    h5py = _h5py()
    path = Path(path)
    params = recording.report.synthesis or {}
    meta = {k: v for k, v in {"synthetic": True, **params}.items()
            if isinstance(v, (int, float, str, bool, np.number))}
    meta.update(attrs or {})
    text = h5py.string_dtype("utf-8")
    opts = {"track_times": False}
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w", libver=("earliest", "v110"), track_order=True) as f:
            f.attrs["imurig_dataset"] = KIND
            f.attrs["frame"] = recording.frame
            f.attrs["rate_hz"] = float(recording.rate)
            for k, v in sorted(meta.items()):
                if k not in f.attrs:
                    f.attrs[k] = v
            f.create_dataset("times", data=np.asarray(recording.times, np.float64), **opts)
            f.create_dataset("q_GS", data=np.asarray(recording.q_GS, np.float64), **opts)
            f.create_dataset("sensors", data=list(recording.sensors), dtype=text, **opts)
            f.create_dataset("mountings", data=np.asarray(mountings, np.float64), **opts)
            f.create_dataset("truth_R", data=np.asarray(truth_R, np.float64), **opts)
            if truth is not None:
                f.create_dataset("truth_local", data=np.asarray(truth.local, np.float64),
                                 **opts)
                f.create_dataset("joints", data=list(truth.skeleton.names), dtype=text, **opts)
    return path


def _member(h5py, f, key: str, path: Path):
    """``/key`` as a dataset stored in this file (no link elsewhere, no virtual or external
    storage, which would make the file read another one), refused otherwise."""
    try:
        link = f.get(key, getlink=True)
        obj = f.get(key) if isinstance(link, h5py.HardLink) else None
        if obj is None:
            raise FormatError(f"dataset /{key} is missing or a link to another place",
                              file=path, expected="a dataset stored in the file itself",
                              fix=_FIX)
        if not isinstance(obj, h5py.Dataset) or obj.is_virtual or obj.external \
                or obj.shape is None:
            raise FormatError(f"/{key} is not a dataset stored in the file itself", file=path,
                              fix=_FIX)
    except _H5_ERRORS as e:
        raise FormatError(f"dataset /{key} cannot be opened ({e})", file=path,
                          fix=_FIX) from None
    if any(n > MAX_SAMPLES for n in obj.shape):
        raise FormatError(f"dataset /{key} declares {obj.shape}, more than imurig reads",
                          file=path, fix=f"cut the recording into parts of at most "
                                         f"{MAX_SAMPLES} samples")
    return obj


def _numbers(h5py, f, key: str, path: Path, shape: tuple) -> np.ndarray:
    """``/key`` as float64 of ``shape`` (None: any size there)."""
    obj = _member(h5py, f, key, path)
    want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
    if obj.dtype.kind not in "fiu" or len(obj.shape) != len(shape) or any(
            s is not None and s != n for s, n in zip(shape, obj.shape, strict=True)):
        raise FormatError(f"dataset /{key} is {obj.dtype} {obj.shape}", file=path,
                          expected=f"numbers of shape {want}", fix=_FIX)
    try:
        return np.asarray(obj[()], dtype=np.float64)
    except _H5_ERRORS as e:
        raise FormatError(f"dataset /{key} cannot be read ({e})", file=path, fix=_FIX) from None


def _names(h5py, f, key: str, path: Path) -> list[str]:
    obj = _member(h5py, f, key, path)
    if len(obj.shape) != 1 or obj.shape[0] > MAX_SENSORS or obj.dtype.kind not in "OSU":
        raise FormatError(f"dataset /{key} is not a list of names", file=path, fix=_FIX)
    try:
        return [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in obj[()]]
    except (*_H5_ERRORS, UnicodeError) as e:
        raise FormatError(f"dataset /{key} cannot be read ({e})", file=path, fix=_FIX) from None


def _open(path: Path):
    h5py = _h5py()
    try:
        f = h5py.File(path, "r")
    except _H5_ERRORS as e:
        raise FormatError(f"not a readable HDF5 file ({e})", file=path, fix=_FIX) from None
    if _text(f.attrs.get("imurig_dataset")) != KIND:
        f.close()
        raise FormatError("this HDF5 file is not an imurig synth dataset file", file=path,
                          expected=f"a root attribute imurig_dataset = {KIND!r}", fix=_FIX)
    return h5py, f


def _text(v) -> str | None:
    if isinstance(v, bytes):
        return v.decode("utf-8", errors="replace")
    return v if isinstance(v, str) else None


def _attrs(f) -> dict:
    out = {}
    for k, v in f.attrs.items():
        if isinstance(v, (bytes, str)):
            out[k] = _text(v)
        elif isinstance(v, np.generic) and v.shape == ():
            out[k] = v.item()
    return out


def read_synth_h5(path) -> Recording:
    """The recording of one dataset file (module docstring), its root attributes in
    ``report.synthesis``; refuses a file of another kind, links to other files and
    inconsistent shapes."""
    from ..validate import check_times

    path = Path(path)
    h5py, f = _open(path)
    with f:
        sensors = _names(h5py, f, "sensors", path)
        times = _numbers(h5py, f, "times", path, (None,))
        q = _numbers(h5py, f, "q_GS", path, (len(times), len(sensors), 4))
        attrs = _attrs(f)
    check_times(times, file=path, lines=np.arange(len(times)))
    finite = np.all(np.isfinite(q), axis=-1)
    norms = np.linalg.norm(np.where(finite[..., None], q, 0.0), axis=-1)
    bad = finite & (np.abs(norms - 1.0) > 1e-6)
    if bad.any() or np.any(np.isinf(q)):
        n, s = np.argwhere(bad | np.any(np.isinf(q), axis=-1))[0]
        raise FormatError(f"q_GS at sample {n} of sensor {sensors[s]} is not a unit "
                          "quaternion", file=path, expected="unit quaternions or NaN", fix=_FIX)
    frame = attrs.get("frame") or "xsens-nwu"
    why = ("'frame' attribute" if attrs.get("frame")
           else "assumed xsens-nwu (no 'frame' attribute)")
    try:
        return Recording(times=times, sensors=sensors, q_GS=q, frame=frame,
                         bones={s: s for s in sensors}, source=str(path),
                         report=ReadReport(format="imurig-h5", frame_source=why,
                                           synthesis={k: v for k, v in attrs.items()
                                                      if k not in ("frame",)}))
    except (KeyError, ValueError) as e:
        raise FormatError(f"the file's recording is inconsistent ({e})", file=path,
                          fix=_FIX) from None


def read_truth(path) -> dict[str, np.ndarray | list[str]]:
    """The truth arrays of one dataset file: ``truth_R`` (N, S, 4), ``mountings`` (S, 4) and,
    when stored, ``truth_local`` (N, J, 4) with its ``joints``."""
    path = Path(path)
    h5py, f = _open(path)
    with f:
        sensors = _names(h5py, f, "sensors", path)
        n = _member(h5py, f, "times", path).shape[0]
        out = {"truth_R": _numbers(h5py, f, "truth_R", path, (n, len(sensors), 4)),
               "mountings": _numbers(h5py, f, "mountings", path, (len(sensors), 4))}
        if "truth_local" in f:
            joints = _names(h5py, f, "joints", path)
            out["joints"] = joints
            out["truth_local"] = _numbers(h5py, f, "truth_local", path, (n, len(joints), 4))
    return out


def index_row(file: str, rec: Recording, clip: str, seed: int) -> dict:
    """The index line of one dataset file (:data:`INDEX_COLUMNS`)."""
    return {"file": file, "clip": clip, "seed": seed, "frames": rec.n_frames,
            "rate_hz": f"{rec.rate:.6g}", "seconds": f"{rec.duration:.6g}",
            "sensors": " ".join(rec.sensors)}


def read_index(folder) -> list[dict]:
    """The rows of a dataset's ``index.csv``: ``file`` (relative to the folder), ``clip``,
    ``seed`` (int), ``frames`` (int), ``rate_hz``, ``seconds`` and ``sensors`` (a list)."""
    path = Path(folder) / INDEX
    try:
        with open(path, encoding="utf-8", newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as e:
        raise ImuRigError(f"cannot read the dataset's index: {e.strerror}", file=path,
                          fix="give the folder imurig batch --synth wrote") from None
    out = []
    for i, r in enumerate(rows, start=2):
        try:
            out.append({**r, "seed": int(r["seed"]), "frames": int(r["frames"]),
                        "rate_hz": float(r["rate_hz"]), "seconds": float(r["seconds"]),
                        "sensors": r["sensors"].split()})
        except (KeyError, TypeError, ValueError, AttributeError):
            raise FormatError("an index row lacks a column or a number", file=path, line=i,
                              expected=",".join(INDEX_COLUMNS), fix=_FIX) from None
    return out


def iter_dataset(folder) -> Iterator[tuple[dict, Recording]]:
    """Each (index row, Recording) of a dataset in index order, one file open at a time. A
    file the index names must lie in the folder (an index cannot make imurig read elsewhere)."""
    root = Path(folder).resolve()
    for row in read_index(folder):
        p = (root / row["file"]).resolve()
        if p.parent != root:
            raise FormatError(f"the index names a file outside the dataset: {row['file']}",
                              file=Path(folder) / INDEX, expected="file names in the folder",
                              fix=_FIX)
        yield row, read_synth_h5(p)


def _sniff(head: str, path: Path) -> bool:
    """An HDF5 file whose root says it is an imurig dataset file (h5py needed to tell)."""
    if not head[1:4] == "HDF":
        return False
    try:
        import h5py

        with h5py.File(path, "r") as f:
            return _text(f.attrs.get("imurig_dataset")) == KIND
    except Exception:  # noqa: BLE001 - whatever h5py makes of a hostile file: not ours
        return False


REGISTRY.add_reader("imurig-h5", read_synth_h5, holds="orientations",
                    extensions=(".h5", ".hdf5"), sniff=_sniff,
                    describe="imurig synth datasets (.h5, imurig batch --synth)")
