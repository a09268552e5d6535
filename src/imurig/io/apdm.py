"""APDM (Opal / Motion Studio) CSV exports, the old layout and ``Format=7``.

Old layout::

    Test Name:,Pendulum Test 01
    Sample Rate:,128,Hz
    Time,Static/Acceleration/X,...,Static/Orientation/Scalar,Static/Orientation/X,...
    s,m/s^2,...                                  (units)
    0.0074,0.10,...

``Format=7``: three header lines, sensor labels over their column groups (each group opened
by the device's case id), quantity names (``Accelerometer``, ..., ``Orientation``) and
components (``X, Y, Z``; ``S, X, Y, Z`` for the orientation), then rows whose ``Time`` is in
microseconds (since the epoch; the times returned start at 0, ``report.time_origin_us``
keeps the first).

Orientation ``q_GS`` is ``Orientation/Scalar,X,Y,Z`` (``S,X,Y,Z``), w first. Earth frame:
x magnetic north, y west, z up (``xsens-nwu``): on the fixtures, the magnetometer turned into
G points north along +x with no west part and the accelerometer up along +z; both are
checked on every file. Sensor labels name the sensor; labels of body locations assign bones
(:data:`LOCATION_TO_BONE`: ``Lumbar`` -> hips, ``Right Ankle`` -> rightLowerLeg, since Opals
at the "ankle" are worn on the distal shank, ``Left Wrist`` -> leftLowerArm, ...).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ReportBuilder
from ..validate import (
    check_earth_frame,
    check_north,
    check_times,
    check_unique,
    clean_quaternions,
    warn,
)
from .table import TIME_UNITS, Cursor, component_columns, parse_rows, read_text

FRAME = "xsens-nwu"
_SIDED = {"thigh": "UpperLeg", "upper leg": "UpperLeg", "shank": "LowerLeg",
          "lower leg": "LowerLeg", "ankle": "LowerLeg", "foot": "Foot", "upper arm": "UpperArm",
          "forearm": "LowerArm", "lower arm": "LowerArm", "wrist": "LowerArm", "hand": "Hand",
          "shoulder": "Shoulder"}
#: APDM sensor location label (lower case) -> canonical humanoid bone.
LOCATION_TO_BONE: dict[str, str] = {
    "lumbar": "hips", "sacrum": "hips", "pelvis": "hips", "sternum": "chest",
    "chest": "chest", "torso": "chest", "head": "head", "neck": "neck",
    **{f"{side} {k}": side + v for k, v in _SIDED.items() for side in ("left", "right")},
}


def looks_like_apdm(first_line: str) -> bool:
    """True for the first line of an APDM CSV export."""
    s = first_line.lstrip().lower()
    return s.startswith("format=") or s.startswith("test name:") or s.startswith(
        "sample rate:")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.split(",")]


def _format7_names(labels: list[str], quantities: list[str], comps: list[str]) -> list[str]:
    """Column names ``<sensor>/<quantity>/<component>`` from the three Format=7 lines."""
    n = max(len(labels), len(quantities), len(comps))
    labels, quantities, comps = (x + [""] * (n - len(x)) for x in (labels, quantities, comps))
    starts = [c for c in range(1, n) if re.fullmatch(r"\d+", labels[c])]
    sensor = [""] * n
    for k, s in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else n
        name = next((labels[c] for c in range(s + 1, end) if labels[c]), labels[s])
        for c in range(s, end):
            sensor[c] = name
    names, q = [quantities[0] or "Time"], ""
    for c in range(1, n):
        q = quantities[c] or q
        names.append(f"{sensor[c]}/{q}/{comps[c]}" if comps[c] else f"{sensor[c]}/{q}")
    return names


def read_apdm(path) -> Recording:
    """Read an APDM CSV export (module docstring) into a :class:`Recording`.

    ``q_GS`` (N, S, 4) w-first in ``xsens-nwu`` (x north, y west, z up); one sensor per label.
    """
    path = Path(path)
    notes = ReportBuilder(format="apdm")
    cur = Cursor(read_text(path, notes))
    first = cur.next() or ""
    head: dict[str, tuple[str, int]] = {}
    if first.lstrip().lower().startswith("format="):
        notes.set(format="apdm-format" + first.split(",")[0].partition("=")[2].strip())
        labels = _cells(first)
        quantities, comps = _cells(cur.next() or ""), _cells(cur.next() or "")
        hline = cur.line
        cols = _format7_names(labels, quantities, comps)
        scale, unit = 1e-6, "us"
    else:
        line = first
        while line is not None and _cells(line)[0].endswith(":"):
            c = _cells(line)
            head[c[0][:-1].lower()] = (" ".join(x for x in c[1:] if x), cur.line)
            line = cur.next()
        if line is None:
            raise FormatError("no column labels after the header lines", file=path,
                              expected="Time,<Sensor>/Orientation/Scalar,...",
                              fix="export the data rows too")
        hline = cur.line
        cols = _cells(line)
        scale, unit = 1.0, "s"
        units = cur.peek(1)
        if units and not re.match(r"\s*[-+.\d]", _cells(units[0])[0] or "0"):
            cur.next()
            unit = _cells(units[0])[0].lower() or "s"
            scale = TIME_UNITS.get(unit.replace("µ", "u"))
            if scale is None:
                raise FormatError(f"unknown time unit {unit!r}", file=path, line=cur.line,
                                  expected="s, ms or us", fix="export the time in seconds")
    if not cols or cols[0].lower() != "time":
        raise FormatError(f"first column is {cols[0] if cols else ''!r}, not 'Time'",
                          file=path, line=hline, expected="Time,<Sensor>/<Quantity>/<X>,...",
                          fix="is this an APDM CSV export?")
    found = component_columns(cols, file=path, line=hline, skip=(0,))
    if not found.groups:
        raise FormatError("no orientation columns", file=path, line=hline,
                          expected="<Sensor>/Orientation/Scalar,X,Y,Z (or S,X,Y,Z)",
                          fix="export orientation from APDM's software")
    sensors = list(found.groups)
    check_unique(sensors, file=path, line=hline)
    pos = {c: i for i, c in enumerate(cols)}
    vec_cols: dict[tuple[str, str], list[int]] = {}  # (sensor, acc|mag) -> 3 columns
    for s in sensors:
        for kind, names in (("acc", ("Acceleration", "Accelerometer")),
                            ("mag", ("Magnetic Field", "Magnetometer"))):
            for n in names:
                idx = [pos[f"{s}/{n}/{a}"] for a in "XYZ" if f"{s}/{n}/{a}" in pos]
                if len(idx) == 3:
                    vec_cols[s, kind] = idx
                    break
    usecols = [0] + [c for s in sensors for c in found.groups[s]] + [
        c for idx in vec_cols.values() for c in idx]
    data, lines = parse_rows(cur, delimiter=",", ncols=len(cols), usecols=usecols, file=path,
                             header_line=hline, fix="export a recording with samples")
    raw_t = data[:, 0]
    check_times(raw_t, file=path, lines=lines)
    times = (raw_t - raw_t[0]) * scale if unit == "us" else raw_t * scale
    if unit == "us":
        notes.set(time_origin_us=float(raw_t[0]))
    S = len(sensors)
    q = clean_quaternions(data[:, 1:1 + 4 * S].reshape(-1, S, 4), sensors, file=path,
                          lines=lines, notes=notes)
    at = 1 + 4 * S
    vec = {key: data[:, at + 3 * i:at + 3 * i + 3] for i, key in enumerate(vec_cols)}
    for k, s in enumerate(sensors):
        check_earth_frame(q[:, k], FRAME, s, file=path, notes=notes,
                          acc_S=vec.get((s, "acc")), mag_S=vec.get((s, "mag")),
                          stated="assumed")
    check_north(notes)
    notes.set(rate_source=f"Time column ({unit})")
    if "sample rate" in head:
        value, line = head["sample rate"]
        m = re.match(r"\s*(\d+(?:\.\d*)?)", value)
        if m and times.size > 1:
            actual = (times.size - 1) / (times[-1] - times[0])
            if np.isclose(actual, float(m.group(1)), rtol=0.01):
                notes.set(rate_source=f"Time column ({unit}); 'Sample Rate: {value}' agrees")
            else:
                warn(notes, f"{path}:{line}: 'Sample Rate: {value}' but the Time column "
                           f"steps at {actual:.4g} Hz; the Time column is used")
    notes.set(frame_source="APDM earth frame (x north, y west, z up)")
    notes.set(header={k: v for k, (v, _) in head.items()})
    bones = {s: LOCATION_TO_BONE[s.lower()] for s in sensors if s.lower() in LOCATION_TO_BONE}
    return Recording(times=times, sensors=sensors, q_GS=q, frame=FRAME, bones=bones,
                     source=str(path), report=notes.build())


REGISTRY.add_reader("apdm", read_apdm, holds="orientations",
                    extensions=(".csv", ".tsv", ".txt"),
                    sniff=lambda head, path: looks_like_apdm(head.split("\n", 1)[0]),
                    describe="APDM .csv exports")
