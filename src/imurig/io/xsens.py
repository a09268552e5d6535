"""Xsens MT Manager text exports: one file per sensor, read as one :class:`Recording`.

A file is ``// key: value`` header lines, one line of column names, then one row per sample,
cells separated by tab, comma, semicolon, space or ``|`` (detected), empty cells or ``NaN``
for missing values. Read from it:

* orientation ``q_GS`` (sensor -> earth), from the first present of ``Quat_q0..Quat_q3``
  (w, x, y, z), ``Mat[r][c]`` (``R_GS[r-1, c-1]``, listed column by column) or
  ``Roll, Pitch, Yaw`` (degrees, ``R_GS = Rz(yaw) Ry(pitch) Rx(roll)``);
* the earth frame from ``// Coordinate system:`` (ENU, NWU, NED); without that line NWU, the
  frame of MT Manager exports before 2019. Where the file also holds ``Acc_*`` or ``Mag_*``
  the frame is checked against gravity and magnetic north (a warning on disagreement);
* the sample index from ``PacketCounter`` (16-bit, unwrapped), else from ``SampleTimeFine``
  (10 kHz ticks of the sensor clock, 32-bit), else the row number;
* the rate from ``// Update Rate:``, else from ``SampleTimeFine``, else the ``rate`` given
  by the caller (``--rate``); never guessed: without any, :class:`FormatError`.

Several files (a folder, a glob, a list) are aligned on the sample index and trimmed to the
span all sensors cover; ``report.trimmed`` says what was cut from each.
"""

from __future__ import annotations

import glob as _glob
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import frames as fr
from ..errors import FormatError
from ..euler import quat_from_xsens_rpy
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ReportBuilder
from ..validate import (
    check_earth_frame,
    check_north,
    check_unique,
    clean_quaternions,
    quat_from_matrices,
    warn,
)
from .table import (
    Cursor,
    comment_header,
    parse_rows,
    read_text,
    sniff_delimiter,
    sorted_union,
    split_cells,
)

QUAT = [f"Quat_q{i}" for i in range(4)]
MAT = [f"Mat[{r}][{c}]" for r in (1, 2, 3) for c in (1, 2, 3)]  # row-major names
EULER = ["Roll", "Pitch", "Yaw"]
FRAMES = {"enu": "enu", "nwu": "xsens-nwu", "ned": "ned"}
COUNTER_WRAP = 1 << 16
TICK_S = 1e-4  # SampleTimeFine: 10 kHz
TICK_WRAP = 1 << 32
_DEVICE = re.compile(r"_([0-9A-Fa-f]{8})$")
_XSENS_COLUMNS = ("PacketCounter", "SampleTimeFine", "Quat_q0", "Mat[1][1]")


@dataclass
class SensorFile:
    """One sensor's export as read: ``q_GS (n, 4)``, ``index (n,)`` integer sample numbers
    (packet counter, clock ticks / period, or row), ``lines (n,)`` file lines."""

    path: Path
    sensor: str
    prefix: str
    q_GS: np.ndarray
    index: np.ndarray
    lines: np.ndarray
    frame: str
    frame_source: str
    rate: float
    rate_source: str
    index_kind: str  # "PacketCounter", "SampleTimeFine" or "row"
    rate_given: bool = False  # the rate came from the caller (--rate), not the file
    notes: ReportBuilder = field(default_factory=ReportBuilder)  # what reading it found


def looks_like_xsens(text_head: str) -> bool:
    """True for the start of an MT Manager export (``//`` header or its column names)."""
    s = text_head.lstrip()
    return s.startswith("//") or any(c in text_head[:4000] for c in _XSENS_COLUMNS)


def holds_raw(text_head: str) -> bool:
    """True when an export's head names accelerometer and gyroscope columns."""
    return "Gyr_X" in text_head and "Acc_X" in text_head


def _column_names(text_head: str) -> set[str]:
    """The lower-case cells of the first line that is not a ``//`` header line."""
    for line in text_head.splitlines():
        s = line.strip()
        if s and not s.startswith("//"):
            return {c.lower() for c in re.split(r"[\s,;]+", s)}
    return set()


def sniff(text_head: str, path=None) -> bool:
    """An MT Manager export this reader takes: one with orientation columns, or one without
    raw signals either (the reader then says which columns it lacks); exports of raw signals
    only are the raw reader's (:mod:`imurig.io.xsens_raw`)."""
    if not looks_like_xsens(text_head):
        return False
    cols = _column_names(text_head)
    return any(n[0].lower() in cols for n in (QUAT, MAT, EULER)) or not holds_raw(text_head)


