"""Native CSV: recordings in, animations out.

Recording layout::

    # frame: xsens-nwu            (optional comment lines "# key: value")
    time,hips.w,hips.x,hips.y,hips.z,rightUpperArm.w,...
    0.00,1,0,0,0,...

Time in seconds; one ``.w .x .y .z`` group per sensor (any order of groups, the four
components in any order); empty cells or ``nan`` are missing samples.

Animation layout: ``# frame: <name>``, ``# rig: <name>``, ``# frames: <rows>`` (a file cut
short is refused), ``# driven: <bone>,...`` (the bones the sensors drove, when known)
comments, then ``time,root.px,root.py,root.pz,<joint>.w,<joint>.x,<joint>.y,<joint>.z,...``
with local rotations ``q_PJ``.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ClipReport, ReportBuilder
from .atomic import atomic_open

_COMPONENTS = ("w", "x", "y", "z")


def _formats(ncols: int) -> list[str]:
    """Time to the nanosecond in fixed point (``%g`` would round a Unix time stamp such as
    1.7e9 s to whole seconds and merge rows), values to 9 significant digits."""
    return ["%.9f"] + ["%.9g"] * (ncols - 1)


def read_recording_csv(path) -> Recording:
    """Read the native CSV recording layout (module docstring) into a :class:`Recording`.

    ``q_GS`` (N, S, 4) w-first in the ``# frame:`` line's frame (default ``xsens-nwu``).
    Quaternions are normalised (with a warning when a norm is off 1 by more than 1e-3); a
    norm far from 1 (< 0.5 or > 1.5) means a wrong column and raises :class:`FormatError`
    with the row. Parsing and validation are :func:`imurig.io.table.read_table`'s.
    """
    from .table import read_table

    return read_table(path, strict=True)


def write_recording_csv(rec: Recording, path, *, comments: dict | None = None) -> Path:
    """Write a :class:`Recording` in the native CSV layout (NaN as empty cells), atomically;
    ``comments`` become ``# key: value`` lines after the frame line."""
    path = Path(path)
    cols = ["time"] + [f"{s}.{k}" for s in rec.sensors for k in _COMPONENTS]
    data = np.concatenate((rec.times[:, None], rec.q_GS.reshape(rec.n_frames, -1)), axis=1)
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", fmt=_formats(data.shape[1]))
    body = buf.getvalue().replace("nan", "")
    with atomic_open(path) as f:
        f.write(f"# frame: {rec.frame}\n")
        f.write("".join(f"# {k}: {v}\n" for k, v in (comments or {}).items()))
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
    with atomic_open(path) as f:
        f.write(f"# frame: {sk.frame}\n# rig: {sk.name}\n# frames: {anim.n_frames}\n")
        if anim.driven_bones is not None:
            f.write(f"# driven: {','.join(anim.driven_bones)}\n")
        f.write("# rotations: local q_PJ (w,x,y,z) of each joint relative to its parent\n")
        f.write(",".join(cols) + "\n")
        np.savetxt(f, data, delimiter=",", fmt=_formats(data.shape[1]))
    return path


def read_animation_csv(path, skeleton):
    """Read :func:`write_animation_csv` output back onto ``skeleton`` (same joint names)."""
    from ..animation import Animation
    from ..validate import check_times
    from .table import Cursor, comment_header, parse_block, read_text

    path = Path(path)
    cur = Cursor(read_text(path, ReportBuilder()))
    meta, header = comment_header(cur, prefixes=("#",))
    if header is None:
        raise FormatError("no header line found", file=path,
                          expected="time,<root>.px,<root>.py,<root>.pz,<joint>.w,...",
                          fix="read a file written by imurig (write_animation_csv)")
    hline = cur.line
    cols = [c.strip() for c in header.split(",")]
    pos = {c: i for i, c in enumerate(cols)}
    try:
        idx = np.array([[pos[f"{n}.{k}"] for k in _COMPONENTS] for n in skeleton.names])
    except KeyError as e:
        raise FormatError(f"column {e.args[0]!r} missing", file=path, line=hline,
                          fix="read the file onto the rig it was written for") from None
    body, first = cur.rest()
    data, lines = parse_block(body, first, delimiter=",", ncols=len(cols),
                              usecols=range(len(cols)), file=path)
    declared = meta.get("frames")
    if declared is not None and declared.value != str(data.shape[0]):
        raise FormatError(f"'# frames: {declared.value}' but {data.shape[0]} rows follow",
                          file=path, line=declared.line,
                          expected=f"{declared.value} data rows",
                          fix="the file is truncated or was edited: write it again")
    bad = ~np.all(np.isfinite(data), axis=1)
    if np.any(bad):
        raise FormatError("an empty or non-finite cell", file=path,
                          line=int(lines[np.argmax(bad)]), expected="a number in every cell",
                          fix="read a file written by imurig (write_animation_csv)")
    check_times(data[:, 0], file=path, lines=lines)
    local = data[:, idx]
    off = np.abs(np.linalg.norm(local, axis=-1) - 1.0).max(axis=1, initial=0.0)
    if np.any(off > 1e-3):
        raise FormatError("a rotation is not a unit quaternion", file=path,
                          line=int(lines[np.argmax(off > 1e-3)]),
                          expected="w,x,y,z of norm 1 for every joint",
                          fix="read a file written by imurig (write_animation_csv)")
    driven = meta.get("driven")
    report = ClipReport(source=str(path), driven_bones=None if driven is None else [
        b for b in (s.strip() for s in driven.value.split(",")) if b])
    return Animation(skeleton=skeleton, times=data[:, 0], local=local,
                     root_translation=data[:, 1:4], report=report)


REGISTRY.add_writer("csv", write_animation_csv, extensions=(".csv",), describe="animation CSV")
