"""BVH motion capture files: :func:`read_bvh`, :func:`read_bvh_skeleton`, :func:`write_bvh`.

BVH semantics used here (the common reading, e.g. Blender's and three.js'):

* every joint's rest frame is axis-aligned with the file's world (rest_local = identity);
  ``OFFSET`` is the joint's position in its parent's coordinates;
* the rotation channels of a joint, in the order listed, are intrinsic Euler angles in
  degrees: ``Zrotation Xrotation Yrotation`` means ``q_PJ = Rz · Rx · Ry``;
* position channels replace the ``OFFSET`` of their joint. Only the root's become
  ``Animation.root_translation``; a non-root joint whose position channels leave its
  ``OFFSET`` by more than 1e-3 units is listed in ``report.non_root_translation``
  (joint name -> largest deviation), because an :class:`Animation` cannot hold it.

``Frames:`` must not exceed the number of data lines (a truncated file raises); surplus data
lines are kept and noted in ``report.frame_count``.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import euler
from .. import quat as Q
from ..animation import Animation
from ..errors import FormatError, ImuRigError, RigError
from ..formats import REGISTRY
from ..reports import ClipReport, RigSource
from ..skeleton import Skeleton
from ..validate import MAX_SPAN, ImuRigWarning, regular_file
from .atomic import atomic_open

_CHANNELS = {f"{a}{kind}": (kind, i) for i, a in enumerate("xyz")
             for kind in ("position", "rotation")}
_CHANNEL_LIST = "Xposition Yposition Zposition Xrotation Yrotation Zrotation"
_TRANSLATION_TOL = 1e-3
FRAME_TIME_MIN, FRAME_TIME_MAX = 1e-6, 3600.0  # seconds: 1 MHz .. one frame an hour
JITTER = 0.05  # a step more than 5 % off the median step is a gap or jitter
WRITE_CHUNK = 50_000  # frames converted at once: memory stays bounded for any length
THREE_RESERVED = "[]:./"  # three.js PropertyBinding's track-path syntax characters
BVH_NAMES = ("keep", "portable")


@dataclass
class _Header:
    names: list = field(default_factory=list)
    parents: list = field(default_factory=list)
    offsets: list = field(default_factory=list)
    channels: list = field(default_factory=list)  # per joint: [("rotation", axis), ...]
    end_sites: dict = field(default_factory=dict)
    line: int = 0  # lines consumed so far


def _err(path, line, message, expected=None, fix=None) -> FormatError:
    return FormatError(message, file=path, line=line, expected=expected, fix=fix)


def _floats(tokens, path, line, what):
    try:
        vals = [float(t) for t in tokens]
    except ValueError:
        raise _err(path, line, f"non-numeric value in {what}: {' '.join(tokens)!r}",
                   expected=f"{what} followed by numbers",
                   fix="repair or re-export the file") from None
    if not all(np.isfinite(vals)):
        raise _err(path, line, f"non-finite value in {what}: {' '.join(tokens)!r}",
                   expected=f"{what} followed by finite numbers",
                   fix="repair or re-export the file")
    return vals


def _open_text(path: Path) -> io.StringIO:
    """The file's text (UTF-8, a byte-order mark and CR/CRLF line ends allowed) as a stream;
    a FIFO or device is refused before it is opened, bytes that are not UTF-8 name their
    line."""
    if regular_file(path) is None:
        raise _err(path, None, "file not found", fix="check the path")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise _err(path, None, f"cannot read the file: {e.strerror}",
                   fix="check the path and its permissions") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise _err(path, line, f"bytes that are not UTF-8 text (0x{raw[e.start]:02x})",
                   expected="a UTF-8 (or ASCII) text file",
                   fix="re-export the file, or convert it to UTF-8 (iconv -t utf-8)") from None
    return io.StringIO(text, newline=None)


def _read_header(f, path) -> _Header:
    """Parse HIERARCHY up to and including the MOTION line; ``f`` is left after it."""
    h = _Header()
    stack: list[tuple[str, int]] = []  # open blocks: ("joint", j) or ("end", j)
    pending: tuple[str, int] | None = None  # declared, waiting for its "{"
    started = False
    while True:
        raw = f.readline()
        if not raw:
            break
        h.line += 1
        s = raw.strip()
        if not s:
            continue
        word, *rest = s.split(None, 1)
        kw = word.upper()
        rest = rest[0] if rest else ""
        if not started:
            if kw != "HIERARCHY":
                raise _err(path, h.line, f"not a BVH file: found {s[:40]!r} before HIERARCHY",
                           expected="the first line 'HIERARCHY'",
                           fix="check that this is a BVH motion file")
            started = True
            continue
        if kw in ("ROOT", "JOINT"):
            name = rest.strip()
            brace = name.endswith("{")
            name = name.rstrip("{").strip()
            if pending is not None or not name:
                raise _err(path, h.line, f"malformed {kw} line {s!r}",
                           expected=f"'{kw} name' followed by '{{'", fix="repair the hierarchy")
            if kw == "ROOT":
                if stack or h.names:
                    raise _err(path, h.line, "a second ROOT (or ROOT inside a joint)",
                               expected="one ROOT hierarchy per file",
                               fix="split the file into one file per skeleton")
                parent = -1
            else:
                if not stack or stack[-1][0] != "joint":
                    raise _err(path, h.line, f"JOINT {name!r} outside any joint block",
                               expected="JOINT inside a ROOT/JOINT '{ ... }' block",
                               fix="check the braces of the hierarchy")
                parent = stack[-1][1]
            h.names.append(name)
            h.parents.append(parent)
            h.offsets.append([0.0, 0.0, 0.0])
            h.channels.append([])
            pending = ("joint", len(h.names) - 1)
            if brace:  # "JOINT name {" on one line
                stack.append(pending)
                pending = None
        elif kw == "END":
            if pending is not None or not stack or stack[-1][0] != "joint":
                raise _err(path, h.line, "End Site outside a joint block",
                           expected="End Site inside a JOINT '{ ... }' block",
                           fix="check the braces of the hierarchy")
            pending = ("end", stack[-1][1])
        elif set(s) <= set("{} \t"):
            for ch in s.replace(" ", "").replace("\t", ""):
                if ch == "{":
                    if pending is None:
                        raise _err(path, h.line, "'{' without ROOT, JOINT or End Site",
                                   expected="'{' right after ROOT/JOINT/End Site",
                                   fix="check the braces of the hierarchy")
                    stack.append(pending)
                    pending = None
                else:
                    if pending is not None or not stack:
                        raise _err(path, h.line, "unbalanced braces: '}' closes nothing",
                                   expected="as many '}' as '{'",
                                   fix="remove the extra '}' or add the missing '{'")
                    stack.pop()
        elif kw == "OFFSET":
            if not stack:
                raise _err(path, h.line, "OFFSET outside a joint block",
                           expected="OFFSET inside ROOT/JOINT/End Site braces",
                           fix="check the braces of the hierarchy")
            vals = _floats(rest.split(), path, h.line, "OFFSET")
            if len(vals) != 3:
                raise _err(path, h.line, f"OFFSET has {len(vals)} values",
                           expected="OFFSET x y z", fix="repair the OFFSET line")
            kind, j = stack[-1]
            if kind == "joint":
                h.offsets[j] = vals
            else:
                h.end_sites.setdefault(j, np.array(vals))
        elif kw == "CHANNELS":
            if not stack or stack[-1][0] != "joint":
                raise _err(path, h.line, "CHANNELS outside a joint block",
                           expected="CHANNELS inside ROOT/JOINT braces",
                           fix="check the braces of the hierarchy")
            toks = rest.split()
            if not toks or not toks[0].isdigit() or int(toks[0]) != len(toks) - 1:
                raise _err(path, h.line, f"CHANNELS count does not match the names: {s!r}",
                           expected="CHANNELS n name_1 ... name_n",
                           fix="repair the CHANNELS line")
            for t in toks[1:]:
                if t.lower() not in _CHANNELS:
                    raise _err(path, h.line, f"unknown channel {t!r}",
                               expected=_CHANNEL_LIST, fix="rename or remove the channel")
            h.channels[stack[-1][1]] = [_CHANNELS[t.lower()] for t in toks[1:]]
        elif kw == "MOTION":
            if stack or pending is not None:
                raise _err(path, h.line, f"unbalanced braces: {len(stack)} block(s) still "
                           "open at MOTION", expected="as many '}' as '{'",
                           fix="add the missing '}'")
            if not h.names:
                raise _err(path, h.line, "HIERARCHY has no ROOT", expected="ROOT name { ... }",
                           fix="check that this is a BVH motion file")
            return h
        else:
            raise _err(path, h.line, f"unexpected {word!r} in HIERARCHY",
                       expected="ROOT, JOINT, End Site, OFFSET, CHANNELS, braces or MOTION",
                       fix="repair the hierarchy")
    if not started:
        raise _err(path, h.line or None, "empty file: no HIERARCHY", expected="HIERARCHY",
                   fix="check that this is a BVH motion file")
    if stack:
        raise _err(path, h.line, f"unbalanced braces: {len(stack)} block(s) never closed",
                   expected="as many '}' as '{'", fix="add the missing '}'")
    raise _err(path, h.line, "missing MOTION section", expected="MOTION, Frames:, Frame Time:",
               fix="the file is truncated or not a BVH motion file")


def _skeleton(h: _Header, path: Path, frame: str) -> Skeleton:
    from ..humanoid import detect  # lazy: the name tables are only needed when reading rigs

    J = len(h.names)
    return Skeleton(names=h.names, parents=np.asarray(h.parents), rest_local=Q.identity(J),
                    offsets=np.asarray(h.offsets, float).reshape(J, 3), frame=frame,
                    humanoid=detect(h.names, h.parents), end_sites=dict(h.end_sites),
                    name=path.stem, source=RigSource(kind="bvh", path=str(path)))


def read_bvh_skeleton(path, *, frame: str = "bvh") -> Skeleton:
    """The hierarchy of a BVH file as a :class:`Skeleton` (motion data is not read)."""
    path = Path(path)
    return _skeleton(_read_header(_open_text(path), path), path, frame)


def _header_value(f, h: _Header, path, key: str) -> str:
    while True:
        raw = f.readline()
        h.line += 1
        if not raw:
            raise _err(path, h.line, f"missing '{key}:' line after MOTION",
                       expected=f"{key}: value", fix="the file is truncated")
        if raw.strip():
            break
    name, sep, value = raw.partition(":")
    if not sep or " ".join(name.split()).lower() != key.lower():
        raise _err(path, h.line, f"expected '{key}:' but found {raw.strip()[:40]!r}",
                   expected=f"{key}: value", fix="repair the lines after MOTION")
    return value.strip()


def _number(text: str, kind, h: _Header, path):
    try:
        return kind(text)
    except ValueError:
        raise _err(path, h.line, f"{text!r} is not a valid number here",
                   expected="Frames: integer, Frame Time: seconds per frame",
                   fix="repair the lines after MOTION") from None


def _diagnose(text: str, first_line: int, n_channels: int, path) -> FormatError:
    """Find the first bad motion line (only run after the fast numpy parse failed)."""
    for k, raw in enumerate(text.splitlines()):
        toks = raw.split()
        if not toks:
            continue
        line = first_line + k
        if len(toks) != n_channels:
            return _err(path, line, f"motion line {line} has {len(toks)} values, "
                        f"the hierarchy declares {n_channels} channels",
                        expected=f"{n_channels} numbers per frame",
                        fix="the file is damaged: repair or remove that line")
        try:
            np.array(toks, dtype=np.float64)
        except ValueError:
            bad = next(t for t in toks if not _is_float(t))
            return _err(path, line, f"non-numeric value {bad!r} on motion line {line}",
                        expected="numbers only", fix="repair or remove that line")
    return _err(path, first_line, "motion data could not be read",
                expected=f"{n_channels} numbers per frame", fix="repair the motion block")


def _is_float(t: str) -> bool:
    try:
        float(t)
    except ValueError:
        return False
    return True


def read_bvh(path, *, frame: str = "bvh") -> Animation:
    """Read a BVH file into an :class:`Animation` whose ``.skeleton`` is its hierarchy.

    ``frame`` names the file's world coordinate system (:mod:`imurig.frames`); nothing is
    converted. ``local`` (N, J, 4) holds ``q_PJ`` from the rotation channels (rest =
    identity), ``root_translation`` (N, 3) the root's position channels, ``times`` =
    ``arange(N) · Frame Time``. Raises :class:`FormatError` with file and line on bad input.
    """
    path = Path(path)
    f = _open_text(path)
    h = _read_header(f, path)
    n_declared = _number(_header_value(f, h, path, "Frames"), int, h, path)
    frames_line = h.line
    if n_declared < 0:
        raise _err(path, h.line, f"Frames must not be negative, got {n_declared}",
                   expected="Frames: the number of motion lines", fix="repair the Frames line")
    dt = _number(_header_value(f, h, path, "Frame Time"), float, h, path)
    if not FRAME_TIME_MIN <= dt <= FRAME_TIME_MAX:  # also refuses nan
        raise _err(path, h.line, f"Frame Time {dt:g} s is not a usable frame time",
                   expected=f"Frame Time: seconds per frame between {FRAME_TIME_MIN:g} and "
                            f"{FRAME_TIME_MAX:g}, e.g. 0.0333333",
                   fix="repair the Frame Time line")
    first_line = h.line + 1
    text = f.read()
    skel = _skeleton(h, path, frame)
    n_ch = sum(len(c) for c in h.channels)
    data = _parse_motion(text, first_line, n_ch, path)
    report = {}
    if data.shape[0] < n_declared:
        raise _err(path, frames_line, f"Frames: {n_declared} but only {data.shape[0]} motion "
                   "lines follow", expected=f"{n_declared} motion lines",
                   fix="the file is truncated: re-export it or set Frames to the line count")
    if data.shape[0] > n_declared:
        report["frame_count"] = {"declared": n_declared, "found": int(data.shape[0])}
    return _animation(skel, h, data, dt, report)


def _parse_motion(text: str, first_line: int, n_ch: int, path) -> np.ndarray:
    if not text.strip():
        return np.zeros((0, n_ch))
    try:
        data = np.loadtxt(io.StringIO(text), dtype=np.float64, ndmin=2)
    except ValueError:
        raise _diagnose(text, first_line, n_ch, path) from None
    if data.shape[1] != n_ch:
        raise _diagnose(text, first_line, n_ch, path)
    bad = ~np.isfinite(data)
    if np.any(bad):
        k = int(np.argmax(bad.any(axis=1)))
        line = first_line + _data_line_index(text, k)
        raise _err(path, line, f"non-finite value on motion line {line}",
                   expected="finite numbers (degrees, lengths)", fix="repair or remove that line")
    return data


def _data_line_index(text: str, k: int) -> int:
    """Index among all lines of ``text`` of its ``k``-th non-blank line (the row numpy read)."""
    seen = -1
    for i, raw in enumerate(text.splitlines()):
        if raw.strip():
            seen += 1
            if seen == k:
                return i
    return 0


def _animation(skel: Skeleton, h: _Header, data: np.ndarray, dt: float, report) -> Animation:
    N, J = data.shape[0], skel.n_joints
    local = np.tile(Q.identity(), (N, J, 1))
    root_translation = None
    by_order: dict[str, tuple[list, list]] = {}  # Euler order -> (joints, column triples)
    col = 0
    for j, chans in enumerate(h.channels):
        cols = np.arange(col, col + len(chans))
        col += len(chans)
        rot = [(c, a) for c, (kind, a) in zip(cols, chans, strict=True) if kind == "rotation"]
        pos = [(c, a) for c, (kind, a) in zip(cols, chans, strict=True) if kind == "position"]
        order = "".join("XYZ"[a] for _, a in rot)
        if order in euler.ORDERS:
            js, cs = by_order.setdefault(order, ([], []))
            js.append(j)
            cs.append([c for c, _ in rot])
        else:  # unusual channel sets (1, 2 or repeated axes): the product in listed order
            for c, a in rot:
                axis = np.eye(3)[a]
                local[:, j] = Q.mul(local[:, j], Q.from_axis_angle(axis, np.deg2rad(data[:, c])))
        if pos:
            t = np.tile(skel.offsets[j], (N, 1))
            for c, a in pos:
                t[:, a] = data[:, c]
            if h.parents[j] < 0:
                root_translation = t
            elif N and np.abs(t - skel.offsets[j]).max() > _TRANSLATION_TOL:
                dev = float(np.abs(t - skel.offsets[j]).max())
                report.setdefault("non_root_translation", {})[skel.names[j]] = dev
    for order, (js, cs) in by_order.items():
        local[:, js] = euler.from_euler(data[:, np.asarray(cs)], order, degrees=True)
    return Animation(skeleton=skel, times=np.arange(N) * dt, local=local,
                     root_translation=root_translation, report=ClipReport(**report))


def _dfs(parents: np.ndarray) -> list[int]:
    roots = np.nonzero(parents < 0)[0]
    if len(roots) != 1:
        raise RigError(f"BVH needs exactly one root joint, the rig has {len(roots)}",
                       fix="export each hierarchy separately")
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    order, todo = [], [int(roots[0])]
    while todo:
        j = todo.pop()
        order.append(j)
        todo.extend(reversed(children[j]))
    return order


def write_bvh(anim: Animation, path, *, order: str = "ZXY", scale: float = 1.0,
              decimals: int = 6, names: str = "keep") -> Path:
    """Write ``anim`` as BVH with axis-aligned rest frames (the file's world is frame "bvh").

    Each joint's channels hold ``r_J = (q_WP(t) ⊗ q_WP(rest)*)* ⊗ (q_WJ(t) ⊗ q_WJ(rest)*)``
    as intrinsic Euler angles in ``order`` (a Tait-Bryan order), degrees, made continuous in
    time; the rig's own rest rotations (e.g. glTF bone frames) are thereby removed. OFFSETs
    are the rest bone vectors in world axes; the root's is ``0 0 0`` and its position channels
    hold its world position per frame (Blender and MotionBuilder read a position channel as
    the position, three.js' BVHLoader adds it to the OFFSET: with a zero root OFFSET both
    readings agree). A leaf joint gets an End Site from ``skeleton.end_sites`` (turned into world
    axes likewise) or else a tenth of its incoming bone (along +Y, a tenth of the mean bone
    length, when that bone has zero length). Whitespace in names becomes ``_``; ``names``
    ``"keep"`` keeps the rest (``mixamorig:Hips``: Blender and MotionBuilder bind by it), with
    a warning when a name holds a character three.js reserves, ``"portable"`` drops those
    characters as three.js's ``GLTFLoader`` does (:func:`portable_names`). Lengths are
    multiplied by ``scale``; ``decimals`` digits are written. Returns ``path``.
    """
    order = str(order).upper()
    if names not in BVH_NAMES:
        raise ImuRigError(f"unknown BVH naming {names!r}", expected=" or ".join(BVH_NAMES),
                          fix="give --bvh-names keep or --bvh-names portable")
    if order not in euler.TAIT_BRYAN:
        raise ValueError(f"BVH order must be one of {', '.join(euler.TAIT_BRYAN)}, "
                         f"got {order!r}")
    dt = frame_time(anim.times, path)
    sk = anim.skeleton.in_frame("bvh")
    dfs = _dfs(sk.parents)
    root = dfs[0]
    rest_world = sk.rest_world()
    nonroot = sk.parents >= 0
    parent_rest = np.where(nonroot[:, None], rest_world[np.maximum(sk.parents, 0)],
                           sk.root_parent)
    offsets = Q.rotate(parent_rest, sk.offsets)
    offsets[root] = 0.0  # the root's channels carry its position (see the docstring)
    joint_names = _joint_names(sk.names, names, path)
    header = _hierarchy_lines(sk, joint_names, dfs, offsets * scale, rest_world, order, scale,
                              decimals)
    N = anim.n_frames
    path = Path(path)
    with atomic_open(path) as f:
        f.write("\n".join(header) + "\n")
        f.write(f"MOTION\nFrames: {N}\nFrame Time: {dt:.10g}\n")
        last = None  # the previous chunk's last angles: the Euler curves continue across chunks
        for s in range(0, N, WRITE_CHUNK):
            motion, last = _motion_rows(anim, slice(s, min(s + WRITE_CHUNK, N)), dfs, order,
                                        scale, last)
            np.savetxt(f, motion, fmt=f"%.{decimals}f", delimiter=" ")
    return path


def _motion_rows(anim: Animation, frames: slice, dfs, order: str, scale: float, last):
    """The MOTION rows (n, 3 + 3J) of ``anim``'s ``frames`` in the file's frame "bvh", and
    their last Euler angles (J, 3), which the next chunk's curves continue from (``last``
    of the previous chunk, None for the first)."""
    part = Animation(anim.skeleton, anim.times[frames], anim.local[frames],
                     anim.root_translation[frames]).in_frame("bvh")
    sk = part.skeleton
    rel = part.world_relative_to_rest()  # (n, J, 4) world motion since rest
    rel_parent = np.empty_like(rel)
    root = dfs[0]
    rel_parent[:, root] = Q.identity()  # the root parent does not move
    nonroot = sk.parents >= 0
    rel_parent[:, nonroot] = rel[:, sk.parents[nonroot]]
    r = Q.mul(Q.conj(rel_parent), rel)
    del rel, rel_parent
    angles = euler.to_euler(r[:, dfs], order, degrees=True)
    if last is not None:  # frame 0 of continuous_euler is kept: seed it with the last result
        angles = np.concatenate((last[None], angles))
    angles = euler.continuous_euler(angles, order, degrees=True)
    if last is not None:
        angles = angles[1:]
    root_pos = sk.root_parent_position + Q.rotate(sk.root_parent, part.root_translation)
    n = angles.shape[0]
    return np.concatenate((root_pos * scale, angles.reshape(n, -1)), axis=1), angles[-1]


def frame_time(times, path=None) -> float:
    """The one frame time BVH stores for ``times`` (N,): the median step (the nominal rate,
    which a gap or a stray time stamp does not move, unlike the mean). Warns
    (:class:`~imurig.validate.ImuRigWarning`) naming the largest step when any step is off
    the median by more than ``JITTER`` of it, because a fixed-rate file then plays the motion
    after it at the wrong time; refuses non-finite, non-increasing or absurd time stamps."""
    t = np.asarray(times, dtype=np.float64)
    if t.size < 2:
        return 1.0 / 30.0
    if not np.all(np.isfinite(t)):
        k = int(np.argmax(~np.isfinite(t)))
        raise ImuRigError(f"cannot write BVH: time stamp of frame {k} is {t[k]}", file=path,
                          expected="finite times in seconds",
                          fix="repair the recording's time column")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0))
        raise ImuRigError(f"cannot write BVH: time does not increase at frame {k + 1} "
                          f"({t[k]:.10g} then {t[k + 1]:.10g})", file=path,
                          expected="strictly increasing times",
                          fix="sort the recording by time and remove duplicate rows")
    span = float(t[-1] - t[0])
    if span > MAX_SPAN:
        raise ImuRigError(f"cannot write BVH: the time stamps span {span:.4g} s "
                          f"({t[0]:.6g} to {t[-1]:.6g})", file=path,
                          expected=f"a take of at most {MAX_SPAN:g} s, times in seconds",
                          fix="repair the recording's time column (a stray or wrongly scaled "
                              "time stamp)")
    dt = float(np.median(steps))
    if not FRAME_TIME_MIN <= dt <= FRAME_TIME_MAX:
        raise ImuRigError(f"cannot write BVH: the median time step is {dt:.4g} s", file=path,
                          expected=f"a frame time between {FRAME_TIME_MIN:g} and "
                                   f"{FRAME_TIME_MAX:g} s",
                          fix="check the recording's time unit (seconds), or resample it "
                              "(imurig retarget --resample 60)")
    off = np.abs(steps - dt)
    if off.max() > JITTER * dt:
        k = int(np.argmax(off))
        rate = 1.0 / dt
        warnings.warn(
            f"irregular time base: the largest step is {steps[k]:.4g} s (at {t[k]:.4g} s), "
            f"the median {dt:.4g} s; BVH stores one frame time, so it is written as "
            f"{dt:.6g} s ({rate:.4g} Hz) and the motion after each gap plays early; "
            f"fix: resample onto a uniform grid (imurig retarget --resample {rate:.4g}, or "
            f"Animation.resample({rate:.4g}))", ImuRigWarning, stacklevel=3)
    return dt


def portable_names(names) -> list[str]:
    """Joint names three.js can bind: whitespace becomes ``_`` and the characters its
    ``PropertyBinding`` reserves for track paths (``[]:./``) are dropped, as its
    ``GLTFLoader`` names nodes (``mixamorig:Hips`` -> ``mixamorigHips``); a name left empty or
    taken by an earlier joint gets a ``_2``, ``_3``... suffix."""
    out: list[str] = []
    taken: set[str] = set()
    for j, name in enumerate(names):
        base = "".join(c for c in "_".join(str(name).split()) if c not in THREE_RESERVED)
        base = base or f"joint{j}"
        cand, k = base, 1
        while cand in taken:
            k += 1
            cand = f"{base}_{k}"
        taken.add(cand)
        out.append(cand)
    return out


def _joint_names(names, mode: str, path) -> list[str]:
    """The names written for ``names`` under ``mode`` (``keep`` or ``portable``)."""
    if mode == "portable":
        return portable_names(names)
    kept = ["_".join(str(n).split()) or f"joint{j}" for j, n in enumerate(names)]
    clash = [n for n in kept if any(c in THREE_RESERVED for c in n)]
    if clash:
        warnings.warn(
            f"{Path(path).name}: joint names such as {clash[0]!r} hold characters three.js "
            f"reserves ({THREE_RESERVED}): its BVHLoader reads the file, but an AnimationMixer "
            "binds none of those tracks; Blender and MotionBuilder bind by these names, so they "
            "are kept. fix: --bvh-names portable (names as three.js's GLTFLoader gives them)",
            ImuRigWarning, stacklevel=3)
    return kept


def _hierarchy_lines(sk: Skeleton, names, dfs, offsets, rest_world, order, scale, decimals):
    def vec(v):
        return " ".join(f"{x:.{decimals}f}" for x in v)

    rot_channels = " ".join(f"{a}rotation" for a in order)
    children = {j: [] for j in dfs}
    for j in dfs:
        if sk.parents[j] >= 0:
            children[int(sk.parents[j])].append(j)
    bones = np.linalg.norm(offsets[[j for j in dfs if sk.parents[j] >= 0]], axis=-1)
    default_len = 0.1 * (bones[bones > 0].mean() if np.any(bones > 0) else scale)

    lines = ["HIERARCHY"]
    todo: list = [(dfs[0], 0)]
    while todo:
        item, depth = todo.pop()
        tab = "\t" * depth
        if item == "}":
            lines.append(tab + "}")
            continue
        j = item
        name = names[j]
        if sk.parents[j] < 0:
            lines += [f"ROOT {name}", "{", f"\tOFFSET {vec(offsets[j])}",
                      f"\tCHANNELS 6 Xposition Yposition Zposition {rot_channels}"]
        else:
            lines += [f"{tab}JOINT {name}", tab + "{", f"{tab}\tOFFSET {vec(offsets[j])}",
                      f"{tab}\tCHANNELS 3 {rot_channels}"]
        if not children[j]:
            if j in sk.end_sites:
                tip = Q.rotate(rest_world[j], sk.end_sites[j]) * scale
            else:  # a tenth of the incoming bone, continuing its direction
                n = np.linalg.norm(offsets[j]) if sk.parents[j] >= 0 else 0.0
                tip = 0.1 * offsets[j] if n > 0 else np.array([0.0, default_len, 0.0])
            lines += [f"{tab}\tEnd Site", tab + "\t{", f"{tab}\t\tOFFSET {vec(tip)}",
                      tab + "\t}"]
        todo.append(("}", depth))
        todo.extend((c, depth + 1) for c in reversed(children[j]))
    return lines


REGISTRY.add_writer("bvh", write_bvh, extensions=(".bvh",), describe="BVH")
