"""Time windows of a recording and the T-pose reference taken from one.

One reading of a time spec serves ``--tpose``, ``--align``, ``--second-pose``, ``--reset``
and the viewer's sensor boxes: ``None`` (the first sample), a time in seconds (the nearest
sample), or a window ``(t0, t1)`` / ``"t0:t1"`` (every sample inside). A time more than one
sample step outside the recording, or a window with no sample in it, is refused with the
recording's range: a T-pose at 50 s of a 21 s recording is a typing error, not its last frame.

The T-pose reference ``q_GS(t0)`` follows one rule for missing samples: a single time takes
each sensor's sample there, a window the rotation mean of each sensor's valid samples in it,
and a sensor with no valid sample at the time or in the window is an error (a held pose is no
T-pose). Elsewhere a recording's gaps hold the last valid sample (:func:`fill_missing`).
"""

from __future__ import annotations

import numpy as np

from . import quat as Q
from .errors import MappingError


def parse(spec, what: str = "T-pose"):
    """``None``, a time (float) or a window ``(t0, t1)`` from a number, a pair or a string
    ``"1.5"`` / ``"0:2"``."""
    if spec is None:
        return None
    try:
        if isinstance(spec, str):
            a, sep, b = spec.partition(":")
            spec = (float(a), float(b)) if sep else float(a)
        if np.ndim(spec) == 0:
            return float(spec)
        t0, t1 = map(float, spec)
    except (TypeError, ValueError):  # text, a pair of three, bytes, an object: the one message
        raise MappingError(f"cannot read the {what} time {spec!r}",
                           expected="a time in seconds (1.5) or a window (0:2)",
                           fix="write e.g. 0:1") from None
    if not (np.isfinite(t0) and np.isfinite(t1)):  # 0:inf would take any length of recording
        raise MappingError(f"the {what} window {t0:g}:{t1:g} is not finite",
                           expected="a window t0:t1 in seconds", fix="write e.g. 0:1")
    return t0, t1


def indices(times: np.ndarray, spec, what: str = "T-pose") -> np.ndarray:
    """Frame indices of ``spec`` (module docstring) in ``times`` (N,) seconds."""
    spec = parse(spec, what)
    if times.size == 0:
        raise MappingError(f"no {what}: the recording has no samples",
                           fix="record for longer")
    if spec is None:
        return np.array([0])
    inside = f"times between {times[0]:.3f} and {times[-1]:.3f} s (the recording's range)"
    if isinstance(spec, float):
        # one sample step of slack: "0" names the first sample of a recording starting at 0.01
        step = float(np.median(np.diff(times))) * (1 + 1e-9) if times.size > 1 else 0.0
        if not times[0] - step <= spec <= times[-1] + step:
            raise MappingError(f"the {what} time {spec:g} s is outside the recording",
                               expected=inside, fix=f"choose the {what} time inside the "
                                                    "recording")
        return np.array([int(np.argmin(np.abs(times - spec)))])
    t0, t1 = spec
    sel = np.nonzero((times >= t0) & (times <= t1))[0]
    if sel.size == 0:
        raise MappingError(f"no samples in the {what} window {t0}:{t1} s", expected=inside,
                           fix=f"choose the {what} window inside the recording")
    return sel


def fill_missing(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hold the last valid sample of ``q`` (N, S, 4) (the first valid one before any);
    returns (filled, held (N, S) bool). A sensor with no valid sample stays NaN."""
    valid = np.all(np.isfinite(q), axis=-1)  # (N, S)
    if valid.all():  # nothing to hold: no copy (hour-long recordings)
        return q, ~valid
    N = q.shape[0]
    idx = np.where(valid, np.arange(N)[:, None], -1)
    last = np.maximum.accumulate(idx, axis=0)
    first = np.argmax(valid, axis=0)
    src = np.where(last < 0, first[None, :], last)
    filled = np.take_along_axis(q, src[..., None], axis=0)
    return filled, ~valid


def tpose_reference(q_GS: np.ndarray, valid: np.ndarray, times: np.ndarray, spec,
                    names, source=None) -> tuple[np.ndarray, np.ndarray]:
    """T-pose orientations ``q_GS(t0)`` (S, 4) from the samples ``q_GS`` (N, S, 4), ``valid``
    (N, S) where a sample is real: one sample, or the mean of a window's valid samples
    (module docstring); returns them with the window's frame indices. ``names`` (S,) and
    ``source`` name the sensors and the file in the error."""
    win = indices(times, spec, "T-pose")
    ok = valid[win]
    empty = ~ok.any(axis=0)
    if np.any(empty):
        raise MappingError("no valid sample in the T-pose window for "
                           + ", ".join(np.array(names)[empty]),
                           file=source, fix="choose another --tpose time")
    if win.size == 1:
        return q_GS[win[0]], win
    win_GS = q_GS[win]
    return np.stack([Q.mean(win_GS[ok[:, k], k], axis=0) for k in range(q_GS.shape[1])]), win
