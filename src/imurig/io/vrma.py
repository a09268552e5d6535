"""VRM Animation files (.vrma, extension ``VRMC_vrm_animation``) as motion.

A VRMA file is a glTF with no mesh or skin: a node hierarchy whose default node pose is the
rest pose (a T-pose), a humanoid map (``humanoid.humanBones``: bone -> node) and animation
channels on those nodes. :func:`read_vrma_rig` reads the hierarchy under the ``hips`` node as a
:class:`Skeleton` in the ``"gltf"`` frame (leaf nodes that are not human bones become end
sites), :func:`read_vrma` its animation sampled onto it (local rotations = node rotations).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import humanoid as H
from ..animation import Animation
from ..errors import FormatError
from ..reports import RigSource
from ..skeleton import Skeleton
from .gltf import (
    _local_matrices,
    _node_order,
    _node_parents,
    _world_matrices,
    joint_frames,
    read_gltf_animation,
)
from .gltf_mesh import load

EXTENSION = "VRMC_vrm_animation"


def read_vrma_rig(path) -> Skeleton:
    """The skeleton of a .vrma file (module docstring); ``source.vrm = "animation"``."""
    doc = load(path)
    path, g = doc.path, doc.items("nodes")
    ext = (doc.gltf.get("extensions") or {}).get(EXTENSION)
    if not isinstance(ext, dict) or "humanoid" not in ext:
        raise FormatError(f"not a VRM animation: no {EXTENSION} humanoid", file=path,
                          expected="a .vrma file (VRM Animation 1.0)",
                          fix="export the motion as VRMA, or give a .glb/.bvh clip")
    node_names = [n.get("name") or "" for n in g]
    by_node = H.from_vrm1(ext["humanoid"], node_names)
    if "hips" not in by_node:
        raise FormatError("the VRM animation's humanoid has no hips", file=path,
                          fix="export the animation with its hips bone")
    parent = _node_parents(doc)
    order = _node_order(doc, parent)
    local_M = _local_matrices(doc)
    node_W = _world_matrices(local_M, parent, order)
    bone_nodes = set(by_node.values())
    below = {by_node["hips"]}
    for i in order:
        if parent[i] in below:
            below.add(i)
    members = {n for n in below if n in bone_nodes or g[n].get("children")}
    nodes = [i for i in order if i in members]
    joint_of = {n: j for j, n in enumerate(nodes)}
    parents = np.array([joint_of.get(int(parent[n]), -1) for n in nodes], dtype=np.int64)
    names, rest_local, offsets, root, end_sites = joint_frames(
        doc, nodes, parents, node_W[nodes], parent, local_M, node_W, members)
    rp, q_rp, p_rp, s_rp = root
    return Skeleton(names=names, parents=parents, rest_local=rest_local, offsets=offsets,
                    frame="gltf", humanoid={b: joint_of[n] for b, n in by_node.items()
                                            if n in joint_of},
                    root_parent=q_rp, root_parent_position=p_rp, end_sites=end_sites,
                    name=Path(path).stem,
                    source=RigSource(kind="gltf", path=str(path), nodes=nodes, rest="node",
                                     root_parent_node=rp, root_parent_scale=s_rp,
                                     vrm="animation", document=doc))


def read_vrma(path, *, rig: Skeleton | None = None) -> Animation:
    """The animation of a .vrma file on its own skeleton (default) or on ``rig`` read from the
    same file: ``local`` (N, J, 4) node rotations, ``root_translation`` (N, 3) the hips'."""
    return read_gltf_animation(path, rig=read_vrma_rig(path) if rig is None else rig,
                               animation=0)


def vrma_summary(path) -> dict:
    """What ``imurig info`` shows of a .vrma's motion: frames, duration, mean rate, the human
    bones with a rotation channel, whether the hips translate, and the bones the recording's
    sensors drove (a file imurig wrote says)."""
    sk = read_vrma_rig(path)
    anim = read_vrma(path, rig=sk)
    doc = sk.source.document
    bone_of = {n: b for b, n in H.from_vrm1(doc.gltf["extensions"][EXTENSION]["humanoid"],
                                           [x.get("name") or "" for x in doc.items("nodes")])
               .items()}
    a = doc.items("animations")[0]
    rotated = [bone_of[c["target"]["node"]] for c in a["channels"]
               if c["target"].get("node") in bone_of and c["target"]["path"] == "rotation"]
    moved = any(bone_of.get(c["target"].get("node")) == "hips"
                and c["target"]["path"] == "translation" for c in a["channels"])
    out = {"frames": anim.n_frames,
           "duration_s": round(float(anim.times[-1] - anim.times[0]), 3),
           "rate_hz": round(anim.fps, 3),
           "rotation_tracks": [b for b in H.BONES if b in rotated]
           + sorted(set(rotated) - set(H.BONES)),
           "hips_translation": moved}
    if anim.driven_bones is not None:
        out["driven_bones"] = anim.driven_bones
    return out
