"""phyphox CSV exports: raw accelerometer (with g), gyroscope and magnetometer of one phone.

phyphox exports an experiment's data as CSV (comma, tab or semicolon separated; a decimal
point or, with semicolons, a decimal comma), one file per data set with a header row such as
``"Time (s)","Gyroscope x (rad/s)","Gyroscope y (rad/s)","Gyroscope z (rad/s)","Absolute (rad/s)"``
(the "Gyroscope" experiment), ``"Acceleration x (m/s^2)"``... ("Acceleration with g") and
``"Magnetic field x (µT)"``... ("Magnetometer"). The files of one phone are read from the
export folder (or listed); each signal is found by its column names, the unit from the
parentheses. "Linear Acceleration" (without g) cannot be fused and is refused. phyphox gives no
orientation: the signals are fused (``imurig fuse``, ``retarget --fuse``), the accelerometer
and magnetometer interpolated onto the gyroscope's times. phyphox reports the acceleration
with g as the applied force (a phone flat on a table reads about +9.81 m/s² on z) on Android
and iOS alike, the sign the fusion expects.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..raw import RawRecording, parse_unit
from ..reports import ReportBuilder
from ..validate import check_times
from .named_csv import hold_onto
from .table import Cursor, parse_block, read_text, sniff_delimiter, split_cells

_COL = re.compile(r"^(?P<what>.*?)\s*(?P<axis>[xyz])?\s*\((?P<unit>[^)]*)\)$")
SIGNALS = {"gyr": ("gyroscope",), "acc": ("acceleration",), "mag": ("magnetic field",)}
UNITS = {"rad/s": "rad/s", "deg/s": "deg/s", "°/s": "deg/s", "m/s^2": "m/s2", "m/s²": "m/s2",
         "m/s2": "m/s2", "µt": "uT", "μt": "uT", "ut": "uT", "g": "g",
         "âµt": "uT", "â°/s": "deg/s"}  # µ and ° of a file read as Latin-1 (not UTF-8)
FIX = ("export the phyphox experiment as CSV (Gyroscope, Acceleration with g, Magnetometer), "
       "and give the folder or its files")
_DECIMAL_COMMA = re.compile(r"\d,\d")


def _signals(path: Path, notes) -> dict[str, tuple[np.ndarray, np.ndarray, str]]:
    """``{signal: (times (n,), values (n, 3), unit)}`` of one phyphox CSV file."""
    cur = Cursor(read_text(path, notes))
    header = cur.next()
    if header is None or not header.strip():
        raise FormatError("empty phyphox export", file=path, fix=FIX)
    d = sniff_delimiter(header, cur.peek(3))
    cells = split_cells(header, d)
    time = next((i for i, c in enumerate(cells) if c.lower() in ("time (s)", "t (s)")), None)
    if time is None:
        raise FormatError('no "Time (s)" column: not a phyphox export', file=path, line=1,
                          fix=FIX)
    found: dict[str, dict[str, int]] = {}
    units: dict[str, str] = {}
    for i, c in enumerate(cells):
        m = _COL.match(c.strip())
        if not m or not m["axis"]:
            continue
        what = m["what"].lower()
        if "linear" in what:
            raise FormatError("linear acceleration (without g) cannot be fused", file=path,
                              line=1, fix="record phyphox's 'Acceleration with g' instead")
        for sig, words in SIGNALS.items():
            if any(w in what for w in words):
                found.setdefault(sig, {})[m["axis"]] = i
                units[sig] = parse_unit(sig, UNITS.get(m["unit"].strip().lower(),
                                                       m["unit"].strip()), file=path, line=1)
    body, first = cur.rest()
    if d in ";\t" and _DECIMAL_COMMA.search(body[:4096]):
        body = body.replace(",", ".")
    use = [time] + [found[s][a] for s in found if len(found[s]) == 3 for a in "xyz"]
    data, lines = parse_block(body, first, delimiter=d, ncols=len(cells), usecols=use,
                              file=path)
    if data.shape[0] == 0:
        raise FormatError("the phyphox export has a header but no data rows", file=path,
                          line=1, fix=FIX)
    keep = np.all(np.isfinite(data), axis=1)  # phyphox leaves the cells of a late start blank
    data, lines = data[keep], lines[keep]
    check_times(data[:, 0], file=path, lines=lines)
    out, k = {}, 1
    for s in found:
        if len(found[s]) == 3:
            out[s] = (data[:, 0], data[:, k:k + 3], units[s])
            k += 3
    return out


def read_phyphox(src) -> RawRecording:
    """One phone's phyphox CSV files (a folder, a file or a list) as a :class:`RawRecording`
    with one sensor, ``phone`` (named after the folder)."""
    items = [Path(p) for p in src] if isinstance(src, (list, tuple)) else [Path(src)]
    files = []
    for p in items:
        files += sorted(f for f in p.iterdir() if f.suffix.lower() == ".csv") if p.is_dir() \
            else [p]
    notes = ReportBuilder()
    sig: dict = {}
    where: dict[str, str] = {}
    for f in files:
        for s, v in _signals(f, notes).items():
            if s in sig:
                raise FormatError(f"two files hold the {s} signal ({where[s]} and {f})",
                                  file=f, fix="give the files of one recording")
            sig[s], where[s] = v, str(f)
    for need in ("gyr", "acc"):
        if need not in sig:
            raise FormatError(f"no {'gyroscope' if need == 'gyr' else 'acceleration'} "
                              "columns in the phyphox export", file=items[0],
                              expected='"Gyroscope x (rad/s)"..., "Acceleration x (m/s^2)"...',
                              fix=FIX)
    t, gyr, gu = sig["gyr"]
    acc = hold_onto(sig["acc"][0], sig["acc"][1], t)
    mag = hold_onto(sig["mag"][0], sig["mag"][1], t) if "mag" in sig else \
        np.full_like(gyr, np.nan)
    units = {"gyr": gu, "acc": sig["acc"][2], "mag": sig["mag"][2] if "mag" in sig else "uT"}
    name = items[0].name if items[0].is_dir() else items[0].parent.name or "phone"
    name = "".join(c for c in name if c.isprintable() and c not in ',"')[:64] or "phone"
    notes.set(format="phyphox", files=where, aligned_on="the gyroscope's time",
              units_source="phyphox column headers")
    return RawRecording(times=t - t[0], sensors=[name], acc=acc[:, None], gyr=gyr[:, None],
                        mag=mag[:, None], units=units, source=str(src), report=notes.build())


def sniff(head: str, path) -> bool:
    first = head.split("\n", 1)[0].replace('"', "")
    return first.startswith("Time (s)") and bool(
        re.search(r"(Gyroscope|Acceleration|Magnetic field) [xyz] \(", first))


REGISTRY.add_reader("phyphox", read_phyphox, holds="raw",
                    folders=True, own_folders=True, extensions=(".csv",),
                    sniff=sniff, describe="phyphox CSV exports (Gyroscope, Acceleration with "
                                          "g, Magnetometer)")
