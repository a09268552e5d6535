"""Run one hostile case in a forked child with its memory and time capped.

A blow-up then counts as a failure of that case instead of taking the test run down: the child
gets an address-space limit (``resource.setrlimit``) and the parent kills it after a deadline.
The outcome says how the case ended:

- ``ok``: the call returned;
- ``error``: it raised :class:`ImuRigError` (the only exception a user may see);
- ``crash``: any other exception (with its traceback), or the child died of a signal;
- ``memory``: it hit the memory cap (MemoryError, or killed while allocating);
- ``timeout``: it ran past the deadline and was killed.
"""

from __future__ import annotations

import json
import os
import resource
import select
import signal
import time
import traceback
from collections import Counter
from dataclasses import dataclass

from imurig.errors import ImuRigError

MEMORY = 3 << 30  # address space per case: far above any sane input's need
TIMEOUT = 30.0  # seconds per case: generous for a loaded 2-core machine


@dataclass(frozen=True)
class Outcome:
    kind: str  # ok | error | crash | memory | timeout
    detail: str = ""  # the error's text or the traceback

    @property
    def failed(self) -> bool:
        return self.kind in ("crash", "memory", "timeout")


def _child(fn, args, kwargs, memory, w) -> None:
    resource.setrlimit(resource.RLIMIT_AS, (memory, memory))
    try:
        out = fn(*args, **kwargs)
        check = getattr(out, "__hostile_check__", None)
        res = {"kind": "ok", "detail": "" if check is None else str(check)}
    except ImuRigError as e:
        res = {"kind": "error", "detail": str(e), "file": e.file}
    except MemoryError:
        res = {"kind": "memory", "detail": traceback.format_exc()}
    except BaseException:  # noqa: BLE001 - every other escape is what we are looking for
        res = {"kind": "crash", "detail": traceback.format_exc()}
    os.write(w, json.dumps(res).encode())
    os._exit(0)


def isolated(fn, *args, memory: int = MEMORY, timeout: float = TIMEOUT, **kwargs) -> Outcome:
    """``fn(*args, **kwargs)`` in a forked child under a memory cap and a deadline."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            os.close(r)
            _child(fn, args, kwargs, memory, w)
        finally:  # e.g. the parent died and the result write failed: never return into it
            os._exit(1)
    os.close(w)
    chunks, deadline = [], time.monotonic() + timeout
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return Outcome("timeout", f"no result after {timeout} s")
            ready, _, _ = select.select([r], [], [], min(left, 1.0))
            if ready:
                data = os.read(r, 1 << 16)
                if not data:
                    break
                chunks.append(data)
    finally:
        os.close(r)
    _, status = os.waitpid(pid, 0)
    if not chunks:
        sig = os.WTERMSIG(status) if os.WIFSIGNALED(status) else None
        kind = "memory" if sig == signal.SIGKILL else "crash"
        return Outcome(kind, f"child ended without a result (status {status}, signal {sig})")
    res = json.loads(b"".join(chunks))
    return Outcome(res["kind"], res["detail"])


class Tally:
    """Counts of outcomes over a fuzz run, with the first few failures kept for the report."""

    def __init__(self, name: str):
        self.name = name
        self.counts: Counter = Counter()
        self.failures: list[str] = []

    def add(self, outcome: Outcome, case: str = "") -> None:
        self.counts[outcome.kind] += 1
        if outcome.failed and len(self.failures) < 5:
            self.failures.append(f"{outcome.kind} on {case}:\n{outcome.detail}")

    @property
    def cases(self) -> int:
        return sum(self.counts.values())

    def assert_clean(self) -> None:
        bad = {k: self.counts[k] for k in ("crash", "memory", "timeout") if self.counts[k]}
        assert not bad, f"{self.name}: {bad}\n" + "\n".join(self.failures)

    def line(self) -> str:
        return f"{self.name}: {self.cases} cases, " + ", ".join(
            f"{k} {v}" for k, v in sorted(self.counts.items()))
