"""Vector geometry about an up axis: horizontal projection and signed angles.

Vectors are float64 arrays ``(..., 3)`` in one frame's components; ``up`` (3,) is a unit
vector in the same components. The sign of an angle follows the right-hand rule about ``up``
in those components, the rule :func:`imurig.quat.from_axis_angle` applies to the same
components, so ``from_axis_angle(up, signed_angle(a, b, up))`` turns ``a`` towards ``b`` in a
left-handed frame too. Quaternion yaw and twist are in :mod:`imurig.quat`.
"""

from __future__ import annotations

import numpy as np


def cross(a, b) -> np.ndarray:
    """``a × b`` of (..., 3) arrays, broadcast: the same products in the same order as
    ``np.cross`` (bit-identical), without its axis handling, which made it 3 times slower on
    the few vectors of one live frame (``python -m bench.live_root``)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def horizontal(v, up) -> np.ndarray:
    """The part of ``v`` (..., 3) perpendicular to the unit ``up`` (3,): ``v - (v·u) u``."""
    v = np.asarray(v, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    return v - (v @ up)[..., None] * up


def signed_angle(a, b, axis) -> np.ndarray:
    """Signed angle (radians, in [-π, π]) about the unit ``axis`` (3,) from ``a`` to ``b``
    (..., 3), both perpendicular to ``axis``: ``atan2((a × b)·axis, a·b)``."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.arctan2(cross(a, b) @ np.asarray(axis, dtype=np.float64),
                      np.sum(a * b, axis=-1))


def yaw_between(a, b, up) -> np.ndarray:
    """The heading change (radians, in [-π, π]) about ``up`` from ``a`` to ``b`` (..., 3): the
    signed angle between their horizontal projections (0 when either is vertical)."""
    return signed_angle(horizontal(a, up), horizontal(b, up), up)
