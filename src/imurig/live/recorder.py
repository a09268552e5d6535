"""Crash-safe recording of a live session.

Two append-only text files, written with unbuffered ``os.write`` of whole lines and flushed at
least every ``flush_every`` seconds, so a killed process leaves complete lines only:

* ``OUT`` — every raw sample as it arrived: ``# imurig live samples`` header, ``# frame:``,
  ``# bone: <id> <bone>`` lines, then ``time,sensor,w,x,y,z`` rows. :func:`read_live_samples`
  (and so ``imurig.read_recording``) turns it back into a :class:`Recording`.
* ``OUT.frames.csv`` — every mapped frame of the session's rig, in the animation CSV layout
  of :mod:`imurig.io.csv` (``time``, root position, local ``q_PJ`` per joint).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ReadReport

MAGIC = "# imurig live samples"


class Recorder:
    """Appends samples and frames; ``close()`` flushes the rest."""

    def __init__(self, path, *, frame: str, bones: dict[str, str], joint_names=None,
                 flush_every: float = 0.25):
        self.path = Path(path)
        self.frames_path = self.path.with_name(self.path.name + ".frames.csv")
        self.flush_every = flush_every
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        head = [MAGIC, f"# frame: {frame}"] + [f"# bone: {k} {v}" for k, v in bones.items()]
        os.write(self._fd, ("\n".join(head) + "\ntime,sensor,w,x,y,z\n").encode())
        self._ffd = None
        self.joint_names = joint_names
        self._lines: list[str] = []
        self._flines: list[str] = []
        self._last = time.monotonic()
        self.samples = 0
        self.frames = 0

    def add_samples(self, samples) -> None:
        for t, sid, q, _ in samples:
            if q is not None:
                self._lines.append(f"{t:.6f},{sid},{q[0]:.9g},{q[1]:.9g},{q[2]:.9g},{q[3]:.9g}\n")
        self.samples += len(samples)
        self._maybe_flush()

    def add_frame(self, t: float, root: np.ndarray, local: np.ndarray) -> None:
        if self.joint_names is None:
            return
        if self._ffd is None:
            self._ffd = os.open(self.frames_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            cols = ["time", "root.px", "root.py", "root.pz"] + [
                f"{n}.{c}" for n in self.joint_names for c in "wxyz"]
            os.write(self._ffd, (",".join(cols) + "\n").encode())
        vals = np.concatenate(([t], root, local.ravel()))
        self._flines.append(",".join(f"{v:.9g}" for v in vals) + "\n")
        self.frames += 1
        self._maybe_flush()

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._last >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        # one write of complete lines: a kill leaves the file ending on a line boundary
        if self._lines:
            os.write(self._fd, "".join(self._lines).encode())
            self._lines.clear()
        if self._flines and self._ffd is not None:
            os.write(self._ffd, "".join(self._flines).encode())
            self._flines.clear()
        self._last = time.monotonic()

    def close(self) -> None:
        self.flush()
        os.close(self._fd)
        if self._ffd is not None:
            os.close(self._ffd)


def is_live_samples(path) -> bool:
    try:
        with open(path, encoding="utf-8") as f:
            return f.readline().strip() == MAGIC
    except (OSError, UnicodeDecodeError):
        return False


MAX_SENSORS = 256  # sensor ids in one take (a session records at most its map + 16)
MAX_CELLS = 1 << 24  # distinct times x sensors of the pivoted take (512 MiB of float64 x 4)


def read_live_samples(path) -> Recording:
    """Pivot a samples file into a :class:`Recording`: one row per distinct sample time,
    NaN where a sensor had no sample at that time. A truncated last line is ignored. The
    size of the result is checked before it is allocated: at most :data:`MAX_SENSORS` ids
    and :data:`MAX_CELLS` times x ids."""
    path = Path(path)
    frame, bones, rows, lines = None, {}, [], []
    with open(path, encoding="utf-8", errors="replace") as f:
        text = f.read()
    complete = text if text.endswith("\n") else text[:text.rfind("\n") + 1]
    for n, line in enumerate(complete.split("\n"), 1):
        if line.startswith("# frame:"):
            frame = line.split(":", 1)[1].strip()
        elif line.startswith("# bone:"):
            sid, _, bone = line[7:].strip().rpartition(" ")  # an id may hold a space
            bones[sid] = bone.strip()
        elif line and not line.startswith("#") and not line.startswith("time,"):
            c = line.split(",")
            if len(c) != 6:
                raise FormatError(f"row has {len(c)} cells, expected 6", file=path, line=n,
                                  fix="the file is damaged in the middle; cut that line")
            rows.append(c)
            lines.append(n)
    if not rows:
        raise FormatError("no samples recorded", file=path, fix="record for longer")
    ids = list(dict.fromkeys(r[1] for r in rows))
    if len(ids) > MAX_SENSORS:
        raise FormatError(f"{len(ids)} sensor ids; a take holds at most {MAX_SENSORS}",
                          file=path, fix="keep the rows of the sensors you need (grep)")
    try:
        values = np.array([[r[0]] + r[2:] for r in rows], dtype=np.float64)
    except ValueError:
        bad = next(k for k, r in enumerate(rows) if not _numbers([r[0]] + r[2:]))
        raise FormatError("a time or quaternion cell is not a number", file=path,
                          line=lines[bad], expected="time,sensor,w,x,y,z",
                          fix="the file is damaged in the middle; cut that line") from None
    finite = np.all(np.isfinite(values), axis=1)
    if not finite.all():
        bad = int(np.argmin(finite))
        raise FormatError("a time or quaternion cell is not finite", file=path,
                          line=lines[bad], fix="the file is damaged in the middle; cut that line")
    t, q = values[:, 0], values[:, 1:]
    times, inv = np.unique(t, return_inverse=True)
    if times.size * len(ids) > MAX_CELLS:
        raise FormatError(f"{times.size} distinct times x {len(ids)} sensors is too large to "
                          "read at once", file=path,
                          fix="split the take, or keep the rows of the sensors you need")
    out = np.full((times.size, len(ids), 4), np.nan)
    pos = {s: k for k, s in enumerate(ids)}
    col = np.array([pos[r[1]] for r in rows])
    out[inv, col] = q
    why = "'# frame:' line" if frame else "assumed xsens-nwu (no '# frame:' line)"
    return Recording(times=times, sensors=ids, q_GS=out, frame=frame or "xsens-nwu",
                     bones={s: bones[s] for s in ids if s in bones}, source=str(path),
                     report=ReadReport(format="imurig-live", live_samples=len(rows),
                                       frame_source=why,
                                       rate_source="time column (as the samples arrived)"))


def _numbers(cells) -> bool:
    try:
        [float(c) for c in cells]
    except ValueError:
        return False
    return True


# the session file's reader sits beside its writer; it registers like the io modules do
REGISTRY.add_reader("live", read_live_samples, holds="orientations",
                    sniff=lambda head, path: head.split("\n", 1)[0].strip() == MAGIC,
                    describe="imurig live session files (imurig live --record)")
