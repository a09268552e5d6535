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

**Online (causal) API**, for the live path (``imurig live --root legs``): :class:`FootLock`
``(skeleton, *, params=RootParams())``; :meth:`FootLock.step` ``(local, times, root_step,
root_translation) -> (local, corrections)`` takes the frames :class:`imurig.rootmotion.
RootMotion` has just stepped (one frame or a chunk) and gives their foot-locked local
rotations and the ankle corrections, holding each side's state between calls;
:meth:`FootLock.reset` starts again. Every step looks only backwards (the correction starts at
the plant, the speed gate compares with the frame before, the fade starts at lift-off), so it
adds no frame of latency. The offline path (:func:`lock_planted_feet`, ``imurig retarget
--root legs``) runs the same class over the whole take, so live and offline agree exactly.
A frame whose points are not finite moves nothing: its increment and the next frame's are
zero (no news of where the points were) and the state keeps nothing else of it; a frame
without a finite time is no news at the time before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat as Q
from .rootmotion import (
    RootParams,
    RootStep,
    chain_pose,
    contact_points,
    step_frames,
    usable_geometry,
)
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


class _Drift:
    """The corrections of steps 1-2 (module docstring), causal: :meth:`step` takes the next
    frames of the contact points in W ``points_W`` (n, K, 3), their ``weights`` (n, K) and
    ``times`` (n,) and gives ``c`` (n, 2, 3), holding each side's state between calls. ``side``
    (K,) 0 left / 1 right, ``up`` (3,); a point counts while it slides slower than ``slow``
    (world units per s); a correction is at most ``cap`` long (world units)."""

    def __init__(self, side: np.ndarray, up: np.ndarray, blend_s: float, slow: float,
                 cap: float):
        self.side, self.up = np.asarray(side), np.asarray(up, float)
        self.blend_s, self.slow, self.cap = blend_s, slow, cap
        self.sides = [np.nonzero(self.side == s)[0] for s in (0, 1)]
        self.reset()

    def reset(self) -> None:
        self._p = None   # (K, 3) the previous frame's points (NaN: no news of them)
        self._t = None   # its time
        self._w = None   # (K,) its weights, gated
        # per side: planted at the previous frame; the correction at the last planted frame
        # and its time (the fade's start); at the current plant, what the fade left and the
        # sum of the increments since
        self._on = [False, False]
        self._end: list = [None, None]
        self._t_end: list = [None, None]
        self._left = [np.zeros(3), np.zeros(3)]
        self._sum = [np.zeros(3), np.zeros(3)]

    def step(self, points_W: np.ndarray, weights: np.ndarray, times: np.ndarray) -> np.ndarray:
        P = np.array(points_W, float)
        W = np.nan_to_num(np.asarray(weights, float), nan=0.0, posinf=0.0, neginf=0.0)
        t = np.array(times, float)
        c = np.zeros((len(t), 2, 3))
        # a frame without a time is no news of its points, at the time before it; before any
        # time at all it is forgotten
        bad_t = ~np.isfinite(t)
        if bad_t.any():
            last = np.maximum.accumulate(np.where(bad_t, -1, np.arange(len(t))))
            have = last >= 0
            t = np.where(have, t[np.maximum(last, 0)],
                         self._t if self._t is not None else np.nan)
            P[bad_t] = np.nan
            use = np.isfinite(t)
            if not use.all():
                c[use] = self.step(P[use], W[use], t[use])
                return c
        n = len(t)
        if n == 0:
            return c
        first = self._p is None
        P_all = P if first else np.concatenate([self._p[None], P])
        t_all = t if first else np.concatenate([[self._t], t])
        dp = np.diff(P_all, axis=0)
        dp = dp - (dp @ self.up)[..., None] * self.up
        speed = np.linalg.norm(dp, axis=-1) / np.maximum(np.diff(t_all), 1e-9)[:, None]
        gate = np.ones(W.shape, bool)
        # a point pushing off is lifting, not drifting (NaN: no news)
        gate[int(first):] = ~(speed >= self.slow)
        w = np.where(gate, W, 0.0)
        w_all = w if first else np.concatenate([self._w[None], w])
        fade = max(self.blend_s, 1e-9)
        for s, ks in enumerate(self.sides):
            active = w[:, ks].sum(axis=1) > 0
            # the increment between a frame and the one before, over the points planted at both
            w_both = np.minimum(w_all[1:, ks], w_all[:-1, ks])
            den = w_both.sum(axis=1)
            inc = np.zeros((n, 3))
            inc[int(first):] = -np.einsum("nk,nkc->nc", w_both, dp[:, ks]) \
                / np.where(den > 0, den, 1.0)[:, None]
            inc[int(first):][den <= 0] = 0.0
            inc[~np.isfinite(inc).all(axis=1)] = 0.0  # a frame without a pose moves nothing
            on, end, t_end = self._on[s], self._end[s], self._t_end[s]
            left, total = self._left[s], self._sum[s]
            for i in range(n):
                if active[i]:
                    if not on:  # planted: from zero, or from what the last fade left
                        left = np.zeros(3) if end is None else \
                            end * max(0.0, 1.0 - (t[i] - t_end) / fade)
                        total = np.zeros(3)
                    else:
                        total = total + inc[i]
                    run = left + total
                    # the disagreement of two planted feet is a few cm; more is a foot turning
                    # or pushing off while still counted as planted, which the legs must not
                    # pull back
                    size = np.linalg.norm(run[None], axis=-1)[0]
                    end = run * min(1.0, self.cap / max(size, 1e-12))
                    t_end = t[i]
                    c[i, s] = end
                elif end is not None:  # lifted: fades linearly to zero over blend_s
                    c[i, s] = end * np.clip(1.0 - (t[i] - t_end) / fade, 0.0, 1.0)
                on = bool(active[i])
            self._on[s], self._end[s], self._t_end[s] = on, end, t_end
            self._left[s], self._sum[s] = left, total
        self._p, self._t, self._w = P[-1].copy(), float(t[-1]), w[-1].copy()
        return c


