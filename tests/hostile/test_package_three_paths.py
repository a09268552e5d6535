"""The viewer's /three/ space, fuzzed: request paths built from the pieces of traversal
(``..``, encodings, separators, NUL, hidden names, symlinks out) and of real names never get
anything but the bundle's own files, the page and the allowed file. A quick budget by default;
``pytest -m fuzz`` runs 10,000 cases."""

from __future__ import annotations

import os
import random

import pytest

from imurig.viewer import server as S

from .harness import Outcome, Tally

SECRET = b"TOP-SECRET-CONTENT"
PIECES = ["three", "three.js", "alias.js", "evil.js", ".hidden.js", "LICENSE", "up", "build",
          "secret.js", "secret.txt", "..", ".", "", "%2e%2e", "%2E%2e", "%252e%252e", "%2f",
          "%5c", "%00", "\\", "\x00", "?x=1", "#a", "f", "config.json", "index.html",
          "viewer.js", "é", "%ff", "//", "three.module.js", "a" * 300, "%", "..%2f"]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("three-fuzz")
    three = root / "three"
    (three / "build").mkdir(parents=True)
    (three / "three.js").write_text("export const REVISION = 'x';\n")
    (three / "build" / "three.module.js").write_bytes(SECRET)
    (three / "LICENSE").write_bytes(SECRET)
    (three / ".hidden.js").write_bytes(SECRET)
    (root / "secret.js").write_bytes(SECRET)
    (root / "secret.txt").write_bytes(SECRET)
    os.symlink(root / "secret.js", three / "evil.js")
    os.symlink(three / "three.js", three / "alias.js")
    os.symlink(root, three / "up")
    data = root / "data"
    data.mkdir()
    (data / "char.glb").write_bytes(b"glTF-allowed")
    (data / "neighbour.glb").write_bytes(SECRET)
    s = S.Site(three)
    s.add_file(data / "char.glb")
    allowed = {os.path.realpath(p) for p in s.allowed_paths()} | \
        {os.path.realpath(three / "three.js")}
    return s, allowed


def case(rng: random.Random) -> str:
    n = rng.randint(1, 6)
    parts = [rng.choice(PIECES) for _ in range(n)]
    head = rng.choice(["/three/", "/", "/f/", "/three//", "//", ""])
    return head + "/".join(parts)


def check(site, allowed, path: str) -> Outcome:
    try:
        res = site.resolve(path)
    except Exception as e:  # noqa: BLE001 - the resolver must never raise
        return Outcome("crash", f"{type(e).__name__}: {e}")
    if res is None or res.data is not None:
        return Outcome("ok")
    real = os.path.realpath(res.path)
    if real not in allowed or SECRET in open(real, "rb").read():
        return Outcome("crash", f"served {real}")
    return Outcome("ok")


def run(site, n: int, seed: int) -> Tally:
    s, allowed = site
    rng = random.Random(seed)
    tally = Tally("viewer /three/ paths")
    for _ in range(n):
        p = case(rng)
        tally.add(check(s, allowed, p), repr(p))
    return tally


def test_three_paths_quick(site):
    tally = run(site, 300, 1)
    tally.assert_clean()
    assert tally.counts["ok"] == 300


@pytest.mark.fuzz
def test_three_paths_long(site, capsys):
    tally = run(site, 10_000, 2)
    with capsys.disabled():
        print("\nfuzz " + tally.line())
    tally.assert_clean()
