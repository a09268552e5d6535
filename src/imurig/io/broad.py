"""BROAD trials (Berlin Robust Orientation Estimation Assessment Dataset), HDF5, and its metric.

D. Laidig, M. Caruso, A. Cereatti, T. Seel, *BROAD - A Benchmark for Robust Inertial
Orientation Estimation*, Data 6(7):72, 2021 (data CC-BY-4.0). One file is one trial of one
IMU with an optical (OMC) reference, root datasets:

* ``imu_gyr`` (N, 3) rad/s, ``imu_acc`` (N, 3) m/s², ``imu_mag`` (N, 3) µT, sensor frame;
* ``opt_quat`` (N, 4) w-first, sensor -> ENU earth frame (its y axis magnetic north), NaN
  rows where the optical tracking dropped out;
* ``movement`` (N,) bool, the samples the errors are computed over;
* attribute ``sampling_rate`` (Hz).

The released reference is already expressed in the IMU's sensor frame and in an ENU frame
aligned with magnetic north: the dataset's authors estimated the two constant rotations
(marker body -> IMU sensor, optical world -> ENU) and applied them, so a 9-axis estimate is
compared with ``opt_quat`` directly. A 6-axis estimate has its own heading zero; its constant
heading offset must be removed first (:func:`heading_offset`).

The metric (:func:`errors`, the paper's): the error quaternion in the earth frame
``q_e = q_est ⊗ q_ref*``; total error ``2 acos|w_e|``; heading error the angle of its
rotation about the vertical, ``2 atan(|z_e / w_e|)``; inclination error the rest,
``2 acos(sqrt(w_e² + z_e²))``; each an RMS in degrees over the ``movement`` samples with a
reference (NaN reference rows skipped).

``h5py`` is imported when a file is read: ``pip install 'imurig[hdf5]'``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import quat as Q
from ..errors import FormatError, ImuRigError
from ..formats import REGISTRY
from ..raw import RawRecording
from ..reports import ReadReport
from ..validate import check_memory, regular_file

REQUIRED = ("imu_gyr", "imu_acc", "imu_mag", "opt_quat", "movement")


def _h5py():
    try:
        import h5py
    except ImportError:
        raise ImuRigError("reading HDF5 files (BROAD) needs the h5py package",
                          fix="pip install 'imurig[hdf5]'  (or: pip install h5py)") from None
    return h5py


@dataclass
class BroadTrial:
    """One BROAD trial: the raw IMU signals, the reference ``q_ref`` (N, 4) sensor -> ENU
    (NaN rows where the optical tracking dropped out), the ``movement`` mask (N,) and the
    file's description."""

    raw: RawRecording
    q_ref: np.ndarray
    movement: np.ndarray
    info: str
    name: str


#: Most samples a trial may have: 2·10⁷ (19 hours at BROAD's 286 Hz) need about 2.3 GB for
#: the five datasets as float64, before the fusion's own arrays. A larger declared shape is
#: refused before anything is read, so a file cannot make imurig allocate from its header.
MAX_SAMPLES = 20_000_000
_WIDTH = {"imu_gyr": 3, "imu_acc": 3, "imu_mag": 3, "opt_quat": 4, "movement": None}
_FIX = "give an unmodified BROAD data_hdf5/*.hdf5 trial"
# what h5py raises for a file it cannot make sense of (corrupt headers, unsupported types)
_H5_ERRORS = (OSError, RuntimeError, ValueError, TypeError, KeyError, IndexError,
              AttributeError, NotImplementedError, OverflowError)


