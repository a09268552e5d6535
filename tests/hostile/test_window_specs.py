"""Hostile T-pose/alignment specs and recordings for the one window module: any text a user can
type after --tpose/--align/--second-pose/--reset, and recordings with gaps, one sample or
uneven times, give either frame indices inside the recording (a time within one sample step
of it) or an ImuRigError naming the recording's range; never another exception or a hang.

The default run tries a quick budget; ``pytest -m fuzz`` runs 10,000 cases.
"""

from __future__ import annotations

import numpy as np
import pytest

from imurig import window
from imurig.errors import ImuRigError

from .harness import Tally, isolated

QUICK = 200
LONG = 10_000
ATOMS = ["0", "1", "-1", "2.5", "1e308", "-1e308", "1e-320", "nan", "inf", "-inf", "NaN",
         "1_0", "0x10", " ", "", ":", "::", "e", "1e", "٣", "½", "\x00", "\u200b", "+", "-",
         "99999999999999999999999", "0.0000001", "20.99", "21", "-0"]


def _spec(rng: np.random.Generator, times: np.ndarray):
    kind = rng.integers(8)
    if kind >= 6:  # inside or near the recording, as text or numbers
        t0, t1 = (times[0], times[-1]) if times.size else (0.0, 1.0)
        a, b = np.sort(t0 + (t1 - t0 + 1e-9) * rng.uniform(-0.2, 1.2, 2))
        return rng.choice([f"{a:.9g}", f"{a:.9g}:{b:.9g}"]) if kind == 6 else (float(a), float(b))
    if kind == 0:  # text: atoms joined by colons and spaces
        parts = rng.choice(ATOMS, size=rng.integers(1, 4))
        return rng.choice([":", " : ", ",", ""]).join(parts)
    if kind == 1:  # a number
        return float(rng.choice([rng.normal() * 30, np.nan, np.inf, -np.inf, 1e308, -0.0]))
    if kind == 2:  # a pair
        a, b = rng.normal(size=2) * rng.choice([1, 20, 1e300])
        return (float(a), float(b))
    if kind == 3:  # odd containers
        odd = [(), (1.0,), (1.0, 2.0, 3.0), ("a", "b"), (None, 1), "0:1:2", "1:", ":1"]
        return odd[int(rng.integers(len(odd)))]
    if kind == 4:  # other types
        other = [None, b"0:1", object(), True, 3 + 2j]
        return other[int(rng.integers(len(other)))]
    return str(rng.bytes(int(rng.integers(0, 12))).decode("latin-1"))


def _recording(rng: np.random.Generator):
    n = int(rng.choice([0, 1, 2, 3, 50, 400]))
    step = rng.choice([0.01, 1e-9, 1.0, 1000.0])
    times = float(rng.normal() * 10) + np.cumsum(rng.uniform(0.2, 1.8, n) * step)
    S = int(rng.integers(1, 4))
    q = rng.normal(size=(n, S, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q[rng.random((n, S)) < rng.choice([0.0, 0.3, 0.95])] = np.nan
    return times, q


def _case(seed: int):
    rng = np.random.default_rng(seed)
    times, q = _recording(rng)
    spec = _spec(rng, times)
    win = window.indices(times, spec, "T-pose")
    assert win.ndim == 1 and win.size >= 1 and win.min() >= 0 and win.max() < times.size
    parsed = window.parse(spec)
    if isinstance(parsed, float):  # a time: within one sample step of the recording
        step = np.median(np.diff(times)) if times.size > 1 else 0.0
        assert times[0] - 1.01 * step <= parsed <= times[-1] + 1.01 * step
    valid = np.all(np.isfinite(q), axis=-1)
    q0, _ = window.tpose_reference(q, valid, times, spec, [f"s{k}" for k in range(q.shape[1])])
    assert np.all(np.isfinite(q0)) and np.allclose(np.linalg.norm(q0, axis=-1), 1, atol=1e-9)
    return None


def _run(n: int) -> Tally:
    tally = Tally("window specs")
    for seed in range(n):
        tally.add(isolated(_case, seed, timeout=60), f"seed {seed}")
    return tally


def test_hostile_specs_quick():
    tally = _run(QUICK)
    print(tally.line())
    tally.assert_clean()
    assert tally.counts["ok"] > 0 and tally.counts["error"] > 0  # both paths are exercised


@pytest.mark.fuzz
def test_hostile_specs_long():
    tally = _run(LONG)
    print(tally.line())
    tally.assert_clean()


def test_errors_name_the_range():
    times = np.arange(100) / 10.0
    for spec in ("50", "-5", "nan", "inf", "50:60", "-1e308:-1e300"):
        with pytest.raises(ImuRigError) as e:
            window.indices(times, spec)
        assert "between 0.000 and 9.900 s" in e.value.expected, spec
