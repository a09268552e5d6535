"""The subject's facing at the calibration, found from what the body does (``--heading auto``).

Frames: ``G`` the recording's earth frame (right-handed, ``up`` its up axis), ``S`` a sensor.
Every sensor's motion since the calibration is ``Δ_G(t) = q_GS(t) ⊗ q_GS(t0)*``, whatever its
mounting. Between two neighbouring segments ``a`` (parent) and ``b`` (child) whose frames agree
at the calibration (straight legs: thigh and shank upright), ``r(t) = Δ_a(t)* ⊗ Δ_b(t)`` is
the joint's rotation written in the calibration pose's axes in G, so its rotation vector
points along the joint's axis there:

* **knee**: flexion swings the foot backwards, a rotation about the subject's *left* (x
  forward, y left, z up: ``R_y(θ)·(-z)`` points backwards for θ > 0), and a knee barely
  extends beyond straight, so the mean horizontal rotation vector of the bent samples points
  left, for both legs;
* **hip** (thigh against pelvis), used only when no knee can be read (no shank sensor, or
  straight knees): its axis moves with the pelvis's tilt and twist (up to 10° off on CMU's
  walk), where a knee is a hinge. Flexion (forward, up to
  about 30° in gait, far more in a squat) is a rotation about the subject's *right*, extension
  (backwards, some 10°) about the left: the anatomical range tips the mean to the right.

``forward = left × up``. Each joint's axis is the principal axis of its rotation vectors over
the samples bent more than :data:`MIN_BEND_DEG`, signed by the joint's range and laid
horizontal; the two sides are averaged. Their axes toe out, not always symmetrically
(Bandai's walk has the knees at -4.5° and +13.3° from the hip line), so with a pelvis sensor
the knees' facing is combined with the direction of travel in gait: the line the shanks swing
along in the pelvis's turning frame, each cue weighted by how well its two sides agree
(:func:`_with_gait`). The confidence is how hinge-like the
joints moved (the principal axis's share of the rotation vectors' second moment, times how
horizontal that axis is at the calibration; random rotations score about 0.2) times how well
the joints agree (the length of their unit axes' mean).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import quat as Q
from . import vec as V
from .errors import MappingError

#: Samples bent less than this (degrees) say nothing about a joint's axis.
MIN_BEND_DEG = 15.0
#: Fewer bent samples than this over the recording: no estimate from that joint.
MIN_SAMPLES = 10
#: Below this confidence ``--heading auto`` does not trust the motion.
MIN_CONFIDENCE = 0.7
#: Two sides agreeing closer than this (degrees) weigh as if they agreed to it: the knees of
#: a clean hinge model agree exactly, which must not make the gait's weight zero by a division.
SIDES_FLOOR_DEG = 0.1

# (parent bone, child bone, +1 when the mean rotation vector points left, -1 right)
_KNEES = (("leftUpperLeg", "leftLowerLeg", 1.0), ("rightUpperLeg", "rightLowerLeg", 1.0))
_HIPS = (("hips", "leftUpperLeg", -1.0), ("hips", "rightUpperLeg", -1.0))


@dataclass(frozen=True)
class FacingEstimate:
    """What :func:`facing_from_motion` found: ``facing_G`` (3,) the unit horizontal forward
    in G at the calibration, ``confidence`` in [0, 1], ``joints`` joint -> (azimuth of its
    own estimate in degrees, bent samples), ``spread_deg`` the largest angle between two
    joints' estimates, ``method`` "knees" or "hips", ``gait`` the direction of travel's
    part when the knees were combined with it (:func:`_with_gait`: its azimuth, the angle
    between its two sides and its weight), else None."""

    facing_G: np.ndarray
    confidence: float
    joints: dict
    spread_deg: float
    method: str
    gait: dict | None = None


def bent_rotvecs(q_GS, q0_GS, a: int, b: int, min_deg: float) -> np.ndarray:
    """Rotation vectors (n, 3) of ``r(t) = Δ_a(t)* ⊗ Δ_b(t)`` (module docstring; in G at the
    calibration) over the samples bent more than ``min_deg`` degrees."""
    d_a = Q.mul(q_GS[:, a], Q.conj(q0_GS[a]))
    d_b = Q.mul(q_GS[:, b], Q.conj(q0_GS[b]))
    rv = Q.to_rotvec(Q.mul(Q.conj(d_a), d_b))
    ok = np.all(np.isfinite(rv), axis=-1) & (np.linalg.norm(rv, axis=-1) > np.deg2rad(min_deg))
    return rv[ok]


def _joint_axis(q_GS, q0_GS, a: int, b: int, up: np.ndarray, sign: float):
    """The axis (3,) of the joint between sensors ``a`` and ``b`` (module docstring) in G at
    the calibration, horizontal and oriented to point left, with how hinge-like the joint
    moved (module docstring) and the number of bent samples; None when fewer than
    :data:`MIN_SAMPLES` bent."""
    v = bent_rotvecs(q_GS, q0_GS, a, b, MIN_BEND_DEG)
    if len(v) < MIN_SAMPLES:
        return None
    w, vecs = np.linalg.eigh(v.T @ v)
    axis = vecs[:, -1]
    # the principal axis has no sign: the joint's range does (a knee bends one way, a hip
    # flexes further than it extends)
    if (v.sum(axis=0) @ axis) * sign < 0:
        axis = -axis
    # hinge-like: one axis carries the motion, and it lies horizontal at the calibration
    hinge = float(w[-1] / w.sum()) * float(np.linalg.norm(V.horizontal(axis, up)))
    axis = V.horizontal(axis, up)
    axis /= np.linalg.norm(axis)
    return axis, hinge, len(v)


def facing_from_motion(q_GS: np.ndarray, q0_GS: np.ndarray, bones: list[str],
                       up: np.ndarray, north: np.ndarray) -> FacingEstimate | None:
    """The subject's facing at the calibration from the knees (else the hips), or None when
    the sensors or the motion cannot tell (no leg pair, or legs never bent).

    ``q_GS`` (N, S, 4) the recording (missing samples NaN or held), ``q0_GS`` (S, 4) the
    calibration orientations, ``bones`` (S,) each sensor's bone, ``up`` (3,) G's up and
    ``north`` (3,) its forward axis (the zero of the joints' compass azimuths)."""
    up = np.asarray(up, float)
    groups, joints = [], {}
    for pairs in (_KNEES, _HIPS):
        axes = []
        for pa, ch, sign in pairs:
            if pa not in bones or ch not in bones:
                continue
            got = _joint_axis(q_GS, q0_GS, bones.index(pa), bones.index(ch), up, sign)
            if got is None:
                continue
            axes.append(got)
            joints[f"{pa}-{ch}"] = {"facing_azimuth_deg": round(azimuth(
                                        np.cross(got[0], up), up, north), 2),
                                    "hinge": round(got[1], 3), "bent_samples": got[2]}
        if axes:
            groups.append(axes)
            break  # the hips only without a knee: their axis moves with the pelvis's tilt
    if not groups:
        return None
    # each group (knees, hips) averaged over its sides first: the two sides' axes toe out
    # symmetrically, and one side bending more must not pull the estimate
    group_axes = []
    for axes in groups:
        m = np.sum([ax for ax, _, _ in axes], axis=0)
        group_axes.append(m / np.linalg.norm(m))
    left = np.sum(group_axes, axis=0)
    left /= np.linalg.norm(left)
    facing = V.horizontal(np.cross(left, up), up)
    facing /= np.linalg.norm(facing)
    every = [ax for axes in groups for ax, _, _ in axes]
    spread = max((float(np.degrees(np.arccos(np.clip(d1 @ d2, -1, 1))))
                  for i, d1 in enumerate(every) for d2 in every[i + 1:]), default=0.0)
    hinge = float(np.mean([q for axes in groups for _, q, _ in axes]))
    agree = float(np.linalg.norm(np.sum(every, axis=0)) / len(every))
    method = " and ".join(n for n, g in zip(("knees", "hips"), (_KNEES, _HIPS), strict=True)
                          if any(f"{pa}-{ch}" in joints for pa, ch, _ in g))
    gait = None
    if method == "knees" and len(every) == 2:
        facing, gait = _with_gait(facing, every, q_GS, q0_GS, bones, up, north)
    return FacingEstimate(facing_G=facing, confidence=round(hinge * agree, 3), joints=joints,
                          spread_deg=round(spread, 2), method=method, gait=gait)


def _swing_line(q_GS, q0_GS, pelvis: int, shank: int, up: np.ndarray):
    """The horizontal line (3,) along which the shank's lower end swings, in G at the
    calibration, with the pelvis's turns since then taken out (a walk that turns keeps its
    sagittal plane in the body); None when it swung more than :data:`MIN_BEND_DEG` in fewer
    than :data:`MIN_SAMPLES` samples."""
    d_p = Q.mul(q_GS[:, pelvis], Q.conj(q0_GS[pelvis]))
    turn = Q.yaw_about(up, Q.twist_angle(d_p, up))
    d_s = Q.mul(Q.conj(turn), Q.mul(q_GS[:, shank], Q.conj(q0_GS[shank])))
    # the shank hangs straight down at the calibration (T, N or A pose alike)
    foot = V.horizontal(Q.rotate(d_s, -up), up)
    ok = np.all(np.isfinite(foot), axis=-1)
    foot = foot[ok][np.linalg.norm(foot[ok], axis=-1) > np.sin(np.deg2rad(MIN_BEND_DEG))]
    if len(foot) < MIN_SAMPLES:
        return None
    return np.linalg.eigh(foot.T @ foot)[1][:, -1]


def _with_gait(facing, knee_axes, q_GS, q0_GS, bones, up, north):
    """``facing`` from the knees combined with the direction of travel in gait (the line the
    shanks swing along, :func:`_swing_line`), each cue weighted by the inverse square of the
    angle between its two sides' estimates (floored at :data:`SIDES_FLOOR_DEG`): a knee toes
    out, so the two knees' axes disagree by about twice that, and a shank swings off the line
    of travel by its own amount on each side. Returns (the facing, the gait cue's report), or
    (``facing``, None) without a pelvis sensor or a swing on both sides."""
    if "hips" not in bones or not all(s in bones for s in ("leftLowerLeg", "rightLowerLeg")):
        return facing, None
    lines = [_swing_line(q_GS, q0_GS, bones.index("hips"), bones.index(s), up)
             for s in ("leftLowerLeg", "rightLowerLeg")]
    if any(ln is None for ln in lines):
        return facing, None
    lines = [ln if ln @ facing >= 0 else -ln for ln in lines]  # a line: forward by the knees

    def sides_deg(a, b):
        return float(np.degrees(np.arccos(np.clip(a @ b, -1, 1))))

    w_knees = max(sides_deg(*knee_axes), SIDES_FLOOR_DEG) ** -2
    w_gait = max(sides_deg(*lines), SIDES_FLOOR_DEG) ** -2
    travel = lines[0] + lines[1]
    travel /= np.linalg.norm(travel)
    both = w_knees * facing + w_gait * travel
    both /= np.linalg.norm(both)
    return both, {"facing_azimuth_deg": round(azimuth(travel, up, north), 2),
                  "sides_deg": round(sides_deg(*lines), 2),
                  "weight": round(w_gait / (w_gait + w_knees), 3)}


def azimuth(v: np.ndarray, up: np.ndarray, north: np.ndarray) -> float:
    """Compass azimuth (degrees, clockwise from ``north`` seen from above) of ``v``'s
    horizontal part."""
    return float(np.rad2deg(-V.signed_angle(north, V.horizontal(v, up), up)) % 360)


def nearest_axis(q0_GS: np.ndarray, facing_G: np.ndarray) -> tuple[str, float]:
    """The sensor axis (``"+x"``...``"-z"``) nearest to pointing along ``facing_G`` at the
    calibration, for a sensor at ``q0_GS`` (4,), and its angle from it in degrees (the
    horizontal direction only)."""
    best, ang = "+x", 180.0
    for name, axis in (("+x", (1, 0, 0)), ("-x", (-1, 0, 0)), ("+y", (0, 1, 0)),
                       ("-y", (0, -1, 0)), ("+z", (0, 0, 1)), ("-z", (0, 0, -1))):
        d = Q.rotate(q0_GS, np.asarray(axis, float))
        n = np.linalg.norm(d)
        a = float(np.degrees(np.arccos(np.clip(d @ facing_G / n, -1, 1))))
        if a < ang:
            best, ang = name, a
    return best, ang


#: An explicit sensor axis further than this from the motion's facing is refused.
CONTRADICTION_DEG = 60.0


def decide(auto: bool, bone: str | None, sensor_axis, q_GS: np.ndarray, q0_GS: np.ndarray,
           bones: list[str], up: np.ndarray, north: np.ndarray, source=None
           ) -> tuple[float | None, str]:
    """The heading a retarget uses, from the motion.

    ``auto``: returns (the facing's compass azimuth in degrees, how it was found), or
    (None, why not) when no knee (or hip) bent enough or the joints disagree (confidence
    below :data:`MIN_CONFIDENCE`): the caller then falls back to the pelvis sensor's +x.
    An explicit ``bone`` sensor axis (``sensor_axis`` (3,), sensor coordinates) is checked:
    when the motion is clear and the axis points more than :data:`CONTRADICTION_DEG` from
    its facing (the knees would bend backwards or sideways), :class:`MappingError` names the
    axis that fits; otherwise returns (None, "")."""
    est = facing_from_motion(q_GS, q0_GS, bones, up, north)
    if auto:
        if est is None:
            return None, ("no knee or hip bent more than "
                          f"{MIN_BEND_DEG:g}° in {MIN_SAMPLES} samples")
        if est.confidence < MIN_CONFIDENCE:
            return None, (f"the {est.method} gave no clear axis (confidence "
                          f"{est.confidence:.2f} < {MIN_CONFIDENCE})")
        per = ", ".join(f"{k} {v['facing_azimuth_deg']:.1f}°" for k, v in est.joints.items())
        if est.gait is not None:
            per += (f"; with the direction of travel {est.gait['facing_azimuth_deg']:.1f}° "
                    f"weighing {est.gait['weight']:.2f}")
        return azimuth(est.facing_G, up, north), (f"the motion ({est.method}: {per}; "
                                                  f"confidence {est.confidence:.2f})")
    if est is None or est.confidence < MIN_CONFIDENCE or bone not in bones:
        return None, ""
    q0 = q0_GS[bones.index(bone)]
    given = V.horizontal(Q.rotate(q0, np.asarray(sensor_axis, float)), up)
    axis = (np.round(np.asarray(sensor_axis, float), 3) + 0.0).tolist()  # no "-0.0"
    fits, by = nearest_axis(q0, est.facing_G)
    if np.linalg.norm(given) < 0.5:  # more than 60° from horizontal: no facing at all
        tilt = float(np.degrees(np.arccos(np.clip(np.linalg.norm(given), 0, 1))))
        problem = f"the {bone} sensor axis {axis} is {tilt:.0f}° from horizontal at the T-pose"
    else:
        off = float(np.degrees(np.arccos(np.clip(given @ est.facing_G / np.linalg.norm(given),
                                                 -1, 1))))
        if off <= CONTRADICTION_DEG:
            return None, ""
        what = "backwards" if off > 180 - CONTRADICTION_DEG else "sideways"
        problem = (f"the {bone} sensor axis {axis} points {off:.0f}° away from the facing "
                   f"the {est.method} show: with it the knees would bend {what}")
    raise MappingError(
        problem, file=source,
        expected=f"the {bone} sensor's axis that points forward: {bone}:{fits} fits "
                 f"({by:.0f}° off)",
        fix=f"use --heading {bone}:{fits}, or --heading auto")
