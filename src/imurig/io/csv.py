"""Native CSV: recordings in, animations out.

Recording layout::

    # frame: xsens-nwu            (optional comment lines "# key: value")
    time,hips.w,hips.x,hips.y,hips.z,rightUpperArm.w,...
    0.00,1,0,0,0,...

Time in seconds; one ``.w .x .y .z`` group per sensor (any order of groups, the four
components in any order); empty cells or ``nan`` are missing samples.

Animation layout: ``# frame: <name>``, ``# joints: ...`` comments, then
``time,root.px,root.py,root.pz,<joint>.w,<joint>.x,<joint>.y,<joint>.z,...`` with local
rotations ``q_PJ``.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..recording import Recording

_COMPONENTS = ("w", "x", "y", "z")
_EMPTY = re.compile(r"(?<=,)(?=,|\r?$)|^(?=,)", re.MULTILINE)


def _header(lines, path):
    meta: dict[str, str] = {}
    for i, line in enumerate(lines):
        s = line.strip()
        if not s:
            continue
        if s.startswith("#"):
            key, sep, value = s[1:].partition(":")
            if sep:
                meta[key.strip().lower()] = value.strip()
            continue
        return i, meta
    raise FormatError("no header line found", file=path,
                      expected="time,<sensor>.w,<sensor>.x,<sensor>.y,<sensor>.z,...",
                      fix="add the header line (see docs/formats.md)")


def _parse_columns(cols, path, line):
    if not cols or cols[0].strip().lower() not in ("time", "t", "time_s"):
        raise FormatError(f"first column is {cols[0]!r}, not 'time'", file=path, line=line,
                          expected="time,<sensor>.w,<sensor>.x,<sensor>.y,<sensor>.z,...",
                          fix="make the first column the time in seconds, named 'time'")
    groups: dict[str, dict[str, int]] = {}
    for c, name in enumerate(cols[1:], start=1):
        sensor, dot, comp = name.strip().rpartition(".")
        comp = comp.lower()
        if not dot or not sensor or comp not in _COMPONENTS:
            raise FormatError(f"column {c + 1} is named {name!r}", file=path, line=line,
                              expected="<sensor>.w, <sensor>.x, <sensor>.y or <sensor>.z",
                              fix="name every quaternion column <sensor>.<component>")
        g = groups.setdefault(sensor, {})
        if comp in g:
            raise FormatError(f"column {name!r} appears twice", file=path, line=line,
                              fix="give each sensor one column per component")
        g[comp] = c
    for sensor, g in groups.items():
        lack = [k for k in _COMPONENTS if k not in g]
        if lack:
            raise FormatError(f"sensor {sensor!r} lacks the column(s) "
                              + ", ".join(f"{sensor}.{k}" for k in lack),
                              file=path, line=line, expected="all of .w .x .y .z per sensor",
                              fix="add the missing component columns")
    if not groups:
        raise FormatError("the header names no sensor", file=path, line=line,
                          expected="time,<sensor>.w,<sensor>.x,<sensor>.y,<sensor>.z,...",
                          fix="add one .w .x .y .z column group per sensor")
    return groups


def _bad_row(body_lines, first_line, ncols, path):
    for k, line in enumerate(body_lines):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = line.split(",")
        if len(cells) != ncols:
            raise FormatError(f"row has {len(cells)} cells, the header has {ncols}",
                              file=path, line=first_line + k,
                              fix="make every row as long as the header")
        for c, cell in enumerate(cells):
            s = cell.strip()
            if s == "":
                continue
            try:
                float(s)
            except ValueError:
                raise FormatError(f"cell {c + 1} is {s!r}, not a number", file=path,
                                  line=first_line + k,
                                  fix="write numbers; leave the cell empty for a missing "
                                      "sample") from None


def read_recording_csv(path) -> Recording:
    """Read the native CSV recording layout (module docstring) into a :class:`Recording`.

    Quaternions are normalised; a quaternion whose norm is far from 1 (< 0.5 or > 1.5) means
    a wrong column and raises :class:`FormatError` with the row.
    """
    path = Path(path)
    text = path.read_text(encoding="utf-8-sig")
    lines = text.splitlines()
    h, meta = _header(lines, path)
    cols = [c.strip() for c in lines[h].split(",")]
    groups = _parse_columns(cols, path, h + 1)
    body_lines = lines[h + 1:]
    body = "\n".join(ln for ln in body_lines if ln.strip() and not ln.lstrip().startswith("#"))
    try:
        data = np.loadtxt(io.StringIO(_EMPTY.sub("nan", body)), delimiter=",", ndmin=2)
    except ValueError:
        _bad_row(body_lines, h + 2, len(cols), path)
        raise
    if data.size == 0:
        raise FormatError("the file has a header but no data rows", file=path,
                          fix="record some samples")
    if data.shape[1] != len(cols):
        _bad_row(body_lines, h + 2, len(cols), path)
    times = data[:, 0]
    if not np.all(np.isfinite(times)):
        row = int(np.nonzero(~np.isfinite(times))[0][0])
        raise FormatError("a time cell is empty", file=path, line=h + 2 + row,
                          fix="every row needs a time")
    back = np.nonzero(np.diff(times) <= 0)[0]
    if back.size:
        raise FormatError(f"time does not increase ({times[back[0]]} then "
                          f"{times[back[0] + 1]})", file=path, line=h + 3 + int(back[0]),
                          fix="sort the rows by time and remove duplicates")
    sensors = list(groups)
    idx = np.array([[groups[s][k] for k in _COMPONENTS] for s in sensors])
    q = data[:, idx]  # (N, S, 4)
    q[~np.all(np.isfinite(q), axis=-1)] = np.nan
    n = np.linalg.norm(q, axis=-1)
    bad = np.isfinite(n) & ((n < 0.5) | (n > 1.5))
    if np.any(bad):
        r, s = map(int, np.argwhere(bad)[0])
        raise FormatError(f"sensor {sensors[s]!r} has a quaternion of norm {n[r, s]:.3g}",
                          file=path, line=h + 2 + r,
                          expected="unit quaternions w,x,y,z",
                          fix="check the column names and order (w first)")
    q = q / n[..., None]
    return Recording(times=times, sensors=sensors, q_GS=q,
                     frame=meta.get("frame", "xsens-nwu"), source=str(path),
                     meta={"header": meta, "frame_stated": "frame" in meta})


def write_recording_csv(rec: Recording, path) -> Path:
    """Write a :class:`Recording` in the native CSV layout (NaN as empty cells)."""
    path = Path(path)
    cols = ["time"] + [f"{s}.{k}" for s in rec.sensors for k in _COMPONENTS]
    data = np.concatenate((rec.times[:, None], rec.q_GS.reshape(rec.n_frames, -1)), axis=1)
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", fmt="%.9g")
    body = buf.getvalue().replace("nan", "")
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(f"# frame: {rec.frame}\n")
        f.write(",".join(cols) + "\n")
        f.write(body)
    return path


def write_animation_csv(anim, path) -> Path:
    """Write local rotations ``q_PJ`` per joint and the root translation, one row per frame."""
    path = Path(path)
    sk = anim.skeleton
    root = sk.names[int(np.nonzero(sk.parents < 0)[0][0])]
    cols = ["time", f"{root}.px", f"{root}.py", f"{root}.pz"]
    cols += [f"{n}.{k}" for n in sk.names for k in _COMPONENTS]
    data = np.concatenate((anim.times[:, None], anim.root_translation,
                           anim.local.reshape(anim.n_frames, -1)), axis=1)
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(f"# frame: {sk.frame}\n# rig: {sk.name}\n")
        f.write("# rotations: local q_PJ (w,x,y,z) of each joint relative to its parent\n")
        f.write(",".join(cols) + "\n")
        np.savetxt(f, data, delimiter=",", fmt="%.9g")
    return path


def read_animation_csv(path, skeleton):
    """Read :func:`write_animation_csv` output back onto ``skeleton`` (same joint names)."""
    from ..animation import Animation

    path = Path(path)
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    h, meta = _header(lines, path)
    cols = lines[h].split(",")
    data = np.loadtxt(io.StringIO("\n".join(lines[h + 1:])), delimiter=",", ndmin=2)
    pos = {c: i for i, c in enumerate(cols)}
    try:
        idx = np.array([[pos[f"{n}.{k}"] for k in _COMPONENTS] for n in skeleton.names])
    except KeyError as e:
        raise FormatError(f"column {e.args[0]!r} missing", file=path, line=h + 1,
                          fix="read the file onto the rig it was written for") from None
    return Animation(skeleton=skeleton, times=data[:, 0], local=data[:, idx],
                     root_translation=data[:, 1:4])
