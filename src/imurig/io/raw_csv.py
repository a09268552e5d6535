"""Native raw CSV: accelerometer, gyroscope and magnetometer samples of several sensors.

Layout::

    # acc_unit: m/s2          (required: m/s2, g or mg)
    # gyr_unit: rad/s         (required: rad/s or deg/s)
    # mag_unit: uT            (required when there are mag columns: uT, nT, gauss, mG, a.u.)
    # time_unit: s            (optional: s, ms, us; default s)
    time,hips.acc_x,hips.acc_y,hips.acc_z,hips.gyr_x,hips.gyr_y,hips.gyr_z,hips.mag_x,...
    0.00,0.1,0.2,9.8,0.001,-0.002,0.0,21.0,3.2,-40.1,...

One row per instant; per sensor the columns ``<sensor>.acc_x..z`` and ``<sensor>.gyr_x..z``
(required) and ``<sensor>.mag_x..z`` (a 6-axis sensor has none), in any order; values in the
sensor's own axes. Empty cells or ``nan`` are missing samples. Other comment lines
``# key: value`` are kept in ``report.header``. Units are never guessed: a file without its
unit lines is refused unless the caller states them (``acc_unit=`` / ``--acc-unit``).
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..raw import SIGNALS, RawRecording, parse_unit
from ..reports import ReportBuilder
from ..validate import check_times, check_unique
from .atomic import atomic_open
from .table import (
    TIME_UNITS,
    Cursor,
    comment_header,
    parse_rows,
    read_text,
    sniff_delimiter,
    split_cells,
)

_COL = re.compile(r"^(?P<sensor>.+)\.(?P<sig>acc|gyr|mag)_(?P<axis>[xyz])$", re.IGNORECASE)
_AXES = "xyz"
_HINT = {"acc": "m/s2 (or g)", "gyr": "rad/s (or deg/s)", "mag": "uT (or gauss, a.u.)"}
EXAMPLE_HEADER = ("# acc_unit: m/s2\n# gyr_unit: rad/s\n# mag_unit: uT\n"
                  "time,hips.acc_x,hips.acc_y,hips.acc_z,hips.gyr_x,hips.gyr_y,hips.gyr_z,"
                  "hips.mag_x,hips.mag_y,hips.mag_z")


def read_raw_csv(path, *, acc_unit: str | None = None, gyr_unit: str | None = None,
                 mag_unit: str | None = None) -> RawRecording:
    """Read the native raw CSV (module docstring) into a :class:`RawRecording`.

    ``acc_unit``, ``gyr_unit``, ``mag_unit`` state (or override, with a note in
    ``report.unit_overrides``) the units of the file's ``# *_unit:`` lines. Raises
    :class:`FormatError` naming the line for a missing time column, an incomplete axis group,
    an unknown or missing unit, or a time that does not increase.
    """
    path = Path(path)
    notes = ReportBuilder(format="raw-csv")
    cur = Cursor(read_text(path, notes))
    head, header = comment_header(cur, prefixes=("#",))
    if header is None:
        raise FormatError("no column header found", file=path, expected=EXAMPLE_HEADER,
                          fix="write the unit lines and the column names before the data")
    hline = cur.line
    d = sniff_delimiter(header, cur.peek(3))
    cols = split_cells(header, d)
    check_unique(cols, file=path, what="column", line=hline)
    t_col = next((i for i, c in enumerate(cols) if c.lower() in ("time", "t")), None)
    if t_col is None:
        raise FormatError("no time column", file=path, line=hline,
                          expected="a first column named time (seconds)",
                          fix="add a time column; see docs/fusion.md for the layout")
    groups: dict[str, dict[str, dict[str, int]]] = {}
    for i, c in enumerate(cols):
        m = _COL.match(c)
        if m:
            groups.setdefault(m["sensor"], {}).setdefault(m["sig"].lower(), {})[
                m["axis"].lower()] = i
    if not groups:
        raise FormatError("no <sensor>.acc_x / <sensor>.gyr_x columns", file=path, line=hline,
                          expected=EXAMPLE_HEADER.split("\n")[-1],
                          fix="name the columns <sensor>.acc_x ... <sensor>.gyr_z")
    for s, g in groups.items():
        for sig in ("acc", "gyr"):
            if sig not in g:
                raise FormatError(f"sensor {s!r} has no {sig} columns", file=path, line=hline,
                                  expected=f"{s}.{sig}_x,{s}.{sig}_y,{s}.{sig}_z",
                                  fix="a raw sensor needs accelerometer and gyroscope columns")
        for sig, ax in g.items():
            lack = [a for a in _AXES if a not in ax]
            if lack:
                raise FormatError(f"sensor {s!r}: {sig} columns incomplete (no "
                                  + ", ".join(f"{s}.{sig}_{a}" for a in lack) + ")",
                                  file=path, line=hline, fix="give all three axes")
    any_mag = any("mag" in g for g in groups.values())
    given = {"acc": acc_unit, "gyr": gyr_unit, "mag": mag_unit}
    units: dict[str, str] = {}
    for kind in SIGNALS:
        h = head.get(f"{kind}_unit")
        stated = parse_unit(kind, h.value, file=path, line=h.line) if h else None
        if given[kind] is not None:
            units[kind] = parse_unit(kind, given[kind])
            if stated and stated != units[kind]:
                notes.put("unit_overrides", kind, f"{stated} -> {units[kind]}")
        elif stated:
            units[kind] = stated
        elif kind != "mag" or any_mag:
            raise FormatError(f"the {kind} unit is not stated", file=path, line=hline,
                              expected=f"a line '# {kind}_unit: {_HINT[kind]}' before the "
                                       "header",
                              fix=f"add '# {kind}_unit: <unit>' to the file or pass "
                                  f"--{kind}-unit")
        else:
            units[kind] = "uT"
    scale = 1.0
    h = head.get("time_unit")
    if h is not None:
        scale = TIME_UNITS.get(h.value.strip().lower())
        if scale is None:
            raise FormatError(f"unknown time unit {h.value!r}", file=path, line=h.line,
                              expected=" or ".join(TIME_UNITS), fix="write e.g. # time_unit: ms")
    sensors = list(groups)
    use = [t_col]
    for s in sensors:
        for sig in SIGNALS:
            if sig in groups[s]:
                use += [groups[s][sig][a] for a in _AXES]
    data, lines = parse_rows(cur, delimiter=d, ncols=len(cols), usecols=use, file=path,
                             header_line=hline, fix="write the samples below the header",
                             comment="#")
    times = data[:, 0] * scale
    check_times(times, file=path, lines=lines)
    N, S = data.shape[0], len(sensors)
    arr = {sig: np.full((N, S, 3), np.nan) for sig in SIGNALS}
    k = 1
    for j, s in enumerate(sensors):
        for sig in SIGNALS:
            if sig in groups[s]:
                arr[sig][:, j] = data[:, k:k + 3]
                k += 3
    notes.set(header={key: v.value for key, v in head.items()})
    return RawRecording(times=times, sensors=sensors, acc=arr["acc"], gyr=arr["gyr"],
                        mag=arr["mag"], units=units, source=str(path), report=notes.build())


def write_raw_csv(raw: RawRecording, path) -> Path:
    """Write ``raw`` in the native raw CSV layout, in its own units (NaN as empty cells);
    magnetometer columns only for sensors that have samples."""
    path = Path(path)
    cols = ["time"]
    blocks = [raw.times[:, None]]
    for j, s in enumerate(raw.sensors):
        for sig in SIGNALS:
            if sig == "mag" and not raw.has_mag[j]:
                continue
            cols += [f"{s}.{sig}_{a}" for a in _AXES]
            blocks.append(getattr(raw, sig)[:, j])
    data = np.concatenate(blocks, axis=1)
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", fmt="%.10g")
    body = buf.getvalue().replace("nan", "")
    with atomic_open(path) as f:
        for kind in SIGNALS:
            f.write(f"# {kind}_unit: {raw.units[kind]}\n")
        f.write(",".join(cols) + "\n")
        f.write(body)
    return path


REGISTRY.add_reader("csv", read_raw_csv, holds="raw",
                    sniff=lambda head, path: all(c in head.lower() for c in (".gyr_x", ".acc_x")),
                    options=("acc_unit", "gyr_unit", "mag_unit"),
                    describe="native raw CSV (time,<sensor>.acc_x,...,<sensor>.gyr_x,...)")
