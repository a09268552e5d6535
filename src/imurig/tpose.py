"""T-pose normalisation: the rotations that bring a rig's rest pose into a canonical T-pose.

Frames: ``W`` the rig's world (:attr:`Skeleton.frame`), quaternions ``(..., 4)`` w-first as in
:mod:`imurig.quat`. The mapper refers every sensor to the rig's canonical T-pose
``q_WJ(T) = c_j ⊗ q_WJ(rest)`` (:meth:`Skeleton.tpose_world`); this module finds ``c_j``.

The canonical T-pose, in the character's own frame (``up`` the frame's up, ``forward`` the
facing found from the hips or shoulders, ``left = up × forward`` in the right-handed reference
frame of :mod:`imurig.frames`):

* torso: left as it is when upright; a segment more than :data:`UPRIGHT_TOLERANCE_DEG` from
  ``up`` (a rig lying down) is swung upright (hips by the hips -> head vector);
* arms: upper arm -> lower arm and lower arm -> hand along the character's left (left arm) or
  right (right arm), horizontal;
* legs: upper leg -> lower leg and lower leg -> foot straight down;
* feet: foot -> toes turned about ``up`` onto ``forward`` (its pitch is kept).

Each correction is the shortest rotation (swing) of the bone's direction onto its canonical
direction, applied in world space after the parent's correction, so the bone's twist is kept
and the corrected pose is a pose of the rig: its world rotations are the forward kinematics
of corrected local rotations. Joints without a canonical direction (shoulders, hands, head,
toes, fingers, twist bones) keep their local rotation and so follow their parent.

The reference pose that is normalised is the rest pose, or any pose of the rig (e.g. frame 0
of a BVH clip whose zero pose lies on its side); ``c_j`` is always relative to the rest pose,
so exported local rotations stay in the rig's own rest frames.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from .reports import TposeReport
from .skeleton import Skeleton

#: A torso segment within this angle of up is taken as the character's natural posture.
UPRIGHT_TOLERANCE_DEG = 30.0

# bone -> (canonical direction, kind, target bones in order of preference)
_TORSO = {"hips": ("head", "neck", "upperChest", "chest"),
          "spine": ("chest", "upperChest", "neck", "head"),
          "chest": ("upperChest", "neck", "head"),
          "upperChest": ("neck", "head"),
          "neck": ("head",)}
RULES: dict[str, tuple[str, str, tuple[str, ...]]] = {
    **{b: ("up", "upright", t) for b, t in _TORSO.items()},
    **{f"{s}{b}": (s if s == "left" else "right", "swing", (f"{s}{c}",))
       for s in ("left", "right") for b, c in (("UpperArm", "LowerArm"),
                                               ("LowerArm", "Hand"))},
    **{f"{s}{b}": ("down", "swing", (f"{s}{c}",))
       for s in ("left", "right") for b, c in (("UpperLeg", "LowerLeg"), ("LowerLeg", "Foot"))},
    **{f"{s}Foot": ("forward", "yaw", (f"{s}Toes",)) for s in ("left", "right")},
}


def canonical_axes(sk: Skeleton, positions: np.ndarray) -> dict[str, np.ndarray]:
    """Unit ``up``, ``down``, ``forward``, ``back``, ``left``, ``right`` (3,) in W for a pose
    with joint positions ``positions`` (J, 3); forward from :func:`skeleton.facing_of`."""
    F = fr.get(sk.frame)
    fwd = sk.facing_of(positions)
    fwd_R = F.C_FR.T @ fwd
    left = F.C_FR @ np.cross(np.array([0.0, 0.0, 1.0]), fwd_R)
    left /= np.linalg.norm(left)
    return {"up": F.up, "down": -F.up, "forward": fwd, "back": -fwd, "left": left,
            "right": -left}


def _yaw_onto(d: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Rotation about ``up`` turning the horizontal part of ``d`` onto that of ``target``."""
    if min(np.linalg.norm(V.horizontal(d, up)), np.linalg.norm(V.horizontal(target, up))) < 1e-6:
        return Q.identity()
    return Q.from_axis_angle(up, V.yaw_between(d, target, up))


