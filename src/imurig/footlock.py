"""Foot locking by leg IK: a planted foot stays where it was planted when the root alone cannot
keep it there.

Root motion (:mod:`imurig.rootmotion`) moves only the root, so in double support it can
cancel the mean motion of the planted points, not each one: when the two planted feet, on the
character's proportions, disagree by a few centimetres, each slides by its share. This module
takes that share back with the legs.

Frames: ``W`` the rig's world, positions in world units. Per side:

1. **Drift.** While any of the side's contact points is planted (weight > 0), the correction
   ``c(t)`` (3,) horizontal in W integrates the weighted world motion of its planted points,
   ``Δc = -Σ w_k Δp_k / Σ w_k``; it starts at zero when the foot plants, so the foot is where
   it was put down. A point that lifts leaves the sum without a jump (increments, not
   anchors), and so does one sliding faster than :data:`LOCK_SPEED` (pushing off, not
   drifting). In single support the root already cancels that motion: ``c`` does not grow,
   and keeps what the double support gave it. ``c`` is at most :data:`LOCK_MAX` long (the
   disagreement of two planted feet is a few centimetres; more is a foot turning or pushing
   off while still counted as planted).
2. **Release.** When the foot lifts, ``c`` fades linearly to zero over ``blend_s`` (no pop);
   a foot planted again during the fade starts from what is left.
3. **Two-bone IK.** The ankle's target is ``A' = A + c``. The leg (thigh at ``H``, knee ``K``,
   ankle ``A``) turns about the hip by the shortest arc taking ``A - H`` to ``A' - H``, then
   bends in that turned knee plane so that thigh and shank keep their lengths (law of
   cosines; the reach is clipped just short of straight). Thigh and shank both turn about the
   knee plane's normal after the common swing, so the knee stays a hinge and keeps its swing
   plane. The foot's world rotation is put back: the ankle and foot keep what the sensors
   say, and every bone outside the two legs is untouched. Near a straight knee a few
   millimetres ask a large bend: the correction is scaled down so that no thigh or shank
   turns more than :data:`MAX_TURN_DEG`.

The rotation change on each thigh and shank (the angle of its world rotation's change) is
reported as :class:`LockReport`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat as Q
from .rootmotion import RootParams, RootStep, contact_points, foot_geometry
from .skeleton import Skeleton

_SIDES = ("left", "right")
#: × leg length per s: a planted point sliding faster is taken to be lifting, not drifting
LOCK_SPEED = 0.6
#: × leg length: the longest correction (two planted feet disagree by a few cm)
LOCK_MAX = 0.03
#: degrees: the most foot locking turns a thigh or shank
MAX_TURN_DEG = 5.0


@dataclass(frozen=True)
class LockReport:
    """What foot locking did: ``frames`` the frames whose legs it changed, of ``of`` frames;
    ``max_deg`` and ``median_deg`` the rotation change of a thigh or shank over those frames;
    ``max_correction`` the largest ankle correction (world units)."""

    frames: int = 0
    of: int = 0
    max_deg: float = 0.0
    median_deg: float = 0.0
    max_correction: float = 0.0

    def lines(self) -> list[str]:
        if not self.frames:
            return ["foot locking by the legs: no frame needed it"]
        return [f"foot locking by the legs on {self.frames} of {self.of} frames (a foot "
                f"planted while the other was down kept where it was put): thigh and shank "
                f"turned by at most {self.max_deg:.2f}° (median {self.median_deg:.2f}°)"]

    def as_dict(self) -> dict:
        return {"frames": self.frames, "of": self.of, "max_deg": self.max_deg,
                "median_deg": self.median_deg, "max_correction": self.max_correction}


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    on = np.concatenate(([False], mask, [False])).astype(int)
    d = np.diff(on)
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(),
                    strict=True))


def corrections(points_W: np.ndarray, weights: np.ndarray, side: np.ndarray, up: np.ndarray,
                times: np.ndarray, blend_s: float, slow: float, cap: float) -> np.ndarray:
    """``c`` (N, 2, 3): each side's horizontal ankle correction (module docstring, steps 1-2)
    from the contact points in W ``points_W`` (N, K, 3) with their ``weights`` (N, K); a point
    counts while it slides slower than ``slow`` (world units per s); a correction is at most
    ``cap`` long (world units)."""
    N = len(times)
    c = np.zeros((N, 2, 3))
    dp = np.diff(points_W, axis=0)
    dp = dp - (dp @ up)[..., None] * up
    speed = np.linalg.norm(dp, axis=-1) / np.maximum(np.diff(times), 1e-9)[:, None]
    gate = np.ones(weights.shape, bool)
    gate[1:] = ~(speed >= slow)  # a point pushing off is lifting, not drifting (NaN: no news)
    for s in (0, 1):
        ks = np.nonzero(side == s)[0]
        w = np.where(gate[:, ks], weights[:, ks], 0.0)
        active = w.sum(axis=1) > 0
        # the increment between frames t-1 and t, over the points planted at both
        w_both = np.minimum(w[1:], w[:-1])
        den = w_both.sum(axis=1)
        inc = np.zeros((N, 3))
        inc[1:] = -np.einsum("nk,nkc->nc", w_both, dp[:, ks]) \
            / np.where(den > 0, den, 1.0)[:, None]
        inc[1:][den <= 0] = 0.0
        inc[~np.isfinite(inc).all(axis=1)] = 0.0  # a frame without a pose moves nothing
        left = np.zeros(3)   # what a fade leaves at the next plant
        last_end = None
        for a, b in _runs(active):
            if last_end is not None:
                left = _fade(c, s, last_end, a, times, blend_s)
            inc[a] = 0.0
            run = left + np.cumsum(inc[a:b], axis=0)
            # the disagreement of two planted feet is a few cm; more is a foot turning or
            # pushing off while still counted as planted, which the legs must not pull back
            size = np.linalg.norm(run, axis=-1, keepdims=True)
            c[a:b, s] = run * np.minimum(1.0, cap / np.maximum(size, 1e-12))
            last_end = b
        if last_end is not None:
            _fade(c, s, last_end, N, times, blend_s)
    return c


def _fade(c: np.ndarray, s: int, end: int, until: int, times: np.ndarray,
          blend_s: float) -> np.ndarray:
    """Fade side ``s``'s correction from frame ``end - 1`` to zero over ``blend_s``, on frames
    ``end .. until - 1``; returns the value left at ``until``."""
    c0 = c[end - 1, s].copy()
    if until <= end:
        return c0
    k = np.clip(1.0 - (times[end:until] - times[end - 1]) / max(blend_s, 1e-9), 0.0, 1.0)
    c[end:until, s] = c0 * k[:, None]
    if until < len(times):
        return c0 * max(0.0, 1.0 - (times[until] - times[end - 1]) / max(blend_s, 1e-9))
    return np.zeros(3)


def _two_bone(H, K, A, target, fwd):
    """The world turns ``(R_th, R_sh)`` (n, 4) of thigh and shank (hip ``H``, knee ``K``,
    ankle ``A`` (n, 3)) that put the ankle on ``target`` (module docstring, step 3); ``fwd``
    where the knee bends when the leg is straight."""
    l1 = np.linalg.norm(K - H, axis=-1)
    l2 = np.linalg.norm(A - K, axis=-1)
    d = np.linalg.norm(target - H, axis=-1)
    d = np.clip(d, np.abs(l1 - l2) + 1e-9, 0.9999 * (l1 + l2))
    # the whole leg swings about the hip onto the target's direction
    R1 = Q.between_vectors(A - H, target - H)
    u = (target - H) / np.linalg.norm(target - H, axis=-1, keepdims=True)
    K1 = Q.rotate(R1, K - H)
    v = K1 - np.sum(K1 * u, -1, keepdims=True) * u
    f = Q.rotate(R1, fwd)
    f = f - np.sum(f * u, -1, keepdims=True) * u
    straight = np.linalg.norm(v, axis=-1) < 1e-6 * l1
    v = np.where(straight[:, None], f, v)
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    # and bends in the turned knee plane to the distance the target asks
    x = (l1 ** 2 - l2 ** 2 + d ** 2) / (2 * d)
    y = np.sqrt(np.maximum(l1 ** 2 - x ** 2, 0.0))
    K2 = x[:, None] * u + y[:, None] * v  # relative to H
    A2 = d[:, None] * u
    return (Q.mul(Q.between_vectors(K1, K2), R1),
            Q.mul(Q.between_vectors(Q.rotate(R1, A - K), A2 - K2), R1))


def lock_feet(sk: Skeleton, local: np.ndarray, root_translation: np.ndarray,
              corr: np.ndarray) -> tuple[np.ndarray, LockReport]:
    """New local rotations (N, J, 4) with each side's ankle moved by ``corr`` (N, 2, 3) in W
    (module docstring, step 3), and the :class:`LockReport`. ``local`` is not changed."""
    h = sk.humanoid
    local = np.array(local, float)
    N = local.shape[0]
    mag = np.linalg.norm(corr, axis=-1)  # (N, 2)
    act = mag > 0
    world = sk.fk(local)
    pos = sk.positions(local, root_translation)
    tpose = sk.tpose_world()
    act &= np.isfinite(pos).all(axis=(1, 2))[:, None]  # a frame without a pose stays as it is
    changes = []
    for s, name in enumerate(_SIDES):
        idx = np.nonzero(act[:, s])[0]
        if idx.size == 0:
            continue
        th, sh, ft = h[name + "UpperLeg"], h[name + "LowerLeg"], h[name + "Foot"]
        H, K, A = pos[idx, th], pos[idx, sh], pos[idx, ft]
        # the thigh's forward (the character's at the T-pose, turned with the thigh): where a
        # straight leg's knee bends
        fwd = Q.rotate(Q.mul(world[idx, th], Q.conj(tpose[th])), sk.facing())
        R_th, R_sh = _two_bone(H, K, A, A + corr[idx, s], fwd)
        # a nearly straight knee bends much for a few millimetres: the correction is scaled
        # down where the legs would turn more than MAX_TURN_DEG (continuously: the turn grows
        # as the square root of the reach there, linearly elsewhere), halved if still more
        turn = np.degrees(np.maximum(Q.angle(R_th), Q.angle(R_sh)))
        k = np.minimum(1.0, (MAX_TURN_DEG / np.maximum(turn, 1e-12)) ** 2)
        for _ in range(8):
            over = turn > MAX_TURN_DEG + 1e-9
            if not over.any():
                break
            R_th, R_sh = _two_bone(H, K, A, A + k[:, None] * corr[idx, s], fwd)
            turn = np.degrees(np.maximum(Q.angle(R_th), Q.angle(R_sh)))
            k = np.where(turn > MAX_TURN_DEG + 1e-9, 0.5 * k, k)
        keep = turn <= MAX_TURN_DEG + 1e-9
        R_th = np.where(keep[:, None], R_th, Q.identity())
        R_sh = np.where(keep[:, None], R_sh, Q.identity())
        q_th = Q.mul(R_th, world[idx, th])
        q_sh = Q.mul(R_sh, world[idx, sh])
        q_ft = world[idx, ft]
        # local rotations from the new world ones; joints between them keep theirs, so a
        # joint's parent turned with the bone above it
        for j, q_new, R_above in ((th, q_th, None), (sh, q_sh, R_th), (ft, q_ft, R_sh)):
            p = int(sk.parents[j])
            q_WP = sk.root_parent if p < 0 else world[idx, p]
            if R_above is not None:
                q_WP = Q.mul(R_above, q_WP)
            q = Q.mul(Q.conj(q_WP), q_new)
            # the hemisphere of the rotation it replaces, so the track stays continuous
            flip = np.sum(q * local[idx, j], axis=-1) < 0
            local[idx, j] = np.where(flip[:, None], -q, q)
        changes.append(np.degrees(np.maximum(Q.angle(R_th), Q.angle(R_sh))))
    acting = act.any(axis=1)
    if not changes:
        return local, LockReport(of=N)
    deg = np.concatenate(changes)
    return local, LockReport(frames=int(acting.sum()), of=N, max_deg=float(deg.max()),
                             median_deg=float(np.median(deg)),
                             max_correction=float(mag.max()))


def lock_planted_feet(sk: Skeleton, local: np.ndarray, times: np.ndarray,
                      root_translation: np.ndarray, step: RootStep, *,
                      params: RootParams | None = None) -> tuple[np.ndarray, LockReport]:
    """Foot locking (module docstring) after :func:`imurig.rootmotion.root_motion`: its
    ``root_translation`` (N, 3) and per-frame ``step``; returns the new local rotations and the
    :class:`LockReport`."""
    geo = foot_geometry(sk)
    if isinstance(geo, str):
        return np.asarray(local), LockReport(of=len(times))
    P = contact_points(sk, geo, local) + step.displacement[:, None]
    blend = (params or RootParams()).blend_s
    corr = corrections(P, step.weights, geo.side, geo.up, np.asarray(times, float), blend,
                       LOCK_SPEED * geo.leg_length, LOCK_MAX * geo.leg_length)
    return lock_feet(sk, local, root_translation, corr)