def sensor_id_of(path: Path) -> tuple[str, str]:
    """``(device id, trial prefix)`` from a file name ``<prefix>_<8 hex digits>.txt``."""
    m = _DEVICE.search(path.stem)
    if not m:
        return path.stem, path.stem
    return m.group(1).upper(), path.stem[:m.start()]


def _columns(cols, names) -> tuple[list[int] | None, list[str]]:
    """Indices of ``names`` in ``cols`` (case-insensitive) and the names not found; the
    indices are None unless all were found."""
    pos = {c.lower(): i for i, c in enumerate(cols)}
    got = [pos.get(n.lower()) for n in names]
    lack = [n for n, g in zip(names, got, strict=True) if g is None]
    return (None if lack else got), lack


def _orientation_columns(cols, path, line):
    """(kind, column indices) of the orientation; partial groups and none at all raise."""
    for kind, names in (("quaternion", QUAT), ("matrix", MAT), ("euler", EULER)):
        got, lack = _columns(cols, names)
        if got is not None:
            return kind, got
        if len(lack) < len(names):
            raise FormatError(f"the {kind} columns are incomplete: " + ", ".join(lack)
                              + " missing", file=path, line=line,
                              fix="export all orientation components from MT Manager")
    raise FormatError("no orientation columns: the file holds " + ", ".join(cols[:12])
                      + ("..." if len(cols) > 12 else ""), file=path, line=line,
                      expected="Quat_q0..Quat_q3, Mat[1][1]..Mat[3][3] or Roll, Pitch, Yaw",
                      fix="export orientation (quaternion, rotation matrix or Euler angles) "
                          "in MT Manager's export settings")


