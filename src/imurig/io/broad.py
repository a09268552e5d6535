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
from ..raw import RawRecording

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


def load_broad(path, sensor: str = "imu") -> BroadTrial:
    """Read a BROAD ``.hdf5`` trial (module docstring); ``sensor`` names the IMU."""
    h5py = _h5py()
    path = Path(path)
    if not path.exists():
        raise FormatError("file not found", file=path, fix="check the path")
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise FormatError(f"not an HDF5 file ({e})", file=path,
                          fix="give a BROAD data_hdf5/*.hdf5 trial") from None
    with f:
        lack = [k for k in REQUIRED if k not in f]
        if lack:
            raise FormatError("not a BROAD trial: dataset(s) " + ", ".join(lack) + " missing",
                              file=path, expected="root datasets " + ", ".join(REQUIRED),
                              fix="give a BROAD data_hdf5/*.hdf5 trial")
        if "sampling_rate" not in f.attrs:
            raise FormatError("no sampling_rate attribute", file=path,
                              fix="give a BROAD data_hdf5/*.hdf5 trial")
        rate = float(np.asarray(f.attrs["sampling_rate"]).reshape(-1)[0])
        data = {k: np.asarray(f[k], dtype=np.float64) for k in REQUIRED}
        info = f.attrs.get("info", "")
        info = info.decode() if isinstance(info, bytes) else str(info)
    N = data["imu_gyr"].shape[0]
    for k in REQUIRED:
        want = (N,) if k == "movement" else (N, 4 if k == "opt_quat" else 3)
        got = data[k].reshape(N, -1) if k != "movement" else data[k].reshape(-1)
        if got.shape != want:
            raise FormatError(f"dataset {k} has shape {data[k].shape}, expected {want}",
                              file=path, fix="give an unmodified BROAD trial")
        data[k] = got
    if not (np.isfinite(rate) and rate > 0):
        raise FormatError(f"sampling_rate {rate!r} is not a positive number", file=path,
                          fix="give an unmodified BROAD trial")
    raw = RawRecording(times=np.arange(N) / rate, sensors=[sensor],
                       acc=data["imu_acc"][:, None], gyr=data["imu_gyr"][:, None],
                       mag=data["imu_mag"][:, None],
                       units={"acc": "m/s2", "gyr": "rad/s", "mag": "uT"},
                       bones={}, source=str(path),
                       meta={"format": "broad", "rate_hz": rate,
                             "rate_source": "sampling_rate attribute",
                             "info": info})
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
    ``q_ref ⊗ q_est*``, the least-squares yaw (:func:`imurig.heading6.twist_angle`). Used to
    give a 6-axis estimate the reference's heading zero."""
    from ..heading6 import twist_angle

    d = Q.mul(Q.asquat(q_ref), Q.conj(Q.asquat(q_est)))
    sel = np.asarray(mask, bool) & np.all(np.isfinite(d), axis=-1)
    if not sel.any():
        raise ImuRigError("no sample to estimate the heading offset from",
                          fix="choose a window with reference samples")
    return float(twist_angle(Q.mean(d[sel], axis=0), np.array([0.0, 0.0, 1.0])))
