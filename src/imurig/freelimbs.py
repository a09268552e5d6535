"""The pose of free limbs: bones no sensor drives, directly or through a descendant.

Frames: ``W`` the rig's world, ``P`` a joint's parent, ``J`` the joint; quaternions w-first
(:mod:`imurig.quat`). The mapper gives every joint ``q_WJ(t) = Δ_src(t) ⊗ q_WJ(ref)`` with
``Δ_src`` its own sensor's rotation or its nearest driven ancestor's; a free joint therefore
keeps its reference rotation relative to its parent. This module chooses that reference
(``q_WJ(ref)``, (J, 4)); every driven joint's stays the canonical T-pose
(:meth:`Skeleton.tpose_world`), so the driven bones' rotations do not depend on the choice.

* ``"tpose"``: the canonical T-pose (arms straight out, as a suit without arm sensors had).
* ``"rest"``: the rig's own rest pose for free joints (``q_PJ = rest_local``).
* ``"relaxed"`` (default): arms hang at the sides. Where the rig's rest pose already has its
  arms down (an A-pose or arms-down rig, :meth:`Skeleton.pose_kind`), the free arm joints take
  the rest pose; otherwise a free upper arm is turned down from the T about the body's
  forward axis to :data:`ARM_DOWN_DEG` below horizontal and a free lower arm bent
  :data:`ELBOW_BEND_DEG` forward at the elbow. Other free joints (a free leg, the head) keep
  the T-pose, which is already a relaxed stance for them.
"""

from __future__ import annotations

import numpy as np

from . import quat as Q
from .skeleton import Skeleton
from .tpose import canonical_axes

MODES = ("relaxed", "rest", "tpose")
ARM_DOWN_DEG = 78.0
ELBOW_BEND_DEG = 15.0
_ARM = {f"{s}{b}" for s in ("left", "right") for b in ("Shoulder", "UpperArm", "LowerArm",
                                                       "Hand")}


def free_joints(sk: Skeleton, driven) -> np.ndarray:
    """(J,) True for joints with no driven joint in their subtree (themselves included);
    ``driven`` the joint indices a sensor drives."""
    J = sk.n_joints
    has = np.zeros(J, bool)
    has[list(driven)] = True
    for j in range(J - 1, 0, -1):  # parents come before children: children first here
        p = sk.parents[j]
        if p >= 0 and has[j]:
            has[p] = True
    return ~has


def reference_world(sk: Skeleton, driven, mode: str = "relaxed") -> tuple[np.ndarray, dict]:
    """``q_WJ(ref)`` (J, 4) for the mapper and a report ``{"mode", "pose", "bones"}``: the
    canonical T-pose with the free joints posed by ``mode`` (module docstring)."""
    if mode not in MODES:
        raise ValueError(f"free limbs mode {mode!r}: expected one of {', '.join(MODES)}")
    tpose = sk.tpose_world()
    free = free_joints(sk, driven)
    bone = sk.bone_of_joint()
    kind = sk.rest_pose_kind()
    arms_down_at_rest = kind in ("A-pose", "arms down")
    report = {"mode": mode, "pose": "T-pose", "bones": []}
    if mode == "tpose" or not free.any():
        return tpose, report
    t_local = sk.local_from_world(tpose)
    axes = canonical_axes(sk, sk.positions(sk.tpose_local()))
    down = np.deg2rad(ARM_DOWN_DEG)
    bend = np.deg2rad(ELBOW_BEND_DEG)
    pos_T = sk.positions(sk.tpose_local())
    world = tpose.copy()
    changed = []
    for j, p in enumerate(sk.parents):
        if not free[j] or p < 0:
            continue
        b = bone.get(j, "")
        arm = b in _ARM or _in_arm(sk, j, bone)
        if mode == "rest" or (arm and arms_down_at_rest):
            world[j] = Q.mul(world[p], sk.rest_local[j])
            changed.append(b or sk.names[j])
            continue
        world[j] = Q.mul(world[p], t_local[j])
        if b.endswith("UpperArm") or b.endswith("LowerArm"):
            child = _child_bone(sk, j, bone)
            if child is None:
                continue
            d_T = pos_T[child] - pos_T[j]
            d = Q.rotate(Q.mul(world[j], Q.conj(tpose[j])), d_T)  # the bone's direction now
            d /= np.linalg.norm(d)
            side = axes["left"] if b.startswith("left") else axes["right"]
            if b.endswith("UpperArm"):
                target = np.cos(down) * side + np.sin(down) * axes["down"]
            else:
                fwd = axes["forward"] - np.dot(axes["forward"], d) * d
                target = np.cos(bend) * d + np.sin(bend) * fwd / np.linalg.norm(fwd)
            world[j] = Q.mul(Q.between_vectors(d, target), world[j])
            changed.append(b)
    if changed:
        report["pose"] = "rest pose" if mode == "rest" else (
            "arms as at rest (" + kind + ")" if arms_down_at_rest else "arms hanging")
        report["bones"] = [c for c in changed if c]
    return world, report


def _in_arm(sk: Skeleton, j: int, bone: dict) -> bool:
    """Whether joint ``j`` (a finger, a twist bone) lies below an arm bone."""
    a = sk.parents[j]
    while a >= 0:
        if bone.get(a, "") in _ARM:
            return True
        a = sk.parents[a]
    return False


def _child_bone(sk: Skeleton, j: int, bone: dict) -> int | None:
    """The joint of the next arm bone below ``j`` (lower arm, hand)."""
    b = bone[j]
    want = b.replace("UpperArm", "LowerArm") if b.endswith("UpperArm") else \
        b.replace("LowerArm", "Hand")
    k = sk.humanoid.get(want)
    return k
