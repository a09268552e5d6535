"""Synthetic recordings with a known answer.

Truth is each segment's world rotation relative to the T-pose, ``D_R(t)`` (N, 4), written in
the body-centred reference frame ``R`` (x forward, y left, z up; see :mod:`imurig.frames`) of
a subject who faces forward. A virtual sensor on that segment, for a subject facing compass
azimuth ``h`` in earth frame ``G`` and strapped on with the constant rotation ``M``, reads

    ``q_GS(t) = C_GR(Y_h ⊗ D_R(t) ⊗ Y_h*) ⊗ M``

(``C_GR`` the basis change of :func:`frames.convert_quat`, ``Y_h`` the yaw by ``-h`` about up).
"""

from __future__ import annotations

import numpy as np

from . import frames as fr
from . import quat as Q
from .recording import Recording

PAPER_SENSORS = ("hips", "rightUpperArm", "rightLowerArm", "rightHand")
_X, _Y, _Z = np.eye(3)


def _rot(axis, ang):
    return Q.from_axis_angle(np.broadcast_to(axis, np.shape(ang) + (3,)), ang)


def _ease(u):
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def arm_circles(rate: float = 60.0, hold: float = 1.0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The seed paper's experiment: the right arm swung through full circles in every
    direction (frontal, horizontal, sagittal, cone) with elbow, wrist and pelvis motion.

    Returns ``times`` (N,) and truth ``{bone: D_R (N, 4)}`` for :data:`PAPER_SENSORS`;
    the first ``hold`` seconds are a still T-pose.
    """
    phases = (4.0, 4.0, 2.0, 4.0, 2.0, 4.0)
    T = hold + sum(phases)
    t = np.arange(0.0, T + 1e-9, 1.0 / rate)
    s = np.clip(t - hold, 0.0, None)
    edges = np.concatenate(([0.0], np.cumsum(phases)))
    arm = Q.identity(t.shape)
    fwd = _rot(_Z, np.full(t.shape, np.pi / 2))  # arm pointing forward
    for k in range(len(phases)):
        sel = (s >= edges[k]) & (s < edges[k + 1])
        u = _ease((s[sel] - edges[k]) / phases[k])
        if k == 0:
            arm[sel] = _rot(_X, 2 * np.pi * u)                      # frontal circle
        elif k == 1:
            arm[sel] = _rot(_Z, 2 * np.pi * u)                      # horizontal circle
        elif k == 2:
            arm[sel] = _rot(_Z, np.pi / 2 * u)                      # bring forward
        elif k == 3:
            arm[sel] = Q.mul(_rot(_Y, 2 * np.pi * u), fwd[sel])     # sagittal circle
        elif k == 4:
            arm[sel] = _rot(_Z, np.pi / 2 * (1 - u))                # back to the side
        else:
            amp = np.deg2rad(45.0) * np.sin(np.pi * u)              # cone circumduction
            arm[sel] = Q.mul(_rot(_X, amp * np.sin(2 * np.pi * u)),
                             _rot(_Z, amp * np.cos(2 * np.pi * u) - amp))
    env = _ease(s / 1.0) * _ease((T - hold - s) / 1.0)
    pelvis = Q.mul(_rot(_Z, np.deg2rad(25.0) * env * np.sin(2 * np.pi * s / 7.0)),
                   _rot(_Y, np.deg2rad(8.0) * env * np.sin(2 * np.pi * s / 5.0)))
    elbow = _rot(_Z, np.deg2rad(70.0) * env * 0.5 * (1 - np.cos(2 * np.pi * s / 3.0)))
    wrist = Q.mul(_rot(-_Y, np.deg2rad(50.0) * env * np.sin(2 * np.pi * s / 2.5)),
                  _rot(_Z, np.deg2rad(30.0) * env * np.sin(2 * np.pi * s / 1.7)))
    upper = Q.mul(pelvis, arm)
    lower = Q.mul(upper, elbow)
    hand = Q.mul(lower, wrist)
    truth = {"hips": pelvis, "rightUpperArm": upper, "rightLowerArm": lower, "rightHand": hand}
    return t, {b: Q.continuous(Q.normalize(q)) for b, q in truth.items()}


def random_mountings(n: int, seed: int) -> np.ndarray:
    """``n`` uniformly random rotations (n, 4): sensors strapped on any way at all."""
    g = np.random.default_rng(seed).normal(size=(n, 4))
    return Q.positive_w(g / np.linalg.norm(g, axis=-1, keepdims=True))


def virtual_recording(times, truth: dict[str, np.ndarray], *, frame: str = "xsens-nwu",
                      heading_deg: float = 0.0, mountings: np.ndarray | None = None,
                      seed: int = 0) -> Recording:
    """Virtual sensors reading ``truth`` (module docstring); sensors are named after bones."""
    bones = list(truth)
    M = random_mountings(len(bones), seed) if mountings is None else np.asarray(mountings)
    F = fr.get(frame)
    Y = _rot(_Z, np.deg2rad(-heading_deg))
    D = np.stack([truth[b] for b in bones], axis=1)  # (N, S, 4) in R
    D_G = fr.convert_quat_by(Q.mul(Q.mul(Y, D), Q.conj(Y)), F.C_FR)
    q_GS = Q.mul(D_G, M[None])
    return Recording(times=times, sensors=bones, q_GS=q_GS, frame=F.name,
                     bones={b: b for b in bones},
                     meta={"synthetic": True, "heading_deg": heading_deg})


def expected_world_delta(truth_R: np.ndarray, frame: str, facing: np.ndarray) -> np.ndarray:
    """What a correct mapper produces for ``truth_R`` (N, 4) on a rig in ``frame`` facing
    ``facing``: ``Δ_W = Y ⊗ C_WR(D_R) ⊗ Y*`` with ``Y`` the yaw from the frame's forward to the
    rig's facing."""
    F = fr.get(frame)
    D_W = fr.convert_quat_by(truth_R, F.C_FR)
    f = facing - np.dot(facing, F.up) * F.up
    f /= np.linalg.norm(f)
    ang = np.arctan2(np.dot(np.cross(F.forward, f), F.up), np.dot(F.forward, f))
    Y = Q.from_axis_angle(F.up, ang)
    return Q.mul(Q.mul(Y, D_W), Q.conj(Y))
