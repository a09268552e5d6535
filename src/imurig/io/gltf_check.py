"""Structural checks of a glTF document (the parsed JSON) before anything is read from it.

:func:`check_document` verifies every index, count, offset, stride and range imurig (or the
GLB it writes) relies on: buffers, bufferViews, accessors (sparse too), nodes (children form
a forest: no cycle, no node with two parents; finite transforms), skins, meshes, scenes,
animations, images, textures and the VRM humanoid maps. A problem is a FormatError naming the
JSON path (``accessors[3].count``), what was expected and a fix; later code indexes freely.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..errors import FormatError
from .gltf_file import EXPORT_FIX, MAX_FILE_BYTES

COMPONENT_SIZE = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
N_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
FLOAT = 5126
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
# Game and VRM characters have a few hundred to a few thousand nodes and up to ~1000 joints
# (fingers, face, hair and cloth bones); the caps are far above that and keep a hostile file
# from making imurig do millions of per-node steps.
MAX_NODES = 100_000
MAX_JOINTS = 10_000
# An accessor without a bufferView is zeros imurig allocates: bound it like a buffer.
MAX_ZERO_BYTES = MAX_FILE_BYTES // 4
_ARRAYS = ("accessors", "animations", "buffers", "bufferViews", "cameras", "images",
           "materials", "meshes", "nodes", "samplers", "scenes", "skins", "textures")


class _Checker:
    def __init__(self, g: dict, path: Path):
        self.g, self.path = g, path
        for k in _ARRAYS:
            if self.present(g, k, ""):
                self.array(g[k], k)
        self.n = {k: len(g.get(k) or []) for k in _ARRAYS}

    def fail(self, where: str, problem: str, expected: str):
        where = where.lstrip(".")  # top-level keys are named without a leading dot
        raise FormatError(f"{where}: {problem}", file=self.path, expected=expected,
                          fix=EXPORT_FIX)

    # -- values ------------------------------------------------------------------------------
    # An optional property is absent or of its type: an explicit null is refused (the schema
    # does), so that later code can read ``d.get(key, default)`` without meeting None.
    def present(self, d: dict, key: str, where: str) -> bool:
        if key not in d:
            return False
        if d[key] is None:
            self.fail(f"{where}.{key}", "is null", "the property left out, or a value")
        return True

    def obj(self, v, where: str) -> dict:
        if not isinstance(v, dict):
            self.fail(where, f"is {_kind(v)}", "a JSON object")
        return v

    def array(self, v, where: str, *, min_items: int = 0) -> list:
        if not isinstance(v, list) or len(v) < min_items:
            self.fail(where, f"is {_kind(v)}", "an array" + (
                f" of at least {min_items} item{'s' * (min_items != 1)}" if min_items else ""))
        return v

    def integer(self, d: dict, key: str, where: str, *, lo: int = 0, hi: int | None = None,
                default=None, required: bool = False):
        if not self.present(d, key, where):
            if required:
                self.fail(f"{where}.{key}", "is missing", "an integer")
            return default
        v = d[key]
        if type(v) is not int or v < lo or (hi is not None and v > hi):
            rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            self.fail(f"{where}.{key}", f"is {_show(v)}", f"an integer {rng}")
        return v

    def index(self, d: dict, key: str, kind: str, where: str, *, required: bool = False):
        n = self.n[kind]
        if not self.present(d, key, where) and not required:
            return None
        v = d.get(key)
        if type(v) is not int or not 0 <= v < n:
            self.fail(f"{where}.{key}", f"is {_show(v)}, not one of the {n} {kind}",
                      f"an index into {kind} (0..{n - 1})" if n else f"no reference: the "
                      f"file has no {kind}")
        return v

    def indices(self, d: dict, key: str, kind: str, where: str, *, min_items: int = 0,
                unique: bool = True) -> list:
        if not self.present(d, key, where) and not min_items:
            return []
        items = self.array(d.get(key), f"{where}.{key}", min_items=min_items)
        n = self.n[kind]
        for k, x in enumerate(items):
            if type(x) is not int or not 0 <= x < n:
                self.fail(f"{where}.{key}[{k}]", f"is {_show(x)}, not one of the {n} {kind}",
                          f"an index into {kind} (0..{n - 1})")
        if unique and len(set(items)) != len(items):
            self.fail(f"{where}.{key}", "lists an index twice", "unique indices")
        return items

    def numbers(self, d: dict, key: str, where: str, size: int | None = None):
        if not self.present(d, key, where):
            return None
        v = d[key]
        ok = isinstance(v, list) and (size is None or len(v) == size) and all(
            type(x) in (int, float) and math.isfinite(x) for x in v)
        if not ok:
            self.fail(f"{where}.{key}", f"is {_show(v)}",
                      f"an array of {size or 'some'} finite numbers")
        return v

    def string(self, d: dict, key: str, where: str, *, choices=None, required=False):
        if not self.present(d, key, where) and not required:
            return None
        v = d.get(key)
        if not isinstance(v, str) or (choices is not None and v not in choices):
            self.fail(f"{where}.{key}", f"is {_show(v)}",
                      "one of " + ", ".join(choices) if choices else "a string")
        return v

    def items(self, kind: str):
        arr = self.g.get(kind)
        if arr is None:
            return []
        self.array(arr, kind)
        return [(i, self.obj(x, f"{kind}[{i}]")) for i, x in enumerate(arr)]

    # -- the document ------------------------------------------------------------------------
    def run(self) -> None:
        g = self.g
        if self.n["nodes"] > MAX_NODES:
            self.fail("nodes", f"has {self.n['nodes']} nodes, more than imurig reads "
                      f"({MAX_NODES})", f"at most {MAX_NODES} nodes (a character has a few "
                      "thousand at most)")
        if self.present(g, "extensions", ""):
            self.obj(g["extensions"], "extensions")
        self.index(g, "scene", "scenes", "")
        self.buffers()
        self.buffer_views()
        self.accessors()
        self.nodes()
        self.skins()
        self.meshes()
        for i, sc in self.items("scenes"):
            self.indices(sc, "nodes", "nodes", f"scenes[{i}]")
        self.animations()
        for i, im in self.items("images"):
            self.string(im, "uri", f"images[{i}]")
            self.index(im, "bufferView", "bufferViews", f"images[{i}]")
        for i, tx in self.items("textures"):
            self.index(tx, "source", "images", f"textures[{i}]")
            self.index(tx, "sampler", "samplers", f"textures[{i}]")
        for kind in ("materials", "cameras", "samplers"):
            self.items(kind)
        self.vrm()

    def buffers(self) -> None:
        for i, b in self.items("buffers"):
            self.integer(b, "byteLength", f"buffers[{i}]", hi=MAX_FILE_BYTES, required=True)
            self.string(b, "uri", f"buffers[{i}]")

    def buffer_views(self) -> None:
        bufs = self.g.get("buffers") or []
        for i, v in self.items("bufferViews"):
            w = f"bufferViews[{i}]"
            b = self.index(v, "buffer", "buffers", w, required=True)
            off = self.integer(v, "byteOffset", w, default=0)
            n = self.integer(v, "byteLength", w, lo=1, required=True)
            self.integer(v, "byteStride", w, lo=1, hi=252)
            size = bufs[b]["byteLength"]
            if off + n > size:
                self.fail(w, f"bytes {off}..{off + n} run past the end of buffer {b} "
                          f"({size} bytes)", "byteOffset + byteLength <= the buffer's "
                          "byteLength")

    def accessors(self) -> None:
        views = self.g.get("bufferViews") or []
        for i, a in self.items("accessors"):
            w = f"accessors[{i}]"
            ct = a.get("componentType")
            if type(ct) is not int or ct not in COMPONENT_SIZE:
                self.fail(f"{w}.componentType", f"is {_show(ct)}",
                          "one of 5120, 5121, 5122, 5123, 5125, 5126")
            tp = self.string(a, "type", w, choices=tuple(N_COMPONENTS), required=True)
            count = self.integer(a, "count", w, lo=1, required=True)
            off = self.integer(a, "byteOffset", w, default=0)
            if self.present(a, "normalized", w) and not isinstance(a["normalized"], bool):
                self.fail(f"{w}.normalized", f"is {_show(a['normalized'])}", "true or false")
            elem = element_size(ct, tp)
            bv = self.index(a, "bufferView", "bufferViews", w)
            if bv is None:
                if count * elem > MAX_ZERO_BYTES:
                    self.fail(f"{w}.count", f"{count} elements without a bufferView is more "
                              "than imurig allocates", f"at most {MAX_ZERO_BYTES // elem}")
            else:
                view = views[bv]
                stride = view.get("byteStride") or elem
                if stride < elem:
                    self.fail(f"bufferViews[{bv}].byteStride", f"{stride} is smaller than "
                              f"the {elem}-byte elements of accessor {i}",
                              f"a stride of at least {elem}")
                end = off + stride * (count - 1) + elem
                if end > view["byteLength"]:
                    self.fail(w, f"{count} elements from byte {off} (stride {stride}) end at "
                              f"byte {end}, past the end of bufferView {bv} "
                              f"({view['byteLength']} bytes)", "count, byteOffset and "
                              "stride that fit in the bufferView")
            if self.present(a, "sparse", w):
                self.sparse(a, w, count, elem)

    def sparse(self, a: dict, w: str, count: int, elem: int) -> None:
        views = self.g.get("bufferViews") or []
        sp = self.obj(a["sparse"], f"{w}.sparse")
        n = self.integer(sp, "count", f"{w}.sparse", lo=1, hi=count, required=True)
        for part in ("indices", "values"):
            pw = f"{w}.sparse.{part}"
            p = self.obj(sp.get(part), pw)
            bv = self.index(p, "bufferView", "bufferViews", pw, required=True)
            off = self.integer(p, "byteOffset", pw, default=0)
            if part == "indices":
                ct = p.get("componentType")
                if type(ct) is not int or ct not in (5121, 5123, 5125):
                    self.fail(f"{pw}.componentType", f"is {_show(ct)}", "5121, 5123 or 5125")
                size = COMPONENT_SIZE[ct]
            else:
                size = elem
            if off + n * size > views[bv]["byteLength"]:
                self.fail(pw, f"{n} items from byte {off} run past the end of bufferView {bv}",
                          "sparse data that fits in its bufferView")

    def nodes(self) -> None:
        parent = [-1] * self.n["nodes"]
        for i, nd in self.items("nodes"):
            w = f"nodes[{i}]"
            for c in self.indices(nd, "children", "nodes", w):
                if c == i or parent[c] >= 0:
                    self.fail(f"{w}.children", f"node {c} is its own child or has two parents "
                              f"(nodes {parent[c]} and {i})" if c != i else
                              f"node {i} is its own child", "the nodes form a tree")
                parent[c] = i
            # only the properties a node has are checked: a 100,000-node file stays quick
            for key, kind in (("mesh", "meshes"), ("skin", "skins"), ("camera", "cameras")):
                if key in nd:
                    self.index(nd, key, kind, w)
            if "name" in nd:
                self.string(nd, "name", w)
            if "matrix" in nd:
                self.numbers(nd, "matrix", w, 16)
            else:
                for key, size in (("translation", 3), ("scale", 3), ("rotation", 4)):
                    if key in nd:
                        self.numbers(nd, key, w, size)
                r = nd.get("rotation")
                if r is not None and not sum(x * x for x in r) > 1e-12:
                    self.fail(f"{w}.rotation", "is a zero quaternion", "a unit quaternion")
            if "weights" in nd:
                self.numbers(nd, "weights", w)
        # every node reached from a root exactly once: anything left is on a cycle
        seen, stack = 0, [i for i, p in enumerate(parent) if p < 0]
        nodes = self.g.get("nodes") or []
        while stack:
            i = stack.pop()
            seen += 1
            stack.extend(nodes[i].get("children") or [])
        if seen != len(parent):
            self.fail("nodes", "the node hierarchy has a cycle", "the nodes form a tree")

    def skins(self) -> None:
        accs = self.g.get("accessors") or []
        for i, sk in self.items("skins"):
            w = f"skins[{i}]"
            joints = self.indices(sk, "joints", "nodes", w, min_items=1)
            if len(joints) > MAX_JOINTS:
                self.fail(f"{w}.joints", f"has {len(joints)} joints, more than imurig reads "
                          f"({MAX_JOINTS})", f"at most {MAX_JOINTS} joints")
            self.index(sk, "skeleton", "nodes", w)
            k = self.index(sk, "inverseBindMatrices", "accessors", w)
            if k is not None:
                a = accs[k]
                if a["type"] != "MAT4" or a["componentType"] != FLOAT:
                    self.fail(f"{w}.inverseBindMatrices", f"accessor {k} is {a['type']} of "
                              f"component type {a['componentType']}", "a float MAT4 accessor")
                if a["count"] < len(joints):
                    self.fail(f"{w}.inverseBindMatrices", f"accessor {k} has {a['count']} "
                              f"matrices for {len(joints)} joints", "one matrix per joint")

    def meshes(self) -> None:
        for i, m in self.items("meshes"):
            w = f"meshes[{i}]"
            prims = self.array(m.get("primitives"), f"{w}.primitives", min_items=1)
            for k, p in enumerate(prims):
                pw = f"{w}.primitives[{k}]"
                self.obj(p, pw)
                self.attributes(self.obj(p.get("attributes"), f"{pw}.attributes"),
                                f"{pw}.attributes")
                self.index(p, "indices", "accessors", pw)
                self.index(p, "material", "materials", pw)
                self.integer(p, "mode", pw, hi=6)
                for t, tg in enumerate(self.array(p.get("targets", []), f"{pw}.targets")):
                    self.attributes(self.obj(tg, f"{pw}.targets[{t}]"), f"{pw}.targets[{t}]")
            self.numbers(m, "weights", w)

    def attributes(self, attrs: dict, w: str) -> None:
        for name in attrs:
            self.index(attrs, name, "accessors", w, required=True)

    def animations(self) -> None:
        accs = self.g.get("accessors") or []
        for i, an in self.items("animations"):
            w = f"animations[{i}]"
            self.string(an, "name", w)
            samplers = self.array(an.get("samplers"), f"{w}.samplers", min_items=1)
            for k, s in enumerate(samplers):
                sw = f"{w}.samplers[{k}]"
                self.obj(s, sw)
                inp = self.index(s, "input", "accessors", sw, required=True)
                self.index(s, "output", "accessors", sw, required=True)
                self.string(s, "interpolation", sw, choices=INTERPOLATIONS)
                a = accs[inp]
                if a["type"] != "SCALAR" or a["componentType"] != FLOAT:
                    self.fail(f"{sw}.input", f"accessor {inp} is {a['type']} of component "
                              f"type {a['componentType']}", "a float SCALAR accessor (times)")
            n_samplers = len(samplers)
            for k, ch in enumerate(self.array(an.get("channels"), f"{w}.channels",
                                              min_items=1)):
                cw = f"{w}.channels[{k}]"
                self.obj(ch, cw)
                s = self.integer(ch, "sampler", cw, hi=n_samplers - 1, required=True)
                t = self.obj(ch.get("target"), f"{cw}.target")
                self.index(t, "node", "nodes", f"{cw}.target")
                p = self.string(t, "path", f"{cw}.target", required=True)
                want = {"rotation": "VEC4", "translation": "VEC3", "scale": "VEC3"}.get(p)
                if want is None:
                    continue
                sm = samplers[s]
                a_in, a_out = accs[sm["input"]], accs[sm["output"]]
                keys = a_in["count"] * (3 if sm.get("interpolation") == "CUBICSPLINE" else 1)
                if a_out["type"] != want or a_out["count"] != keys:
                    self.fail(f"{w}.samplers[{s}].output", f"accessor {sm['output']} has "
                              f"{a_out['count']} {a_out['type']} values for {a_in['count']} "
                              f"key times", f"{keys} {want} values for the {p} channel {k}")

    def vrm(self) -> None:
        ext = self.g.get("extensions") or {}
        for key in ("VRMC_vrm", "VRMC_vrm_animation"):
            if key in ext:
                w = f"extensions.{key}"
                e = self.obj(ext[key], w)
                if "humanoid" in e:
                    h = self.obj(e["humanoid"], f"{w}.humanoid")
                    bones = self.obj(h.get("humanBones"), f"{w}.humanoid.humanBones")
                    for name, b in bones.items():
                        bw = f"{w}.humanoid.humanBones.{name}"
                        self.index(self.obj(b, bw), "node", "nodes", bw, required=True)
        if "VRM" in ext:
            e = self.obj(ext["VRM"], "extensions.VRM")
            if "humanoid" in e:
                h = self.obj(e["humanoid"], "extensions.VRM.humanoid")
                bones = self.array(h.get("humanBones"), "extensions.VRM.humanoid.humanBones")
                for k, b in enumerate(bones):
                    bw = f"extensions.VRM.humanoid.humanBones[{k}]"
                    self.obj(b, bw)
                    self.string(b, "bone", bw, required=True)
                    self.index(b, "node", "nodes", bw, required=True)


def element_size(component_type: int, type_: str) -> int:
    """Bytes of one element; matrix columns start on 4-byte boundaries."""
    size = COMPONENT_SIZE[component_type]
    if type_.startswith("MAT"):
        rows = int(type_[3])
        return (rows * size + (-(rows * size) % 4)) * rows
    return N_COMPONENTS[type_] * size


def _kind(v) -> str:
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean",
            type(None): "null"}.get(type(v), "a number")


def _show(v) -> str:
    if isinstance(v, (dict, list)):
        return _kind(v)
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


def check_document(g: dict, path: Path) -> None:
    """FormatError at the first structural problem of the glTF JSON ``g`` (module docstring)."""
    _Checker(g, path).run()
