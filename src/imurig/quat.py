"""Vectorised unit-quaternion algebra.

Conventions (written once, referred to everywhere):

* A quaternion is a float64 array of shape ``(..., 4)`` laid out **w-first**: ``(w, x, y, z)``.
* The product is Hamilton's: ``i*j = k``.
* ``q_AB`` rotates coordinates from frame B into frame A:
  ``v_A = q_AB ⊗ v_B ⊗ q_AB*`` (an active rotation of the vector by ``q_AB``), so rotations
  compose as ``q_AC = q_AB ⊗ q_BC`` and ``mul(q_AB, q_BC)`` is ``q_AC``.
* The matrix of ``q_AB`` is ``R_AB`` with ``v_A = R_AB @ v_B``.
* ``q`` and ``-q`` are the same rotation; functions that return a rotation may return either,
  except where stated (``positive_w``, ``continuous``).

All functions broadcast over leading dimensions and never loop over frames in Python.
"""

from __future__ import annotations

import numpy as np

from .vec import cross

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def asquat(q) -> np.ndarray:
    """Return ``q`` as a float64 array with last dimension 4 (no normalisation)."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternion arrays need a last dimension of 4, got shape {q.shape}")
    return q


def to_xyzw(q) -> np.ndarray:
    """The scalar-last layout ``(x, y, z, w)`` (..., 4) that glTF, three.js and VMC use."""
    return asquat(q)[..., [1, 2, 3, 0]]


def from_xyzw(q) -> np.ndarray:
    """w-first quaternions (..., 4) from the scalar-last layout ``(x, y, z, w)``."""
    return asquat(q)[..., [3, 0, 1, 2]]


def identity(shape=()) -> np.ndarray:
    """Identity quaternions of the given leading shape, ``shape + (4,)``."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    out = np.zeros(shape + (4,))
    out[..., 0] = 1.0
    return out


def mul(a, b) -> np.ndarray:
    """Hamilton product ``a ⊗ b`` of ``(..., 4)`` arrays: ``mul(q_AB, q_BC) = q_AC``."""
    a = asquat(a)
    b = asquat(b)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def left_matrix(a) -> np.ndarray:
    """``L(a)`` (..., 4, 4) with ``a ⊗ b = L(a) @ b``."""
    w, x, y, z = np.moveaxis(asquat(a), -1, 0)
    m = np.stack((w, -x, -y, -z, x, w, -z, y, y, z, w, -x, z, -y, x, w), axis=-1)
    return m.reshape(m.shape[:-1] + (4, 4))


def right_matrix(b) -> np.ndarray:
    """``R(b)`` (..., 4, 4) with ``a ⊗ b = R(b) @ a``."""
    w, x, y, z = np.moveaxis(asquat(b), -1, 0)
    m = np.stack((w, -x, -y, -z, x, w, z, -y, y, -z, w, x, z, y, -x, w), axis=-1)
    return m.reshape(m.shape[:-1] + (4, 4))


def conj(q) -> np.ndarray:
    """Conjugate ``q*``; for unit quaternions the inverse: ``conj(q_AB) = q_BA``."""
    q = asquat(q)
    out = -q
    out[..., 0] = q[..., 0]
    return out


def inv(q) -> np.ndarray:
    """Inverse of any non-zero quaternion: ``q* / |q|²``."""
    q = asquat(q)
    return conj(q) / np.sum(q * q, axis=-1, keepdims=True)


def norm(q) -> np.ndarray:
    """Euclidean norm, shape ``(...)``."""
    return np.linalg.norm(asquat(q), axis=-1)


def normalize(q) -> np.ndarray:
    """Unit quaternions; a zero quaternion raises ``ValueError`` (it is no rotation)."""
    q = asquat(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0) or not np.all(np.isfinite(n)):
        raise ValueError("cannot normalise a zero or non-finite quaternion")
    return q / n


def positive_w(q) -> np.ndarray:
    """The representative with ``w >= 0`` of each rotation (the double cover resolved)."""
    q = asquat(q)
    return np.where(q[..., :1] < 0, -q, q)


