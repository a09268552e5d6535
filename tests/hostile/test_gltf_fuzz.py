"""Structure-aware fuzzing of the glTF readers and the GLB writer on the real characters.

Each case mutates a real file (/work/shared/assets: glTF JSON with an external .bin made from a
GLB, GLB, VRM, VRMA): JSON values set out of range, negative, huge, to the wrong type, NaN,
deleted keys and arrays, hierarchy cycles and shared children; URIs pointing outside the folder
(traversal, absolute, ``file:``), at a FIFO, ``/dev/zero``, a symlink out, or ``data:`` of the
wrong size; GLB chunk headers and bytes. The case runs in a forked child (memory cap,
deadline) that reads it the way imurig does (load_rig, read_gltf_animation, read_vrma) and
writes a GLB from what loaded. Outcomes: only ``ok`` or ``error`` (ImuRigError) are allowed.

No read leaves the folder: the child records every file it opens (an audit hook) and fails
when one lies outside the case's folder and imurig's own installation, and a canary file
beside the folder must never appear in an output or an error message.

The quick budget runs by default; ``pytest -m fuzz`` runs 10,000 cases per format.
"""

from __future__ import annotations

import json
import os
import random
import struct
import sys
from pathlib import Path

import pytest

from tests.conftest import shared
from tests.hostile.gltf_files import CANARY
from tests.hostile.harness import Tally, isolated

QUICK, FULL = 120, 10_000
FORMATS = {
    "gltf": "khronos_RiggedFigure.glb",  # written as .gltf + .bin for the case
    "glb": "khronos_CesiumMan.glb",
    "vrm": "vrm0_sphere.vrm",
    "vrma": "vrma_test.vrma",
}
_ALLOWED_ROOTS = tuple({os.path.realpath(p) for p in (sys.prefix, sys.base_prefix,
                                                      sys.exec_prefix)}) + \
    (str(Path(__file__).resolve().parents[2]),)


# --------------------------------------------------------------------------------------------
# the seed files
# --------------------------------------------------------------------------------------------
def _split(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + n])
    rest = data[20 + n:]
    blob = rest[8:8 + struct.unpack_from("<I", rest, 0)[0]] if len(rest) >= 8 else b""
    return doc, blob


