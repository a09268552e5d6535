"""Rigs: the two built-in characters and :func:`load_rig` for files.

The built-in humanoid stands in a T-pose in the glTF frame (y up, faces +z, its left is +x),
meters. Two variants share the geometry but not the bone axes (the seed paper's
"Modeling A" and "Modeling B"):

* ``a``: every joint frame aligned with the world (rest world rotation = identity).
* ``b``: every joint frame has its +y along the bone towards its child and an arbitrary,
  different roll about it, as many DCC exports do; local axes differ from ``a`` everywhere.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import quat as Q
from .errors import RigError
from .skeleton import Skeleton

# joint, parent, rest world position (x left, y up, z forward)
_LAYOUT = (
    ("hips", None, (0.0, 1.00, 0.0)),
    ("spine", "hips", (0.0, 1.10, -0.01)),
    ("chest", "spine", (0.0, 1.24, -0.01)),
    ("upperChest", "chest", (0.0, 1.37, -0.01)),
    ("neck", "upperChest", (0.0, 1.50, 0.0)),
    ("head", "neck", (0.0, 1.60, 0.01)),
    ("leftShoulder", "upperChest", (0.03, 1.45, 0.0)),
    ("leftUpperArm", "leftShoulder", (0.17, 1.45, 0.0)),
    ("leftLowerArm", "leftUpperArm", (0.45, 1.45, 0.0)),
    ("leftHand", "leftLowerArm", (0.71, 1.45, 0.0)),
    ("rightShoulder", "upperChest", (-0.03, 1.45, 0.0)),
    ("rightUpperArm", "rightShoulder", (-0.17, 1.45, 0.0)),
    ("rightLowerArm", "rightUpperArm", (-0.45, 1.45, 0.0)),
    ("rightHand", "rightLowerArm", (-0.71, 1.45, 0.0)),
    ("leftUpperLeg", "hips", (0.09, 0.95, 0.0)),
    ("leftLowerLeg", "leftUpperLeg", (0.09, 0.52, 0.0)),
    ("leftFoot", "leftLowerLeg", (0.09, 0.08, -0.02)),
    ("leftToes", "leftFoot", (0.09, 0.02, 0.12)),
    ("rightUpperLeg", "hips", (-0.09, 0.95, 0.0)),
    ("rightLowerLeg", "rightUpperLeg", (-0.09, 0.52, 0.0)),
    ("rightFoot", "rightLowerLeg", (-0.09, 0.08, -0.02)),
    ("rightToes", "rightFoot", (-0.09, 0.02, 0.12)),
)
_TIPS = {"head": (0.0, 0.22, 0.0), "leftHand": (0.17, 0.0, 0.0),
         "rightHand": (-0.17, 0.0, 0.0), "leftToes": (0.0, 0.0, 0.07),
         "rightToes": (0.0, 0.0, 0.07)}
BUILTIN = {"a": "imurig-modeling-a", "b": "imurig-modeling-b"}


def _bone_axes(names, parents, pos) -> np.ndarray:
    """Variant b: +y along the bone to the first child (or tip), roll = 37° × joint index."""
    J = len(names)
    out = np.empty((J, 4))
    for j in range(J):
        kids = [c for c in range(J) if parents[c] == j]
        d = (pos[kids[0]] - pos[j]) if kids else np.asarray(_TIPS[names[j]])
        q_along = Q.between_vectors(np.array([0.0, 1.0, 0.0]), d)
        roll = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.deg2rad(37.0 * (j + 1)))
        out[j] = Q.mul(q_along, roll)
    return out


def builtin_rig(variant: str = "a") -> Skeleton:
    """The procedural humanoid, ``variant`` ``"a"`` or ``"b"`` (module docstring)."""
    v = variant.lower().removeprefix("builtin:").removeprefix("modeling-")
    if v not in BUILTIN:
        raise RigError(f"no built-in rig {variant!r}", expected="'a' or 'b'",
                       fix="use --rig a, --rig b or a rig file")
    names = [n for n, _, _ in _LAYOUT]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in _LAYOUT])
    pos = np.array([p for _, _, p in _LAYOUT])
    J = len(names)
    world = Q.identity(J) if v == "a" else _bone_axes(names, parents, pos)
    parent_world = np.where((parents < 0)[:, None], Q.identity(), world[parents])
    rest_local = Q.mul(Q.conj(parent_world), world)
    delta = pos - np.where((parents < 0)[:, None], 0.0, pos[parents])
    offsets = Q.rotate(Q.conj(parent_world), delta)
    tips = {names.index(n): Q.rotate(Q.conj(world[names.index(n)]), np.array(t))
            for n, t in _TIPS.items()}
    return Skeleton(names=names, parents=parents, rest_local=rest_local, offsets=offsets,
                    frame="gltf", humanoid={n: i for i, n in enumerate(names)},
                    end_sites=tips, name=BUILTIN[v], source={"kind": "builtin", "variant": v})


def load_rig(spec, *, require_humanoid: bool = True) -> Skeleton:
    """A rig from a built-in name (``a``, ``b``) or a file (.glb, .gltf, .vrm, .bvh).

    Raises :class:`RigError` when the rig has no recognisable humanoid (the bones the
    mapper needs) and ``require_humanoid`` is set.
    """
    s = str(spec)
    if s.lower().removeprefix("builtin:").removeprefix("modeling-") in BUILTIN:
        return builtin_rig(s)
    path = Path(s)
    if not path.exists():
        raise RigError("rig file not found", file=path,
                       fix="give a .glb/.gltf/.vrm/.bvh file, or 'a' / 'b' for a built-in rig")
    ext = path.suffix.lower()
    if ext in (".glb", ".gltf", ".vrm"):
        from .io.gltf import read_gltf_rig
        sk = read_gltf_rig(path)
    elif ext == ".bvh":
        from .io.bvh import read_bvh_skeleton
        sk = read_bvh_skeleton(path)
    else:
        raise RigError(f"unknown rig format {ext!r}", file=path,
                       expected=".glb, .gltf, .vrm or .bvh",
                       fix="export the character as glTF binary (.glb) or BVH")
    if require_humanoid:
        from .humanoid import missing_required
        lack = missing_required(sk.humanoid)
        if lack:
            shown = ", ".join(sk.names[:8]) + ("..." if len(sk.names) > 8 else "")
            raise RigError(
                "no recognisable humanoid: bones " + ", ".join(lack) + " not found among "
                f"{len(sk.names)} joints ({shown})",
                file=path,
                expected="joint names of a known scheme (Mixamo, VRM, CMU, Unreal, Daz, ...)",
                fix="rename the joints, or use a VRM/Mixamo-style rig")
    return sk