def rotate(q_AB, v_B) -> np.ndarray:
    """Rotate vectors: ``v_A = q_AB ⊗ v_B ⊗ q_AB*``; ``q (..., 4)``, ``v (..., 3)`` broadcast."""
    q = asquat(q_AB)
    v = np.asarray(v_B, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    # v' = v + 2w (u × v) + 2 u × (u × v), valid for unit q
    t = 2.0 * cross(u, v)
    return v + w * t + cross(u, t)


def to_matrix(q_AB) -> np.ndarray:
    """Rotation matrices ``R_AB`` of shape ``(..., 3, 3)`` from unit quaternions ``(..., 4)``."""
    q = asquat(q_AB)
    w, x, y, z = np.moveaxis(q, -1, 0)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.stack(
        (
            1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
        ),
        axis=-1,
    )
    return m.reshape(q.shape[:-1] + (3, 3))


def from_matrix(R_AB) -> np.ndarray:
    """Unit quaternions ``q_AB`` ``(..., 4)`` from rotation matrices ``(..., 3, 3)``.

    Uses the largest-diagonal branch (Shepperd) for every element, so it is exact near
    180° rotations too. The matrix must be a proper rotation (orthonormal, det +1); use
    :func:`from_matrix_polar` for matrices that carry scale or shear.
    """
    R = np.asarray(R_AB, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices need shape (..., 3, 3), got {R.shape}")
    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack(
        (
            np.stack((1 + tr, m21 - m12, m02 - m20, m10 - m01), axis=-1),
            np.stack((m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20), axis=-1),
            np.stack((m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21), axis=-1),
            np.stack((m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22), axis=-1),
        ),
        axis=-2,
    )
    diag = np.stack((tr, m00, m11, m22), axis=-1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    return positive_w(normalize(q))


def from_matrix_polar(M) -> np.ndarray:
    """Rotation part of general 3x3 matrices (scale/shear removed by polar decomposition)."""
    M = np.asarray(M, dtype=np.float64)
    U, _, Vt = np.linalg.svd(M)
    R = U @ Vt
    det = np.linalg.det(R)
    if np.any(det < 0):
        raise ValueError("matrix contains a reflection; it has no rotation part")
    return from_matrix(R)


def from_axis_angle(axis, angle) -> np.ndarray:
    """Quaternions for rotations by ``angle`` (radians) about ``axis`` ``(..., 3)``."""
    axis = np.asarray(axis, dtype=np.float64)
    angle = np.asarray(angle, dtype=np.float64)
    n = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise ValueError("rotation axis must be non-zero")
    half = 0.5 * angle[..., None]
    return np.concatenate((np.cos(half), np.sin(half) * axis / n), axis=-1)


def from_rotvec(rv) -> np.ndarray:
    """Quaternions from rotation vectors ``(..., 3)`` (axis × angle in radians)."""
    rv = np.asarray(rv, dtype=np.float64)
    th = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * th
    # sin(th/2)/th with its series near 0
    k = np.where(th > 1e-8, np.sin(half) / np.where(th > 1e-8, th, 1.0), 0.5 - th**2 / 48.0)
    return np.concatenate((np.cos(half), k * rv), axis=-1)


def to_rotvec(q) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` (angle in [0, π]) from unit quaternions."""
    q = positive_w(asquat(q))
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    th = 2.0 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, th / np.where(s > 1e-12, s, 1.0), 2.0)
    return k * q[..., 1:]


def body_rates(q, dt) -> np.ndarray:
    """Mean angular velocity ``(N-1, ...3)`` between consecutive orientations ``q_AB``
    ``(N, ..., 4)`` along axis 0, in the moving frame B: ``log(q_i* ⊗ q_i+1) / dt``, ``dt``
    a step (s) or the steps ``(N-1,)``."""
    q = asquat(q)
    dt = np.asarray(dt, float)
    return to_rotvec(mul(conj(q[:-1]), q[1:])) / dt.reshape(dt.shape + (1,) * (q.ndim - 1))


def angle(q) -> np.ndarray:
    """Rotation angle in radians, in ``[0, π]``, of each unit quaternion."""
    q = asquat(q)
    s = np.linalg.norm(q[..., 1:], axis=-1)
    return 2.0 * np.arctan2(s, np.abs(q[..., 0]))


def angle_between(a, b) -> np.ndarray:
    """Geodesic angle (radians, ``[0, π]``) between rotations ``a`` and ``b``."""
    return angle(mul(conj(a), b))


def slerp(a, b, t) -> np.ndarray:
    """Spherical linear interpolation from ``a`` (t=0) to ``b`` (t=1) along the short arc.

    ``a``, ``b`` ``(..., 4)`` unit quaternions, ``t`` broadcastable to ``(...)``.
    """
    a = asquat(a)
    b = asquat(b)
    t = np.asarray(t, dtype=np.float64)
    d = np.sum(a * b, axis=-1)
    b = np.where((d < 0)[..., None], -b, b)
    d = np.abs(d)
    th = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(th)
    small = s < 1e-9
    safe = np.where(small, 1.0, s)
    wa = np.where(small, 1.0 - t, np.sin((1.0 - t) * th) / safe)
    wb = np.where(small, t, np.sin(t * th) / safe)
    return normalize(wa[..., None] * a + wb[..., None] * b)


def continuous(q, axis: int = 0) -> np.ndarray:
    """Flip signs along ``axis`` (time) so that consecutive quaternions have a positive dot.

    The first element keeps its sign; every later one is the representative closest to its
    predecessor, which removes the ``q``/``-q`` jumps that break interpolation in players.
    """
    q = np.moveaxis(asquat(q), axis, 0).copy()
    if q.shape[0] < 2:
        return np.moveaxis(q, 0, axis)
    d = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumsum(d < 0, axis=0) % 2
    q[1:] *= np.where(flips[..., None] == 1, -1.0, 1.0)
    return np.moveaxis(q, 0, axis)


def mean(q, axis: int = 0, weights=None) -> np.ndarray:
    """Rotation mean along ``axis`` (Markley's eigenvector of ``Σ w q qᵀ``; sign-invariant).

    Returns unit quaternions with ``w >= 0``. Used to average a T-pose window.
    """
    q = np.moveaxis(asquat(q), axis, -2)  # (..., n, 4)
    if weights is None:
        w = np.ones(q.shape[:-1])
    else:
        w = np.broadcast_to(np.moveaxis(np.asarray(weights, float), axis, -1), q.shape[:-1])
    M = np.einsum("...n,...ni,...nj->...ij", w, q, q)
    _, vecs = np.linalg.eigh(M)
    return positive_w(vecs[..., :, -1])


def yaw_about(axis_up, angle_rad) -> np.ndarray:
    """``Z(ψ)`` (..., 4): rotations by ``angle_rad`` (radians, (...)) about the unit
    ``axis_up`` (3,) (heading changes)."""
    return from_axis_angle(axis_up, angle_rad)


def wrap_angle(a) -> np.ndarray:
    """Angles (radians) into ``[-π, π)``."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def twist_angle(q, axis_up) -> np.ndarray:
    """Angle (radians, in [-π, π)) of the twist of ``q`` (..., 4) about the unit ``axis_up``
    (3,): the yaw ``ψ`` maximising ``|⟨Z(ψ), q⟩|``, i.e. the least-squares heading part."""
    q = asquat(q)
    return wrap_angle(2.0 * np.arctan2(q[..., 1:] @ np.asarray(axis_up, float), q[..., 0]))


def best_yaw(q, axis_up) -> float:
    """The yaw ``ψ`` (radians) maximising ``Σ ⟨Z(ψ), q_i⟩²`` over samples ``q`` (n, 4): the
    principal eigenvector ``(c, s)`` of ``Σ [w_i, v_i·up]ᵀ [w_i, v_i·up]``, ``ψ = 2 atan2(s, c)``
    (closed form, sign-invariant)."""
    q = asquat(q)
    p = np.stack((q[:, 0], q[:, 1:] @ np.asarray(axis_up, float)), axis=-1)
    _, vec = np.linalg.eigh(p.T @ p)
    c, s = vec[:, -1]
    return float(wrap_angle(2.0 * np.arctan2(s, c)))


def yaw_onto(q, reference, axis_up) -> tuple[float, float, np.ndarray]:
    """The yaw ``ψ`` about ``axis_up`` that best turns ``reference`` (4,) onto the samples
    ``q`` (n, 4) of one sensor: :func:`best_yaw` of ``A = q ⊗ reference*`` (= ``Z(ψ) ⊗ tilt``).
    Returns ``ψ`` (radians), the tilt left (radians, the angle of ``Z(ψ)* ⊗ mean(A)``: the
    pose mismatch) and each sample's own twist angle (n,)."""
    A = mul(q, conj(reference)[None])
    psi = best_yaw(A, axis_up)
    tilt = float(angle(mul(conj(yaw_about(axis_up, psi)), mean(A, axis=0))))
    return psi, tilt, twist_angle(A, axis_up)


def between_vectors(a, b) -> np.ndarray:
    """Shortest-arc rotation ``q`` with ``rotate(q, â) = b̂`` for ``(..., 3)`` vectors."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    d = np.sum(a * b, axis=-1, keepdims=True)
    c = cross(a, b)
    q = np.concatenate((1.0 + d, c), axis=-1)
    # antiparallel: any axis perpendicular to a
    anti = (d[..., 0] < -1 + 1e-12)
    if np.any(anti):
        perp = cross(a, np.array([1.0, 0.0, 0.0]))
        bad = np.linalg.norm(perp, axis=-1) < 1e-6
        perp = np.where(bad[..., None], cross(a, np.array([0.0, 1.0, 0.0])), perp)
        q = np.where(anti[..., None], np.concatenate((np.zeros_like(d), perp), axis=-1), q)
    return normalize(q)
