"""Euler angles: the 12 axis sequences, intrinsic or extrinsic, and the Xsens roll-pitch-yaw.

Conventions (quaternions as in :mod:`imurig.quat`: ``(..., 4)`` w-first, Hamilton, ``q_AB``):

* ``angles[..., i]`` is the angle about axis ``order[i]``; ``order`` is one of the six
  Tait-Bryan sequences ``XYZ XZY YXZ YZX ZXY ZYX`` or the six proper ones
  ``XYX XZX YXY YZY ZXZ ZYZ``, case-insensitive.
* Intrinsic (rotations about the moving axes): ``R = R_o0(a0) · R_o1(a1) · R_o2(a2)``.
  Extrinsic (about the fixed axes): ``R = R_o2(a2) · R_o1(a1) · R_o0(a0)``.
  This is scipy's ``Rotation.from_euler`` with an upper-case (intrinsic) or lower-case
  (extrinsic) ``seq``. BVH channel order is intrinsic.
* Positive angles turn counter-clockwise about the axis in a right-handed frame.

:func:`to_euler` returns the first and third angles in ``(-π, π]``, the middle one in
``[-π/2, π/2]`` (Tait-Bryan) or ``[0, π]`` (proper). At gimbal lock (the middle angle within
``GIMBAL_EPS`` rad of ±π/2, resp. 0 or π) only the sum or difference of the outer angles is
defined; the third angle ``angles[..., 2]`` is then set to 0, as scipy does. scipy's threshold
is 1e-7 rad; ours is tighter so that the angles returned near the lock still reproduce the
rotation to about 1e-10 rad (forcing the third angle to 0 costs up to twice the distance from
the lock).
"""

from __future__ import annotations

import numpy as np

from . import quat as Q

TAIT_BRYAN = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
PROPER = ("XYX", "XZX", "YXY", "YZY", "ZXZ", "ZYZ")
ORDERS = TAIT_BRYAN + PROPER
GIMBAL_EPS = 1e-10


def _axes(order: str) -> tuple[int, int, int]:
    key = str(order).upper()
    if key not in ORDERS:
        raise ValueError(f"unknown Euler order {order!r}; expected one of {', '.join(ORDERS)}")
    return tuple("XYZ".index(c) for c in key)