def _unwrap(v: np.ndarray, wrap: int) -> np.ndarray:
    """Undo counter wrap-around: a step down by more than half the range is a wrap."""
    d = np.diff(v)
    jumps = np.concatenate(([0], np.cumsum(d < -wrap // 2)))
    return v + jumps * wrap


def _rate_from_header(head, path) -> tuple[float | None, str | None]:
    h = head.get("update rate")
    if h is None:
        return None, None
    m = re.match(r"\s*(\d+(?:\.\d*)?)\s*(?:hz)?\s*$", h.value, re.IGNORECASE)
    rate = float(m.group(1)) if m else 0.0
    if not m or not 0 < rate < 1e6:
        raise FormatError(f"cannot read the update rate {h.value!r}", file=path, line=h.line,
                          expected="// Update Rate: 100.0Hz",
                          fix="correct the header line or pass --rate")
    return rate, f"'// Update Rate: {h.value}' (line {h.line})"


def open_export(path, expected: str):
    """The header of one MT Manager export: ``(notes (a ReportBuilder), cursor at the first
    data row, '//' header lines, delimiter, column names, header line number)``; ``expected``
    names the columns the caller needs, for the error when the column header is missing."""
    notes = ReportBuilder()
    cur = Cursor(read_text(path, notes))
    head, header = comment_header(cur, prefixes=("//",))
    if header is None:
        raise FormatError("no column header after the '//' lines", file=path,
                          expected=expected, fix="export the data rows too")
    hline = cur.line
    d = sniff_delimiter(header, cur.peek(3))
    cols = split_cells(header, d)
    check_unique(cols, file=path, what="column", line=hline)
    return notes, cur, head, d, cols, hline


def read_xsens_file(path, *, rate: float | None = None) -> SensorFile:
    """Read one MT Manager export (module docstring). ``rate`` (Hz) overrides the file's."""
    path = Path(path)
    notes, cur, head, d, cols, hline = open_export(path, "PacketCounter<TAB>...<TAB>Quat_q0...")
    kind, ocols = _orientation_columns(cols, path, hline)
    # optional columns left empty in the first row (SampleTimeFine of many exports) are
    # dropped: empty cells cost the parser a slow pass
    first_row = (cur.peek(1) or [""])[0].split(d)

    def filled(c):
        return c < len(first_row) and first_row[c].strip() != ""

    extra = {name: c for name in ("PacketCounter", "SampleTimeFine")
             if (c := next((i for i, n in enumerate(cols) if n.lower() == name.lower()),
                           None)) is not None and filled(c)}
    vectors = {}
    for v in ("Acc", "Mag"):
        got, _ = _columns(cols, [f"{v}_{a}" for a in "XYZ"])
        if got is not None and all(filled(c) for c in got):
            vectors[v] = got
    usecols = ocols + list(extra.values()) + [c for g in vectors.values() for c in g]
    data, lines = parse_rows(cur, delimiter=d, ncols=len(cols), usecols=usecols, file=path,
                             header_line=hline, fix="export a recording with samples")
    sensor = head["deviceid"].value.upper() if head.get("deviceid") and \
        head["deviceid"].value else sensor_id_of(path)[0]
    k = len(ocols)
    if kind == "quaternion":
        q = clean_quaternions(data[:, None, :4], [sensor], file=path, lines=lines,
                              notes=notes)[:, 0]
    elif kind == "matrix":
        q = quat_from_matrices(data[:, None, :9].reshape(-1, 1, 3, 3), [sensor], file=path,
                               lines=lines, notes=notes)[:, 0]
    else:
        with np.errstate(all="ignore"):
            rpy = np.where(np.abs(data[:, :3]) < 1e6, data[:, :3], np.nan)
            q = quat_from_xsens_rpy(np.nan_to_num(rpy), degrees=True)
        q[~np.all(np.isfinite(rpy), axis=-1)] = np.nan
        q = clean_quaternions(q[:, None], [sensor], file=path, lines=lines, notes=notes)[:, 0]
    col = {name: data[:, k + i] for i, name in enumerate(extra)}
    index, index_kind, rate, rate_source = time_base(col, rate, head, path, lines, notes)
    h = head.get("coordinate system")
    if h is not None:
        frame = FRAMES.get(h.value.strip().lower())
        if frame is None:
            raise FormatError(f"unknown coordinate system {h.value!r}", file=path,
                              line=h.line, expected="ENU, NWU or NED",
                              fix="correct the header line, or pass --frame")
        frame_source, stated = f"'// Coordinate system: {h.value}' (line {h.line})", "stated"
    else:
        frame = "xsens-nwu"
        frame_source = "assumed NWU (no '// Coordinate system:' line: MT Manager exports " \
                       "before 2019 are NWU)"
        stated = "assumed"
    at = k + len(extra)
    vec = {v: data[:, at + 3 * i: at + 3 * i + 3] for i, v in enumerate(vectors)}
    check_earth_frame(q, frame, sensor, file=path, notes=notes, acc_S=vec.get("Acc"),
                      mag_S=vec.get("Mag"), stated=stated)
    notes.set(header={key: v.value for key, v in head.items()})
    notes.set(orientation=kind)
    return SensorFile(path=path, sensor=sensor, prefix=sensor_id_of(path)[1], q_GS=q,
                      index=index, lines=lines, frame=frame, frame_source=frame_source,
                      rate=rate, rate_source=rate_source, index_kind=index_kind, notes=notes,
                      rate_given=rate is not None)


def _increasing(index, what, path, lines):
    back = np.nonzero(np.diff(index) <= 0)[0]
    if back.size:
        r = int(back[0])
        raise FormatError(f"{what} does not increase ({index[r]} then {index[r + 1]})",
                          file=path, line=int(lines[r + 1]),
                          fix="remove repeated or out-of-order rows")


def _integers(v, what, path, lines):
    bad = ~np.isfinite(v) | (v < 0) | (v >= 2.0 ** 53) | (v != np.floor(v))
    if np.any(bad):
        r = int(np.argmax(bad))
        raise FormatError(f"{what} {v[r]} is not a counter value", file=path,
                          line=int(lines[r]), fix=f"every row needs its {what}")
    return v.astype(np.int64)


def time_base(col, rate, head, path, lines, notes):
    """Integer sample index (n,), its kind, the rate (Hz) and where the rate came from, for
    one export's numeric columns ``col`` (name -> (n,)) and header ``head``; ``rate`` an
    explicit rate or None. Shared by the orientation and the raw Xsens readers."""
    header_rate, header_src = _rate_from_header(head, path)
    stf = col.get("SampleTimeFine")
    has_stf = stf is not None and np.all(np.isfinite(stf))
    tick_rate = None
    if has_stf:
        ticks = _unwrap(_integers(stf, "SampleTimeFine", path, lines), TICK_WRAP)
        _increasing(ticks, "SampleTimeFine", path, lines)
        period = float(np.median(np.diff(ticks))) if ticks.size > 1 else None
        tick_rate = 1.0 / (period * TICK_S) if period else None
    pc = col.get("PacketCounter")
    if pc is not None and np.any(np.isfinite(pc)):
        index = _unwrap(_integers(pc, "PacketCounter", path, lines), COUNTER_WRAP)
        _increasing(index, "PacketCounter", path, lines)
        kind = "PacketCounter"
    elif has_stf and tick_rate:
        index = np.rint((ticks - ticks[0]) / period).astype(np.int64) + int(
            np.rint(ticks[0] / period))
        _increasing(index, "SampleTimeFine", path, lines)
        kind = "SampleTimeFine"
    else:
        index = np.arange(lines.size, dtype=np.int64)
        kind = "row"
    if rate is not None:
        if not (np.isfinite(rate) and rate > 0):
            raise FormatError(f"the rate {rate!r} is not a positive number", file=path,
                              fix="pass the sample rate in Hz, e.g. --rate 100")
        src = f"{rate:g} Hz given (--rate)"
        other = header_rate or tick_rate
        if other and abs(other - rate) > 1e-3 * rate:
            warn(notes, f"{path}: --rate {rate:g} Hz overrides the file's {other:g} Hz")
        return index, kind, float(rate), src
    if header_rate:
        if tick_rate and abs(tick_rate - header_rate) > 0.01 * header_rate:
            warn(notes, f"{path}: SampleTimeFine steps give {tick_rate:.4g} Hz, the header "
                        f"says {header_rate:g} Hz; using the header")
        return index, kind, header_rate, header_src
    if tick_rate:
        return index, kind, tick_rate, "SampleTimeFine steps (10 kHz ticks)"
    raise FormatError("no sample rate: the file has no '// Update Rate:' line and no "
                      "SampleTimeFine values" + (", and PacketCounter counts samples "
                                                 "without saying how fast" if kind ==
                                                 "PacketCounter" else ""),
                      file=path, expected="'// Update Rate: 100.0Hz' in the header, or "
                                          "SampleTimeFine in the columns",
                      fix="pass the rate the sensors recorded at: --rate HZ (Python: "
                          "rate=HZ)")


def expand(paths) -> list[Path]:
    """Files named by ``paths``: a file, a folder (its ``*_<device id>.txt`` files, else all
    ``.txt``), a glob pattern, or a list of these; sorted, each once."""
    items = paths if isinstance(paths, (list, tuple)) else [paths]
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            txt = sorted(f for f in p.iterdir() if f.suffix.lower() == ".txt" and f.is_file())
            named = [f for f in txt if _DEVICE.search(f.stem)]
            found = named or txt
            if not found:
                raise FormatError("the folder holds no Xsens exports (.txt)", file=p,
                                  fix="give the folder MT Manager exported to, or the files")
            out += found
        elif p.exists():
            out.append(p)
        elif any(ch in str(item) for ch in "*?["):
            found = sorted(Path(f) for f in _glob.glob(str(item)) if Path(f).is_file())
            if not found:
                raise FormatError("the pattern matches no file", file=item,
                                  fix="check the folder and the pattern")
            out += found
        else:
            raise FormatError("file not found", file=p, fix="check the path")
    seen: dict[Path, None] = {}
    for p in out:
        seen.setdefault(p.resolve(), None)
    return list(seen)


def read_xsens(paths, *, rate: float | None = None,
               trial_prefix: str | None = None) -> Recording:
    """Read MT Manager exports (one file per sensor) as one :class:`Recording`.

    ``paths`` a file, folder, glob or list (:func:`expand`); ``trial_prefix`` keeps only
    files whose name starts with it (OpenSense's ``<trial_prefix>`` of ``myIMUMappings.xml``);
    ``rate`` (Hz) overrides or supplies the rate. Returns ``q_GS`` (N, S, 4) w-first in the
    files' earth frame (converted to the first file's when they differ, with a warning),
    sensors named by device id, on the sample grid all files share; ``report.trimmed`` per
    sensor the samples and seconds cut at the start and end, ``report.missing`` the samples
    a sensor lacks inside the common span.
    """
    files = expand(paths)
    if trial_prefix:
        keep = [f for f in files if f.name.startswith(trial_prefix)]
        if not keep:
            raise FormatError(f"no file name starts with the trial prefix {trial_prefix!r}",
                              file=files[0].parent if files else paths,
                              fix="check <trial_prefix> in the mapping file")
        files = keep
    prefixes = sorted({sensor_id_of(f)[1] for f in files if _DEVICE.search(f.stem)})
    folder = any(Path(p).is_dir() for p in (paths if isinstance(paths, (list, tuple))
                                              else [paths]))
    if len(prefixes) > 1 and folder and not trial_prefix:
        raise FormatError("the files belong to several trials: " + ", ".join(prefixes),
                          file=files[0].parent,
                          fix="give one trial's files (a glob such as "
                              f"'{prefixes[0]}_*.txt') or a mapping XML with <trial_prefix>")
    parts = [read_xsens_file(f, rate=rate) for f in files]
    return combine(parts)


def combine(parts: list[SensorFile]) -> Recording:
    """Align per-sensor files on their sample index and trim to the common span."""
    notes = ReportBuilder(format="xsens", files={p.sensor: str(p.path) for p in parts})
    for p in parts:
        notes.merge(p.notes)
    sensors = [p.sensor for p in parts]
    dup = [s for s in sensors if sensors.count(s) > 1]
    if dup:
        both = [str(p.path) for p in parts if p.sensor == dup[0]]
        raise FormatError(f"sensor id {dup[0]!r} appears twice: " + " and ".join(both),
                          file=both[1], fix="give each sensor's file once")
    first = parts[0]
    kinds = {p.index_kind for p in parts}
    if len(kinds) > 1:
        raise FormatError("the files keep time differently: " + ", ".join(
            f"{p.path.name}: {p.index_kind}" for p in parts), file=first.path,
            fix="export every sensor with the same columns (PacketCounter)")
    for p in parts[1:]:
        if abs(p.rate - first.rate) > 1e-3 * first.rate:
            raise FormatError(f"sensors recorded at different rates: {first.rate:g} Hz "
                              f"({first.path.name}) and {p.rate:g} Hz", file=p.path,
                              fix="export all sensors of a trial at one rate")
        if p.frame != first.frame:
            p.q_GS = fr.convert_quat(p.q_GS, p.frame, first.frame)
            warn(notes, f"{p.path}: earth frame {p.frame} converted to {first.frame} "
                       f"(the frame of {first.path.name})")
    if first.index_kind == "PacketCounter" and len(parts) > 1:
        # each file was unwrapped on its own: shift by whole wraps onto the first file
        for p in parts[1:]:
            p.index = p.index - COUNTER_WRAP * np.rint(
                (p.index[0] - first.index[0]) / COUNTER_WRAP).astype(np.int64)
    start = max(int(p.index[0]) for p in parts)
    end = min(int(p.index[-1]) for p in parts)
    if start > end:
        raise FormatError("the files do not overlap in time", file=first.path,
                          fix="give files of one trial")
    grid = sorted_union([p.index[(p.index >= start) & (p.index <= end)] for p in parts])
    q = np.full((grid.size, len(parts), 4), np.nan)
    trimmed, missing = {}, {}
    for s, p in enumerate(parts):
        inside = (p.index >= start) & (p.index <= end)
        q[np.searchsorted(grid, p.index[inside]), s] = p.q_GS[inside]
        cut0, cut1 = int(np.sum(p.index < start)), int(np.sum(p.index > end))
        if cut0 or cut1:
            trimmed[p.sensor] = {"start": cut0, "end": cut1,
                                 "start_s": round(cut0 / p.rate, 4),
                                 "end_s": round(cut1 / p.rate, 4)}
        if grid.size - int(inside.sum()):
            missing[p.sensor] = int(grid.size - inside.sum())
    lost = int(np.sum(np.diff(grid) - 1)) if grid.size > 1 else 0
    if lost:
        notes.set(packets_lost=lost)
        warn(notes, f"{lost} sample(s) lost by every sensor (gaps in the "
                   f"{first.index_kind}); the times keep the gaps")
    if trimmed:
        notes.set(trimmed=trimmed)
    if missing:
        notes.set(missing=missing)
    times = (grid - start) / first.rate
    notes.set(rate_source=first.rate_source, rate_given=first.rate_given,
              frame_source=first.frame_source,
              aligned_on=first.index_kind, index_start=start,
              orientation={p.sensor: p.notes.get("orientation") for p in parts})
    check_north(notes)
    if first.index_kind == "row" and len(parts) > 1:
        warn(notes, "the files have no PacketCounter or SampleTimeFine: rows aligned by "
                   "position, which is right only if all sensors started together")
    return Recording(times=times, sensors=sensors, q_GS=q, frame=first.frame,
                     source=str(first.path if len(parts) == 1 else first.path.parent),
                     report=notes.build())


REGISTRY.add_reader("xsens", read_xsens, holds="orientations", sniff=sniff, folders=True,
                    extensions=(".txt", ".csv", ".tsv"), options=("rate", "trial_prefix"),
                    describe="Xsens MT Manager .txt exports (file, folder or glob)")
