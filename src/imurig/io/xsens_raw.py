"""Raw signals from Xsens MT Manager text exports (``Acc_*``, ``Gyr_*``, ``Mag_*`` columns).

The same files :mod:`imurig.io.xsens` reads orientations from; here only the raw columns are
read: ``Acc_X..Z`` (m/s²), ``Gyr_X..Z`` (rad/s) and, when exported, ``Mag_X..Z`` (arbitrary
units: MT Manager normalises the field to 1 at the place of calibration), all in the sensor's
axes. MT Manager states no units in the file; these are its documented export units
(override with ``--acc-unit`` etc. if the export settings were changed).

Header, delimiter, time base and file handling are :mod:`imurig.io.xsens`'s: ``//`` header
lines, delimiter detected, sample index from ``PacketCounter`` (unwrapped) or
``SampleTimeFine``, rate from ``// Update Rate:`` / ``SampleTimeFine`` / ``rate=``; several
files (one per sensor, a folder, a glob) are aligned on the sample index and trimmed to the
span all cover, samples a sensor lacks inside it are NaN.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..raw import RawRecording
from ..reports import ReadReport
from .table import parse_rows, sorted_union
from .xsens import expand, holds_raw, open_export, sensor_id_of, time_base

UNITS = {"acc": "m/s2", "gyr": "rad/s", "mag": "a.u."}
_GROUPS = {"acc": "Acc", "gyr": "Gyr", "mag": "Mag"}


def _group(cols, prefix):
    pos = {c.lower(): i for i, c in enumerate(cols)}
    got = [pos.get(f"{prefix}_{a}".lower()) for a in "XYZ"]
    if all(g is None for g in got):
        return None
    if any(g is None for g in got):
        return "partial"
    return got


def read_xsens_raw_file(path, *, rate: float | None = None) -> dict:
    """One export's raw columns: ``{"sensor", "index" (n,), "rate", "acc", "gyr", "mag"
    (n, 3, NaN when absent), "lines", "index_kind", "rate_source", "notes"}``."""
    path = Path(path)
    notes, cur, head, d, cols, hline = open_export(path,
                                                  "PacketCounter<TAB>...<TAB>Acc_X...Gyr_X...")
    groups = {k: _group(cols, p) for k, p in _GROUPS.items()}
    for k, g in groups.items():
        if g == "partial":
            raise FormatError(f"the {_GROUPS[k]}_X/Y/Z columns are incomplete", file=path,
                              line=hline, fix=f"export all three {_GROUPS[k]} axes")
    for k in ("acc", "gyr"):
        if groups[k] is None:
            raise FormatError(f"no {_GROUPS[k]}_X/Y/Z columns: no raw signals to fuse",
                              file=path, line=hline,
                              expected="Acc_X, Acc_Y, Acc_Z, Gyr_X, Gyr_Y, Gyr_Z (and Mag_*)",
                              fix="export 'Acceleration' and 'Rate of turn' (and "
                                  "'Magnetic field') in MT Manager, or read the orientation "
                                  "with `imurig retarget` directly")
    extra = {name: c for name in ("PacketCounter", "SampleTimeFine")
             if (c := next((i for i, n in enumerate(cols) if n.lower() == name.lower()),
                           None)) is not None}
    use = groups["acc"] + groups["gyr"] + (groups["mag"] or []) + list(extra.values())
    data, lines = parse_rows(cur, delimiter=d, ncols=len(cols), usecols=use, file=path,
                             header_line=hline, fix="export a recording with samples")
    k = 6 + (3 if groups["mag"] else 0)
    col = {name: data[:, k + i] for i, name in enumerate(extra)}
    index, kind, rate, rate_source = time_base(col, rate, head, path, lines, notes)
    sensor = head["deviceid"].value.upper() if head.get("deviceid") and \
        head["deviceid"].value else sensor_id_of(path)[0]
    mag = data[:, 6:9] if groups["mag"] else np.full((data.shape[0], 3), np.nan)
    notes.set(header={key: v.value for key, v in head.items()})
    return {"sensor": sensor, "path": path, "index": index, "rate": rate, "acc": data[:, 0:3],
            "gyr": data[:, 3:6], "mag": mag, "lines": lines, "index_kind": kind,
            "rate_source": rate_source, "notes": notes}


def read_xsens_raw(paths, *, rate: float | None = None) -> RawRecording:
    """Raw signals of MT Manager exports (module docstring) as one :class:`RawRecording`:
    sensors named by device id, times from the shared sample index (first common sample at
    0 s), units ``m/s2``, ``rad/s``, ``a.u.``."""
    files = expand(paths)
    parts = [read_xsens_raw_file(f, rate=rate) for f in files]
    sensors = [p["sensor"] for p in parts]
    dup = [s for s in sensors if sensors.count(s) > 1]
    if dup:
        raise FormatError(f"sensor id {dup[0]!r} appears twice", file=parts[-1]["path"],
                          fix="give each sensor's file once")
    r0 = parts[0]["rate"]
    for p in parts[1:]:
        if abs(p["rate"] - r0) > 1e-3 * r0:
            raise FormatError(f"sensors recorded at different rates: {r0:g} Hz and "
                              f"{p['rate']:g} Hz", file=p["path"],
                              fix="export all sensors of a trial at one rate")
    start = max(int(p["index"][0]) for p in parts)
    end = min(int(p["index"][-1]) for p in parts)
    if start > end:
        raise FormatError("the files do not overlap in time", file=parts[0]["path"],
                          fix="give files of one trial")
    grid = sorted_union([p["index"][(p["index"] >= start) & (p["index"] <= end)]
                         for p in parts])
    N, S = grid.size, len(parts)
    arr = {k: np.full((N, S, 3), np.nan) for k in ("acc", "gyr", "mag")}
    missing = {}
    for j, p in enumerate(parts):
        inside = (p["index"] >= start) & (p["index"] <= end)
        rows = np.searchsorted(grid, p["index"][inside])
        for k in arr:
            arr[k][rows, j] = p[k][inside]
        if N - int(inside.sum()):
            missing[p["sensor"]] = int(N - inside.sum())
    report = ReadReport(
        format="xsens-raw", files={p["sensor"]: str(p["path"]) for p in parts},
        rate_source=parts[0]["rate_source"], rate_given=rate is not None,
        aligned_on=parts[0]["index_kind"], index_start=start,
        units_source="MT Manager export units (m/s², rad/s, normalised field)",
        warnings=[w for p in parts for w in p["notes"].get("warnings", [])], missing=missing)
    src = parts[0]["path"] if S == 1 else parts[0]["path"].parent
    return RawRecording(times=(grid - start) / r0, sensors=sensors, acc=arr["acc"],
                        gyr=arr["gyr"], mag=arr["mag"], units=dict(UNITS), source=str(src),
                        report=report)


REGISTRY.add_reader("xsens", read_xsens_raw, holds="raw", folders=True, options=("rate",),
                    extensions=(".txt", ".csv", ".tsv"),
                    sniff=lambda head, path: holds_raw(head),
                    describe="Xsens MT Manager exports with Acc_X/Gyr_X columns")
