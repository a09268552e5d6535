"""Progress bars with an ETA for long work, on a terminal only (tqdm).

A bar is drawn on stderr when the ``imurig`` command has turned bars on (:func:`enable`; its
``--quiet`` keeps them off) and stderr is a terminal: piped or redirected output never gets
one, and library calls stay silent unless the caller enables them. A disabled bar is still a
tqdm object, so the code that reports progress is the same either way.

With ``IMURIG_PROGRESS=lines`` in the environment, each stage of :func:`steps` is also printed
as a line ``imurig-progress K/N what`` on stderr, for a program that runs imurig and shows its
progress (the Blender add-on).

Two shapes: :func:`bar` counts items (frames rendered, sensors fused, files read, cases run),
:func:`steps` names the stages of work that is one vectorised step each (read, map, write).
"""

from __future__ import annotations

import os
import sys

from tqdm import tqdm

_state = {"enabled": False}


def enable(on: bool = True) -> None:
    """Turn bars on (the CLI does, unless ``--quiet``) or off."""
    _state["enabled"] = bool(on)


def enabled() -> bool:
    return _state["enabled"]


def bar(iterable=None, *, total: int | None = None, desc: str | None = None,
        unit: str = "it") -> tqdm:
    """A tqdm bar over ``iterable`` (or of ``total`` items), cleared when it closes; shown only
    when bars are on and stderr is a terminal."""
    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False,
                dynamic_ncols=True, disable=None if enabled() else True)


class Steps:
    """A bar over named stages: ``step("reading")`` finishes the stage before and names the
    one starting; :meth:`close` finishes the last."""

    def __init__(self, desc: str, n: int):
        self._bar = bar(total=n, desc=desc, unit="step")
        self._running = False
        self._k, self._n = 0, n

    def __call__(self, what: str) -> None:
        if self._running:
            self._bar.update(1)
        self._running = True
        self._k += 1
        self._bar.set_postfix_str(what, refresh=True)
        if os.environ.get("IMURIG_PROGRESS") == "lines":  # for a front end reading stderr
            print(f"imurig-progress {self._k}/{self._n} {what}", file=sys.stderr, flush=True)

    def close(self) -> None:
        self._bar.close()


def steps(desc: str, n: int) -> Steps:
    return Steps(desc, n)


def run(func, *args):
    """``func(*args)`` with every bar closed afterwards, so that what is printed next (a
    result, an error message) starts on a clean line."""
    try:
        return func(*args)
    finally:
        for b in list(getattr(tqdm, "_instances", ())):
            b.close()


def write(text: str) -> None:
    """One line on stderr that leaves any bar intact below it (a warning during the work)."""
    tqdm.write(text, file=sys.stderr)
