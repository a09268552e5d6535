"""Test characters made from the shipped VRM 0.x sample sphere (CC0), parsed and packed with
``struct``/``json`` here, independently of imurig's glTF code.

:func:`vrm1_sphere`: the sphere as a VRM 1.0 character. VRM 1.0 characters face +z (0.x ones
-z), so the whole character is turned 180° about y first: every node translation, vertex
position and normal, and every inverse bind matrix (``D M D``, ``D = diag(-1, 1, -1, 1)``);
then ``VRMC_vrm`` (meta, humanoid, expressions, look-at, first person) and
``VRMC_springBone`` (a collider and a spring) replace the 0.x extension.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from imurig.samples import FILES

SPHERE = FILES / "sphere.vrm"
JSON_CHUNK, BIN_CHUNK = 0x4E4F534A, 0x004E4942
TURN = np.array([-1.0, 1.0, -1.0])  # 180° about y on x, y, z


def read_glb(path) -> tuple[dict, bytes]:
    """JSON and binary chunk of a GLB."""
    data = Path(path).read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert magic == b"glTF" and version == 2 and length == len(data)
    n, kind = struct.unpack_from("<II", data, 12)
    assert kind == JSON_CHUNK
    js = json.loads(data[20:20 + n])
    rest = data[20 + n:]
    if not rest:
        return js, b""
    m, kind = struct.unpack_from("<II", rest)
    assert kind == BIN_CHUNK
    return js, rest[8:8 + m]


def pack_glb(js: dict, blob: bytes) -> bytes:
    j = json.dumps(js).encode()
    j += b" " * (-len(j) % 4)
    b = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(j), JSON_CHUNK) + j + struct.pack("<II", len(b), BIN_CHUNK) + b
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _float_view(js, blob: bytearray, acc: int, n: int) -> np.ndarray:
    a = js["accessors"][acc]
    bv = js["bufferViews"][a["bufferView"]]
    assert a["componentType"] == 5126 and bv.get("byteStride") in (None, 4 * n)
    off = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
    return np.frombuffer(blob, "<f4", a["count"] * n, off).reshape(-1, n)


def vrm1_sphere(out) -> Path:
    """Write the sphere as a VRM 1.0 character facing +z (module docstring) to ``out``."""
    js, data = read_glb(SPHERE)
    blob = bytearray(data)
    for node in js["nodes"]:
        if "translation" in node:
            node["translation"] = (np.asarray(node["translation"]) * TURN).tolist()
        assert node.get("rotation", [0, 0, 0, 1]) == [0, 0, 0, 1] and "matrix" not in node
    done = set()
    for mesh in js["meshes"]:
        for prim in mesh["primitives"]:
            for attr in ("POSITION", "NORMAL"):
                i = prim["attributes"][attr]
                if i in done:
                    continue
                done.add(i)
                v = _float_view(js, blob, i, 3)
                v[:] = v * TURN.astype(np.float32)
                if "min" in js["accessors"][i]:
                    lo, hi = np.asarray(js["accessors"][i]["min"]), \
                        np.asarray(js["accessors"][i]["max"])
                    turned = np.stack([lo * TURN, hi * TURN])
                    js["accessors"][i]["min"] = turned.min(axis=0).tolist()
                    js["accessors"][i]["max"] = turned.max(axis=0).tolist()
    D = np.diag([-1.0, 1.0, -1.0, 1.0]).astype(np.float32)
    for skin in js["skins"]:
        m = _float_view(js, blob, skin["inverseBindMatrices"], 16).reshape(-1, 4, 4)
        m[:] = np.transpose(D @ np.transpose(m, (0, 2, 1)) @ D, (0, 2, 1))  # column-major
    old = js["extensions"].pop("VRM")
    bones = {b["bone"]: {"node": b["node"]} for b in old["humanoid"]["humanBones"]}
    mesh_node = next(i for i, n in enumerate(js["nodes"]) if "mesh" in n)
    js["extensions"]["VRMC_vrm"] = {
        "specVersion": "1.0",
        "meta": {"name": "sphere", "version": "1", "authors": ["FMS_Cat"],
                 "licenseUrl": "https://vrm.dev/licenses/1.0/", "avatarPermission": "everyone",
                 "commercialUsage": "corporation", "allowRedistribution": True},
        "humanoid": {"humanBones": bones},
        "expressions": {"preset": {"happy": {"isBinary": False, "morphTargetBinds": []}}},
        "lookAt": {"type": "bone", "offsetFromHeadBone": [0.0, 0.06, 0.0]},
        "firstPerson": {"meshAnnotations": [{"node": mesh_node, "type": "both"}]}}
    js["extensions"]["VRMC_springBone"] = {
        "specVersion": "1.0",
        "colliders": [{"node": bones["head"]["node"],
                       "shape": {"sphere": {"offset": [0.0, 0.0, 0.0], "radius": 0.1}}}],
        "colliderGroups": [{"name": "head", "colliders": [0]}],
        "springs": [{"name": "arm", "colliderGroups": [0],
                     "joints": [{"node": bones["leftLowerArm"]["node"], "stiffness": 1.0},
                                {"node": bones["leftHand"]["node"]}]}]}
    js["extensionsUsed"] = [e for e in js["extensionsUsed"] if e != "VRM"] + \
        ["VRMC_vrm", "VRMC_springBone"]
    out = Path(out)
    out.write_bytes(pack_glb(js, bytes(blob)))
    return out
