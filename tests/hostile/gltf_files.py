"""Small glTF rigs for the hostile-input tests: a 4-joint chain whose inverse bind matrices live
in a buffer the test chooses (an external .bin, a data: URI, a GLB chunk), and the canary file
outside the rig's folder whose bytes must never reach an output or an error."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

CANARY = b"CANARY-OUTSIDE-THE-RIG-FOLDER"


def chain_nodes() -> list[dict]:
    nodes = [{"name": "Armature", "children": [1]}]
    for i in range(1, 5):
        q = Rotation.from_rotvec([0.1 * i, 0.2, -0.05 * i]).as_quat().tolist()
        nodes.append({"name": f"j{i}", "translation": [0.0, 0.3, 0.01 * i], "rotation": q})
        if i < 4:
            nodes[-1]["children"] = [i + 1]
    return nodes


def chain_ibm() -> bytes:
    """Inverse bind matrices of the chain's node pose, column-major float32 (scipy FK)."""
    world, M = [], np.eye(4)
    for node in chain_nodes()[1:]:
        L = np.eye(4)
        L[:3, :3] = Rotation.from_quat(node["rotation"]).as_matrix()
        L[:3, 3] = node["translation"]
        M = M @ L
        world.append(M)
    return np.linalg.inv(np.array(world)).transpose(0, 2, 1).astype("<f4").tobytes()


def chain_doc(uri: str | None, byte_length: int) -> dict:
    """The chain rig with its one buffer at ``uri`` (None: the GLB binary chunk)."""
    buf = {"byteLength": byte_length}
    if uri is not None:
        buf["uri"] = uri
    return {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": chain_nodes(), "buffers": [buf],
            "bufferViews": [{"buffer": 0, "byteLength": len(chain_ibm())}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4,
                           "type": "MAT4"}],
            "skins": [{"joints": [1, 2, 3, 4], "inverseBindMatrices": 0}]}


def canary_payload() -> bytes:
    """Valid IBM bytes followed by the canary: a file that loads, if it is ever opened."""
    return chain_ibm() + CANARY


def glb_bytes(doc: dict, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<II", len(js), 0x4E4F534A) + js
    if blob:
        chunks += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def data_uri(data: bytes) -> str:
    return "data:application/octet-stream;base64," + base64.b64encode(data).decode()


def layout(root: Path) -> tuple[Path, Path]:
    """``root/rig`` (the rig's folder) and ``root/outside/canary.bin`` (never to be read)."""
    rig, outside = root / "rig", root / "outside"
    rig.mkdir(parents=True, exist_ok=True)
    outside.mkdir(exist_ok=True)
    canary = outside / "canary.bin"
    canary.write_bytes(canary_payload())
    return rig, canary


def write_gltf(path: Path, uri: str | None, byte_length: int | None = None, **extra) -> Path:
    doc = chain_doc(uri, len(canary_payload()) if byte_length is None else byte_length)
    doc.update(extra)
    path.write_text(json.dumps(doc))
    return path
