"""VRM Animation files (.vrma, ``VRMC_vrm_animation`` 1.0) from any humanoid animation.

A VRM Animation is a glTF without mesh or skin: one node per humanoid bone, in the
*normalised humanoid* the specification defines (the VRM T-pose: y up, facing +z, the
character's left towards +x, every bone's rest rotation the identity), a humanoid map
(``humanoid.humanBones``: bone -> node) and one animation with a rotation channel per bone
and a translation channel on ``hips``. A player (three-vrm, UniVRM) turns each channel into the
motion of its own VRM's bone, so one file plays on every VRM character.

:func:`normalised` rewrites an animation of any humanoid rig onto that skeleton. With
``q_WJ(t)`` a bone's world rotation, ``q_WJ(T)`` its rotation in the reference pose and ``Y``
the yaw about up that turns the rig's facing onto +z. The reference is the rig's canonical
T-pose (:meth:`Skeleton.tpose_world`), except for a VRM character: there it is the VRM's own
rest pose, which VRM players take as its T-pose, so that the file played on that character
poses it exactly as imurig's ``.vrm`` export does (a VRM whose rest is not quite a T-pose, the
sample sphere's legs 1° off straight down, keeps that offset, as every VRM animation does):

* the bone's world motion since the T-pose, in the normalised frame:
  ``Δ(t) = Y ⊗ q_WJ(t) ⊗ q_WJ(T)* ⊗ Y*`` (its world rotation there, as its rest is identity);
* its node rotation, relative to the nearest humanoid ancestor ``p`` the rig has:
  ``q_pb(t) = Δ_p(t)* ⊗ Δ_b(t)`` (``Δ_hips`` itself for the hips);
* node translations: the rig's T-pose joint positions turned by ``Y``, differences to the
  parent bone, in the rig's units; the hips' track is its world position over time (``Y``
  applied), which players scale by the ratio of their VRM's hips height to this file's.

Bones the rig lacks (a rig without ``upperChest``) have no node; their children hang on the
nearest ancestor there is, as the specification allows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import humanoid as H
from .. import quat as Q
from ..animation import Animation
from ..errors import RigError
from ..formats import REGISTRY
from ..skeleton import Skeleton
from .gltf import _add_animation
from .gltf_mesh import save_document
from .vrma import EXTENSION

SPEC_VERSION = "1.0"
UP = np.array([0.0, 1.0, 0.0])  # the glTF frame's up, about which the facing is turned


def facing_yaw(forward) -> np.ndarray:
    """Rotation (4,) about +y that turns the horizontal direction ``forward`` (3,) onto +z."""
    f = np.asarray(forward, float)
    return Q.from_axis_angle(UP, -np.arctan2(f[0], f[2]))


def normalised(anim: Animation) -> Animation:
    """``anim`` on the normalised humanoid (module docstring): joints named and ordered as
    :data:`imurig.humanoid.BONES` (those the rig has), rest rotations identity, frame
    ``"gltf"``; the report is kept. :class:`RigError` when a bone VRM requires is missing."""
    anim = anim.in_frame("gltf")
    sk = anim.skeleton
    lack = H.missing_required(sk.humanoid)
    if lack:
        raise RigError(f"rig {sk.name!r} has no {', '.join(lack)}: a VRM Animation needs the "
                       "bones VRM requires", expected=", ".join(H.REQUIRED),
                       fix="give the rig's bone names with --humanoid-map, or leave --rig out "
                           "to write onto the normalised humanoid")
    bones = [b for b in H.BONES if b in sk.humanoid]
    joints = [sk.humanoid[b] for b in bones]
    parents = np.array([-1 if (p := H.canonical_parent(b, bones)) is None else bones.index(p)
                        for b in bones], dtype=np.int64)
    Y = facing_yaw(sk.facing())
    # a VRM's players measure motion from its own rest pose, the VRM T-pose by definition:
    # for a VRM rig that pose, so that played on that VRM the file poses it exactly as the
    # .vrm export does; for any other rig its canonical T-pose
    own = sk.source.vrm in ("0.x", "1.0")
    ref_local = sk.rest_local if own else sk.tpose_local()
    ref_world = sk.fk(ref_local)[joints]
    # world motion since the reference, in the normalised frame (= the world rotation there)
    delta = Q.mul(Q.mul(Y, Q.mul(anim.world()[:, joints], Q.conj(ref_world))), Q.conj(Y))
    parent_delta = np.where((parents < 0)[None, :, None], Q.identity(),
                            delta[:, np.maximum(parents, 0)])
    local = Q.normalize(Q.mul(Q.conj(parent_delta), delta))
    pos_T = Q.rotate(Y, sk.positions(ref_local)[joints])
    offsets = pos_T - np.where((parents < 0)[:, None], 0.0, pos_T[np.maximum(parents, 0)])
    hips = Q.rotate(Y, anim.positions()[:, sk.humanoid["hips"]])
    rig = Skeleton(names=bones, parents=parents, rest_local=Q.identity(len(bones)),
                   offsets=offsets, frame="gltf", humanoid={b: i for i, b in enumerate(bones)},
                   name="VRM normalised humanoid")
    return Animation(skeleton=rig, times=anim.times, local=local, root_translation=hips,
                     report=anim.report)


def vrma_document(rig: Skeleton) -> tuple[dict, bytearray, list[int]]:
    """A glTF of the normalised skeleton ``rig`` (one node per bone, node i = joint i) with
    the ``VRMC_vrm_animation`` extension; returns (JSON, empty binary, node of each joint)."""
    nodes = []
    for j, b in enumerate(rig.names):
        node = {"name": b, "translation": [float(v) for v in rig.offsets[j]]}
        kids = rig.children(j)
        if kids:
            node["children"] = kids
        nodes.append(node)
    g = {"asset": {"version": "2.0", "generator": "imurig"},
         "extensionsUsed": [EXTENSION],
         "extensions": {EXTENSION: {"specVersion": SPEC_VERSION, "humanoid": {
             "humanBones": {b: {"node": j} for j, b in enumerate(rig.names)}}}},
         "buffers": [{"byteLength": 0}], "bufferViews": [], "accessors": [], "nodes": nodes,
         "scenes": [{"nodes": [int(j) for j in np.nonzero(rig.parents < 0)[0]]}], "scene": 0,
         "animations": []}
    return g, bytearray(), list(range(rig.n_joints))


def write_vrma(anim: Animation, path, *, name: str = "imurig",
               root_motion: bool | None = None) -> Path:
    """Write ``anim`` (any humanoid rig) as a VRM Animation: a rotation channel for every
    humanoid bone the rig has (the driven bones among them, listed in the animation's
    ``extras``) and the hips' translation when the hips move (``root_motion`` None), always
    (True) or never (False)."""
    path = Path(path)
    norm = normalised(anim)
    if root_motion is None:
        root_motion = bool(np.ptp(norm.root_translation, axis=0).max() > 0)
    g, blob, nodes = vrma_document(norm.skeleton)
    _add_animation(g, blob, norm, nodes, name, 1.0 if root_motion else None)
    save_document(g, blob, path)
    return path


REGISTRY.add_writer("vrma", write_vrma, extensions=(".vrma",),
                    describe="VRM Animation (plays on any VRM; needs no rig)")