def corrections(points_W: np.ndarray, weights: np.ndarray, side: np.ndarray, up: np.ndarray,
                times: np.ndarray, blend_s: float, slow: float, cap: float) -> np.ndarray:
    """``c`` (N, 2, 3): each side's horizontal ankle correction (module docstring, steps 1-2)
    over a whole take, from the contact points in W ``points_W`` (N, K, 3) with their
    ``weights`` (N, K); a point counts while it slides slower than ``slow`` (world units per
    s); a correction is at most ``cap`` long (world units). The causal stepper
    :class:`FootLock` runs, over the frames in order."""
    return _Drift(side, up, blend_s, slow, cap).step(points_W, weights, times)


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


def _leg_pose(sk: Skeleton, local: np.ndarray, root_translation: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """World rotations (N, J, 4) and positions (N, J, 3) of the joints from the root to both
    feet (the others NaN), as :meth:`Skeleton.fk` and :meth:`Skeleton.positions` compute them:
    the IK needs no other joint, and a live frame no forward kinematics of the arms."""
    h = sk.humanoid
    chain: set[int] = set()
    for name in _SIDES:
        j = h[name + "Foot"]
        while j >= 0:
            chain.add(j)
            j = int(sk.parents[j])
    w, p = chain_pose(sk, sorted(chain), local, root_translation)  # parents first
    world = np.full(local.shape, np.nan)
    pos = np.full(local.shape[:-1] + (3,), np.nan)
    for j in w:
        world[:, j], pos[:, j] = w[j], p[j]
    return world, pos


def lock_feet(sk: Skeleton, local: np.ndarray, root_translation: np.ndarray,
              corr: np.ndarray, *, tpose: np.ndarray | None = None,
              facing: np.ndarray | None = None) -> tuple[np.ndarray, LockReport]:
    """New local rotations (N, J, 4) with each side's ankle moved by ``corr`` (N, 2, 3) in W
    (module docstring, step 3), and the :class:`LockReport`. ``local`` is not changed;
    ``tpose`` and ``facing`` the rig's :meth:`Skeleton.tpose_world` and
    :meth:`Skeleton.facing` when the caller keeps them."""
    h = sk.humanoid
    local = np.array(local, float)
    N = local.shape[0]
    mag = np.linalg.norm(corr, axis=-1)  # (N, 2)
    act = mag > 0
    if not act.any():  # no correction asked: no forward kinematics for nothing
        return local, LockReport(of=N)
    world, pos = _leg_pose(sk, local, np.asarray(root_translation, float))
    tpose = sk.tpose_world() if tpose is None else tpose
    facing = sk.facing() if facing is None else facing
    # a frame without a pose stays as it is: every joint's position is finite when the
    # rotations of all joints with a child are (and the root's translation)
    inner = np.unique(sk.parents[sk.parents >= 0])
    act &= (np.isfinite(local[:, inner]).all(axis=(1, 2))
            & np.isfinite(root_translation).all(axis=-1))[:, None]
    changes = []
    for s, name in enumerate(_SIDES):
        idx = np.nonzero(act[:, s])[0]
        if idx.size == 0:
            continue
        th, sh, ft = h[name + "UpperLeg"], h[name + "LowerLeg"], h[name + "Foot"]
        H, K, A = pos[idx, th], pos[idx, sh], pos[idx, ft]
        # the thigh's forward (the character's at the T-pose, turned with the thigh): where a
        # straight leg's knee bends
        fwd = Q.rotate(Q.mul(world[idx, th], Q.conj(tpose[th])), facing)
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


class FootLock:
    """Causal foot locking (module docstring, "Online API"): feed frames in time order with
    :meth:`step`, after :class:`imurig.rootmotion.RootMotion` has stepped them; ``geometry``
    is :func:`imurig.rootmotion.foot_geometry`'s, or raises ``ValueError`` with the reason
    when the rig has none. :attr:`report` is the :class:`LockReport` of the last step."""

    latency_frames = 0

    def __init__(self, skeleton: Skeleton, *, params: RootParams | None = None):
        self.skeleton = skeleton
        self.geometry = geo = usable_geometry(skeleton)
        self.params = params or RootParams()
        self._tpose, self._facing = skeleton.tpose_world(), skeleton.facing()
        # the feet's points only (a knee knelt on is no foot to lock; side -1 is neither)
        self._drift = _Drift(np.where(geo.on_foot, geo.side, -1), geo.up, self.params.blend_s,
                             LOCK_SPEED * geo.leg_length, LOCK_MAX * geo.leg_length)
        self.report = LockReport()

    def reset(self) -> None:
        """Start again: no foot is planted, no correction is left to fade."""
        self._drift.reset()
        self.report = LockReport()

    def step(self, local, times, root_step: RootStep, root_translation
             ) -> tuple[np.ndarray, np.ndarray]:
        """The foot-locked local rotations and the ankle corrections in W of one frame
        (``local`` (J, 4), ``times`` a float: (J, 4) and (2, 3)) or a chunk (``local``
        (n, J, 4), ``times`` (n,): (n, J, 4) and (n, 2, 3)), following the frames already
        stepped; ``root_step`` is what :meth:`RootMotion.step` gave for the same frames and
        ``root_translation`` (n, 3) the root's translation they are posed with."""
        local, t, one = step_frames(local, times)
        P = contact_points(self.skeleton, self.geometry, local) \
            + np.asarray(root_step.displacement, float)[:, None]
        corr = self._drift.step(P, root_step.weights, t)
        new, self.report = lock_feet(self.skeleton, local,
                                     np.asarray(root_translation, float).reshape(-1, 3), corr,
                                     tpose=self._tpose, facing=self._facing)
        return (new[0], corr[0]) if one else (new, corr)


def lock_planted_feet(sk: Skeleton, local: np.ndarray, times: np.ndarray,
                      root_translation: np.ndarray, step: RootStep, *,
                      params: RootParams | None = None) -> tuple[np.ndarray, LockReport]:
    """Foot locking (module docstring) after :func:`imurig.rootmotion.root_motion`: its
    ``root_translation`` (N, 3) and per-frame ``step``; returns the new local rotations and the
    :class:`LockReport`. :class:`FootLock` run over the whole take, as live."""
    try:
        lock = FootLock(sk, params=params)
    except ValueError:  # the rig's feet do not hang from its legs
        return np.asarray(local), LockReport(of=len(times))
    new, _ = lock.step(local, np.asarray(times, float), step, root_translation)
    return new, lock.report
