"""RepoIMU CSV files: raw IMU signals with a Vicon reference orientation.

A. Szczęsna, P. Skurowski, P. Pruszowski, D. Pęszor, M. Paszkuta, K. Wojciechowski,
*Reference data set for accuracy evaluation of orientation estimation algorithms for inertial
motion capture systems*, ICCVG 2016, doi:10.1007/978-3-319-46418-3_45. One file per IMU
(a T-stick, or one segment of a three-segment pendulum), ``;``-separated, two header lines::

    Time (s);Vicon Orientation;;;;IMU Acceleration;;;IMU Gyroscope;;;IMU Magnetometer;;;
    ;W;X;Y;Z;X;Y;Z;X;Y;Z;X;Y;Z;

Columns: time (s); the Vicon quaternion w, x, y, z (expressed relative to the start pose, so
the first row is about identity; all zeros where there is no Vicon data); accelerometer
(m/s²), gyroscope (rad/s) and magnetometer (normalised, about 1: arbitrary units) in the IMU's
axes. The units are not written in the files; they are what the values show (about 9.8 at
rest; rates of a few rad/s for a swinging pendulum; field norm about 1).

The pendulum files' rows come at the Vicon rate (about 163 Hz) and repeat the last IMU sample
until a new one arrives (gyroscope and magnetometer about 50 Hz, accelerometer about 25 Hz):
``report.held_fraction`` reports the share of repeated gyroscope rows and
``report.imu_rate_hz`` the rate of new samples per signal. By default (``hold=False``) the
IMU's own samples are recovered: each signal's value at the row where it first appears (a
row that differs from the one before in any axis), linearly interpolated over the rows that
repeat it. Integrating the repeated rows as they are (``hold=True``) is a staircase: the
gyroscope then lags by about half its 20 ms sample interval and every swing's rate is cut
into steps, which costs 0.1-0.3° of relative orientation on the pendulum
(``tests/test_repoimu.py``). A sample's time is that of its first row; it arrived within the
row interval before (6 ms at most). Files whose rows are all new samples (the T-stick, 100 Hz)
are unchanged.

Several files of one trial (``Pendulum_Test03_Trial1_Segment_1..3``) are several sensors,
aligned on their timestamps (ms resolution) over the union of their rows, NaN where a file
has no row; each sensor is named after the part of the file name following ``TrialN_``
(``Segment_1``), else the file stem.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..raw import RawRecording
from ..reports import ReadReport, ReportBuilder
from ..validate import check_times
from .table import Cursor, parse_rows, read_text, sorted_union

UNITS = {"acc": "m/s2", "gyr": "rad/s", "mag": "a.u."}
NCOLS = 14
_NAME = re.compile(r"Trial\d+_(?P<part>.+)$", re.IGNORECASE)


@dataclass
class RepoImuTrial:
    """RepoIMU files read together: the raw signals and the Vicon reference ``q_ref``
    (N, S, 4) w-first (each sensor's marker orientation relative to its start pose; NaN where
    the file has no Vicon data or no row)."""

    raw: RawRecording
    q_ref: np.ndarray


def sensor_name(path) -> str:
    """``Segment_1`` for ``Pendulum_Test03_Trial1_Segment_1.csv``, else the file stem."""
    stem = Path(path).stem
    m = _NAME.search(stem)
    return m["part"] if m else stem


def _read_one(path: Path):
    notes = ReportBuilder()  # a RepoIMU file is ASCII: a decoding note would be its only one
    cur = Cursor(read_text(path, notes))
    h1, h2 = cur.next(), cur.next()
    if h1 is None or not h1.startswith("Time (s)") or "IMU Gyroscope" not in h1 or h2 is None:
        raise FormatError("not a RepoIMU file: the first line is not the RepoIMU header",
                          file=path, line=1,
                          expected="Time (s);Vicon Orientation;;;;IMU Acceleration;;;"
                                   "IMU Gyroscope;;;IMU Magnetometer;;;",
                          fix="give a RepoIMU .csv file")
    cells = [c.strip() for c in h2.split(";")]
    if cells[:5] != ["", "W", "X", "Y", "Z"]:
        raise FormatError("the second header line is not RepoIMU's", file=path, line=2,
                          expected=";W;X;Y;Z;X;Y;Z;X;Y;Z;X;Y;Z;", fix="give a RepoIMU .csv")
    data, lines = parse_rows(cur, delimiter=";", ncols=NCOLS, usecols=range(NCOLS), file=path,
                             header_line=2, fix="give a RepoIMU file with samples")
    check_times(data[:, 0], file=path, lines=lines)
    return data, lines


def _unhold(t, x):
    """``x`` (n, 3) rows of a file at times ``t`` (n,) that repeat the last sample until a new
    one arrives -> the samples (the rows that differ from the previous row) interpolated
    linearly over the repeats, and the number of samples."""
    new = np.ones(x.shape[0], bool)
    new[1:] = np.any(x[1:] != x[:-1], axis=-1)
    ts, xs = t[new], x[new]
    if ts.size < 2:
        return x.copy(), int(ts.size)
    return np.stack([np.interp(t, ts, xs[:, k]) for k in range(3)], axis=-1), int(ts.size)


def load_repoimu(paths, *, hold: bool = False) -> RepoImuTrial:
    """Read one or several RepoIMU files (module docstring) with their Vicon reference.

    ``hold=False`` (default) recovers the IMU's own samples from the rows that repeat them
    (interpolated between the rows where each first appears); ``hold=True`` keeps the rows'
    values as they are (sample-and-hold)."""
    items = [Path(p) for p in (paths if isinstance(paths, (list, tuple)) else [paths])]
    names = [sensor_name(p) for p in items]
    if len(set(names)) < len(names):
        raise FormatError("two files give the same sensor name: " + ", ".join(names),
                          file=items[-1], fix="give the segment files of one trial")
    parts = [_read_one(p) for p in items]
    keys = [np.round(d[:, 0] * 1000.0).astype(np.int64) for d, _ in parts]
    for k, (p, (_, lines)) in zip(keys, zip(items, parts, strict=True), strict=True):
        same = np.nonzero(np.diff(k) <= 0)[0]
        if same.size:
            raise FormatError("two rows share a millisecond timestamp", file=p,
                              line=int(lines[same[0] + 1]), fix="remove the repeated row")
    grid = sorted_union(keys)
    N, S = grid.size, len(items)
    arr = {k: np.full((N, S, 3), np.nan) for k in ("acc", "gyr", "mag")}
    q_ref = np.full((N, S, 4), np.nan)
    held, rates = {}, {}
    for j, ((d, _), k) in enumerate(zip(parts, keys, strict=True)):
        rows = np.searchsorted(grid, k)
        t_file = d[:, 0]
        span = t_file[-1] - t_file[0]
        rates[names[j]] = {}
        for kind, cols in (("acc", slice(5, 8)), ("gyr", slice(8, 11)), ("mag", slice(11, 14))):
            x, n_new = _unhold(t_file, d[:, cols])
            arr[kind][rows, j] = d[:, cols] if hold else x
            rates[names[j]][kind] = round(float((n_new - 1) / span), 2) if span > 0 else None
        q = d[:, 1:5]
        n = np.linalg.norm(q, axis=-1)
        q_ref[rows, j] = np.where((n > 0.5)[:, None], q / np.where(n > 0, n, 1)[:, None],
                                  np.nan)
        if d.shape[0] > 1:
            held[names[j]] = round(float(np.mean(np.all(d[1:, 8:11] == d[:-1, 8:11],
                                                        axis=-1))), 4)
    report = ReadReport(
        format="repoimu", files={s: str(p) for s, p in zip(names, items, strict=True)},
        held_fraction=held, imu_rate_hz=rates,
        imu_samples="held rows (as in the file)" if hold else
                    "samples interpolated over the rows that repeat them",
        units_source="RepoIMU convention (m/s², rad/s, normalised field)",
        reference=None if np.isfinite(q_ref).any() else "none (no Vicon data in the file)")
    src = items[0] if S == 1 else items[0].parent
    raw = RawRecording(times=grid / 1000.0, sensors=names, acc=arr["acc"], gyr=arr["gyr"],
                       mag=arr["mag"], units=dict(UNITS), source=str(src), report=report)
    return RepoImuTrial(raw=raw, q_ref=q_ref)


def read_repoimu(paths, *, hold: bool = False) -> RawRecording:
    """The raw signals of RepoIMU files (:func:`load_repoimu`)."""
    return load_repoimu(paths, hold=hold).raw


def reference_gaps(times, q_ref, *, jump_rad_s: float = 1.0, max_gap_s: float = 0.5):
    """(N, S) True where the Vicon reference is reconstructed rather than measured.

    Where the optical system lost markers, Vicon Nexus fills the gap, and the filled stretch
    starts and ends with a jump of the angular rate: ``jump_rad_s`` (1 rad/s) from one row to
    the next, an angular acceleration of about 160 rad/s² at 163 Hz, which the pendulum
    cannot produce. Two such jumps of a sensor's reference no more than ``max_gap_s`` apart
    bound a filled stretch; it is marked, with the jump rows themselves. Uses the reference
    alone (rows are taken as uniformly spaced, the mean interval), never the IMU.
    """
    t = np.asarray(times, float)
    q = np.asarray(q_ref, float)
    N, S = q.shape[:2]
    dt = (t[-1] - t[0]) / (N - 1)
    from .. import quat as Q

    out = np.zeros((N, S), bool)
    for s in range(S):
        rate = Q.body_rates(q[:, s], dt)                                 # (N-1, 3)
        step = np.linalg.norm(np.diff(rate, axis=0), axis=-1)            # (N-2,)
        jumps = np.nonzero(np.nan_to_num(step, nan=0.0) > jump_rad_s)[0] + 1
        for a, b in zip(jumps[:-1], jumps[1:], strict=True):
            if t[b] - t[a] <= max_gap_s:
                out[a - 1:b + 2, s] = True
        out[np.clip(jumps - 1, 0, N - 1), s] = True
        out[np.clip(jumps + 1, 0, N - 1), s] = True
        out[jumps, s] = True
    return out


def sniff(head: str, path=None) -> bool:
    """A RepoIMU file: its first line names the time and the IMU gyroscope columns."""
    first = head.lstrip().split("\n", 1)[0]
    return first.startswith("Time (s)") and "IMU Gyroscope" in first


REGISTRY.add_reader("repoimu", read_repoimu, holds="raw", sniff=sniff, several=True,
                    describe="RepoIMU CSV files (one per segment)")
