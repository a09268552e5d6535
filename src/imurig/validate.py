"""Load-time validation shared by every reader: what is kept, repaired, masked or refused.

Every reader turns its file into times ``(N,)`` and orientations ``q_GS (N, S, 4)`` w-first
(sensor S -> earth G), together with the 1-based file line of each row, and hands them here:

* times: a non-finite or non-increasing time is an error naming the row's line;
* quaternions (:func:`clean_quaternions`): a NaN or empty component masks the sample (a NaN
  row); a zero quaternion is masked; a norm off 1 by more than ``Policy.renormalise`` (1e-3)
  is renormalised with a warning, by more than ``Policy.mask`` (0.1) masked with a warning;
* rotation matrices (:func:`quat_from_matrices`): the same rules on the orthonormality error
  ``max |R Rᵀ - I|``; a reflection (det < 0) is masked;
* sensor ids must be unique (:func:`check_unique`);
* the earth frame, where a file also holds raw accelerometer or magnetometer samples, is
  checked against gravity and magnetic north (:func:`check_earth_frame`).

What a reader noticed goes into the :class:`imurig.reports.ReportBuilder` it hands these
checks (``notes``), and so into ``Recording.report``: ``warnings`` (also emitted as
:class:`ImuRigWarning`), ``masked`` (sensor -> reason -> count) and ``renormalised``.
"""

from __future__ import annotations

import errno
import os
import stat
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from .errors import FormatError
from .reports import ReportBuilder


class ImuRigWarning(UserWarning):
    """Something a reader repaired or assumed; the data was still read."""


@dataclass(frozen=True)
class Policy:
    """Norm tolerances: ``|n - 1|`` above ``renormalise`` is renormalised with a warning,
    above ``mask`` masked; above ``reject`` (None: never) the file is refused."""

    renormalise: float = 1e-3
    mask: float = 0.1
    reject: float | None = None


DEFAULT = Policy()


def warn(notes: ReportBuilder, message: str) -> None:
    """Add ``message`` to the report's warnings and emit it as an :class:`ImuRigWarning`."""
    notes.warn(message)
    warnings.warn(message, ImuRigWarning, stacklevel=3)


def regular_file(path, *, folder_ok: bool = False):
    """Refuse, before anything opens it, an input that is not a regular file: reading a FIFO
    waits forever for a writer, a device such as ``/dev/zero`` never ends, a socket cannot be
    read. A folder is refused too unless ``folder_ok``. Returns the path's ``os.stat``
    (following links), or None when it does not exist (the caller says "not found")."""
    try:
        st = os.stat(path)
    except OSError as e:
        if e.errno in (errno.ENAMETOOLONG, errno.ELOOP):  # later opens would fail the same way
            raise FormatError(f"cannot be opened: {e.strerror}", file=str(path)[:200] + "...",
                              fix="give a shorter path without a loop of links") from None
        return None
    except ValueError:  # a NUL byte in the name
        return None
    if stat.S_ISREG(st.st_mode) or (folder_ok and stat.S_ISDIR(st.st_mode)):
        return st
    what = ("a folder" if stat.S_ISDIR(st.st_mode) else
            "a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode) else
            "a socket" if stat.S_ISSOCK(st.st_mode) else "a device")
    raise FormatError(f"is {what}, not a regular file", file=path,
                      expected="a regular file" + (" or a folder" if folder_ok else ""),
                      fix="save the data to a file first and give that file")


