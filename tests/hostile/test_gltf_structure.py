"""Broken glTF structure is a FormatError naming the file and the JSON path, never a
traceback: indices out of range, negative or huge counts/offsets/strides, ranges outside the
bufferView or buffer, no buffers, NaN transforms, wrong JSON types, hierarchy cycles, nodes
with two parents, deep JSON, GLB chunk lengths that disagree with the file, and the node and
joint caps (refused quickly, with no quadratic work below them)."""

from __future__ import annotations

import copy
import json
import struct

import numpy as np
import pytest

from imurig.errors import FormatError
from imurig.io.gltf import read_gltf_animation, read_gltf_rig
from tests.hostile.gltf_files import chain_doc, chain_ibm, glb_bytes
from tests.hostile.harness import isolated

IBM = chain_ibm()


def _anim_doc() -> dict:
    """The chain rig in a GLB with a 3-key rotation animation on j2."""
    t = np.array([0.0, 0.5, 1.0], "<f4").tobytes()
    q = np.array([[0, 0, 0, 1], [0, 0.383, 0, 0.924], [0, 0.707, 0, 0.707]], "<f4").tobytes()
    doc = chain_doc(None, len(IBM) + len(t) + len(q))
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": len(IBM), "byteLength": len(t)},
                           {"buffer": 0, "byteOffset": len(IBM) + len(t), "byteLength": len(q)}]
    doc["accessors"] += [{"bufferView": 1, "componentType": 5126, "count": 3, "type": "SCALAR",
                          "min": [0.0], "max": [1.0]},
                         {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC4"}]
    doc["animations"] = [{"name": "turn", "samplers": [{"input": 1, "output": 2}],
                          "channels": [{"sampler": 0, "target": {"node": 2,
                                                                 "path": "rotation"}}]}]
    return doc, IBM + t + q


def _write(tmp_path, doc, blob, name="case.glb"):
    """The GLB; an infinite number is written as 1e400 (valid JSON that parses to inf)."""
    path = tmp_path / name
    path.write_bytes(_glb_1e400(doc, blob))
    return path


def _glb_1e400(doc, blob) -> bytes:
    data = glb_bytes(doc, blob)
    n = struct.unpack_from("<I", data, 12)[0]
    js = data[20:20 + n].replace(b"-Infinity", b"-1e400").replace(b"Infinity", b"1e400")
    js += b" " * (-len(js) % 4)
    rest = data[20 + n:]
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def test_the_base_case_loads(tmp_path):
    doc, blob = _anim_doc()
    path = _write(tmp_path, doc, blob)
    rig = read_gltf_rig(path)
    anim = read_gltf_animation(path)
    assert rig.n_joints == 4 and anim.n_frames == 3


def _set(path: str, value):
    def mutate(doc):
        *head, last = path.replace("]", "").replace("[", ".").split(".")
        d = doc
        for k in head:
            d = d[int(k)] if isinstance(d, list) else d[k]
        if value is DELETE:
            del d[int(last) if isinstance(d, list) else last]
        else:
            d[int(last) if isinstance(d, list) else last] = value
    return mutate


DELETE = object()

# (mutation, the JSON path the error must name)
CASES = {
    "accessor index out of range": (_set("skins.0.inverseBindMatrices", 7),
                                    "skins[0].inverseBindMatrices"),
    "bufferView index out of range": (_set("accessors.0.bufferView", 9),
                                      "accessors[0].bufferView"),
    "buffer index out of range": (_set("bufferViews.0.buffer", 3), "bufferViews[0].buffer"),
    "skin joint out of range": (_set("skins.0.joints.2", 40), "skins[0].joints[2]"),
    "skin joint negative": (_set("skins.0.joints.0", -1), "skins[0].joints[0]"),
    "skin joint listed twice": (_set("skins.0.joints", [1, 2, 2, 4]), "skins[0].joints"),
    "skeleton out of range": (_set("skins.0.skeleton", 99), "skins[0].skeleton"),
    "negative count": (_set("accessors.0.count", -4), "accessors[0].count"),
    "zero count": (_set("accessors.0.count", 0), "accessors[0].count"),
    "huge count": (_set("accessors.0.count", 10 ** 12), "accessors[0]"),
    "count as string": (_set("accessors.0.count", "4"), "accessors[0].count"),
    "count as float": (_set("accessors.0.count", 4.0), "accessors[0].count"),
    "negative byteOffset": (_set("accessors.0.byteOffset", -64), "accessors[0].byteOffset"),
    "offset past the view": (_set("accessors.0.byteOffset", 64), "accessors[0]"),
    "negative view offset": (_set("bufferViews.0.byteOffset", -8), "bufferViews[0].byteOffset"),
    "view past the buffer": (_set("bufferViews.0.byteOffset", 100), "bufferViews[0]"),
    "negative stride": (_set("bufferViews.0.byteStride", -64), "bufferViews[0].byteStride"),
    "stride smaller than the element": (_set("bufferViews.0.byteStride", 4),
                                        "bufferViews[0].byteStride"),
    "stride too large for the view": (_set("bufferViews.0.byteStride", 128), "accessors[0]"),
    "no buffers": (_set("buffers", DELETE), "bufferViews[0].buffer"),
    "buffers null": (_set("buffers", None), "buffers"),
    "byteOffset null": (_set("accessors.0.byteOffset", None), "accessors[0].byteOffset"),
    "rotation null": (_set("nodes.2.rotation", None), "nodes[2].rotation"),
    "componentType a list": (_set("accessors.0.componentType", [5126]),
                             "accessors[0].componentType"),
    "uri naming the folder": (_set("buffers.0.uri", "."), "buffers[0].uri"),
    "buffers an object": (_set("buffers", {"0": {}}), "buffers"),
    "negative byteLength": (_set("buffers.0.byteLength", -1), "buffers[0].byteLength"),
    "byteLength past the chunk": (_set("buffers.0.byteLength", 10 ** 6), "buffers[0]"),
    "unknown componentType": (_set("accessors.0.componentType", 5130),
                              "accessors[0].componentType"),
    "unknown type": (_set("accessors.0.type", "MAT5"), "accessors[0].type"),
    "IBM accessor of VEC3": (_set("accessors.0.type", "VEC3"), "skins[0].inverseBindMatrices"),
    "infinite node matrix": (_set("nodes.1.matrix", [float("inf")] * 16), "nodes[1].matrix"),
    "infinite translation": (_set("nodes.2.translation", [0, -float("inf"), 0]),
                             "nodes[2].translation"),
    "short rotation": (_set("nodes.2.rotation", [0, 0, 1]), "nodes[2].rotation"),
    "zero rotation": (_set("nodes.2.rotation", [0, 0, 0, 0]), "nodes[2].rotation"),
    "rotation of strings": (_set("nodes.2.rotation", ["0", "0", "0", "1"]),
                            "nodes[2].rotation"),
    "scale null": (_set("nodes.2.scale", "big"), "nodes[2].scale"),
    "node a list": (_set("nodes.3", [1, 2]), "nodes[3]"),
    "node null": (_set("nodes.3", None), "nodes[3]"),
    "name a number": (_set("nodes.3.name", 7), "nodes[3].name"),
    "children a number": (_set("nodes.1.children", 2), "nodes[1].children"),
    "child out of range": (_set("nodes.1.children", [2, 77]), "nodes[1].children[1]"),
    "cycle": (_set("nodes.4.children", [1]), "nodes"),
    "self child": (_set("nodes.4.children", [4]), "nodes[4].children"),
    "two parents": (_set("nodes.0.children", [1, 3]), "nodes[2].children"),
    "mesh out of range": (_set("nodes.1.mesh", 0), "nodes[1].mesh"),
    "skin out of range": (_set("nodes.1.skin", 5), "nodes[1].skin"),
    "scene out of range": (_set("scene", 4), "scene"),
    "scene node out of range": (_set("scenes.0.nodes", [12]), "scenes[0].nodes[0]"),
    "skins a dict": (_set("skins", {"joints": []}), "skins"),
    "no joints": (_set("skins.0.joints", []), "skins[0].joints"),
    "sampler out of range": (_set("animations.0.channels.0.sampler", 3),
                             "animations[0].channels[0].sampler"),
    "sampler input out of range": (_set("animations.0.samplers.0.input", 30),
                                   "animations[0].samplers[0].input"),
    "sampler input not scalar": (_set("animations.0.samplers.0.input", 2),
                                 "animations[0].samplers[0].input"),
    "output count mismatch": (_set("animations.0.samplers.0.interpolation", "CUBICSPLINE"),
                              "animations[0].samplers[0].output"),
    "unknown interpolation": (_set("animations.0.samplers.0.interpolation", "SMOOTH"),
                              "animations[0].samplers[0].interpolation"),
    "target node out of range": (_set("animations.0.channels.0.target.node", 50),
                                 "animations[0].channels[0].target.node"),
    "target missing": (_set("animations.0.channels.0.target", DELETE),
                       "animations[0].channels[0].target"),
    "path missing": (_set("animations.0.channels.0.target.path", DELETE),
                     "animations[0].channels[0].target.path"),
    "translation from a VEC4": (_set("animations.0.channels.0.target.path", "translation"),
                                "animations[0].samplers[0].output"),
    "sparse count past count": (_set("accessors.0.sparse", {
        "count": 9, "indices": {"bufferView": 0, "componentType": 5123},
        "values": {"bufferView": 0}}), "accessors[0].sparse.count"),
    "sparse indices of floats": (_set("accessors.0.sparse", {
        "count": 1, "indices": {"bufferView": 0, "componentType": 5126},
        "values": {"bufferView": 0}}), "accessors[0].sparse.indices.componentType"),
    "sparse values past the view": (_set("accessors.0.sparse", {
        "count": 4, "indices": {"bufferView": 0, "componentType": 5125},
        "values": {"bufferView": 0, "byteOffset": 200}}), "accessors[0].sparse.values"),
    "sparse without indices": (_set("accessors.0.sparse", {
        "count": 1, "values": {"bufferView": 0}}), "accessors[0].sparse.indices"),
    "mesh without primitives": (_set("meshes", [{"primitives": []}]), "meshes[0].primitives"),
    "image bufferView out of range": (_set("images", [{"bufferView": 8}]),
                                      "images[0].bufferView"),
    "texture source out of range": (_set("textures", [{"source": 2}]), "textures[0].source"),
    "VRM humanoid node out of range": (_set("extensions", {"VRMC_vrm": {"humanoid": {
        "humanBones": {"hips": {"node": 40}}}}}), "extensions.VRMC_vrm.humanoid.humanBones"),
    "VRM 0 humanBones an object": (_set("extensions", {"VRM": {"humanoid": {
        "humanBones": {"hips": 1}}}}), "extensions.VRM.humanoid.humanBones"),
    "extensions a list": (_set("extensions", [1]), "extensions"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_broken_structure_is_a_format_error_naming_the_json_path(tmp_path, name):
    mutate, where = CASES[name]
    doc, blob = _anim_doc()
    doc = copy.deepcopy(doc)
    mutate(doc)
    path = _write(tmp_path, doc, blob)
    for read in (read_gltf_rig, read_gltf_animation):
        with pytest.raises(FormatError) as e:
            read(path)
        msg = str(e.value)
        assert where in msg and "case.glb" in msg and e.value.fix and e.value.expected, msg


def test_sparse_index_past_the_count_is_refused(tmp_path):
    """A sparse index is data, checked when the accessor is read."""
    doc, blob = _anim_doc()
    extra = np.array([7], "<u4").tobytes() + np.zeros(16, "<f4").tobytes()
    doc["buffers"][0]["byteLength"] = len(blob) + len(extra)
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": len(blob), "byteLength": 4},
                           {"buffer": 0, "byteOffset": len(blob) + 4, "byteLength": 64}]
    doc["accessors"][0]["sparse"] = {"count": 1,
                                     "indices": {"bufferView": 3, "componentType": 5125},
                                     "values": {"bufferView": 4}}
    with pytest.raises(FormatError, match=r"accessors\[0\]\.sparse\.indices"):
        read_gltf_rig(_write(tmp_path, doc, blob + extra))


def test_nan_key_times_and_values_are_refused(tmp_path):
    doc, blob = _anim_doc()
    t_at = len(IBM)
    bad_t = blob[:t_at] + np.array([0.0, np.nan, 1.0], "<f4").tobytes() + blob[t_at + 12:]
    with pytest.raises(FormatError, match=r"animations\[0\]\.samplers\[0\]\.input"):
        read_gltf_animation(_write(tmp_path, doc, bad_t))
    back = blob[:t_at] + np.array([1.0, 0.5, 0.0], "<f4").tobytes() + blob[t_at + 12:]
    with pytest.raises(FormatError, match="strictly increasing"):
        read_gltf_animation(_write(tmp_path, doc, back))
    bad_q = blob[:-4] + np.array([np.inf], "<f4").tobytes()
    with pytest.raises(FormatError, match=r"samplers\[0\]\.output"):
        read_gltf_animation(_write(tmp_path, doc, bad_q))


@pytest.mark.parametrize("node", [1, 2])
def test_mirrored_joint_is_a_rig_error(tmp_path, node):
    """A negative scale (a mirroring) on a joint has no rotation: RigError, not a traceback."""
    from imurig.errors import RigError

    doc, blob = _anim_doc()
    doc["nodes"][node]["scale"] = [-1.0, 1.0, 1.0]
    with pytest.raises(RigError, match="mirroring") as e:
        read_gltf_rig(_write(tmp_path, doc, blob))
    assert "case.glb" in str(e.value) and e.value.fix


def test_nan_inverse_bind_matrix_is_refused(tmp_path):
    doc, blob = _anim_doc()
    bad = np.array([np.nan], "<f4").tobytes() + blob[4:]
    with pytest.raises(FormatError, match=r"skins\[0\]\.inverseBindMatrices"):
        read_gltf_rig(_write(tmp_path, doc, bad))


def test_nan_literal_in_json_is_refused(tmp_path):
    doc, blob = _anim_doc()
    js = json.dumps(doc).replace('"translation": [0.0, 0.3, 0.01]',
                                 '"translation": [NaN, 0.3, 0.01]')
    assert "NaN" in js
    path = tmp_path / "nan.gltf"
    doc["buffers"][0]["uri"] = "nan.bin"
    (tmp_path / "nan.bin").write_bytes(blob)
    path.write_text(js.replace('"buffers": [{', '"buffers": [{"uri": "nan.bin", '))
    with pytest.raises(FormatError, match="NaN") as e:
        read_gltf_rig(path)
    assert "nan.gltf" in str(e.value)


@pytest.mark.parametrize("where", ["extras", "nodes"])
def test_deep_json_is_a_format_error(tmp_path, where):
    doc, blob = _anim_doc()
    text = json.dumps(doc)
    deep = "[" * 100_000 + "]" * 100_000
    text = text[:-1] + f', "{where}2": {deep}}}' if where == "extras" else \
        text.replace('"nodes": [', '"nodes": [' + deep + ",", 1)
    path = tmp_path / "deep.gltf"
    (tmp_path / "deep.bin").write_bytes(blob)
    path.write_text(text.replace('"buffers": [{', '"buffers": [{"uri": "deep.bin", '))
    res = isolated(read_gltf_rig, path, timeout=60)
    assert res.kind == "error" and "deep.gltf" in res.detail, res


def _glb_header_cases(good: bytes) -> dict:
    n_json = struct.unpack_from("<I", good, 12)[0]
    at_bin = 20 + n_json
    cases = {
        "truncated": good[:len(good) - 10],
        "header longer than the file": good[:8] + struct.pack("<I", len(good) + 100) + good[12:],
        "header shorter than the file": good[:8] + struct.pack("<I", len(good) - 8) + good[12:],
        "trailing bytes": good + b"\0" * 8,
        "json chunk past the end": good[:12] + struct.pack("<I", 10 ** 9) + good[16:],
        "bin chunk past the end": good[:at_bin] + struct.pack("<I", 10 ** 9)
        + good[at_bin + 4:],
        "bin chunk short": good[:at_bin] + struct.pack("<I", 16) + good[at_bin + 4:at_bin + 24],
        "first chunk not json": good[:16] + b"BIN\0" + good[20:],
        "cut inside a chunk header": good[:at_bin + 4],
        "version 1": good[:4] + struct.pack("<I", 1) + good[8:],
    }
    for name in ("bin chunk short", "cut inside a chunk header"):
        data = cases[name]
        cases[name] = data[:8] + struct.pack("<I", len(data)) + data[12:]
    return cases


def test_glb_chunk_lengths_that_disagree_with_the_file_are_refused(tmp_path):
    doc, blob = _anim_doc()
    good = glb_bytes(doc, blob)
    for name, data in _glb_header_cases(good).items():
        path = tmp_path / "bad.glb"
        path.write_bytes(data)
        with pytest.raises(FormatError) as e:
            read_gltf_rig(path)
        assert "bad.glb" in str(e.value) and e.value.fix, name


def _many_nodes(tmp_path, n: int, joints: int, chain: bool) -> object:
    """A GLB with ``n`` nodes (a chain, or a flat list under one root) and a skin on the first
    ``joints`` of them (no IBMs: the node pose)."""
    if chain:
        nodes = [{"name": f"n{i}", "children": [i + 1], "translation": [0, 0.01, 0]}
                 for i in range(n - 1)] + [{"name": f"n{n - 1}"}]
    else:
        nodes = [{"name": "root", "children": list(range(1, n))}] + \
            [{"name": f"n{i}"} for i in range(1, n)]
    doc = {"asset": {"version": "2.0"}, "nodes": nodes,
           "skins": [{"joints": list(range(joints))}], "scenes": [{"nodes": [0]}]}
    path = tmp_path / f"many_{n}_{chain}.glb"
    path.write_bytes(glb_bytes(doc, b""))
    return path


def test_node_cap_refuses_a_300k_node_file(tmp_path):
    from imurig.io.gltf_check import MAX_NODES

    path = _many_nodes(tmp_path, 300_000, 10, chain=False)
    assert path.stat().st_size > 4_000_000
    res = isolated(read_gltf_rig, path, timeout=60)
    assert res.kind == "error" and f"({MAX_NODES})" in res.detail and "nodes" in res.detail, res


def test_joint_cap_is_a_format_error(tmp_path):
    from imurig.io.gltf_check import MAX_JOINTS

    path = _many_nodes(tmp_path, MAX_JOINTS + 10, MAX_JOINTS + 1, chain=False)
    with pytest.raises(FormatError, match=r"skins\[0\]\.joints"):
        read_gltf_rig(path)


def test_deep_chain_at_the_caps_loads(tmp_path):
    """A chain of as many nodes and joints as the caps allow: no recursion, no per-joint walk up
    the chain (one quadratic step would take hours and hit the generous deadline)."""
    from imurig.io.gltf_check import MAX_JOINTS, MAX_NODES

    path = _many_nodes(tmp_path, MAX_NODES, MAX_JOINTS, chain=True)
    res = isolated(_n_joints, path, timeout=240)
    assert res.kind == "ok" and res.detail == str(MAX_JOINTS), res


class _Count(int):
    @property
    def __hostile_check__(self):
        return int(self)


def _n_joints(path):
    return _Count(read_gltf_rig(path).n_joints)
