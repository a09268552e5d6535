"""The pose stood at the calibration: T, N or A (``--pose t|n|a|auto``).

Frames: ``W`` the rig's world, ``G`` the recording's earth frame, ``J`` a joint; quaternions
w-first (:mod:`imurig.quat`). The mapper gives a driven joint ``q_WJ(t) = Δ_W(t) ⊗ q_WJ(ref)``
with ``Δ`` its sensor's rotation since the calibration, so ``q_WJ(ref)`` must be the pose the
subject stood in. For each pose the rig's reference is its canonical T-pose
(:meth:`Skeleton.tpose_world`) with every arm that carries a sensor turned down about the
body's forward axis, shoulder to fingertips as one piece (:func:`pose_world`):

* ``t``: arms out sideways, palms down (the canonical T-pose itself);
* ``a``: arms :data:`DOWN_DEG` ``["a"]`` = 45° below horizontal;
* ``n``: arms at the sides (90° down), palms in (a palm down in the T turns inwards).

``auto`` tells them apart from the elbows (:func:`detect`): an elbow is a hinge whose axis is
perpendicular to the upper arm, so with ``r(t) = Δ_UA(t)* ⊗ Δ_LA(t)`` (the lower arm against
the upper arm, in the calibration pose's axes in G) its axis lies near vertical when the arms
were out (T: 60-75° above horizontal on the CMU and Bandai clips, the humerus a little
turned), horizontal when they hung (N: 0°, whatever the humerus's turn) and in between for A
(``asin(sin e·cos 45°)``: 38-43°). Only an elbow that moves as one counts: a hinge
(:data:`MIN_HINGE`) bending one way (:data:`MIN_ONE_WAY`). The elevation classifies: at
least :data:`T_MIN_DEG` T, below :data:`N_MAX_DEG` N, A between. A T-pose with the palms
forward (the humerus turned out by 90°) reads as N: the poses are as defined above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat as Q
from .errors import MappingError
from .heading_auto import bent_rotvecs
from .skeleton import Skeleton
from .tpose import canonical_axes

POSES = ("t", "n", "a")
DOWN_DEG = {"t": 0.0, "a": 45.0, "n": 90.0}
NAMES = {"t": "T-pose", "n": "N-pose", "a": "A-pose"}
#: Elbow axis elevation (degrees) at and above which the arms were out (T).
T_MIN_DEG = 50.0
#: Below this the arms hung (N); between the two, A.
N_MAX_DEG = 20.0
#: Elbow samples bent less than this (degrees) say nothing about its axis.
MIN_BEND_DEG = 15.0
MIN_SAMPLES = 20
#: An elbow moves about one axis: the principal axis carries at least this share of its
#: rotation vectors' second moment (random rotations: about 0.4; the clips' elbows: 0.97-1).
MIN_HINGE = 0.8
#: ... and bends one way: the projections on it add up to this share of their magnitudes.
MIN_ONE_WAY = 0.9
_SIDES = ("left", "right")


def parse(spec) -> str:
    """``"t"``, ``"n"``, ``"a"`` or ``"auto"`` from a spelling (T, n-pose, A...)."""
    s = str(spec if spec is not None else "auto").strip().lower().removesuffix("-pose")
    s = s.removesuffix("pose").strip()
    if s in POSES or s == "auto":
        return s
    raise MappingError(f"unknown calibration pose {spec!r}",
                       expected="t (arms out), n (arms at the sides), a (arms 45° down) or "
                                "auto", fix="write e.g. --pose n")


def pose_world(sk: Skeleton, pose: str, reference: np.ndarray | None = None,
               sides=_SIDES) -> np.ndarray:
    """``q_WJ(ref)`` (J, 4): ``reference`` (default the canonical T-pose) with the arms of
    ``sides`` from the upper arm down replaced by the T-pose's turned down by
    ``DOWN_DEG[pose]`` about the body's forward axis (module docstring)."""
    tpose = sk.tpose_world()
    world = (tpose if reference is None else np.asarray(reference, float)).copy()
    angle = np.deg2rad(DOWN_DEG[pose])
    if angle == 0.0:
        for side in sides:
            for j in _arm_joints(sk, side):
                world[j] = tpose[j]
        return world
    pos = sk.positions(sk.tpose_local())
    axes = canonical_axes(sk, pos)
    h = sk.humanoid
    for side in sides:
        ua, la = h.get(side + "UpperArm"), h.get(side + "LowerArm")
        if ua is None:
            continue
        tip = la if la is not None else next(iter(sk.children(ua)), None)
        d = pos[tip] - pos[ua] if tip is not None else axes[side]
        d = d / np.linalg.norm(d)
        target = np.cos(angle) * axes[side] + np.sin(angle) * axes["down"]
        R = Q.between_vectors(d, target)  # about forward: the arm stays in the frontal plane
        for j in _arm_joints(sk, side):
            world[j] = Q.mul(R, tpose[j])
    return world


