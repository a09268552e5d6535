"""glTF 2.0 rigs and animations: .glb, .gltf and .vrm (VRM 0.x and 1.0) files.

* :func:`read_gltf_rig` turns a skin into a :class:`Skeleton` in the ``"gltf"`` frame. The rest
  pose is the bind pose of the inverse bind matrices (``rest="bind"``: joint world matrix
  ``inverse(IBM)``, in scene space or, for exporters that bind relative to the skinned mesh
  node, that node's world matrix times it; see :func:`_bind_space`) or the default node pose
  (``rest="node"``). The root joint's parent node (an armature, a Z-up fix-up matrix) becomes
  ``root_parent``, so that a node's world rotation is always ``parent node world ⊗ local``:
  the skeleton's local rotations are node rotations.
* :func:`write_glb` adds one animation to the rig's original file (every mesh, skin, material,
  texture, node and animation kept byte for byte), or builds a new file with a capsule body for
  rigs that do not come from glTF.
* :func:`read_gltf_animation` samples an animation of a file back onto a rig.

glTF stores quaternions x, y, z, w; everything here is w-first (:mod:`imurig.quat`).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from urllib.parse import quote

import numpy as np

from .. import quat as Q
from ..animation import Animation
from ..errors import FormatError, ImuRigError, RigError
from ..formats import REGISTRY
from ..reports import ClipReport, RigSource
from ..skeleton import Skeleton
from .gltf_mesh import (
    EXPORT_FIX,
    REPAIRS,
    Doc,
    Packer,
    accessor,
    load,
    new_document,
    repair_mesh_data,
    sample_channel,
    save_document,
    writable_copy,
)

_SCALE_TOLERANCE = 1e-3  # relative spread of a node's scale factors still taken as uniform


# --------------------------------------------------------------------------------------------
# node graph
# --------------------------------------------------------------------------------------------
def _node_parents(doc: Doc) -> np.ndarray:
    """Parent node of every node (-1 for roots); gltf_check made sure the nodes are a forest."""
    parent = np.full(len(doc.items("nodes")), -1, dtype=np.int64)
    for i, node in enumerate(doc.items("nodes")):
        parent[node.get("children") or []] = i
    return parent


def _node_order(doc: Doc, parent: np.ndarray) -> list[int]:
    """All nodes, depth first from the scene-graph roots (parents before children)."""
    nodes = doc.items("nodes")
    order, stack = [], np.nonzero(parent < 0)[0][::-1].tolist()
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(nodes[i].get("children") or []))
    return order


def _local_matrices(doc: Doc) -> np.ndarray:
    """Local matrices of all nodes: ``matrix`` (column-major) or T ⊗ R ⊗ S, all at once."""
    nodes = doc.items("nodes")
    N = len(nodes)
    t, s = np.zeros((N, 3)), np.ones((N, 3))
    r = np.tile([0.0, 0.0, 0.0, 1.0], (N, 1))  # x, y, z, w as stored
    given, mats = [], []
    for i, node in enumerate(nodes):
        if "matrix" in node:
            given.append(i)
            mats.append(node["matrix"])
            continue
        if "translation" in node:
            t[i] = node["translation"]
        if "rotation" in node:
            r[i] = node["rotation"]
        if "scale" in node:
            s[i] = node["scale"]
    out = np.zeros((N, 4, 4))
    out[:, :3, :3] = Q.to_matrix(Q.normalize(Q.from_xyzw(r))) * s[:, None, :]
    out[:, :3, 3] = t
    out[:, 3, 3] = 1.0
    if given:
        out[given] = np.asarray(mats, float).reshape(-1, 4, 4).transpose(0, 2, 1)
    return out


def _world_matrices(local: np.ndarray, parent: np.ndarray, order: list[int]) -> np.ndarray:
    world = np.empty_like(local)
    for i in order:
        world[i] = local[i] if parent[i] < 0 else world[parent[i]] @ local[i]
    return world


def _rotation(M: np.ndarray, what: str, path: Path) -> np.ndarray:
    try:
        return Q.from_matrix_polar(M[..., :3, :3])
    except ValueError:
        raise RigError(f"{what} contains a mirroring (negative scale); it has no rotation",
                       file=path, fix="apply the transforms in your DCC tool (Blender: "
                       "Ctrl+A > All Transforms) and re-export") from None


def _check_uniform_scale(doc: Doc, local: np.ndarray, nodes) -> None:
    for i in nodes:
        sv = np.linalg.svd(local[i][:3, :3], compute_uv=False)
        if sv[-1] <= 0 or sv[0] / sv[-1] > 1.0 + _SCALE_TOLERANCE:
            name = doc.items("nodes")[i].get("name") or f"node {i}"
            raise RigError(
                f"node {name!r} (index {i}) has a non-uniform scale "
                f"({', '.join(f'{v:.4g}' for v in sv)}); rotations cannot be retargeted "
                "through it", file=doc.path, expected="uniform scale on the joints and their "
                "ancestors", fix="apply the scale in your DCC tool (Blender: select the "
                "armature, Ctrl+A > Scale) and re-export")


def _joint_nodes(doc: Doc, skin: dict, parent: np.ndarray,
                 order: list[int]) -> tuple[set, list[int]]:
    """The skin's joints plus every node between two of them (so the hierarchy is closed);
    when the joints have several roots under different nodes, the nodes below their lowest
    common ancestor too. Returns (members, extra nodes added).

    Linear in the number of nodes (one pass down the tree in ``order``, one up): a node lies
    between two joints when it has a joint above it and one below it."""
    n = len(parent)
    is_joint = np.zeros(n, bool)
    is_joint[skin["joints"]] = True
    above = np.zeros(n, bool)  # some strict ancestor is a joint
    for i in order:
        p = parent[i]
        if p >= 0:
            above[i] = above[p] or is_joint[p]
    below = np.zeros(n, bool)  # some strict descendant is a joint
    for i in reversed(order):
        p = parent[i]
        if p >= 0 and (below[i] or is_joint[i]):
            below[p] = True
    member = is_joint | (above & below)
    member_above = np.zeros(n, bool)  # some strict ancestor is a member
    for i in order:
        p = parent[i]
        if p >= 0:
            member_above[i] = member_above[p] or member[p]
    roots = np.nonzero(member & ~member_above)[0]
    if len({int(parent[r]) for r in roots}) > 1:
        # nodes above some root but not above all of them join (below the common ancestor)
        count = np.zeros(n, np.int64)  # roots strictly below each node
        is_root = np.zeros(n, bool)
        is_root[roots] = True
        for i in reversed(order):
            p = parent[i]
            if p >= 0:
                count[p] += count[i] + is_root[i]
        member |= (count >= 1) & (count < roots.size)
    members = set(np.nonzero(member)[0].tolist())
    return members, sorted(members - set(skin["joints"]))


# --------------------------------------------------------------------------------------------
# rig
# --------------------------------------------------------------------------------------------
def read_gltf_rig(path, *, skin: int = 0, rest: str = "bind") -> Skeleton:
    """The skeleton of skin ``skin`` of a .glb/.gltf/.vrm file, in the ``"gltf"`` frame.

    ``rest="bind"``: rest world rotation/position of each joint from ``inverse(IBM)``
    (rotation by polar decomposition, scale removed); ``rest="node"``: from the default node
    transforms. ``source`` records the node of every joint and how far the two poses differ
    (``bind_vs_node_position`` in world units, ``bind_vs_node_deg``).
    """
    doc = path if isinstance(path, Doc) else load(path)  # or a document already loaded
    return _rig_from_doc(doc, skin=skin, rest=rest)


def _keep(doc: Doc, source: dict) -> RigSource:
    """The :class:`RigSource` of a rig read from ``doc`` (``source`` its fields), keeping the
    parsed document for writing (the file is parsed once per run)."""
    return RigSource(**source, document=doc)


def _rig_from_doc(doc: Doc, *, skin: int, rest: str) -> Skeleton:
    path, skins = doc.path, doc.items("skins")
    if rest not in ("bind", "node"):
        raise ImuRigError(f"unknown rest pose {rest!r}", expected="'bind' or 'node'",
                          fix="use rest='bind' (skinning pose) or rest='node' (node pose)")
    if not skins:
        raise RigError(f"{path.name} has no skin: it is not a rigged character", file=path,
                       expected="a mesh skinned to an armature (a glTF skin)",
                       fix="export the character with its armature and skinning enabled, or "
                           "use a built-in rig (--rig a)")
    if not -len(skins) <= skin < len(skins):
        raise RigError(f"skin {skin} does not exist", file=path,
                       expected=f"0..{len(skins) - 1}", fix="choose another skin index")
    skin %= len(skins)
    sk = skins[skin]
    parent = _node_parents(doc)
    order = _node_order(doc, parent)
    local_M = _local_matrices(doc)
    node_W = _world_matrices(local_M, parent, order)
    members, extra = _joint_nodes(doc, sk, parent, order)
    nodes = [i for i in order if i in members]
    joint_of = {n: j for j, n in enumerate(nodes)}
    parents = np.array([joint_of.get(int(parent[n]), -1) for n in nodes], dtype=np.int64)
    # uniform scale on the joints and everything above them
    above = set(members)
    for n in members:
        p = parent[n]
        while p >= 0 and p not in above:
            above.add(int(p))
            p = parent[p]
    _check_uniform_scale(doc, local_M, sorted(above))

    W_bind, space = _bind_matrices(doc, skin, nodes, parents, local_M, node_W)
    q_node = _rotation(node_W[nodes], "a joint's node transform", path)
    p_node = node_W[nodes][:, :3, 3]
    if W_bind is None:
        rest_used, q_bind, p_bind = "node", q_node, p_node
    else:
        q_bind, p_bind = _rotation(W_bind, "a joint's bind matrix", path), W_bind[:, :3, 3]
        rest_used = rest
    W = W_bind if rest_used == "bind" else node_W[nodes]

    names, rest_local, offsets, root, end_sites = joint_frames(doc, nodes, parents, W, parent,
                                                               local_M, node_W, members)
    rp, q_rp, p_rp, s_rp = root
    source = {
        "kind": "gltf", "path": str(path), "nodes": [int(n) for n in nodes], "skin": skin,
        "rest": rest_used, "extra_joints": [int(n) for n in extra],
        "root_parent_node": rp, "root_parent_scale": s_rp,
        "bind_space_node": space,
        "bind_space": ("scene" if space is None
                       else f"mesh node {doc.items('nodes')[space].get('name') or space!r}"),
        "bind_vs_node_position": float(np.max(np.linalg.norm(p_bind - p_node, axis=-1))),
        "bind_vs_node_deg": float(np.rad2deg(np.max(Q.angle_between(q_bind, q_node)))),
    }
    humanoid, vrm = _humanoid(doc, names, parents, joint_of)
    if vrm:
        source["vrm"] = vrm
    return Skeleton(names=names, parents=parents, rest_local=rest_local, offsets=offsets,
                    frame="gltf", humanoid=humanoid, root_parent=q_rp,
                    root_parent_position=p_rp, end_sites=end_sites, name=path.stem,
                    source=_keep(doc, source))


def joint_frames(doc: Doc, nodes: list[int], parents: np.ndarray, W: np.ndarray,
                 parent: np.ndarray, local_M: np.ndarray, node_W: np.ndarray, members):
    """Skeleton data of the joint nodes ``nodes`` (parents first) posed at world matrices
    ``W`` (J, 4, 4): unique names, ``rest_local`` (J, 4), ``offsets`` (J, 3), the root parent
    ``(node or -1, q_W,rp (4,), position (3,), uniform scale)`` and end sites (a leaf joint's
    first child node that is not a joint, mesh or camera)."""
    g, path = doc.items("nodes"), doc.path
    q_W, p_W = _rotation(W, "a joint's transform", path), W[:, :3, 3]
    rp = int(parent[nodes[int(np.nonzero(parents < 0)[0][0])]])
    if rp >= 0:
        q_rp, p_rp = _rotation(node_W[rp], "the armature node", path), node_W[rp][:3, 3]
        s_rp = float(np.cbrt(np.linalg.det(node_W[rp][:3, :3])))
    else:
        q_rp, p_rp, s_rp = Q.identity(), np.zeros(3), 1.0
    q_P = np.where((parents < 0)[:, None], q_rp, q_W[np.maximum(parents, 0)])
    p_P = np.where((parents < 0)[:, None], p_rp, p_W[np.maximum(parents, 0)])
    rest_local = Q.mul(Q.conj(q_P), q_W)
    offsets = Q.rotate(Q.conj(q_P), p_W - p_P)
    names = _unique_names([g[n].get("name") or f"node{n}" for n in nodes], nodes)
    end_sites = {}
    has_child = np.zeros(len(nodes), bool)
    has_child[parents[parents >= 0]] = True
    for j, n in enumerate(nodes):
        tips = [c for c in g[n].get("children") or [] if c not in members and
                g[c].get("mesh") is None and g[c].get("camera") is None]
        if tips and not has_child[j]:
            d = (W[j] @ local_M[tips[0]])[:3, 3] - p_W[j]
            end_sites[j] = Q.rotate(Q.conj(q_W[j]), d)
    return names, rest_local, offsets, (rp, q_rp, p_rp, s_rp), end_sites


def _bind_matrices(doc: Doc, skin: int, nodes: list[int], parents: np.ndarray,
                   local_M: np.ndarray, node_W: np.ndarray):
    """World matrices of the joints in the bind pose and the bind space node (see
    :func:`_bind_space`), or ``(None, None)`` for a skin without IBMs (identity IBMs: no pose
    of its own). Nodes added between joints (no IBM) ride on their parent's bind pose."""
    sk = doc.items("skins")[skin]
    joints = sk["joints"]
    if sk.get("inverseBindMatrices") is None:
        return None, None
    ibm = accessor(doc, sk["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    ibm = ibm[:len(joints)]  # the checks made sure there is one per joint (or more)
    if not np.isfinite(ibm).all():
        raise FormatError(f"skins[{skin}].inverseBindMatrices: accessor "
                          f"{sk['inverseBindMatrices']} holds NaN or infinite values",
                          file=doc.path, expected="finite matrices", fix=EXPORT_FIX)
    try:
        inv_ibm = np.linalg.inv(ibm)
    except np.linalg.LinAlgError:
        raise RigError(f"skin {skin} has a singular inverse bind matrix", file=doc.path,
                       fix=EXPORT_FIX) from None
    space = _bind_space(doc, skin, nodes, inv_ibm, node_W)
    bind = dict(zip(joints, inv_ibm if space is None else node_W[space] @ inv_ibm,
                    strict=True))
    W = np.empty((len(nodes), 4, 4))
    for j, n in enumerate(nodes):
        if n in bind:
            W[j] = bind[n]
        else:
            W[j] = node_W[n] if parents[j] < 0 else W[parents[j]] @ local_M[n]
    return W, space


def _bind_space(doc: Doc, skin: int, nodes: list[int], inv_ibm: np.ndarray,
                node_W: np.ndarray) -> int | None:
    """The node whose world matrix the bind matrices are relative to: ``None`` for scene
    space (what the glTF specification says), or the mesh node that uses the skin.

    Exporters differ: Blender writes IBMs in scene space; COLLADA2GLTF, FBX2glTF and UniVRM
    write them relative to the skinned mesh node (its Z-up fix-up matrix or scale included),
    so that the mesh is undeformed in the node pose. The bind pose must be reachable by
    rotating joints, so its scale has to match the node tree's; among the spaces that pass,
    the one where the topmost skin joint's bind and node transforms agree best wins.
    """
    joints = doc.items("skins")[skin]["joints"]
    users = [i for i, n in enumerate(doc.items("nodes"))
             if n.get("skin") == skin and n.get("mesh") is not None]
    cands = [None] + [u for u in users[:1] if not np.allclose(node_W[u], np.eye(4))]
    slot = {n: k for k, n in enumerate(joints)}
    k = next(slot[n] for n in nodes if n in slot)
    N = node_W[joints[k]]
    size = max(float(np.ptp(node_W[nodes][:, :3, 3], axis=0).max()), 1e-9)

    def score(c):
        B = inv_ibm[k] if c is None else node_W[c] @ inv_ibm[k]
        try:
            ang = float(Q.angle_between(Q.from_matrix_polar(B[:3, :3]),
                                        Q.from_matrix_polar(N[:3, :3])))
        except ValueError:  # a mirrored transform has no rotation to compare: the last pick
            return True, np.inf  # (the joint's mirroring is then a RigError of its own)
        ratio = abs(np.linalg.det(B[:3, :3]) / np.linalg.det(N[:3, :3])) ** (1 / 3)
        return abs(np.log(ratio)) > 0.01, ang + np.linalg.norm(B[:3, 3] - N[:3, 3]) / size

    return min(cands, key=score)


def _unique_names(names: list[str], nodes: list[int]) -> list[str]:
    seen: dict[str, int] = {}
    for nm in names:
        seen[nm] = seen.get(nm, 0) + 1
    return [nm if seen[nm] == 1 else f"{nm}#{n}" for nm, n in zip(names, nodes, strict=True)]


def _humanoid(doc: Doc, names, parents, joint_of) -> tuple[dict[str, int], str | None]:
    """Canonical bone -> joint index: from the VRM extension when present, else detected."""
    from .. import humanoid as H

    ext = doc.gltf.get("extensions") or {}
    node_names = [n.get("name") or "" for n in doc.items("nodes")]
    if isinstance(ext.get("VRMC_vrm"), dict) and "humanoid" in ext["VRMC_vrm"]:
        by_node, vrm = H.from_vrm1(ext["VRMC_vrm"]["humanoid"], node_names), "1.0"
    elif isinstance(ext.get("VRM"), dict) and "humanoid" in ext["VRM"]:
        by_node, vrm = H.from_vrm0(ext["VRM"]["humanoid"], node_names), "0.x"
    else:
        try:
            return dict(H.detect(names, parents)), None
        except RigError:
            return {}, None  # not a humanoid; the mapper says so when it needs one
    return {b: joint_of[n] for b, n in by_node.items() if n in joint_of}, vrm


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------
def _report_repairs(count: dict[str, int], source) -> None:
    what = {"normals": ("normal", "to unit length"), "weights": ("skin-weight", "to sum 1")}
    done = [f"{n} {what[k][0]} accessor{'s' * (n != 1)} {what[k][1]}"
            for k, n in count.items() if n]
    if done:
        from ..validate import ImuRigWarning

        warnings.warn(f"{Path(source).name if source else 'the character'}: rescaled "
                      + " and ".join(done) + ", as glTF requires and three.js and Blender do "
                      "when drawing (--keep-mesh keeps them as they were)",
                      ImuRigWarning, stacklevel=3)


def write_glb(anim: Animation, path, *, name: str = "imurig",
              root_motion: bool | None = None, keep_mesh: bool = False) -> Path:
    """Write ``anim`` as a glTF binary (.glb, or .vrm through :mod:`imurig.io.vrm_write`);
    .gltf writes the JSON and its binary beside it (``walk.gltf`` + ``walk.bin``).

    A rig read from glTF is written into a copy of its original file with one animation
    ``name`` added: rotation channels on the joints' nodes, node rotation = ``anim.local``.
    Any other rig gets a new file with a node per joint, a skin, a capsule body and the
    animation. ``root_motion``: add a translation channel for the root joint from
    ``anim.root_translation`` (default: when the root moves, and always for new files).
    Mesh data of the original file that the glTF specification forbids and the validator
    reports as errors (normals not of unit length, skin weights not summing to 1) is rescaled
    in new accessors (:func:`~imurig.io.gltf_mesh.repair_mesh_data`), with a warning saying
    what changed: three.js and Blender normalise both when they draw, so the character looks
    and deforms there as before, and the file is valid. Everything else is kept byte for byte.
    ``keep_mesh=True`` keeps those accessors too, errors included.
    """
    anim = anim.in_frame("gltf")
    path = Path(path)
    sk = anim.skeleton
    inputs = []
    if sk.source.kind == "gltf":
        g, blob, nodes, scale, doc = _original_document(sk, path)
        inputs = [sk.source.path, *doc.files.values()]  # a .gltf's .bin replaces none
        _note_vrm_as_glb(sk.source.vrm, path)
        if not keep_mesh:
            _report_repairs(repair_mesh_data(doc, g, blob, REPAIRS), sk.source.path)
        if root_motion is None:
            root_motion = bool(np.ptp(anim.root_translation, axis=0).max() > 0)
    else:
        g, blob, nodes = new_document(sk)
        scale, root_motion = 1.0, root_motion is None or root_motion
    _add_animation(g, blob, anim, nodes, name, scale if root_motion else None)
    save_document(g, blob, path, inputs=inputs)
    return path


def _note_vrm_as_glb(vrm: str | None, path: Path) -> None:
    """A VRM character written as .glb is still a VRM (its extension is kept): say so, as VRM
    apps look for the .vrm extension."""
    if vrm in ("0.x", "1.0") and path.suffix.lower() == ".glb":
        from ..validate import ImuRigWarning

        warnings.warn(f"{path.name} is a VRM {vrm} character (its VRM extension, meta, "
                      "humanoid, expressions and spring bones are kept): name it .vrm for VRM "
                      f"apps (-o {path.with_suffix('.vrm').name})", ImuRigWarning, stacklevel=3)


def _original_document(sk: Skeleton, out: Path):
    src = Path(sk.source.path)
    nodes = list(sk.source.nodes)
    if len(nodes) != sk.n_joints:
        raise RigError(f"rig {sk.name!r} has {sk.n_joints} joints but its glTF source lists "
                       f"{len(nodes)} nodes", file=src,
                       fix="load the rig again with read_gltf_rig")
    doc = sk.source.document
    if not isinstance(doc, Doc):  # a rig made by hand that names its file
        try:
            doc = load(src)
        except FormatError as e:
            raise ImuRigError(f"cannot reopen the rig's original file: {e.message}", file=src,
                              fix="keep the character file where it was loaded from, or load "
                                  "the rig again") from None
    g = writable_copy(doc.gltf)
    buffers = g.setdefault("buffers", [])
    blob = bytearray(doc.buffers[0] if buffers else b"")
    if not buffers:
        buffers.append({"byteLength": 0})
    # the other buffers and images keep working from the new location: relative to it, from
    # the paths the loader checked (inside the rig's folder)
    items = [(f"buffers[{i}]", b) for i, b in enumerate(buffers)][1:] + \
        [(f"images[{i}]", im) for i, im in enumerate(g.get("images") or [])]
    for key, item in items:
        if key in doc.files:
            item["uri"] = quote(Path(os.path.relpath(doc.files[key], out.parent.resolve()))
                                .as_posix())
    return g, blob, nodes, float(sk.source.root_parent_scale), doc


def _add_animation(g: dict, blob: bytearray, anim: Animation, nodes: list[int],
                   name: str, root_scale: float | None) -> None:
    t = (anim.times - anim.times[0]).astype(np.float32)
    if t.size == 0 or np.any(np.diff(t) <= 0):
        raise ImuRigError("cannot write the animation: its times must strictly increase "
                          "(and there must be at least one frame)",
                          fix="resample the recording to a constant rate first")
    pk = Packer(g, blob)
    inp = pk.add(t, "SCALAR", minmax=True)
    local = Q.continuous(Q.normalize(anim.local), axis=0)
    samplers, channels = [], []
    out = {"name": name, "samplers": samplers, "channels": channels}
    if anim.driven_bones is not None:  # what imurig evaluate compares by default
        out["extras"] = {"imurig": {"driven_bones": anim.driven_bones}}
    done = set()
    for j, n in enumerate(nodes):
        if (n, "rotation") in done:
            continue
        done.add((n, "rotation"))
        q = Q.to_xyzw(local[:, j]).astype(np.float32)
        samplers.append({"input": inp, "output": pk.add(q, "VEC4"), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1,
                         "target": {"node": n, "path": "rotation"}})
    if root_scale is not None:
        for j in np.nonzero(anim.skeleton.parents < 0)[0]:
            v = (anim.root_translation / root_scale).astype(np.float32)
            samplers.append({"input": inp, "output": pk.add(v, "VEC3"),
                             "interpolation": "LINEAR"})
            channels.append({"sampler": len(samplers) - 1,
                             "target": {"node": nodes[j], "path": "translation"}})
    g.setdefault("animations", []).append(out)


# --------------------------------------------------------------------------------------------
# reading animations
# --------------------------------------------------------------------------------------------
def read_gltf_animation(path, *, rig: Skeleton | None = None,
                        animation: int | str = -1) -> Animation:
    """Animation ``animation`` (index, default the last, or name) of a glTF file on ``rig``
    (default: the file's own rig), sampled at the union of its key times.

    Rotation channels set joint local rotations, a root translation channel the root
    translation; joints without a channel keep their ``rest_local``. Joints are matched by node
    index when ``rig`` was read from this file, else by node name. The default rig is the
    file's skeleton as stored (bind pose as rest, not T-pose normalised): the local rotations
    are the same either way, but motion relative to imurig's T-pose reference (what
    :mod:`imurig.evaluate` compares) needs ``rig=load_rig(path)``.
    """
    kept = rig.source.document if rig is not None else None
    same_file = isinstance(kept, Doc) and Path(kept.path).resolve() == Path(path).resolve()
    doc = kept if same_file else load(path)  # a rig read from this file brings it parsed
    path, anims = doc.path, doc.items("animations")
    if rig is None:
        rig = _rig_from_doc(doc, skin=0, rest="bind")
    if not anims:
        raise ImuRigError(f"{path.name} has no animations", file=path,
                          fix="export the file with its animation clips")
    names = [a.get("name") or f"animation {i}" for i, a in enumerate(anims)]
    if isinstance(animation, str):
        if animation not in names:
            raise ImuRigError(f"no animation named {animation!r}", file=path,
                              expected="one of: " + ", ".join(names),
                              fix="pass one of the names listed or an index")
        k = names.index(animation)
    elif -len(names) <= animation < len(names):
        k = animation % len(names)
    else:
        raise ImuRigError(f"animation {animation} does not exist", file=path,
                          expected=f"an index in 0..{len(names) - 1}", fix="pass another index")
    a = anims[k]
    frame = rig.frame
    rig = rig.in_frame("gltf")
    same = (rig.source.kind == "gltf" and rig.source.path
            and Path(rig.source.path).resolve() == path.resolve())
    if same:
        joint_of = {n: j for j, n in enumerate(rig.source.nodes)}
    else:
        first: dict[str, int] = {}
        for j, nm in enumerate(rig.names):
            first.setdefault(nm, j)
        joint_of = {i: first[n.get("name")] for i, n in enumerate(doc.items("nodes"))
                    if n.get("name") in first}
    chans = []
    for ch in a["channels"]:
        target = ch["target"]
        j = joint_of.get(target.get("node"))
        what = target["path"]
        is_root_t = what == "translation" and j is not None and rig.parents[j] < 0
        if j is None or not (what == "rotation" or is_root_t):
            continue
        s = a["samplers"][ch["sampler"]]
        t_key, values = accessor(doc, s["input"])[:, 0], accessor(doc, s["output"])
        where = f"animations[{k}].samplers[{ch['sampler']}]"
        if not np.all(np.diff(t_key) > 0) or not np.isfinite(t_key).all():
            raise FormatError(f"{where}.input: the key times are not finite and strictly "
                              "increasing", file=path, expected="increasing times in seconds",
                              fix=EXPORT_FIX)
        if not np.isfinite(values).all():
            raise FormatError(f"{where}.output holds NaN or infinite values", file=path,
                              expected="finite values", fix=EXPORT_FIX)
        if what == "rotation":
            cubic = s.get("interpolation") == "CUBICSPLINE"
            keys = values.reshape(t_key.size, -1, 4)[:, 1 if cubic else 0]
            if not np.all(np.linalg.norm(keys, axis=-1) > 1e-9):
                raise FormatError(f"{where}.output holds a zero quaternion", file=path,
                                  expected="unit quaternions x, y, z, w", fix=EXPORT_FIX)
        chans.append((j, what, t_key, values, s.get("interpolation") or "LINEAR"))
    if not chans:
        raise ImuRigError(f"animation {names[k]!r} moves none of the "
                          f"rig's {rig.n_joints} joints", file=path,
                          fix="check that the animation was made for this rig")
    times = np.unique(np.concatenate([c[2] for c in chans]))
    local = np.repeat(rig.rest_local[None], times.size, axis=0)
    root_t = None
    scale = float(rig.source.root_parent_scale) if same else 1.0
    for j, what, tk, vals, interp in chans:
        try:
            v = sample_channel(tk, vals, times, interp, what == "rotation")
        except ValueError:  # a cubic spline through a zero quaternion
            raise FormatError(f"animations[{k}]: a rotation channel of joint "
                              f"{rig.names[j]!r} passes through a zero quaternion", file=path,
                              expected="rotation keys and tangents that stay away from zero",
                              fix=EXPORT_FIX) from None
        if what == "rotation":
            local[:, j] = v
        else:
            root_t = v * scale
    extras = a.get("extras")
    mine = extras.get("imurig") if isinstance(extras, dict) else None  # untrusted JSON
    driven = mine.get("driven_bones") if isinstance(mine, dict) else None
    if not (isinstance(driven, list) and all(isinstance(b, str) for b in driven)):
        driven = None
    out = Animation(skeleton=rig, times=times, local=local, root_translation=root_t,
                    report=ClipReport(source=str(path), animation=names[k],
                                      driven_bones=driven))
    return out.in_frame(frame)


REGISTRY.add_writer("gltf", write_glb, extensions=(".glb", ".gltf"),
                    describe="glTF (.gltf: JSON and a .bin beside it)")