def tpose_world(sk: Skeleton, reference_local: np.ndarray | None = None
                ) -> tuple[np.ndarray, dict[str, float]]:
    """World rotations ``q_WJ(T)`` (J, 4) of the canonical T-pose (module docstring), from
    the pose ``reference_local`` (J, 4) ``q_PJ`` (default the rest pose).

    Returns them with the swing applied at each corrected humanoid bone, in degrees.
    """
    ref_local = sk.rest_local if reference_local is None else np.asarray(reference_local, float)
    ref_world = sk.fk(ref_local)
    pos = sk.positions(ref_local)
    h = sk.humanoid
    # each corrected bone's direction towards its target joint, in its own joint frame
    rules = {}
    for b, (axis, kind, targets) in RULES.items():
        t = next((h[x] for x in targets if x in h), None)
        if b not in h or t is None or np.linalg.norm(pos[t] - pos[h[b]]) < 1e-9:
            continue
        rules[h[b]] = (b, axis, kind, Q.rotate(Q.conj(ref_world[h[b]]), pos[t] - pos[h[b]]))
    up = fr.get(sk.frame).up
    tol = np.cos(np.deg2rad(UPRIGHT_TOLERANCE_DEG))
    axes = None
    world = ref_world.copy()  # overwritten joint by joint, parents first
    applied: dict[str, float] = {}
    for j, p in enumerate(sk.parents):
        parent = sk.root_parent if p < 0 else world[p]
        world[j] = Q.mul(parent, ref_local[j])
        if j not in rules:
            continue
        b, axis, kind, v = rules[j]
        d = Q.rotate(world[j], v)
        d /= np.linalg.norm(d)
        if kind == "upright":
            s = Q.between_vectors(d, up) if np.dot(d, up) < tol else Q.identity()
        else:
            if axes is None:  # facing of the pose with its torso upright
                axes = canonical_axes(sk, _positions(sk, world, j, ref_local))
            target = axes[axis]
            s = _yaw_onto(d, target, up) if kind == "yaw" else Q.between_vectors(d, target)
        world[j] = Q.mul(s, world[j])
        applied[b] = float(np.rad2deg(Q.angle(s)))
    return world, applied


def _positions(sk: Skeleton, world_done: np.ndarray, upto: int,
               ref_local: np.ndarray) -> np.ndarray:
    """Joint positions (J, 3) of the pose whose joints before ``upto`` have the world
    rotations ``world_done`` and the others their reference local rotations."""
    local = ref_local.copy()
    local[:upto] = sk.local_from_world(world_done)[:upto]
    return sk.positions(local)


def normalise(sk: Skeleton, reference_local: np.ndarray | None = None, *,
              reference: str = "rest") -> Skeleton:
    """``sk`` with :attr:`Skeleton.tpose_correction` set from the pose ``reference_local``
    (J, 4) (default the rest pose, named ``reference`` in the report).

    ``source.tpose`` (:class:`imurig.reports.TposeReport`) reports what was found: the
    reference pose, its kind and arm elevation (:meth:`Skeleton.pose_kind`), and per humanoid
    bone the swing applied to it (degrees, the non-zero ones).
    """
    world, applied = tpose_world(sk, reference_local)
    c = Q.positive_w(Q.mul(world, Q.conj(sk.rest_world())))
    ref_local = sk.rest_local if reference_local is None else np.asarray(reference_local, float)
    kind, elevation = sk.pose_kind(ref_local)
    found = TposeReport(
        reference=reference, reference_kind=kind,
        reference_arm_elevation_deg=None if elevation is None else round(elevation, 1),
        corrected_deg={b: round(a, 2) for b, a in applied.items() if a > 0.05})
    return replace(sk, tpose_correction=c, source=sk.source.with_tpose(found))
