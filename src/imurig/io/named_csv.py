"""Tables of named columns, one header line then numbers: what device apps export (x-IMU3's
logged CSV files, Sensor Logger, phyphox). The columns a reader needs are found by their header
names (case and surrounding quotes ignored); the delimiter is sniffed (comma, tab, semicolon),
and a decimal comma (phyphox's "semicolon, decimal comma" export) is read as a point."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..reports import ReportBuilder
from .table import Cursor, parse_block, read_text, sniff_delimiter, split_cells

_DECIMAL_COMMA = re.compile(r"\d,\d")


def _norm(name: str) -> str:
    return " ".join(name.lower().replace("_", " ").split())


def read_named_csv(path, notes: ReportBuilder, columns: dict[str, tuple[str, ...]], *,
                   required=(), what: str, fix: str) -> tuple[dict[str, np.ndarray],
                                                              np.ndarray]:
    """``{key: values (N,)}`` of the columns named in ``columns`` (key -> accepted header
    names; a key whose names are all missing is left out, unless it is ``required``: then the
    file is refused) and the file line of each row. ``what`` names the file's kind in the
    errors, ``fix`` says what to export instead."""
    path = Path(path)
    cur = Cursor(read_text(path, notes))
    header = cur.next()
    while header is not None and not header.strip():
        header = cur.next()
    if header is None:
        raise FormatError(f"empty {what}", file=path, fix=fix)
    hline = cur.line
    d = sniff_delimiter(header, cur.peek(3))
    cells = [_norm(c) for c in split_cells(header, d)]
    pos = {}
    for key, names in columns.items():
        for n in names:
            if _norm(n) in cells:
                pos[key] = cells.index(_norm(n))
                break
    lack = [k for k in required if k not in pos]
    if lack:
        want = ", ".join(columns[k][0] for k in lack)
        raise FormatError(f"the {what} has no {want} column", file=path, line=hline,
                          expected=", ".join(columns[k][0] for k in columns),
                          fix=fix)
    body, first = cur.rest()
    if d in ";\t" and _DECIMAL_COMMA.search(body[:4096]):
        body = body.replace(",", ".")  # a decimal comma: the delimiter is not a comma
    keys = list(pos)
    data, lines = parse_block(body, first, delimiter=d, ncols=len(cells),
                              usecols=[pos[k] for k in keys], file=path)
    if data.shape[0] == 0:
        raise FormatError(f"the {what} has a header but no data rows", file=path, line=hline,
                          fix=fix)
    return {k: data[:, i] for i, k in enumerate(keys)}, lines


def hold_onto(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``values`` (n, k) sampled at ``t_src`` (n,), increasing, carried onto the times ``t``
    (m,) by linear interpolation; NaN outside ``t_src``'s span (a signal logged at another
    rate than the one whose times are kept)."""
    out = np.full((t.size, values.shape[1]), np.nan)
    if t_src.size == 0:
        return out
    inside = (t >= t_src[0]) & (t <= t_src[-1])
    for k in range(values.shape[1]):
        out[inside, k] = np.interp(t[inside], t_src, values[:, k])
    return out
