"""glTF data for :mod:`imurig.io.gltf`: the checked document, reading accessors and sampling
animation channels, appending bufferViews/accessors and writing GLB, and a new document (nodes,
skin, capsule body) for rigs that do not come from a glTF file.

A document is the plain JSON (dicts and lists, checked by :mod:`imurig.io.gltf_check`) with
numpy views into its buffers: no per-object decoding, so a character loads in milliseconds.

Capsule body: one capsule per bone, from each joint to each child joint (and to its end site
for leaves), in the rig's rest pose (world coordinates, the skeleton's units). Every vertex of
a capsule is fully weighted to the bone's parent joint, so the body moves rigidly with it.
"""

from __future__ import annotations

import copy
import json
import os
import stat
import struct
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import numpy as np

from .. import quat as Q
from ..errors import FormatError, ImuRigError
from ..skeleton import Skeleton
from .atomic import write_bytes, write_text
from .gltf_check import check_document
from .gltf_file import (
    BIN_CHUNK,
    EXPORT_FIX,
    JSON_CHUNK,
    URI_FIX,
    buffer_bytes,
    read_json,
    resolve_uri,
)

_COMPONENT = {5120: "i1", 5121: "u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_CODE = {np.dtype(v).newbyteorder("<"): k for k, v in _COMPONENT.items()}
_N = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, TRIANGLES = 34962, 34963, 4


# --------------------------------------------------------------------------------------------
# the document and its accessors
# --------------------------------------------------------------------------------------------
@dataclass(eq=False, repr=False)
class Doc:
    """A parsed, checked file: its JSON (``gltf``), the bytes of each buffer (exactly
    ``byteLength``) and the checked paths of the files its buffers and images name
    (``{"images[0]": Path}``). Kept with a rig read from it (``source.document``), so
    writing the rig's GLB does not read the file again."""

    gltf: dict
    buffers: list
    path: Path
    files: dict = field(default_factory=dict)

    def __repr__(self) -> str:  # a rig's repr names its file, not megabytes of buffers
        return f"Doc({str(self.path)!r})"

    def items(self, key: str) -> list:
        """A top-level array (``nodes``, ``skins``...), empty when absent."""
        return self.gltf.get(key) or []


def load(path) -> Doc:
    """Parse and check a .glb/.vrm (GLB container) or .gltf (JSON) file; FormatError when it
    is not one, or when it is broken or names files outside its folder."""
    path = Path(path)
    g, blob = read_json(path)
    check_document(g, path)
    files = {}
    for i, im in enumerate(g.get("images") or []):
        uri = im.get("uri")
        if uri is not None and not uri.startswith("data:"):
            files[f"images[{i}]"] = _checked_image(uri, i, path)
    buffers = []
    for i, b in enumerate(g.get("buffers") or []):
        buffers.append(buffer_bytes(b, i, blob, path))
        uri = b.get("uri")
        if uri is not None and not uri.startswith("data:"):
            files[f"buffers[{i}]"] = resolve_uri(uri, path.parent, where=f"buffers[{i}].uri",
                                                 file=path)
    return Doc(g, buffers, path, files)


def _checked_image(uri: str, i: int, path: Path) -> Path:
    """An image file stays in the folder and, when present, is a regular file (imurig does
    not read images; the GLB it writes points at them)."""
    target = resolve_uri(uri, path.parent, where=f"images[{i}].uri", file=path)
    try:
        mode = os.stat(target).st_mode
    except OSError:
        return target  # a missing texture: the character still loads, as in other tools
    if not stat.S_ISREG(mode):
        raise FormatError(f"images[{i}].uri {uri[:200]!r} is not a regular file", file=path,
                          expected="an image file", fix=URI_FIX)
    return target


def accessor(doc: Doc, index: int) -> np.ndarray:
    """Accessor ``index`` as an array ``(count, components)``; float64 for float and
    normalised accessors, the stored integer type otherwise. Handles byteOffset, byteStride,
    matrix column padding and sparse substitution (ranges checked by gltf_check)."""
    g = doc.gltf
    acc = g["accessors"][index]
    dtype, n, count = np.dtype(_COMPONENT[acc["componentType"]]), _N[acc["type"]], acc["count"]
    size = dtype.itemsize
    if acc["type"].startswith("MAT"):
        rows = int(acc["type"][3])
        col = rows * size + (-(rows * size) % 4)  # columns start on 4-byte boundaries
        shape, strides, elem = (count, rows, rows), [0, col, size], col * rows
    else:
        shape, strides, elem = (count, n), [0, size], n * size
    if acc.get("bufferView") is None:
        out = np.zeros((count, n), dtype)
    else:
        bv = g["bufferViews"][acc["bufferView"]]
        buf = doc.buffers[bv["buffer"]]
        start = bv.get("byteOffset", 0) + acc.get("byteOffset", 0)
        strides[0] = bv.get("byteStride") or elem
        out = np.ndarray(shape, dtype, buffer=buf, offset=start, strides=tuple(strides))
        out = out.reshape(count, n).copy()
    sp = acc.get("sparse")
    if sp is not None:
        ivw = g["bufferViews"][sp["indices"]["bufferView"]]
        vvw = g["bufferViews"][sp["values"]["bufferView"]]
        idx = np.frombuffer(doc.buffers[ivw["buffer"]],
                            np.dtype(_COMPONENT[sp["indices"]["componentType"]]), sp["count"],
                            ivw.get("byteOffset", 0) + sp["indices"].get("byteOffset", 0))
        val = np.frombuffer(doc.buffers[vvw["buffer"]], dtype, sp["count"] * n,
                            vvw.get("byteOffset", 0) + sp["values"].get("byteOffset", 0))
        if idx.size and int(idx.max()) >= count:
            raise FormatError(f"accessors[{index}].sparse.indices: index {int(idx.max())} is "
                              f"past the accessor's {count} elements", file=doc.path,
                              expected=f"indices below {count}", fix=EXPORT_FIX)
        out[idx.astype(np.int64)] = val.reshape(-1, n)
    if dtype.kind == "f":
        return out.astype(np.float64)
    if acc.get("normalized"):
        top = float(np.iinfo(dtype).max)
        return np.maximum(out / top, -1.0)
    return out


# --------------------------------------------------------------------------------------------
# animation channels
# --------------------------------------------------------------------------------------------
def sample_channel(t_key: np.ndarray, values: np.ndarray, t: np.ndarray, interp: str,
                   rotation: bool) -> np.ndarray:
    """Channel values at times ``t`` (held before the first / after the last key)."""
    K = t_key.size
    if interp == "CUBICSPLINE":
        v3 = values.reshape(K, 3, -1)
        v, a_in, b_out = v3[:, 1], v3[:, 0], v3[:, 2]
    else:
        v = values.reshape(K, -1)
    if rotation:
        v = Q.from_xyzw(v)
    if K == 1:
        out = np.repeat(v[:1], t.size, axis=0)
    elif interp == "STEP":
        out = v[np.clip(np.searchsorted(t_key, t, "right") - 1, 0, K - 1)]
    else:
        i = np.clip(np.searchsorted(t_key, t, "right") - 1, 0, K - 2)
        dt = t_key[i + 1] - t_key[i]
        u = np.clip((t - t_key[i]) / np.where(dt > 0, dt, 1.0), 0.0, 1.0)
        if interp == "CUBICSPLINE":
            if rotation:
                a_in, b_out = Q.from_xyzw(a_in), Q.from_xyzw(b_out)
            u2, u3 = u * u, u * u * u
            h = np.stack((2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * dt, -2 * u3 + 3 * u2,
                          (u3 - u2) * dt), axis=-1)[..., None]
            out = h[:, 0] * v[i] + h[:, 1] * b_out[i] + h[:, 2] * v[i + 1] + h[:, 3] * a_in[i + 1]
        elif rotation:
            out = Q.slerp(v[i], v[i + 1], u)
        else:
            out = v[i] + u[:, None] * (v[i + 1] - v[i])
    return Q.normalize(out) if rotation else out


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
class Packer:
    """Appends arrays to the binary of buffer 0 as new bufferViews and accessors."""

    def __init__(self, g: dict, blob: bytearray):
        self.g, self.blob = g, blob

    def add(self, array, type_: str, *, target: int | None = None, minmax: bool = False) -> int:
        a = np.ascontiguousarray(array)
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        self.blob.extend(b"\0" * (-len(self.blob) % 4))
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": a.nbytes}
        if target is not None:
            view["target"] = target
        views = self.g.setdefault("bufferViews", [])
        views.append(view)
        self.blob.extend(a.tobytes())
        flat = a.reshape(a.shape[0], -1)
        acc = {"bufferView": len(views) - 1, "componentType": _CODE[a.dtype],
               "count": int(a.shape[0]), "type": type_}
        if minmax:
            acc["min"] = [v.item() for v in flat.min(axis=0)]
            acc["max"] = [v.item() for v in flat.max(axis=0)]
        accs = self.g.setdefault("accessors", [])
        accs.append(acc)
        return len(accs) - 1


def writable_copy(g: dict) -> dict:
    """A copy of a loaded document that writing may change (it appends bufferViews, accessors
    and animations, sets buffer 0 and image URIs, repairs mesh attributes) while the original,
    kept with the rig, stays as read."""
    out = dict(g)
    for key in ("accessors", "animations", "bufferViews", "buffers", "images"):
        if key in out:
            out[key] = [dict(x) for x in out[key]]
    if "meshes" in out:
        out["meshes"] = copy.deepcopy(out["meshes"])
    return out


def document_json(g: dict, *, compact: bool = True) -> str:
    """The JSON text of a document; empty top-level arrays are left out (glTF forbids them)."""
    g = {k: v for k, v in g.items() if not (isinstance(v, list) and not v)}
    try:
        if compact:
            return json.dumps(g, separators=(",", ":"), allow_nan=False)
        return json.dumps(g, indent=1, allow_nan=False)
    except (RecursionError, ValueError) as e:
        raise ImuRigError(f"cannot write the glTF JSON ({type(e).__name__})",
                          fix="re-export the character without deeply nested extras") from None


def companion_bin(path) -> Path:
    """The binary file written beside a ``.gltf`` output: ``walk.gltf`` -> ``walk.bin``."""
    return Path(path).with_suffix(".bin")


def save_document(g: dict, blob: bytearray, path: Path, *, inputs=()) -> None:
    """Write the document as GLB (.glb, .vrm, .vrma...) or, for ``.gltf``, as JSON plus its
    buffer 0 in :func:`companion_bin` (both atomic; the ``.bin`` first, so the JSON never
    names a binary that is not there). ``inputs``: files the ``.bin`` must not replace (the
    rig's own file and the files it references); refused with the fix."""
    g["buffers"][0]["byteLength"] = len(blob)
    if path.suffix.lower() == ".gltf":
        bin_path = companion_bin(path)
        for f in inputs:
            if bin_path.exists() and os.path.exists(f) and os.path.samefile(bin_path, f):
                raise ImuRigError(f"refusing to overwrite the input file {bin_path}: a .gltf "
                                  f"output writes its binary beside it as {bin_path.name}",
                                  file=path, expected="an output whose .bin is not an input",
                                  fix="choose another output name with -o, or write .glb")
        if blob:
            g["buffers"][0]["uri"] = quote(bin_path.name)
            write_bytes(bin_path, bytes(blob))
        else:
            g["buffers"][0].pop("uri", None)
        write_text(path, document_json(g, compact=False))
        return
    g["buffers"][0].pop("uri", None)
    js = document_json(g).encode("utf-8")
    js += b" " * (-len(js) % 4)
    bin_ = bytes(blob) + b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<II", len(js), JSON_CHUNK) + js
    if bin_:
        chunks += struct.pack("<II", len(bin_), BIN_CHUNK) + bin_
    write_bytes(path, struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)


def new_document(sk: Skeleton):
    """A glTF with a node per joint under an armature node, a skin and a capsule body."""
    J = sk.n_joints
    g = {"asset": {"version": "2.0", "generator": "imurig"}, "buffers": [{"byteLength": 0}],
         "bufferViews": [], "accessors": [], "nodes": [], "skins": [], "meshes": [],
         "materials": [], "scenes": [], "animations": []}
    blob = bytearray()
    pk = Packer(g, blob)
    roots = [int(j) for j in np.nonzero(sk.parents < 0)[0]]
    g["nodes"].append({"name": sk.name, "rotation": Q.to_xyzw(sk.root_parent).tolist(),
                       "translation": sk.root_parent_position.tolist(),
                       "children": [1 + j for j in roots]})
    for j in range(J):
        node = {"name": sk.names[j], "rotation": Q.to_xyzw(sk.rest_local[j]).tolist(),
                "translation": sk.offsets[j].tolist()}
        kids = [1 + c for c in sk.children(j)]
        if kids:
            node["children"] = kids
        g["nodes"].append(node)
    M = np.zeros((J, 4, 4))
    M[:, :3, :3] = Q.to_matrix(sk.rest_world())
    M[:, :3, 3] = sk.rest_positions()
    M[:, 3, 3] = 1.0
    ibm = np.linalg.inv(M).transpose(0, 2, 1).reshape(J, 16).astype(np.float32)
    g["skins"].append({"name": sk.name, "joints": list(range(1, J + 1)), "skeleton": 0,
                       "inverseBindMatrices": pk.add(ibm, "MAT4")})
    pos, nrm, joint, tri = body_mesh(sk)
    if len(pos):
        jt = np.zeros((len(pos), 4), np.uint8 if J < 256 else np.uint16)
        jt[:, 0] = joint
        wt = np.zeros((len(pos), 4), np.float32)
        wt[:, 0] = 1.0
        idx = tri.reshape(-1).astype(np.uint16 if len(pos) < 65535 else np.uint32)
        attrs = {"POSITION": pk.add(pos, "VEC3", target=ARRAY_BUFFER, minmax=True),
                 "NORMAL": pk.add(nrm, "VEC3", target=ARRAY_BUFFER),
                 "JOINTS_0": pk.add(jt, "VEC4", target=ARRAY_BUFFER),
                 "WEIGHTS_0": pk.add(wt, "VEC4", target=ARRAY_BUFFER)}
        g["materials"].append({"name": "body", "pbrMetallicRoughness": {
            "baseColorFactor": [0.72, 0.74, 0.78, 1.0], "metallicFactor": 0.0,
            "roughnessFactor": 0.6}})
        g["meshes"].append({"name": f"{sk.name}_body", "primitives": [{
            "attributes": attrs,
            "indices": pk.add(idx, "SCALAR", target=ELEMENT_ARRAY_BUFFER),
            "material": 0, "mode": TRIANGLES}]})
        g["nodes"].append({"name": f"{sk.name}_body", "mesh": 0, "skin": 0})
    g["scenes"].append({"name": sk.name, "nodes": [0] + ([J + 1] if len(pos) else [])})
    g["scene"] = 0
    return g, blob, [1 + j for j in range(J)]


# --------------------------------------------------------------------------------------------
# repairs of a character's own out-of-spec mesh data (write_glb's default)
# --------------------------------------------------------------------------------------------
REPAIRS = ("normals", "weights")
UNIT_TOLERANCE = 1e-6  # a length or weight sum further from 1 than this is rescaled


def repair_mesh_data(doc: Doc, g: dict, blob: bytearray, what) -> dict[str, int]:
    """Replace a character's out-of-spec mesh attributes by fixed copies (new accessors; the
    old ones stay in the buffer, unreferenced): ``"normals"`` scales float NORMALs to unit
    length (renderers normalise them anyway), ``"weights"`` divides float WEIGHTS_0 by
    its sum per vertex (changes the deformation in a player that does not normalise;
    primitives with WEIGHTS_1 are left alone).
    ``doc`` is the original file (its accessors are read), ``g``/``blob`` the document being
    written. Returns the number of accessors replaced per kind."""
    what = tuple(what)
    bad = [w for w in what if w not in REPAIRS]
    if bad:
        raise ValueError(f"unknown repair {bad[0]!r}; expected some of {REPAIRS}")
    pk = Packer(g, blob)
    done: dict[int, int] = {}
    count = {w: 0 for w in what}
    accs = doc.items("accessors")
    for mesh in g.get("meshes") or []:
        for prim in mesh["primitives"]:
            attrs = prim["attributes"]
            names = ["NORMAL"] if "normals" in what else []
            if "weights" in what and "WEIGHTS_1" not in attrs:
                names.append("WEIGHTS_0")
            for attr in names:
                i = attrs.get(attr)
                if i is None or accs[i]["componentType"] != 5126 or \
                        accs[i].get("sparse") is not None:
                    continue
                if i not in done:
                    v = accessor(doc, i)
                    if attr == "NORMAL":
                        n = np.linalg.norm(v, axis=1, keepdims=True)
                        off = (np.abs(n - 1) > UNIT_TOLERANCE) & (n > 0)
                        fixed = np.where(off, v / np.where(n > 0, n, 1), v)
                    else:
                        sm = v.sum(axis=1, keepdims=True)
                        off = (np.abs(sm - 1) > UNIT_TOLERANCE) & (sm > 0)
                        fixed = np.where(off, v / np.where(sm > 0, sm, 1), v)
                    if not off.any():
                        done[i] = i
                    else:
                        done[i] = pk.add(fixed.astype(np.float32), accs[i]["type"],
                                         target=ARRAY_BUFFER, minmax=attr == "NORMAL")
                        count["normals" if attr == "NORMAL" else "weights"] += 1
                attrs[attr] = done[i]
    return count


# --------------------------------------------------------------------------------------------
# capsule body
# --------------------------------------------------------------------------------------------
SEGMENTS = 10  # vertices around each ring
HEMI_RINGS = 3  # rings per hemisphere (the poles are single vertices)
RADIUS_PER_LENGTH = 0.12
RADIUS_MIN, RADIUS_MAX = 0.02, 0.08  # in units of (rig height / 1.7 m)
TORSO_WIDTH = 1.6
_TORSO = {"hips", "spine", "chest", "upperChest"}
_TORSO_CHILD = {"spine", "chest", "upperChest", "neck"}


def _unit_capsule(segments: int = SEGMENTS, hemi: int = HEMI_RINGS):
    """Template of a capsule along +z: unit-sphere directions ``(V, 3)``, top flags ``(V,)``
    (1 for vertices of the top hemisphere, shifted by the bone length) and triangles ``(T, 3)``.

    Vertex ``v = r · dir + L · top · ẑ``; the normal is ``dir``.
    """
    bottom = np.pi - 0.5 * np.pi * np.arange(1, hemi + 1) / hemi  # towards the equator
    top = 0.5 * np.pi * np.arange(hemi, 0, -1) / hemi  # equator to near the top pole
    theta = np.concatenate((bottom, top))
    is_top = np.concatenate((np.zeros(hemi), np.ones(hemi)))
    phi = 2.0 * np.pi * np.arange(segments) / segments
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    rings = np.stack((st * np.cos(phi), st * np.sin(phi), ct * np.ones_like(phi)),
                     axis=-1).reshape(-1, 3)
    dirs = np.concatenate(([[0.0, 0.0, -1.0]], rings, [[0.0, 0.0, 1.0]]))
    flags = np.concatenate(([0.0], np.repeat(is_top, segments), [1.0]))
    n_rings = theta.size
    s = np.arange(segments)
    s1 = (s + 1) % segments
    first, last = 1, 1 + (n_rings - 1) * segments
    pole_top = 1 + n_rings * segments
    # counter-clockwise seen from outside
    tris = [np.stack((np.zeros(segments, int), first + s1, first + s), axis=-1)]
    r = np.arange(n_rings - 1)[:, None]
    a = 1 + r * segments + s  # ring r
    b = a + segments  # ring r + 1 (higher)
    a1 = 1 + r * segments + s1
    b1 = a1 + segments
    tris.append(np.stack((a, a1, b1), axis=-1).reshape(-1, 3))
    tris.append(np.stack((a, b1, b), axis=-1).reshape(-1, 3))
    tris.append(np.stack((np.full(segments, pole_top), last + s, last + s1), axis=-1))
    return dirs, flags, np.concatenate(tris)


def _bones(skeleton: Skeleton):
    """Bone list: parent joint, start and end positions (world, rest pose)."""
    pos = skeleton.rest_positions()
    world = skeleton.rest_world()
    parents = skeleton.parents
    kids = np.nonzero(parents >= 0)[0]
    joint = list(parents[kids])
    start = list(pos[parents[kids]])
    end = list(pos[kids])
    for j, tip in skeleton.end_sites.items():
        joint.append(j)
        start.append(pos[j])
        end.append(pos[j] + Q.rotate(world[j], np.asarray(tip, float)))
    return np.asarray(joint, dtype=np.int64), np.reshape(start, (-1, 3)), np.reshape(end, (-1, 3))


def body_mesh(skeleton: Skeleton):
    """Capsule body of ``skeleton`` in its rest pose.

    Returns ``positions`` (V, 3) float32, ``normals`` (V, 3) float32, ``joints`` (V,) int
    (the joint each vertex is bound to) and ``indices`` (T, 3) int, counter-clockwise.
    """
    joint, start, end = _bones(skeleton)
    d = end - start
    L = np.linalg.norm(d, axis=-1)
    keep = L > 1e-9
    joint, start, d, L = joint[keep], start[keep], d[keep], L[keep]
    if joint.size == 0:
        return (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32),
                np.zeros(0, np.int64), np.zeros((0, 3), np.int64))
    pos = skeleton.rest_positions()
    extent = float(np.max(np.ptp(pos, axis=0))) if len(pos) > 1 else 1.0
    unit = extent / 1.7 if extent > 1e-9 else 1.0
    r = np.clip(RADIUS_PER_LENGTH * L, RADIUS_MIN * unit, RADIUS_MAX * unit)
    bone_of = skeleton.bone_of_joint()
    kid_bone = {}
    for c in range(skeleton.n_joints):
        if skeleton.parents[c] >= 0:
            kid_bone.setdefault(int(skeleton.parents[c]), []).append(bone_of.get(c))
    torso = np.array([bone_of.get(int(j)) in _TORSO and
                      any(b in _TORSO_CHILD for b in kid_bone.get(int(j), []))
                      for j in joint])
    r = np.where(torso, r * TORSO_WIDTH, r)

    dirs, flags, tris = _unit_capsule()
    q = Q.between_vectors(np.array([0.0, 0.0, 1.0]), d)  # (B, 4): +z onto the bone
    local = r[:, None, None] * dirs[None] + (L[:, None] * flags[None])[..., None] \
        * np.array([0.0, 0.0, 1.0])
    positions = start[:, None, :] + Q.rotate(q[:, None, :], local)
    normals = Q.rotate(q[:, None, :], np.broadcast_to(dirs, local.shape))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    V = dirs.shape[0]
    indices = tris[None] + (np.arange(joint.size) * V)[:, None, None]
    return (positions.reshape(-1, 3).astype(np.float32),
            normals.reshape(-1, 3).astype(np.float32),
            np.repeat(joint, V), indices.reshape(-1, 3))