def _dataset(h5py, f, key: str, path: Path):
    """The dataset ``/key`` of ``f`` checked before it is read: a real dataset (not a group,
    a link, a virtual or externally stored dataset, or a null dataspace), a numeric or
    boolean type, the shape (N, width) (N for ``movement``) and at most
    :data:`MAX_SAMPLES` rows."""
    where = f"dataset /{key}"
    try:
        link = f.get(key, getlink=True)
        # only a member stored in this file: an external or soft link, a virtual dataset or
        # external raw storage would make the file read another one (anything on the disk)
        if not isinstance(link, h5py.HardLink):
            raise FormatError(f"{where} is a {type(link).__name__} to another place",
                              file=path, expected="a dataset stored in the file itself",
                              fix=_FIX)
        obj = f.get(key)
        if isinstance(obj, h5py.Dataset) and (obj.is_virtual or obj.external):
            raise FormatError(f"{where} takes its data from other files", file=path,
                              expected="a dataset stored in the file itself", fix=_FIX)
    except _H5_ERRORS as e:
        raise FormatError(f"{where} cannot be opened ({e})", file=path, fix=_FIX) from None
    if not isinstance(obj, h5py.Dataset):
        raise FormatError(f"{where} is a {type(obj).__name__.lower()}, not a dataset",
                          file=path, expected="an array of numbers", fix=_FIX)
    shape, dt = obj.shape, obj.dtype
    if shape is None:
        raise FormatError(f"{where} has no dataspace (null)", file=path, fix=_FIX)
    if dt.kind not in "fiub" or dt.subdtype is not None or dt.names:
        raise FormatError(f"{where} holds {dt} values, not numbers", file=path,
                          expected="float64 (bool for movement)", fix=_FIX)
    width = _WIDTH[key]
    want = "(N,)" if width is None else f"(N, {width})"
    ok = (len(shape) == 1 or (len(shape) == 2 and shape[1] == 1)) if width is None else \
        (len(shape) == 2 and shape[1] == width)
    if not ok:
        raise FormatError(f"{where} has shape {shape}, expected {want}", file=path, fix=_FIX)
    if shape[0] == 0:
        raise FormatError(f"{where} is empty", file=path, expected=f"{want} with N > 0",
                          fix=_FIX)
    if shape[0] > MAX_SAMPLES:
        need = shape[0] * 14 * 8 / 1e9
        raise FormatError(f"{where} declares {shape[0]} samples, more than imurig reads "
                          f"({MAX_SAMPLES}); the trial would need about {need:.3g} GB",
                          file=path, fix="cut the trial into parts of at most "
                                         f"{MAX_SAMPLES} samples")
    return obj


def _rate(f, path: Path) -> float:
    """The ``sampling_rate`` attribute as a positive finite number of Hz."""
    try:
        if "sampling_rate" not in f.attrs:
            raise FormatError("no sampling_rate attribute", file=path,
                              expected="a root attribute sampling_rate (Hz)", fix=_FIX)
        v = np.asarray(f.attrs["sampling_rate"])
    except _H5_ERRORS as e:
        raise FormatError(f"the sampling_rate attribute cannot be read ({e})", file=path,
                          fix=_FIX) from None
    if v.dtype.kind not in "fiu" or v.size != 1:
        raise FormatError(f"sampling_rate is {v.dtype} of shape {v.shape}, not one number",
                          file=path, expected="one positive number (Hz)", fix=_FIX)
    rate = float(v.reshape(-1)[0])
    if not (np.isfinite(rate) and 0 < rate <= 1e6):
        raise FormatError(f"sampling_rate {rate!r} is not a positive number of Hz", file=path,
                          expected="0 < sampling_rate <= 1e6", fix=_FIX)
    return rate


def _info(f) -> str:
    """The ``info`` attribute as text ("" when absent or not text: it is only shown)."""
    try:
        info = f.attrs.get("info", "")
    except _H5_ERRORS:
        return ""
    if isinstance(info, bytes):
        return info.decode("utf-8", errors="replace")
    return info if isinstance(info, str) else ""