def _glb(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc, allow_nan=True).encode()
    js += b" " * (-len(js) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    if blob:
        body += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _seed(fmt: str):
    folder = "vrma" if fmt == "vrma" else "characters"
    data = shared("assets", folder, FORMATS[fmt]).read_bytes()
    return _split(data)


# --------------------------------------------------------------------------------------------
# mutations
# --------------------------------------------------------------------------------------------
def _paths(node, at=(), out=None, limit=4000):
    """Paths to the values of a JSON tree (breadth enough for the whole rig part)."""
    out = [] if out is None else out
    if len(out) >= limit:
        return out
    out.append(at)
    if isinstance(node, dict):
        for k, v in node.items():
            _paths(v, at + (k,), out, limit)
    elif isinstance(node, list):
        for i, v in enumerate(node[:64]):
            _paths(v, at + (i,), out, limit)
    return out


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def _wrong_value(rng: random.Random, old):
    choices = [-1, -(2 ** 31), 2 ** 31, 2 ** 63, 10 ** 30, 0, 1, 3, 7, 255, 65536,
               float("nan"), float("inf"), -0.0, 1.5, "0", "", "../x", None, True, False,
               [], [0], [-1, 5], {}, {"node": 0}, [[[]]]]
    if isinstance(old, int) and not isinstance(old, bool):
        choices += [old + 1, old - 1, old * 1000, -old, old + 2 ** 20]
    if isinstance(old, list):
        choices += [old[:-1], old + old[:1], old[::-1]]
    return rng.choice(choices)


URI_ATTACKS = ["../outside/canary.bin", "%2e%2e/outside/canary.bin", "{canary}",
               "file://{canary}", "file:../outside/canary.bin", "pipe.bin", "/dev/zero",
               "zero.bin", "link.bin", "linkdir/canary.bin", "data:application/octet-stream;"
               "base64,AAAA", "data:,abc", "data:application/octet-stream;base64,####",
               "missing.bin", "sub/../../outside/canary.bin", "..\\outside\\canary.bin",
               "http://127.0.0.1:1/x.bin", "."]


def _mutate_json(rng: random.Random, doc: dict, canary: Path) -> str:
    kind = rng.choice(["value", "value", "value", "delete", "array", "cycle", "uri", "uri",
                       "share"])
    if kind == "uri":
        items = [("buffers", i) for i in range(len(doc.get("buffers") or []))] + \
            [("images", i) for i in range(len(doc.get("images") or []))]
        if not items:
            doc.setdefault("images", []).append({})
            items = [("images", 0)]
        arr, i = rng.choice(items)
        uri = rng.choice(URI_ATTACKS).format(canary=canary)
        doc[arr][i]["uri"] = uri
        return f"{arr}[{i}].uri = {uri!r}"
    nodes = doc.get("nodes") or []
    if kind in ("cycle", "share") and len(nodes) > 2:
        a, b = rng.randrange(len(nodes)), rng.randrange(len(nodes))
        nodes[a].setdefault("children", []).append(b)
        return f"nodes[{a}].children += [{b}] ({kind})"
    if kind == "array":
        key = rng.choice([k for k in doc if k != "asset"] or ["asset"])
        if rng.random() < 0.5:
            del doc[key]
            return f"del {key}"
        doc[key] = _wrong_value(rng, doc[key])
        return f"{key} = {doc[key]!r}"[:200]
    paths = [p for p in _paths(doc) if p and p[0] != "asset"]
    path = rng.choice(paths)
    parent = _get(doc, path[:-1])
    if kind == "delete":
        if isinstance(parent, dict):
            del parent[path[-1]]
        else:
            parent.pop(path[-1])
        return f"del {path}"
    parent[path[-1]] = _wrong_value(rng, parent[path[-1]])
    return f"{path} = {parent[path[-1]]!r}"[:200]


def _mutate_bytes(rng: random.Random, data: bytes) -> tuple[bytes, str]:
    b = bytearray(data)
    n_json = struct.unpack_from("<I", data, 12)[0]
    at_bin = 20 + n_json
    field = rng.choice(["length", "json_len", "bin_len", "bin_kind", "flip", "cut", "append"])
    value = rng.choice([0, 1, 4, 8, len(data) // 2, len(data) - 1, len(data) + 1, 2 ** 31,
                        2 ** 32 - 1])
    if field == "length":
        struct.pack_into("<I", b, 8, value)
    elif field == "json_len":
        struct.pack_into("<I", b, 12, value)
    elif field == "bin_len" and at_bin + 8 <= len(b):
        struct.pack_into("<I", b, at_bin, value)
    elif field == "bin_kind" and at_bin + 8 <= len(b):
        struct.pack_into("<I", b, at_bin + 4, rng.choice([0, 0x4E4F534A, 0xFFFFFFFF]))
    elif field == "flip":
        for _ in range(rng.randint(1, 16)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif field == "cut":
        b = b[:rng.randrange(len(b))]
    else:
        b += bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    return bytes(b), f"bytes: {field} = {value}"


# --------------------------------------------------------------------------------------------
# one case
# --------------------------------------------------------------------------------------------
def _prepare(root: Path) -> tuple[Path, Path]:
    """The case folder (with a FIFO, a /dev/zero link and links out) and the canary."""
    outside = root / "outside"
    outside.mkdir(parents=True, exist_ok=True)
    canary = outside / "canary.bin"
    canary.write_bytes(CANARY * 64)
    case = root / "case"
    case.mkdir(exist_ok=True)
    if not (case / "pipe.bin").exists():
        os.mkfifo(case / "pipe.bin")
        os.symlink("/dev/zero", case / "zero.bin")
        os.symlink(canary, case / "link.bin")
        os.symlink(outside, case / "linkdir")
    return case, canary


def _write_case(fmt: str, case: Path, doc: dict, blob: bytes, raw: bytes | None) -> Path:
    if fmt == "gltf":
        (case / "rig.bin").write_bytes(blob)
        path = case / "rig.gltf"
        path.write_text(json.dumps(doc, allow_nan=True))
        return path
    path = case / {"glb": "rig.glb", "vrm": "rig.vrm", "vrma": "rig.vrma"}[fmt]
    path.write_bytes(raw if raw is not None else _glb(doc, blob))
    return path


def _run_case(path: str, fmt: str, out: str) -> None:
    """What imurig does with the file, under an audit of every file opened."""
    case = os.path.realpath(os.path.dirname(path))
    outside: list[str] = []

    def audit(event, args):
        if event == "open" and isinstance(args[0], (str, bytes, os.PathLike)):
            p = os.path.realpath(os.fsdecode(args[0]))
            if not (p == case or p.startswith(case + os.sep) or p.startswith(_ALLOWED_ROOTS)
                    or p.startswith(os.path.realpath(os.path.dirname(out)))):
                outside.append(p)

    sys.addaudithook(audit)
    try:
        _read_and_write(path, fmt, out)
    finally:
        if outside:
            raise RuntimeError(f"opened files outside the case folder: {outside[:3]}")


def _read_and_write(path: str, fmt: str, out: str) -> None:
    import numpy as np

    from imurig.animation import Animation
    from imurig.io.gltf import read_gltf_animation
    from imurig.rigs import load_rig

    if fmt == "vrma":
        from imurig.io.vrma import read_vrma

        anim = read_vrma(path)
        anim.save(out)
        return
    # the loader and the writer are under test, not the T-pose normalisation (its own tests)
    rig = load_rig(path, require_humanoid=False, normalise=False)
    anim = Animation(rig, np.arange(3) / 30.0, np.repeat(rig.rest_local[None], 3, axis=0))
    anim.save(out)
    try:
        read_gltf_animation(path, rig=rig)
    except Exception as e:  # a file without clips is fine; anything else is re-raised
        if "no animations" not in str(e):
            raise


def _fuzz(fmt: str, cases: int, tmp_path: Path, seed: int = 0) -> Tally:
    import imurig.io.gltf  # noqa: F401 - imported once here, not in every forked case
    import imurig.io.vrma  # noqa: F401
    import imurig.rigs  # noqa: F401

    doc0, blob0 = _seed(fmt)
    text0 = json.dumps(doc0)
    case, canary = _prepare(tmp_path)
    out_dir = tmp_path / "out"
    out_dir.mkdir(exist_ok=True)
    rng = random.Random(f"{fmt}-{seed}")
    tally = Tally(f"glTF fuzz {fmt}")
    for k in range(cases):
        doc = json.loads(text0)
        if fmt == "gltf":
            doc["buffers"][0]["uri"] = "rig.bin"
        raw, what = None, []
        for _ in range(rng.choice([1, 1, 1, 2, 3])):
            try:
                what.append(_mutate_json(rng, doc, canary))
            except (AttributeError, IndexError, KeyError, TypeError, ValueError):
                pass  # an earlier mutation already broke the place this one picked
        if fmt != "gltf" and rng.random() < 0.2:
            raw, w = _mutate_bytes(rng, _glb(doc, blob0))
            what.append(w)
        path = _write_case(fmt, case, doc, blob0, raw)
        out = out_dir / "anim.glb"
        res = isolated(_run_case, str(path), fmt, str(out))
        tally.add(res, f"case {k}: " + "; ".join(what))
        leaked = CANARY.decode() in res.detail or (
            out.exists() and CANARY in out.read_bytes())
        if leaked:
            tally.add(type(res)("crash", "canary leaked"), f"case {k}: " + "; ".join(what))
        if out.exists():
            out.unlink()
        path.unlink()
        if (k + 1) % 1000 == 0:  # long runs report as they go (pytest -s)
            print(tally.line(), flush=True)
    return tally


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_fuzz_gltf_quick(tmp_path, fmt):
    tally = _fuzz(fmt, QUICK // 4 if fmt != "glb" else QUICK // 2, tmp_path)
    print(tally.line())
    tally.assert_clean()
    assert tally.counts["error"] > 0  # the mutations do reach the checks


@pytest.mark.fuzz
@pytest.mark.parametrize("fmt", list(FORMATS))
def test_fuzz_gltf_full(tmp_path, fmt):
    tally = _fuzz(fmt, FULL, tmp_path, seed=1)
    print(tally.line())
    tally.assert_clean()
