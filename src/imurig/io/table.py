"""Text tables: the machinery every text reader shares, and the generic CSV/TSV reader.

Shared (used by :mod:`.xsens`, :mod:`.opensense`, :mod:`.apdm`, :mod:`.csv`):

* :func:`read_text` decodes a file (UTF-8 with or without BOM, UTF-16 with BOM, else
  Latin-1 with a warning) and normalises line ends;
* :class:`Cursor` walks the header lines; :func:`comment_header` reads ``# key: value`` /
  ``// key: value`` lines;
* :func:`sniff_delimiter` picks tab, comma, semicolon, ``|`` or space from the header line;
* :func:`parse_block` turns the data rows into a float array with numpy in one pass, empty
  cells as NaN, and names the line of the first bad row or cell when it cannot;
* :func:`component_columns` recognises quaternion columns by name.

Generic tables (:func:`read_table`): one row per instant; a time column (``time``, ``t``,
``timestamp``, optionally with a unit: ``time_ms``, ``Time (us)``, ``timestamp [s]``) or a
stated rate; and per sensor four quaternion columns, spelled ``<sensor><sep><component>``
with any separator of ``. _ / : - space``, an optional qualifier (``quat``, ``quaternion``,
``orientation``, ``rotation``, ``rot``, ``q``) and the component ``w x y z`` (or ``qw qx qy
qz``, ``scalar``/``s`` for w): ``hips.w``, ``hips_qw``, ``hips/Orientation/Scalar``,
``Right Ankle quat x``. Without a sensor part (``qw,qx,qy,qz``, ``w,x,y,z``) the file's stem
names the sensor. Numbered components (``q0..q3``, ``q1..q4``) do not say which one is w:
the order must be stated (``quat_order="wxyz"`` or ``"xyzw"``, ``--quat-order``, or a
``# quat_order: xyzw`` line). Other columns (accelerations, counters) are ignored.
Header comment lines ``# frame: enu``, ``# rate: 100``, ``# time_unit: ms``,
``# quat_order: wxyz`` state what the columns cannot.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import frames as fr
from ..errors import FormatError, ImuRigError
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ReportBuilder
from ..validate import (
    DEFAULT,
    Policy,
    check_memory,
    check_times,
    check_unique,
    clean_quaternions,
    regular_file,
    warn,
)

DELIMITERS = ("\t", ",", ";", "|", " ")
DELIMITER_NAMES = {"\t": "tab", ",": "comma", ";": "semicolon", "|": "bar", " ": "space"}
COMPONENTS = ("w", "x", "y", "z")
#: Memory a text table needs while it is read, per byte of the file: the bytes, the text, the
#: numbers and the recording (measured 3.2x for an orientation CSV; 5x leaves room).
TEXT_MEMORY_FACTOR = 5

# ---------------------------------------------------------------------------------------------
# decoding and header lines


def read_text(path, notes: ReportBuilder) -> str:
    """The file's text with ``\\n`` line ends. Raises :class:`FormatError` for unreadable or
    binary files; a file that is not UTF-8 is read as Latin-1 with a warning in ``notes``."""
    path = Path(path)
    st = regular_file(path)
    if st is not None:
        check_memory(st.st_size * TEXT_MEMORY_FACTOR, path, "a text table")
    try:
        raw = path.read_bytes()
    except MemoryError:
        raise FormatError(f"the file ({st.st_size / 1e9:.3g} GB) does not fit in memory",
                          file=path, fix="split the recording into shorter files") from None
    except FileNotFoundError:
        raise FormatError("file not found", file=path, fix="check the path") from None
    except IsADirectoryError:
        raise FormatError("is a folder, not a file", file=path,
                          fix="give a file, or a folder of Xsens exports") from None
    except OSError as e:
        raise FormatError(f"cannot read the file: {e.strerror}", file=path,
                          fix="check the path and its permissions") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            text = raw.decode("utf-16")
        except UnicodeDecodeError as e:
            raise FormatError(f"broken UTF-16 text at byte {e.start}", file=path,
                              fix="save the file as UTF-8 text") from None
    else:
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as e:
            line = raw.count(b"\n", 0, e.start) + 1
            text = raw.decode("latin-1")
            warn(notes, f"{path}:{line}: not UTF-8 text; read as Latin-1")
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    nul = text.find("\x00")
    if nul >= 0:
        raise FormatError("binary data (NUL bytes), not a text table", file=path,
                          line=text.count("\n", 0, nul) + 1,
                          fix="give the text export of the recording")
    return text


class Cursor:
    """Reads a text line by line from the top; :meth:`rest` is everything not yet read."""

    def __init__(self, text: str):
        self.text = text
        self.pos = 0
        self.line = 0  # number of the line last returned (1-based)

    def next(self) -> str | None:
        """The next line (without its newline), or None at the end."""
        if self.pos >= len(self.text):
            return None
        end = self.text.find("\n", self.pos)
        end = len(self.text) if end < 0 else end
        out = self.text[self.pos:end]
        self.pos = end + 1
        self.line += 1
        return out

    def peek(self, k: int) -> list[str]:
        """Up to ``k`` following non-blank lines, without consuming them."""
        out, pos = [], self.pos
        while len(out) < k and pos < len(self.text):
            end = self.text.find("\n", pos)
            end = len(self.text) if end < 0 else end
            if self.text[pos:end].strip():
                out.append(self.text[pos:end])
            pos = end + 1
        return out

    def rest(self) -> tuple[str, int]:
        """The unread text and the number of its first line. It is all read then: the cursor
        lets go of the text, so a large file is not held twice."""
        out, first = self.text[self.pos:], self.line + 1
        self.text, self.pos = "", 0
        return out, first


@dataclass
class HeaderValue:
    """A ``key: value`` header line: the value and its line number."""

    value: str
    line: int


def comment_header(cur: Cursor, prefixes=("#", "//")) -> tuple[dict[str, HeaderValue],
                                                                 str | None]:
    """Read comment lines (``# key: value``, ``// key: value``, ``# key = value``) up to the
    first other non-blank line, which is returned (the column header; None at the end).
    Keys are lower-cased with inner whitespace collapsed."""
    meta: dict[str, HeaderValue] = {}
    while (line := cur.next()) is not None:
        s = line.strip()
        if not s:
            continue
        p = next((p for p in prefixes if s.startswith(p)), None)
        if p is None:
            return meta, line
        body = s[len(p):]
        key, sep, value = body.partition(":")
        if not sep:
            key, sep, value = body.partition("=")
        if sep and key.strip():
            meta.setdefault(" ".join(key.lower().split()), HeaderValue(value.strip(), cur.line))
    return meta, None


def sniff_delimiter(header: str, rows: list[str]) -> str:
    """The delimiter of a table from its header line and a few data rows.

    Of tab, comma, semicolon and ``|``, the one the header holds most often and the rows as
    often (a trailing extra one allowed); failing that the most frequent one in the header;
    a space only when the header holds none of the others (column names may contain spaces).
    """
    counts = {d: header.count(d) for d in DELIMITERS[:-1]}
    ranked = sorted((d for d in counts if counts[d]), key=lambda d: -counts[d])
    for d in ranked:
        if all(r.count(d) in (counts[d], counts[d] + 1) for r in rows):
            return d
    if ranked:
        return ranked[0]
    return " " if header.strip().count(" ") else ","


def split_cells(line: str, delimiter: str) -> list[str]:
    """Header cells: split, stripped of blanks and quotes; a trailing empty cell (the header
    ends with a delimiter) is dropped."""
    parts = line.split() if delimiter == " " else line.split(delimiter)
    cells = [c.strip().strip('"').strip("'").strip() for c in parts]
    while len(cells) > 1 and not cells[-1]:
        cells.pop()
    return cells


# ---------------------------------------------------------------------------------------------
# numeric blocks


def parse_block(body: str, first_line: int, *, delimiter: str, ncols: int, usecols,
                file, comment: str | None = None, cells: str = "cells") -> tuple[np.ndarray,
                                                                                   np.ndarray]:
    """Parse data rows into floats.

    ``body`` the rows (``\\n``-separated) starting at file line ``first_line``; every row
    must have ``ncols`` cells (one trailing empty cell is tolerated); ``usecols`` the columns
    returned. Empty cells are NaN; blank lines and lines starting with ``comment`` are
    skipped. Returns ``data (N, len(usecols))`` and ``lines (N,)``, the file line of each row.
    Raises :class:`FormatError` naming the line of the first malformed row or cell.
    """
    usecols = [int(c) for c in usecols]
    end = len(body)  # the rows end before trailing newlines (found without copying the text)
    while end and body[end - 1] == "\n":
        end -= 1
    first_nl = body.find("\n")
    plain = end > 0 and body.find("\n\n", 0, end) < 0 and body[:max(first_nl, 0)].strip() \
        and not (comment and body.find(comment, 0, end) >= 0)
    d = delimiter
    if plain:
        lines = np.arange(first_line, first_line + body.count("\n", 0, end) + 1)
        text = body
        plain = body.count(d, 0, end) == lines.size * (ncols - 1)
    if not plain:  # blank, blank-looking or comment lines, or rows of another length
        text, lines = _rows(body, first_line, comment)
    if lines.size == 0:
        return np.empty((0, len(usecols))), lines
    if '"' in text:
        text = text.replace('"', "")
    if not plain and text.count(d) != lines.size * (ncols - 1):
        text, d = _fix_rows(text, lines, d, ncols, file, cells)
    data = _loadtxt(text, d, usecols, lines.size)
    if data is None:
        data = _loadtxt(_fill_empty(text, d), d, usecols, lines.size)
    if data is None:
        data = _parse_slowly(text, lines, d, usecols, file)
    return data, lines


def parse_rows(cur: Cursor, *, delimiter: str, ncols: int, usecols, file, header_line: int,
               fix: str, comment: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`parse_block` of everything after the header that ``cur`` has read, refusing a
    file with a header but no data rows (``fix`` says what to give instead)."""
    body, first = cur.rest()
    data, lines = parse_block(body, first, delimiter=delimiter, ncols=ncols, usecols=usecols,
                              file=file, comment=comment)
    if data.shape[0] == 0:
        raise FormatError("the file has a header but no data rows", file=file,
                          line=header_line, fix=fix)
    return data, lines


def _rows(body: str, first_line: int, comment: str | None) -> tuple[str, np.ndarray]:
    """The non-blank, non-comment rows of ``body`` and their line numbers."""
    rows = [(i, ln) for i, ln in enumerate(body.split("\n"), first_line)
            if ln.strip() and not (comment and ln.lstrip().startswith(comment))]
    return "\n".join(ln for _, ln in rows), np.array([i for i, _ in rows], dtype=np.int64)


#: Characters handed to one ``np.loadtxt`` call: its ``StringIO`` holds up to 4 bytes per
#: character and the parser its own buffers, so a large table is parsed in pieces of this
#: size into one preallocated array instead of through copies of the whole text.
CHUNK = 1 << 23


def _loadtxt(text: str, d: str, usecols, rows: int) -> np.ndarray | None:
    """The ``rows`` data rows of ``text`` as floats, or None when numpy cannot parse them."""
    out = np.empty((rows, len(usecols)))
    k, start, n = 0, 0, len(text)
    while start < n:
        stop = text.find("\n", min(start + CHUNK, n))
        stop = n if stop < 0 else stop
        piece = text[start:stop]
        start = stop + 1
        if not piece.strip():
            continue
        try:
            with np.errstate(all="ignore"):
                part = np.loadtxt(io.StringIO(piece), delimiter=d, usecols=usecols, ndmin=2,
                                  comments=None, dtype=np.float64)
        except (ValueError, OverflowError, TypeError, IndexError):
            return None
        del piece
        if k + part.shape[0] > rows or part.shape[1] != len(usecols):
            return None
        out[k:k + part.shape[0]] = part
        k += part.shape[0]
    return out if k == rows else None


def _fill_empty(text: str, d: str) -> str:
    """Write ``nan`` into empty cells (str.replace runs at memory speed; a regex would not)."""
    dd = d + d
    while dd in text:
        text = text.replace(dd, d + "nan" + d)
    text = text.replace("\n" + d, "\nnan" + d).replace(d + "\n", d + "nan\n")
    if text.startswith(d):
        text = "nan" + text
    if text.endswith(d):
        text += "nan"
    return text


def _fix_rows(text, lines, d, ncols, file, cells):
    """Rows whose cell count differs from the header: drop one trailing empty cell, or (for
    space-delimited tables aligned with runs of blanks) split on whitespace; otherwise raise."""
    rows = text.split("\n")
    if d == " " and all(len(r.split()) == ncols for r in rows):
        return "\n".join(" ".join(r.split()) for r in rows), " "
    out = []
    for r, line in zip(rows, lines, strict=True):
        n = r.count(d) + 1
        if n == ncols + 1 and r.endswith(d):
            r = r[:-1]
        elif n != ncols:
            raise FormatError(f"row has {n} {cells}, the header has {ncols}", file=file,
                              line=int(line), expected=f"{ncols} {cells} separated by "
                                                       f"{DELIMITER_NAMES[d]}s",
                              fix="make every row as long as the header (leave a cell empty "
                                  "for a missing value)")
        out.append(r)
    return "\n".join(out), d


def _parse_slowly(text, lines, d, usecols, file) -> np.ndarray:
    """Cell by cell: name the first cell that is not a number; numbers numpy's parser refuses
    but Python reads (``1_000``, Unicode digits) are accepted."""
    out = np.empty((lines.size, len(usecols)))
    for k, (r, line) in enumerate(zip(text.rstrip("\n").split("\n"), lines, strict=True)):
        cells = r.split(d)
        for j, c in enumerate(usecols):
            s = cells[c].strip() if c < len(cells) else ""
            if s == "":
                out[k, j] = np.nan
                continue
            try:
                out[k, j] = float(s)
            except ValueError:
                raise FormatError(f"cell {c + 1} is {s[:40]!r}, not a number", file=file,
                                  line=int(line), fix="write numbers; leave the cell empty "
                                                      "for a missing sample") from None
    return out


# ---------------------------------------------------------------------------------------------
# column names

_SEP = r"[._/:\s-]"
_COMP = re.compile(
    rf"(?:^|{_SEP}+)(?P<qual>(?:orientation|quaternion|quat|rotation|rot|q){_SEP}*)?"
    r"(?P<comp>q[wxyz0-4]|w|x|y|z|scalar|s)$", re.IGNORECASE)
_TIME = re.compile(r"^(?:t|(?:time|timestamp|sample[ _]?time|elapsed[ _]?time)"
                   r"(?:[ _]*[\[(]?(?P<unit>s|sec|ms|us|µs|ns)[\])]?)?)$", re.IGNORECASE)
TIME_UNITS = {"s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "ns": 1e-9}
QUAT_ORDERS = ("wxyz", "xyzw")


def time_unit_of(name: str) -> float | None:
    """Seconds per unit of a time column's name (``time_ms`` -> 1e-3), None if not a time."""
    m = _TIME.match(name.strip())
    if not m:
        return None
    return TIME_UNITS[(m["unit"] or "s").lower()]


def split_component(name: str) -> tuple[str, str, str] | None:
    """``(sensor, component, separator)`` of a quaternion column name, or None.

    ``component`` is ``w x y z`` or a number ``0``-``4`` (for ``q0``..``q4``); ``sensor`` is
    ``""`` for bare names (``qw``, ``w``)."""
    m = _COMP.search(name.strip())
    if not m:
        return None
    comp = m["comp"].lower()
    sensor = name.strip()[:m.start()].strip()
    if comp in ("s", "scalar") and not sensor:
        return None  # a bare "s" is a unit or a seconds column, not a scalar part
    comp = {"s": "w", "scalar": "w"}.get(comp, comp)
    comp = comp[1] if len(comp) == 2 else comp
    sep = name.strip()[m.start():m.start("comp")].strip() if sensor else ""
    return sensor, comp, sep


@dataclass
class Columns:
    """Quaternion column groups found in a header: sensor -> 4 column indices w,x,y,z."""

    groups: dict[str, list[int]] = field(default_factory=dict)
    native: bool = False  # every group spelled <sensor>.<w|x|y|z>


def component_columns(cols: list[str], *, file, line: int, quat_order: str | None = None,
                      skip=()) -> Columns:
    """Find the quaternion columns of a header (module docstring for the spellings).

    ``skip`` column indices not to consider (the time column). Raises :class:`FormatError` for
    a group with some but not all four components, a column that appears twice, or numbered
    components without ``quat_order``.
    """
    found: dict[str, dict[str, int]] = {}
    seps: dict[str, set[str]] = {}
    unknown: dict[str, list[int]] = {}
    for c, name in enumerate(cols):
        if c in skip or not name:
            continue
        sc = split_component(name)
        if sc is None:
            prefix = name.rpartition(".")[0]
            if prefix:
                unknown.setdefault(prefix, []).append(c)
            continue
        sensor, comp, sep = sc
        g = found.setdefault(sensor, {})
        if comp in g:
            raise FormatError(f"column {name!r} appears twice", file=file, line=line,
                              fix="give each sensor one column per component")
        g[comp] = c
        seps.setdefault(sensor, set()).add(sep)
    out = Columns()
    for sensor, g in found.items():
        numbered = sorted(k for k in g if k.isdigit())
        named = [k for k in COMPONENTS if k in g]
        if numbered and named:
            raise FormatError(f"sensor {sensor!r} mixes named and numbered components",
                              file=file, line=line, fix="name the four columns w, x, y, z")
        if numbered:
            if len(numbered) != 4 or numbered not in (list("0123"), list("1234")):
                raise FormatError(f"sensor {sensor!r} has quaternion columns "
                                  + ", ".join(cols[g[k]] for k in numbered),
                                  file=file, line=line, expected="q0..q3 or q1..q4",
                                  fix="give all four numbered columns")
            if quat_order is None:
                first, last = cols[g[numbered[0]]], cols[g[numbered[-1]]]
                raise FormatError(f"the columns {first}..{last} do not say which one is w",
                                  file=file, line=line,
                                  expected="the quaternion order stated: wxyz or xyzw",
                                  fix="pass --quat-order wxyz (first is w) or xyzw (last is "
                                      "w), or add a line '# quat_order: wxyz'")
            idx = [g[k] for k in numbered]
            order = quat_order.lower()
            out.groups[sensor] = [idx[order.index(k)] for k in COMPONENTS]
            continue
        if "w" not in g or len(g) == 1:
            continue  # a vector (acceleration...) or a scalar (temperature), not a quaternion
        lack = [k for k in COMPONENTS if k not in g]
        if lack:
            sep = next(iter(seps[sensor]), ".") or "."
            hint = "".join(f" (column {c + 1} {cols[c]!r} names no component w, x, y or z)"
                           for c in unknown.get(sensor, []))
            raise FormatError(f"sensor {sensor!r} lacks the column(s) "
                              + ", ".join(f"{sensor}{sep}{k}" for k in lack) + hint,
                              file=file, line=line, expected="all of w, x, y, z per sensor",
                              fix="add the missing component columns")
        out.groups[sensor] = [g[k] for k in COMPONENTS]
    out.native = bool(out.groups) and all(seps[s] == {"."} and s for s in out.groups)
    return out


# ---------------------------------------------------------------------------------------------
# the generic reader

#: imurig's own CSV: written by :func:`imurig.io.csv.write_recording_csv`, so a norm far from 1
#: means a wrong column, and any other is renormalised (with a warning above 1e-3).
NATIVE = Policy(renormalise=1e-3, mask=0.5, reject=0.5)


def _header_frame(meta: dict[str, HeaderValue], file) -> str | None:
    h = meta.get("frame")
    if h is None:
        return None
    try:
        return fr.get(h.value).name
    except ImuRigError as e:
        raise FormatError(e.message, file=file, line=h.line, expected=e.expected,
                          fix=e.fix) from None


def _number(meta, key, file, kind=float):
    h = meta.get(key)
    if h is None:
        return None
    m = re.match(r"\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)", h.value)
    v = kind(m.group(1)) if m else None
    if v is None or not np.isfinite(v) or v <= 0:
        raise FormatError(f"'{key}: {h.value}' is not a positive number", file=file,
                          line=h.line, fix=f"write e.g. '# {key}: 100'")
    return v


def read_table(path, *, rate: float | None = None, quat_order: str | None = None,
               time_unit: str | None = None, frame: str | None = None,
               strict: bool = False) -> Recording:
    """Read a generic CSV/TSV table (module docstring) into a :class:`Recording`.

    ``q_GS`` (N, S, 4) w-first in the frame of a ``# frame:`` line (else ``xsens-nwu``, with
    a warning unless the file is imurig's own layout); ``rate`` (Hz) gives the times when the
    table has no time column; ``quat_order`` ``"wxyz"``/``"xyzw"`` the order of numbered
    components; ``time_unit`` the time column's unit when its name does not say (``s``,
    ``ms``, ``us``, ``ns``); ``frame`` the earth frame when the file does not state it
    (given, it is not warned about). ``strict`` accepts only imurig's native layout
    (:mod:`imurig.io.csv`). Validation: :mod:`imurig.validate`.
    """
    path = Path(path)
    notes = ReportBuilder()
    cur = Cursor(read_text(path, notes))
    head, header = comment_header(cur)
    if header is None:
        raise FormatError("no header line found", file=path,
                          expected="time,<sensor>.w,<sensor>.x,<sensor>.y,<sensor>.z,...",
                          fix="add the header line (see docs/formats.md)")
    hline = cur.line
    d = sniff_delimiter(header, cur.peek(3))
    cols = split_cells(header, d)
    below = cur.peek(1)
    if below and (sub := _component_line(split_cells(below[0], d))) is not None:
        cols = _grouped(cols, sub)  # "Vicon Orientation;;;" over ";W;X;Y;Z"
        cur.next()
        hline = cur.line
    if quat_order is None and "quat_order" in head:
        quat_order = head["quat_order"].value.strip().lower()
        if quat_order not in QUAT_ORDERS:
            raise FormatError(f"quat_order {quat_order!r}", file=path,
                              line=head["quat_order"].line, expected="wxyz or xyzw",
                              fix="write '# quat_order: wxyz' or '# quat_order: xyzw'")
    t_col = next((c for c, n in enumerate(cols) if time_unit_of(n) is not None), None)
    not_native = _native_error(cols, path, hline)
    if strict and not_native:
        raise not_native
    found = component_columns(cols, file=path, line=hline, quat_order=quat_order,
                              skip=() if t_col is None else (t_col,))
    if not found.groups:
        raise FormatError("no quaternion columns in the header", file=path, line=hline,
                          expected="per sensor four columns such as hips.w hips.x hips.y "
                                   "hips.z, hips_qw.., hips/Orientation/Scalar..",
                          fix="name the columns <sensor>.w .x .y .z (docs/formats.md)")
    native = found.native and not_native is None
    sensors = [s or path.stem for s in found.groups]
    check_unique(sensors, file=path, line=hline)
    usecols = ([t_col] if t_col is not None else []) + [c for g in found.groups.values()
                                                        for c in g]
    data, lines = parse_rows(cur, delimiter=d, ncols=len(cols), usecols=usecols, file=path,
                             header_line=hline, fix="record some samples", comment="#")
    rate = rate if rate is not None else _number(head, "rate", path)
    if t_col is not None:
        unit = time_unit or (head["time_unit"].value if "time_unit" in head else None)
        scale = time_unit_of(cols[t_col]) if unit is None else TIME_UNITS.get(unit.lower())
        if scale is None:
            raise FormatError(f"unknown time unit {unit!r}", file=path,
                              expected="s, ms, us or ns", fix="state the unit as s, ms, us "
                                                              "or ns")
        times = data[:, 0] * scale
        check_times(times, file=path, lines=lines)
        notes.set(rate_source=f"time column {cols[t_col]!r}")
    elif rate is not None:
        times = np.arange(data.shape[0]) / rate
        notes.set(rate_source=f"{rate:g} Hz stated (no time column)", rate_given=True)
    else:
        raise FormatError(f"no time column: the first column is {cols[0]!r}, not 'time'",
                          file=path, line=hline,
                          expected="a column time (s), time_ms, timestamp_us ..., or a rate",
                          fix="name the time column 'time' (seconds), or give the sample "
                              "rate with --rate HZ")
    q = data[:, -4 * len(sensors):].reshape(-1, len(sensors), 4)
    q = clean_quaternions(q, sensors, file=path, lines=lines, notes=notes,
                          policy=NATIVE if native else DEFAULT)
    stated = _header_frame(head, path)
    if stated is None and frame is not None:
        frame = fr.get(frame).name
        notes.set(frame_source="given")
    elif stated is None:
        frame = "xsens-nwu"
        notes.set(frame_source="assumed xsens-nwu (no '# frame:' line)")
        if not native:
            warn(notes, f"{path}: the table does not state its earth frame; assuming "
                        "xsens-nwu (add '# frame: enu' or pass --frame)")
    else:
        frame = stated
        notes.set(frame_source=f"'# frame: {head['frame'].value}' line")
    notes.set(format="imurig-csv" if native else "table",
              header={k: v.value for k, v in head.items()},
              frame_stated="frame" in head, delimiter=DELIMITER_NAMES[d])
    return Recording(times=times, sensors=sensors, q_GS=q, frame=frame, source=str(path),
                     report=notes.build())


_COMPONENT_CELL = re.compile(r"^(?:[wxyzs]|scalar|q[wxyz0-4])$", re.IGNORECASE)


def _component_line(cells: list[str]) -> list[str] | None:
    """The cells of a second header line that names components under grouped names (as
    RepoIMU and similar lab exports write), or None if the line is data or anything else."""
    named = [c for c in cells if c]
    if len(named) < 4 or not all(_COMPONENT_CELL.match(c) for c in named):
        return None
    return cells


def _grouped(groups: list[str], comps: list[str]) -> list[str]:
    """Column names ``<group>/<component>`` from a group line (each name spanning the empty
    cells after it) over a component line."""
    out, g = [], ""
    for k in range(max(len(groups), len(comps))):
        g = (groups[k] if k < len(groups) else "") or g
        c = comps[k] if k < len(comps) else ""
        out.append(f"{g}/{c}" if c else (groups[k] if k < len(groups) else ""))
    return out


def _native_error(cols, path, line) -> FormatError | None:
    """The first rule of the native layout's header the columns break (with the messages its
    users know), or None for a native header."""
    if not cols or cols[0].strip().lower() not in ("time", "t", "time_s"):
        return FormatError(f"first column is {cols[0]!r}, not 'time'", file=path, line=line,
                           expected="time,<sensor>.w,<sensor>.x,<sensor>.y,<sensor>.z,...",
                           fix="make the first column the time in seconds, named 'time'")
    for c, name in enumerate(cols[1:], start=1):
        sensor, dot, comp = name.strip().rpartition(".")
        if not dot or not sensor or comp.lower() not in COMPONENTS:
            return FormatError(f"column {c + 1} is named {name!r}", file=path, line=line,
                               expected="<sensor>.w, <sensor>.x, <sensor>.y or <sensor>.z",
                               fix="name every quaternion column <sensor>.<component>")
    return None


def sorted_union(indices: list[np.ndarray]) -> np.ndarray:
    """The sorted distinct values of 1-D arrays (a union of files' sample indices or times):
    a sort and a neighbour comparison, several times faster than ``np.unique``'s hashing on
    millions of rows; a single increasing array is returned as it is."""
    if len(indices) == 1 and (indices[0].size < 2 or np.all(np.diff(indices[0]) > 0)):
        return indices[0]
    g = np.sort(np.concatenate(indices))
    return g[np.concatenate(([True], g[1:] != g[:-1]))] if g.size else g


REGISTRY.add_reader("table", read_table, holds="orientations", fallback=True,
                    extensions=(".csv", ".tsv", ".txt"),
                    options=("rate", "quat_order", "frame"),
                    describe="CSV/TSV tables of quaternions (imurig CSV among them)")