def load_broad(path, sensor: str = "imu") -> BroadTrial:
    """Read a BROAD ``.hdf5`` trial (module docstring); ``sensor`` names the IMU.

    Every dataset's kind, type and shape is checked before it is read (:func:`_dataset`), so
    a malformed file ends in a :class:`FormatError` naming the dataset, never in a
    traceback or an allocation sized by the file's header."""
    h5py = _h5py()
    path = Path(path)
    if regular_file(path) is None:
        raise FormatError("file not found", file=path, fix="check the path")
    try:
        f = h5py.File(path, "r")
    except _H5_ERRORS as e:
        raise FormatError(f"not an HDF5 file ({e})", file=path,
                          fix="give a BROAD data_hdf5/*.hdf5 trial") from None
    with f:
        try:
            lack = [k for k in REQUIRED if k not in f]
        except _H5_ERRORS as e:
            raise FormatError(f"the root group cannot be listed ({e})", file=path,
                              fix=_FIX) from None
        if lack:
            raise FormatError("not a BROAD trial: dataset(s) " + ", ".join(lack) + " missing",
                              file=path, expected="root datasets " + ", ".join(REQUIRED),
                              fix="give a BROAD data_hdf5/*.hdf5 trial")
        sets = {k: _dataset(h5py, f, k, path) for k in REQUIRED}
        lengths = {k: d.shape[0] for k, d in sets.items()}
        if len(set(lengths.values())) > 1:
            raise FormatError("the datasets differ in length: " + ", ".join(
                f"/{k} {n}" for k, n in lengths.items()), file=path,
                expected="the same number of samples N in every dataset", fix=_FIX)
        rate = _rate(f, path)
        # float64 copies of the datasets, then about as much again in the fusion
        check_memory(next(iter(lengths.values())) * 14 * 8 * 4, path, "a BROAD trial")
        data = {}
        for k, d in sets.items():
            try:
                data[k] = np.asarray(d[()], dtype=np.float64)
            except _H5_ERRORS as e:
                raise FormatError(f"dataset /{k} cannot be read ({e})", file=path,
                                  fix=_FIX) from None
            if data[k].shape != d.shape:  # the header lied about the data
                raise FormatError(f"dataset /{k} read as {data[k].shape}, declared {d.shape}",
                                  file=path, fix=_FIX)
        info = _info(f)
    data["movement"] = data["movement"].reshape(-1)
    raw = RawRecording(times=np.arange(data["movement"].size) / rate, sensors=[sensor],
                       acc=data["imu_acc"][:, None], gyr=data["imu_gyr"][:, None],
                       mag=data["imu_mag"][:, None],
                       units={"acc": "m/s2", "gyr": "rad/s", "mag": "uT"},
                       bones={}, source=str(path),
                       report=ReadReport(format="broad", rate_hz=rate,
                                         rate_source="sampling_rate attribute", info=info))
    return BroadTrial(raw=raw, q_ref=data["opt_quat"], movement=data["movement"] > 0.5,
                      info=info, name=path.stem)


def read_broad(path) -> RawRecording:
    """The raw signals of a BROAD trial (:func:`load_broad`) as a :class:`RawRecording`."""
    return load_broad(path).raw


def error_quaternion(q_est, q_ref) -> np.ndarray:
    """``q_e = q_est ⊗ q_ref*`` (N, 4): the estimate's error expressed in the earth frame."""
    return Q.mul(Q.asquat(q_est), Q.conj(Q.asquat(q_ref)))


def errors(q_est, q_ref, movement) -> dict:
    """BROAD's RMS errors in degrees (module docstring): ``{"total", "heading",
    "inclination"}`` over the ``movement`` (N,) samples; ``q_est`` and ``q_ref`` (N, 4)
    w-first sensor -> ENU. Rows where either is NaN are skipped."""
    e = error_quaternion(q_est, q_ref)
    n = np.linalg.norm(e, axis=-1, keepdims=True)
    e = e / n
    w, z = np.abs(e[:, 0]), e[:, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        total = 2 * np.arccos(np.clip(w, 0, 1))
        heading = 2 * np.arctan(np.abs(z / w))
        incl = 2 * np.arccos(np.clip(np.sqrt(w ** 2 + z ** 2), 0, 1))
    sel = np.asarray(movement, bool) & np.isfinite(total)

    def rms(x):
        return float(np.rad2deg(np.sqrt(np.mean(x[sel] ** 2))))

    return {"total": rms(total), "heading": rms(heading), "inclination": rms(incl)}


def heading_offset(q_est, q_ref, mask) -> float:
    """The constant yaw ``ψ`` (radians, about ENU up) with ``Z(ψ) ⊗ q_est ≈ q_ref`` over the
    samples in ``mask`` (N,) (NaN rows skipped): the twist about up of the mean of
    ``q_ref ⊗ q_est*``, the least-squares yaw (:func:`imurig.quat.twist_angle`). Used to
    give a 6-axis estimate the reference's heading zero."""
    d = Q.mul(Q.asquat(q_ref), Q.conj(Q.asquat(q_est)))
    sel = np.asarray(mask, bool) & np.all(np.isfinite(d), axis=-1)
    if not sel.any():
        raise ImuRigError("no sample to estimate the heading offset from",
                          fix="choose a window with reference samples")
    return float(Q.twist_angle(Q.mean(d[sel], axis=0), np.array([0.0, 0.0, 1.0])))


REGISTRY.add_reader("broad", read_broad, holds="raw",
                    extensions=(".hdf5", ".h5", ".hdf"), describe="BROAD .hdf5 trials")