def _elementary(axis: int, angle: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` of rotations by ``angle`` (rad) about coordinate ``axis``."""
    q = np.zeros(angle.shape + (4,))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 1 + axis] = np.sin(0.5 * angle)
    return q


def from_euler(angles, order: str, *, intrinsic: bool = True, degrees: bool = False) -> np.ndarray:
    """Quaternions ``q (..., 4)`` w-first from Euler angles ``(..., 3)``.

    ``angles[..., i]`` turns about ``order[i]``; see the module docstring for intrinsic /
    extrinsic. The result maps the rotated frame's coordinates into the fixed frame
    (``q_PJ`` for a joint J rotated in its parent P).
    """
    axes = _axes(order)
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (3,):
        raise ValueError(f"Euler angles need a last dimension of 3, got shape {a.shape}")
    if degrees:
        a = np.deg2rad(a)
    q0, q1, q2 = (_elementary(axes[i], a[..., i]) for i in range(3))
    if intrinsic:
        return Q.mul(Q.mul(q0, q1), q2)
    return Q.mul(Q.mul(q2, q1), q0)


def _intrinsic_angles(q: np.ndarray, axes, zero_first: bool) -> np.ndarray:
    """Angles ``(α, β, γ)`` with ``q = q_i(α) ⊗ q_j(β) ⊗ q_k(γ)``, straight from ``q``.

    Each formula below pairs quaternion components into two 2-vectors of lengths
    ``cos`` and ``sin`` of half the (shifted) middle angle, whose directions are the half-sum
    and half-difference of the outer angles. atan2 of these is well conditioned everywhere
    except exactly at the lock, where the vanishing pair's direction is dropped: ``γ = 0``
    (or ``α = 0`` with ``zero_first``, which is the user's third angle for extrinsic orders).
    """
    i, j, k = axes
    w, v = q[..., 0], q[..., 1:]
    if i == k:  # proper Euler: (w, q_i) = cos(β/2)·(cos σ, sin σ), (q_j, e q_l) = sin(β/2)·(…δ)
        l = 3 - i - j
        e = 1.0 if (j - i) % 3 == 1 else -1.0  # Levi-Civita sign of (i, j, l)
        c1, s1 = w, v[..., i]
        c2, s2 = v[..., j], e * v[..., l]
        beta = 2.0 * np.arctan2(np.hypot(c2, s2), np.hypot(c1, s1))
        sigma, delta = np.arctan2(s1, c1), np.arctan2(s2, c2)
        lock_sum = beta <= GIMBAL_EPS  # β ≈ 0: only σ = (α+γ)/2 is defined
        lock_diff = beta >= np.pi - GIMBAL_EPS  # β ≈ π: only δ = (α−γ)/2 is defined
        alpha, gamma = sigma + delta, sigma - delta
        sum_only, diff_only = 2.0 * sigma, 2.0 * delta  # α+γ resp. α−γ
    else:  # Tait-Bryan, β' = β + π/2: (w+q_j, q_i+e q_k) = √2 sin(β'/2)(cos φ1, sin φ1), ...
        e = 1.0 if (j - i) % 3 == 1 else -1.0  # Levi-Civita sign of (i, j, k)
        c1, s1 = w + v[..., j], v[..., i] + e * v[..., k]  # φ1 = (α + eγ)/2
        c2, s2 = w - v[..., j], v[..., i] - e * v[..., k]  # φ2 = (α − eγ)/2
        beta = 2.0 * np.arctan2(np.hypot(c1, s1), np.hypot(c2, s2)) - 0.5 * np.pi
        phi1, phi2 = np.arctan2(s1, c1), np.arctan2(s2, c2)
        lock_sum = beta >= 0.5 * np.pi - GIMBAL_EPS  # only φ1 is defined
        lock_diff = beta <= -0.5 * np.pi + GIMBAL_EPS  # only φ2 is defined
        alpha, gamma = phi1 + phi2, e * (phi1 - phi2)
        sum_only, diff_only = 2.0 * phi1, 2.0 * phi2
    # at a lock keep the defined combination (sum or difference), put the free angle to 0
    sgn = 1.0 if i == k else e  # γ enters the half-sum as sgn·γ
    if zero_first:
        alpha = np.where(lock_sum | lock_diff, 0.0, alpha)
        gamma = np.where(lock_sum, sgn * sum_only, np.where(lock_diff, -sgn * diff_only,
                                                                gamma))
    else:
        gamma = np.where(lock_sum | lock_diff, 0.0, gamma)
        alpha = np.where(lock_sum, sum_only, np.where(lock_diff, diff_only, alpha))
    return np.stack((_wrap(alpha), beta, _wrap(gamma)), axis=-1)


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles into ``(-π, π]``."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def to_euler(q, order: str, *, intrinsic: bool = True, degrees: bool = False) -> np.ndarray:
    """Euler angles ``(..., 3)`` of unit quaternions ``q (..., 4)``: the inverse of
    :func:`from_euler` for the same ``order``/``intrinsic``.

    Ranges and the gimbal-lock rule (third angle 0) are in the module docstring. ``q`` and
    ``-q`` give the same angles. The input is normalised first.
    """
    axes = _axes(order)
    q = Q.normalize(Q.asquat(q))
    if intrinsic:
        out = _intrinsic_angles(q, axes, zero_first=False)
    else:  # extrinsic (o0, o1, o2) = intrinsic (o2, o1, o0) with the angles reversed
        out = _intrinsic_angles(q, axes[::-1], zero_first=True)[..., ::-1]
    return np.rad2deg(out) if degrees else out


def continuous_euler(angles, order: str, *, degrees: bool = False) -> np.ndarray:
    """Remove 360° wraps and branch flips from Tait-Bryan angle curves ``(N, ..., 3)``.

    For every frame (axis 0 is time) the result is, of all triples describing the same
    rotation (``x = (a, b, c)`` and ``F(x) = (a+π, π−b, c+π)``, each plus multiples of 2π),
    the one closest (Euclidean) to the result of the previous frame; frame 0 is kept. The
    rotations are unchanged. The same greedy choice as a loop over frames, but vectorised:
    ``F`` is an isometry modulo 2π with ``F∘F ≡ id``, so whether frame t lies on the other
    branch than frame t-1 follows from the raw angles alone, and the branch of each frame is
    the running parity of those switches.
    """
    if str(order).upper() not in TAIT_BRYAN:
        raise ValueError(f"continuous_euler needs a Tait-Bryan order, got {order!r}")
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (3,) or a.ndim < 2:
        raise ValueError(f"angles need shape (N, ..., 3), got {a.shape}")
    shape = a.shape
    a = a.reshape(shape[0], int(np.prod(shape[1:-1])), 3)
    out = np.empty_like(a)
    if shape[0] == 0:
        return out.reshape(shape)
    out[0] = a[0]
    h = 180.0 if degrees else np.pi
    flipped = np.zeros(a.shape[1], dtype=bool)  # branch of the previous frame
    last = a[0].T.copy()  # its result, (3, M)
    # chunks of frames keep the temporaries in cache; the state carried is (flipped, last)
    chunk = max(16, 32768 // max(a.shape[1], 1))
    for s in range(1, shape[0], chunk):
        e = min(s + chunk, shape[0])
        x = np.moveaxis(a[s - 1:e], -1, 0).copy()  # (3, n+1, M): contiguous components
        last, flipped = _continuous_steps(x, h, last, flipped)
        out[s:e] = np.moveaxis(last, 0, -1)
        last = last[:, -1]
    return out.reshape(shape)


def _continuous_steps(x: np.ndarray, h: float, last: np.ndarray, flipped: np.ndarray):
    """Results ``(3, n, M)`` for raw frames ``x[:, 1:]`` following ``x[:, 0]`` (whose result
    is ``last`` on branch ``flipped``), and the branch of the final frame."""
    d = x[:, 1:] - x[:, :-1]
    _wrap_inplace(d, h)  # steps if neither frame flips, in [-h, h]
    g = x[1, 1:] + x[1, :-1]
    np.subtract(h, g, out=g)
    _wrap_inplace(g, h)  # middle step if only frame t flips: (h - b_t) - b_{t-1}
    d0, d1, d2 = d
    # switch iff |F x_t - x_{t-1}|² < |x_t - x_{t-1}|², i.e.
    # (h-|d0|)² + g² + (h-|d2|)² < d0² + d1² + d2²
    r = np.abs(d0)
    r += np.abs(d2)
    r -= h
    r *= 2.0 * h
    r += d1 * d1
    r -= g * g
    switch = r > 0.0
    parity = np.logical_xor.accumulate(switch, axis=0)
    prev = np.empty_like(switch)  # branch of frame t-1 for every t
    prev[0] = flipped
    np.logical_xor(parity[:-1], flipped, out=prev[1:])
    # the wrapped step between the chosen triples of frames t-1 and t
    shift = switch * h
    d0 -= np.copysign(shift, d0)  # wrap(d0 + h) when switching
    d2 -= np.copysign(shift, d2)
    d[1] = np.where(switch, g, d1) * (1.0 - 2.0 * prev)  # b enters F with a minus sign
    np.cumsum(d, axis=1, out=d)
    d += last[:, None]
    return d, parity[-1] ^ flipped


def _wrap_inplace(x: np.ndarray, h: float) -> None:
    """``x`` into ``[-h, h]`` modulo ``2h``, in place."""
    t = x * (0.5 / h)
    np.rint(t, out=t)
    t *= 2.0 * h
    x -= t


def xsens_rpy_from_quat(q_GS, degrees: bool = True) -> np.ndarray:
    """Xsens roll, pitch, yaw ``(..., 3)`` of sensor orientations ``q_GS (..., 4)``.

    ``q_GS`` (w-first, sensor S → earth G) satisfies ``R_GS = Rz(yaw) · Ry(pitch) · Rx(roll)``.
    This is the seed paper's eq. 1 with its denominators corrected (``2(q0² + q3²) − 1``,
    not ``2q0² + q3² − 1``); pitch lies in [-90°, 90°].
    """
    q = Q.asquat(q_GS)
    q0, q1, q2, q3 = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (q2 * q3 + q0 * q1), 2.0 * (q0 * q0 + q3 * q3) - 1.0)
    pitch = -np.arcsin(np.clip(2.0 * (q1 * q3 - q0 * q2), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (q1 * q2 + q0 * q3), 2.0 * (q0 * q0 + q1 * q1) - 1.0)
    rpy = np.stack((roll, pitch, yaw), axis=-1)
    return np.rad2deg(rpy) if degrees else rpy


def quat_from_xsens_rpy(rpy, degrees: bool = True) -> np.ndarray:
    """Sensor orientations ``q_GS (..., 4)`` w-first from Xsens roll, pitch, yaw ``(..., 3)``.

    ``R_GS = Rz(yaw) · Ry(pitch) · Rx(roll)``: the inverse of :func:`xsens_rpy_from_quat`.
    """
    rpy = np.asarray(rpy, dtype=np.float64)
    return from_euler(rpy[..., ::-1], "ZYX", intrinsic=True, degrees=degrees)