def _arm_joints(sk: Skeleton, side: str) -> list[int]:
    """The joints from the ``side`` upper arm down (fingers, twist bones included)."""
    ua = sk.humanoid.get(side + "UpperArm")
    if ua is None:
        return []
    out, stack = [], [ua]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(sk.children(j))
    return sorted(out)


def driven_sides(sk: Skeleton, joints) -> tuple[str, ...]:
    """The sides whose arm (upper arm down) has a joint a sensor drives."""
    driven = set(int(j) for j in joints)
    return tuple(s for s in _SIDES if driven & set(_arm_joints(sk, s)))


@dataclass(frozen=True)
class PoseFound:
    """What :func:`detect` read: ``pose`` ("t", "n", "a") or None, ``elevation_deg`` per
    elbow, and ``why`` when nothing could be read."""

    pose: str | None
    elevation_deg: dict
    why: str = ""

    def text(self) -> str:
        if self.pose is None:
            return self.why
        els = ", ".join(f"{k} {v:.0f}°" for k, v in self.elevation_deg.items())
        return f"{NAMES[self.pose]} (elbow axes {els} above horizontal)"


def detect(q_GS: np.ndarray, q0_GS: np.ndarray, bones: list[str],
           up: np.ndarray) -> PoseFound:
    """The calibration pose from the elbows (module docstring). ``q_GS`` (N, S, 4) the
    recording (missing samples held), ``q0_GS`` (S, 4) the calibration, ``bones`` (S,)."""
    up = np.asarray(up, float)
    el, pairs = {}, 0
    for side in _SIDES:
        ua, la = side + "UpperArm", side + "LowerArm"
        if ua not in bones or la not in bones:
            continue
        pairs += 1
        v = bent_rotvecs(q_GS, q0_GS, bones.index(ua), bones.index(la), MIN_BEND_DEG)
        if len(v) < MIN_SAMPLES:
            continue
        w, vecs = np.linalg.eigh(v.T @ v)
        p = v @ vecs[:, -1]
        # an elbow is a hinge that bends one way: anything else is no elbow to read
        if w[-1] < MIN_HINGE * w.sum() or abs(p.sum()) < MIN_ONE_WAY * np.abs(p).sum():
            continue
        el[f"{side} elbow"] = float(np.degrees(np.arcsin(min(1.0, abs(vecs[:, -1] @ up)))))
    if not el:
        return PoseFound(None, {}, "no elbow with an upper- and a lower-arm sensor bent more "
                                   f"than {MIN_BEND_DEG:g}° about one axis")
    if len(el) < pairs:  # both arms carry sensors: both elbows must say the same
        return PoseFound(None, el, "only the " + " and ".join(el) + " bent like an elbow")
    kinds = {("t" if e >= T_MIN_DEG else "n" if e < N_MAX_DEG else "a") for e in el.values()}
    if len(kinds) > 1:
        return PoseFound(None, el, "the elbows disagree (" + ", ".join(
            f"{k} {v:.0f}°" for k, v in el.items()) + " above horizontal)")
    return PoseFound(kinds.pop(), el)