def available_memory() -> int | None:
    """Bytes of memory the system can still give (``MemAvailable``), None when unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def check_memory(need: float, path, what: str) -> None:
    """Refuse up front, saying what it needs, an input that would take more memory than the
    system has available (instead of failing part-way with an out-of-memory error)."""
    have = available_memory()
    if have is not None and need > have:
        raise FormatError(f"reading {what} this large needs about {need / 1e9:.3g} GB of "
                          f"memory; {have / 1e9:.3g} GB are available", file=path,
                          fix="split the recording into shorter files, or free memory")


@contextmanager
def captured() -> Iterator[list[str]]:
    """Collect the messages of :class:`ImuRigWarning` raised inside the block (for the CLI,
    which prints each as one line); other warnings pass through unchanged."""
    out: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ImuRigWarning)
        yield out
    for w in caught:
        if issubclass(w.category, ImuRigWarning):
            out.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)


def check_unique(ids, *, file, what: str = "sensor id", line: int | None = None) -> None:
    """Refuse duplicate ids (two columns or two files for one sensor)."""
    seen: set[str] = set()
    for s in ids:
        if s in seen:
            raise FormatError(f"{what} {s!r} appears twice", file=file, line=line,
                              fix=f"give every sensor one {what}; remove or rename the "
                                  "duplicate")
        seen.add(s)


# seconds (11.6 days): a longer take means a stray or wrongly scaled time stamp, which would
# otherwise reach the writers as a frame time of 1e297 s or a resampling grid of 1e300 frames
MAX_SPAN = 1e6


def check_times(times: np.ndarray, *, file, lines: np.ndarray, what: str = "time") -> None:
    """``times`` (N,) must be finite, strictly increasing and span at most ``MAX_SPAN``;
    ``lines`` (N,) the file line of each row, used to name the offending one."""
    bad = ~np.isfinite(times)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise FormatError(f"the {what} is missing or not a number", file=file,
                          line=int(lines[k]), fix=f"every row needs a {what}")
    back = np.nonzero(np.diff(times) <= 0)[0]
    if back.size:
        k = int(back[0])
        raise FormatError(f"{what} does not increase ({times[k]:.10g} then "
                          f"{times[k + 1]:.10g})", file=file, line=int(lines[k + 1]),
                          fix="sort the rows by time and remove duplicates")
    if times.size and times[-1] - times[0] > MAX_SPAN:
        k = int(np.argmax(np.diff(times))) + 1  # the stray stamp ends the largest step
        raise FormatError(f"the {what}s span {times[-1] - times[0]:.4g} s, with a gap of "
                          f"{times[k] - times[k - 1]:.4g} s after sample {k - 1} (to "
                          f"{times[k]:.6g})", file=file, line=int(lines[k]),
                          expected=f"a recording of at most {MAX_SPAN:g} s (11.6 days), "
                                   f"{what}s in seconds",
                          fix=f"split the recording at the gap, or repair that row's {what} "
                              "(or state its unit)")


def _count(notes: ReportBuilder, key: str, sensor: str, reason: str, n: int) -> None:
    if n:
        d = notes.per_sensor(key, sensor)
        d[reason] = d.get(reason, 0) + int(n)


def clean_quaternions(q: np.ndarray, sensors, *, file, lines: np.ndarray, notes: ReportBuilder,
                      policy: Policy = DEFAULT, what: str = "quaternion") -> np.ndarray:
    """Unit quaternions ``(N, S, 4)`` from raw ones: masked samples become NaN rows.

    ``lines`` (N,) file line of each row (for the messages). Raises :class:`FormatError` when
    a norm is off by more than ``policy.reject``.
    """
    q = np.asarray(q, dtype=np.float64)
    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(q), axis=-1)
        n = np.sqrt(np.einsum("...i,...i->...", q, q))  # inf on overflow: a far norm
        off = np.abs(n - 1.0)
    zero = finite & (n == 0)
    if policy.reject is not None:
        bad = finite & ~zero & ~(off <= policy.reject)
        if np.any(bad):
            r, s = map(int, np.argwhere(bad)[0])
            raise FormatError(f"sensor {sensors[s]!r} has a {what} of norm {n[r, s]:.3g}",
                              file=file, line=int(lines[r]), expected="unit quaternions w,x,y,z",
                              fix="check the column names and order (w first)")
    far = finite & ~zero & ~(off <= policy.mask)
    near = finite & ~zero & ~far & (off > policy.renormalise)
    for s, sid in enumerate(sensors):
        _count(notes, "masked", sid, "missing", int((~finite[:, s]).sum()))
        for mask, reason, text in ((zero, "zero", "zero {w} masked"),
                                   (far, "norm", "{w} of norm off 1 by more than {m:g} "
                                                 "masked")):
            k = int(mask[:, s].sum())
            if k:
                _count(notes, "masked", sid, reason, k)
                r = int(np.argmax(mask[:, s]))
                warn(notes, f"{file}:{int(lines[r])}: sensor {sid!r}: {k} "
                           + text.format(w=what + ("s" if k > 1 else ""), m=policy.mask)
                           + (f" (norm {n[r, s]:.3g})" if reason == "norm" else ""))
        k = int(near[:, s].sum())
        if k:
            _count(notes, "renormalised", sid, what, k)
            r = int(np.argmax(near[:, s]))
            warn(notes, f"{file}:{int(lines[r])}: sensor {sid!r}: {k} {what}"
                       f"{'s' if k > 1 else ''} of norm off 1 by up to "
                       f"{float(np.max(off[:, s], where=near[:, s], initial=0)):.3g} "
                       "renormalised")
    keep = finite & ~zero & ~far
    with np.errstate(all="ignore"):
        return np.where(keep[..., None], q / n[..., None], np.nan)


def quat_from_matrices(R: np.ndarray, sensors, *, file, lines: np.ndarray, notes: ReportBuilder,
                       policy: Policy = DEFAULT) -> np.ndarray:
    """Quaternions ``q_GS (N, S, 4)`` from rotation matrices ``R_GS (N, S, 3, 3)``.

    A non-finite or reflecting matrix, or one whose orthonormality error exceeds
    ``policy.mask``, is masked (NaN); above ``policy.renormalise`` it is re-orthonormalised
    (polar decomposition) with a warning.
    """
    R = np.asarray(R, dtype=np.float64)
    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(R), axis=(-2, -1))
        # max |RᵀR - I| and det from the nine components (contiguous (...) arrays are much
        # faster than strided 3x3 reductions)
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = np.ascontiguousarray(
            np.moveaxis(R.reshape(R.shape[:-2] + (9,)), -1, 0))
        err = np.maximum.reduce([
            np.abs(r00 * r00 + r10 * r10 + r20 * r20 - 1),
            np.abs(r01 * r01 + r11 * r11 + r21 * r21 - 1),
            np.abs(r02 * r02 + r12 * r12 + r22 * r22 - 1),
            np.abs(r00 * r01 + r10 * r11 + r20 * r21),
            np.abs(r00 * r02 + r10 * r12 + r20 * r22),
            np.abs(r01 * r02 + r11 * r12 + r21 * r22)])
        det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) \
            + r02 * (r10 * r21 - r11 * r20)
    bad = finite & ~((err <= policy.mask) & (det > 0))
    near = finite & ~bad & (err > policy.renormalise)
    for s, sid in enumerate(sensors):
        _count(notes, "masked", sid, "missing", int((~finite[:, s]).sum()))
        for mask, key, text in ((bad, "masked", "masked (not a rotation: orthonormality "
                                                "error above {m:g} or a reflection)"),
                                (near, "renormalised", "re-orthonormalised (orthonormality "
                                                       "error above {r:g})")):
            k = int(mask[:, s].sum())
            if k:
                _count(notes, key, sid, "matrix", k)
                r = int(np.argmax(mask[:, s]))
                warn(notes, f"{file}:{int(lines[r])}: sensor {sid!r}: {k} rotation matri"
                           f"{'ces' if k > 1 else 'x'} "
                           + text.format(m=policy.mask, r=policy.renormalise))
    out = np.full(R.shape[:-2] + (4,), np.nan)
    good = finite & ~bad
    exact = good & ~near
    out[exact] = Q.from_matrix(R[exact])
    if np.any(near):
        out[near] = Q.from_matrix_polar(R[near])
    return out


def check_earth_frame(q_GS: np.ndarray, frame: str, sensor: str, *, file, notes: ReportBuilder,
                      acc_S: np.ndarray | None = None, mag_S: np.ndarray | None = None,
                      stated: str = "stated") -> None:
    """Check one sensor's raw samples against the earth frame ``frame``.

    ``q_GS`` (N, 4) the sensor's orientations; ``acc_S``/``mag_S`` (N, 3) its accelerometer
    (specific force: points up at rest) and magnetometer samples in sensor coordinates. The
    accelerometer turned into G must on average point within 30° of the frame's up (else a
    warning now). The azimuth of the horizontal magnetic field (degrees counter-clockwise from
    the frame's north) goes to ``magnetic_north_deg[sensor]`` of ``notes``, judged for the whole
    recording by :func:`check_north`. ``stated``: ``"stated"`` or ``"assumed"`` (wording).
    """
    F = fr.get(frame)
    step = max(1, q_GS.shape[0] // 20000)  # an average: 20,000 samples tell as much as all
    q_GS = q_GS[::step]
    ok = np.all(np.isfinite(q_GS), axis=-1)
    for name, v in (("accelerometer", acc_S), ("magnetometer", mag_S)):
        if v is None:
            continue
        v = v[::step]
        use = ok & np.all(np.isfinite(v), axis=-1)
        if not np.any(use):
            continue
        with np.errstate(all="ignore"):
            m = np.mean(Q.rotate(q_GS[use], v[use]), axis=0)
            size = np.linalg.norm(m)
        if not (np.all(np.isfinite(m)) and np.isfinite(size) and size > 0):
            continue
        if name == "accelerometer":
            ang = np.degrees(np.arccos(np.clip(np.dot(m, F.up) / size, -1, 1)))
            if ang > 30:
                warn(notes, f"{file}: sensor {sensor!r}: the accelerometer points {ang:.0f}° "
                           f"away from the {stated} frame {frame}'s up: the earth frame is "
                           "probably wrong (pass --frame)")
            continue
        h = V.horizontal(m, F.up)
        if np.linalg.norm(h) <= 1e-6 * size:
            continue
        ang = np.degrees(V.signed_angle(F.forward, h, F.up))
        notes.put("magnetic_north_deg", sensor, round(float(ang), 1))
        if "magnetic_frame" not in notes:
            notes.set(magnetic_frame=(frame, stated, str(file)))


def check_north(notes: ReportBuilder) -> None:
    """Judge the magnetic north of all sensors of a recording against its earth frame.

    With one sensor, or several that agree within 45° of their mean, a mean more than 45°
    from the frame's north means the frame is probably wrong: a warning. Sensors that
    disagree among themselves sit in a disturbed field (indoors, near steel), which says
    nothing about the frame: ``magnetic_check`` says so, without a warning.
    """
    angles = notes.get("magnetic_north_deg")
    if not angles:
        return
    frame, stated, file = notes.pop("magnetic_frame")
    a = np.radians(np.array(list(angles.values())))
    mean = np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a)))
    spread = np.degrees(np.max(np.abs(np.angle(np.exp(1j * (a - mean))))))
    mean_deg = float(np.degrees(mean))
    if spread > 45:
        notes.set(magnetic_check=f"magnetometers disagree by up to {spread:.0f}° (disturbed "
                                 "field): the earth frame was not checked against them")
        return
    F = fr.get(frame)
    axis = "+" + "xyz"[int(np.argmax(np.abs(F.forward)))]
    notes.set(magnetic_check=f"magnetic north {mean_deg:+.0f}° from the frame's north ({axis})")
    if abs(mean_deg) > 45:
        warn(notes, f"{file}: the magnetometer puts north {mean_deg:+.0f}° (counter-clockwise) "
                   f"from {axis}, the north of the {stated} frame {frame}: the earth frame is "
                   "probably wrong (pass --frame)")
