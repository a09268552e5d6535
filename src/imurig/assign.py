"""Which sensor is on which segment, found from the motion (``--map auto``).

Frames: ``G`` the recording's earth frame (``up`` its up axis), ``B`` the body's axes at the
calibration (x forward, y left, z up), ``S`` a sensor. Every sensor's motion since the
calibration, ``Δ_i(t) = q_GS_i(t) ⊗ q_GS_i(t0)*``, is free of its mounting; between two
sensors ``r_ij(t) = Δ_i(t)* ⊗ Δ_j(t)`` is the rotation of segment j against segment i written
in the calibration pose's axes (every segment's frame is the body's at a T-pose), so joints
show as what they are anatomically, whatever the straps:

1. **Knees**: the two disjoint sensor pairs whose relative rotation is a hinge (one axis
   carries it), about a horizontal axis, bending one way only, and whose angle changes (a knee
   held at one angle makes thigh and shank one rigid body: refused). The thigh is the one of
   each pair that moves less (a shank swings further than its thigh); the knees give the
   heading (:mod:`imurig.heading_auto`), and with it the axes ``B``.
2. **Pelvis**: of the other sensors, the one both thighs move least against (the pelvis turns
   with the legs' swing, the trunk above it counter-rotates). **Left and right legs**: a thigh
   abducts (about +x for the left leg, -x for the right) further than it adducts, and knees
   toe out (the left knee's axis turned to the left of the right's); the two cues must agree.
3. **Elbows**: disjoint pairs hinged about an axis near vertical (the T-pose's arms point
   sideways, an elbow bends about up): the lower arm moves more; an elbow flexes about -z on
   the left, +z on the right.
4. **Hands, then feet**: per lower arm, then per shank, the remaining sensor that moves more
   than it and least against it (a wrist or an ankle turns less than the joint above, and far
   less than any other limb against that segment; hands first, since in walking an arm swings
   with the other leg and comes near a foot's reading).
5. **Torso, head, shoulders**: what remains, by how little it moves against the pelvis
   (torso), whether it turns against the torso mostly about up (head), and against which upper
   arm it moves least (shoulders). Clips where the clavicles move with the upper chest as one
   body, or nearly, are refused here.

Wherever two readings are close (the margins in the code) the assignment is refused, naming
the sensors and the movement that would tell them apart: it never guesses.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from . import window
from .errors import MappingError
from .heading_auto import _joint_axis, azimuth, facing_from_motion

#: The most samples the assignment reads (longer takes are read evenly spaced).
MAX_SAMPLES = 8000
#: Relative rotations smaller than this (degrees) are not read as a joint bending.
MIN_BEND_DEG = 10.0
#: A pair bent in fewer samples than this says nothing.
MIN_SAMPLES = 20
#: A knee's or elbow's hinge score must reach this.
HINGE_MIN = 0.8
#: A knee's angle spans at least this (degrees, 5th to 95th percentile): a knee held at one
#: angle makes thigh and shank one rigid body, and a hip or a trunk lean spans less.
KNEE_RANGE_DEG = 50.0
#: An elbow's angle spans at least this (degrees).
ELBOW_RANGE_DEG = 15.0
#: The two knees' shank/thigh activity ratios agree within this factor (walks: 1.02-1.08;
#: a thigh and a foot read as a knee beside a true knee: 1.31).
KNEE_SYMMETRY = 1.2
#: The activity ratio (RMS angular rate) that tells a distal segment from its proximal one.
MIN_ACTIVITY_RATIO = 1.08
#: Left-right evidence below this (degrees) does not decide.
MIN_SIDE_EVIDENCE_DEG = 1.0
#: The pelvis's RMS angle against the thighs must be this much below the next sensor's.
PELVIS_MARGIN = 1.03
#: A foot turns against its shank at most this fraction of the knee's RMS rate, and this
#: many times slower than any other sensor does.
FOOT_MAX = 1.3
FOOT_MARGIN = 1.3
#: A hand turns against its lower arm at most this many times the elbow's RMS rate (a wrist
#: is quicker than an ankle).
HAND_MAX = 3.5


class AssignmentError(MappingError):
    """The motion cannot decide which sensor is where; the message names the sensors and the
    movement that would decide."""


@dataclass(frozen=True)
class Assignment:
    """What :func:`assign` found: ``bones`` sensor id -> canonical bone, ``confidence`` sensor
    id -> [0, 1] (how clearly the motion decided it), ``facing_azimuth_deg`` the subject's
    facing at the calibration (compass, G), ``how`` sensor id -> the reading that decided."""

    bones: dict[str, str]
    confidence: dict[str, float]
    facing_azimuth_deg: float | None = None
    how: dict[str, str] = field(default_factory=dict)

    def toml(self) -> str:
        """The map as ``imurig --map`` reads it, with each sensor's confidence."""
        lines = ["# found from the motion by imurig assign: sensor id = bone "
                 "(confidence 0..1, how)", "[sensors]"]
        for s, b in self.bones.items():  # JSON strings are TOML basic strings
            lines.append(f"{json.dumps(s)} = {json.dumps(b)}  # {self.confidence[s]:.2f}, "
                         f"{self.how.get(s, '')}")
        return "\n".join(lines) + "\n"


class _Pairs:
    """Relative rotations between sensors, computed once per pair."""

    def __init__(self, D: np.ndarray, dt: float):
        self.D, self.dt = D, dt
        self._rv: dict[tuple[int, int], np.ndarray] = {}

    def rv(self, i: int, j: int) -> np.ndarray:
        """Rotation vectors (N, 3) of ``r_ij`` in G (module docstring)."""
        if (i, j) not in self._rv:
            self._rv[(i, j)] = Q.to_rotvec(Q.mul(Q.conj(self.D[:, i]), self.D[:, j]))
        return self._rv[(i, j)]

    def hinge(self, i: int, j: int):
        """(score, axis (3,) in G signed along the bending, share, one-sidedness, range in
        degrees: the 5th to 95th percentile of the angle about the axis, which a constant
        offset does not widen) of the joint between ``i`` and ``j``; score 0 when barely
        bent."""
        rv = self.rv(i, j)
        ang = np.linalg.norm(rv, axis=-1)
        bent = ang > np.deg2rad(MIN_BEND_DEG)
        if bent.sum() < MIN_SAMPLES:
            return 0.0, np.zeros(3), 0.0, 0.0, 0.0
        v = rv[bent]
        w, vecs = np.linalg.eigh(v.T @ v)
        axis = vecs[:, -1]
        p = v @ axis
        if p.sum() < 0:
            axis, p = -axis, -p
        share = float(w[-1] / w.sum())
        onesided = float(p.sum() / np.abs(p).sum())
        lo, hi = np.percentile(rv @ axis, [5, 95])
        return share * onesided, axis, share, onesided, float(np.degrees(hi - lo))


def _activity(D: np.ndarray, dt: float) -> np.ndarray:
    """RMS angular rate (S,) of each sensor's motion."""
    w = Q.body_rates(D, dt)
    return np.sqrt(np.nanmean(np.sum(w * w, axis=-1), axis=0))


def assign(q_GS: np.ndarray, times: np.ndarray, sensors: list[str], frame: str, *,
           tpose=None, known: dict[str, str] | None = None, source=None) -> Assignment:
    """Find each sensor's segment from the motion (module docstring).

    ``q_GS`` (N, S, 4) the recording (NaN where missing), ``times`` (N,), ``sensors`` (S,)
    ids, ``frame`` the earth frame G, ``tpose`` the calibration (:mod:`imurig.window`),
    ``known`` sensors whose bone is already known (named columns): they are kept and the
    others found. Raises :class:`AssignmentError` when the motion cannot decide."""
    known = dict(known or {})
    F = fr.get(frame)
    up = F.up
    q, held = window.fill_missing(np.asarray(q_GS, float))
    q0, _ = window.tpose_reference(q, ~held, times, tpose, sensors, source)
    # every pair's rotations are kept: an hour-long take is read at most MAX_SAMPLES samples
    # apart evenly (the rates compare segments with one another, at any common step)
    step = max(1, -(-len(times) // MAX_SAMPLES))
    q, t_used = q[::step], np.asarray(times)[::step]
    D = Q.mul(q, Q.conj(q0)[None])
    dt = float(np.median(np.diff(t_used))) if len(t_used) > 1 else 1.0
    pairs = _Pairs(D, dt)
    act = _activity(D, dt)
    S = len(sensors)
    out: dict[int, str] = {sensors.index(s): b for s, b in known.items() if s in sensors}
    conf: dict[int, float] = {k: 1.0 for k in out}
    how: dict[int, str] = {k: "named" for k in out}
    free = [k for k in range(S) if k not in out]

    def refuse(msg: str, movement: str, who) -> None:
        raise AssignmentError(msg + ": " + ", ".join(sensors[k] for k in who), file=source,
                              expected="about 10 s of ordinary movement after the "
                                       "calibration: " + movement,
                              fix=f"record {movement}, or give the map with --map MAP.toml "
                                  "(imurig assign writes one to complete)")

    if len(times) < 2 or times[-1] - times[0] < 3.0:
        refuse("the recording is too short to tell the sensors apart", "walking a few steps "
               "and swinging the arms", free)

    # ---- 1. knees ------------------------------------------------------------------------
    cands = []
    for a in free:
        for b in free:
            if a < b:
                score, axis, share, one, span = pairs.hinge(a, b)
                horiz = float(np.linalg.norm(V.horizontal(axis, up)))
                if span >= KNEE_RANGE_DEG:  # a hip's or a trunk's lean swings less
                    cands.append((score * horiz, a, b, axis, span))
    knees = [c for c in sorted(cands, key=lambda c: -c[0]) if c[0] >= HINGE_MIN]
    legs = []
    for c in knees:
        if all(c[1] not in (d[1], d[2]) and c[2] not in (d[1], d[2]) for d in legs):
            legs.append(c)
        if len(legs) == 2:
            break
    if len(legs) == 1:
        refuse("only one pair of sensors bends like a knee", "walking a few steps (both "
               "knees bending)", [legs[0][1], legs[0][2]])
    if not legs:
        refuse("no pair of sensors bends like a knee, so neither the heading nor the legs "
               "can be found", "walking a few steps", free)
    # the two knees' axes point the same way (left) when both pairs are read thigh -> shank
    (_, a1, b1, ax1, _), (_, a2, b2, ax2, _) = legs
    if ax1 @ ax2 < 0:
        a2, b2, ax2 = b2, a2, -ax2
    prox, dist = act[[a1, a2]].sum(), act[[b1, b2]].sum()
    if max(prox, dist) < MIN_ACTIVITY_RATIO * min(prox, dist):
        refuse("thighs and shanks move alike (the activity ratio is "
               f"{max(prox, dist) / max(min(prox, dist), 1e-12):.2f})",
               "walking a few steps", [a1, b1, a2, b2])
    if prox > dist:  # the first of each pair moves more: it is the shank
        a1, b1, a2, b2, ax1, ax2 = b1, a1, b2, a2, -ax1, -ax2
    ratio = float(max(prox, dist) / min(prox, dist))
    # both legs alike: a pair that is a thigh and a foot (no shank sensor on that leg) bends
    # like a knee too, but its far end moves much more than a shank does
    r1, r2 = act[b1] / act[a1], act[b2] / act[a2]
    if max(r1, r2) > KNEE_SYMMETRY * min(r1, r2):
        refuse(f"the two knees differ (the far segment moves {r1:.2f} and {r2:.2f} times as "
               "much as the near one): one pair may be a thigh and a foot", "a sensor on each "
               "shank, and walking a few steps", [a1, b1, a2, b2])
    thighs, shanks = [a1, a2], [b1, b2]
    legset = set(thighs + shanks)
    est = facing_from_motion(q, q0, _bones_for(S, {a1: "leftUpperLeg", b1: "leftLowerLeg",
                                                   a2: "rightUpperLeg", b2: "rightLowerLeg"}),
                             up, F.forward)
    fwd = est.facing_G
    left = np.cross(up, fwd)
    facing_az = azimuth(fwd, up, F.forward)

    def body(v):  # G -> B components
        return np.stack([v @ fwd, v @ left, v @ up], axis=-1)

    # ---- 2. pelvis, then left and right --------------------------------------------------
    rest = [k for k in free if k not in legset]
    named_pelvis = next((k for k, b in out.items() if b == "hips"), None)
    if not rest and named_pelvis is None:
        refuse("there is no sensor left for the pelvis", "a pelvis sensor", free)
    # the pelvis turns with the thighs (its rotation in phase with their swing), the trunk
    # above it counter-rotates: of all sensors the pelvis is the one the thighs move least
    # against
    pool = rest if named_pelvis is None else [named_pelvis]
    hip = {k: float(np.mean([_rms_angle(pairs.rv(k, t)) for t in thighs])) for k in pool}
    ranked = sorted(hip, key=hip.get)
    pelvis = ranked[0]
    if len(ranked) > 1 and hip[ranked[1]] < PELVIS_MARGIN * hip[ranked[0]]:
        refuse("two sensors move against the thighs equally little, like a pelvis "
               f"({np.degrees(hip[ranked[0]]):.1f}° and {np.degrees(hip[ranked[1]]):.1f}°)",
               "walking a few steps", ranked[:2])
    # the facing reported is the one retarget uses: with a pelvis the knees' is combined
    # with the direction of travel (the sides need only the knees': it is within a few °)
    facing_az = azimuth(facing_from_motion(
        q, q0, _bones_for(S, {a1: "leftUpperLeg", b1: "leftLowerLeg", a2: "rightUpperLeg",
                              b2: "rightLowerLeg", pelvis: "hips"}), up, F.forward).facing_G,
        up, F.forward)
    # abduction of each thigh against the pelvis (about +x for the left leg)
    ab = [float(np.degrees(np.mean(body(pairs.rv(pelvis, t))[:, 0]))) for t in thighs]
    k1 = _joint_axis(q, q0, a1, b1, up, 1.0)
    k2 = _joint_axis(q, q0, a2, b2, up, 1.0)
    toe = 0.0
    if k1 is not None and k2 is not None:  # > 0: knee 1 faces left of knee 2
        toe = float((azimuth(np.cross(k2[0], up), up, F.forward)
                     - azimuth(np.cross(k1[0], up), up, F.forward) + 180) % 360 - 180)
    ev = (ab[0] - ab[1]) / 2.0 + toe / 4.0
    if abs(ev) < MIN_SIDE_EVIDENCE_DEG / 2 or (abs(ab[0] - ab[1]) > 2 and abs(toe) > 3
                                               and np.sign(ab[0] - ab[1]) != np.sign(toe)):
        refuse("the legs' left and right cannot be told (thigh abduction differs by "
               f"{ab[0] - ab[1]:+.1f}°, the knees' axes by {toe:+.1f}°)",
               "jumping jacks or side steps (the legs spreading)", thighs + shanks)
    side_conf = float(min(1.0, abs(ev) / 4.0))
    first_left = ev > 0
    L, R = ("left", "right") if first_left else ("right", "left")
    d_ab, d_toe = (ab[0] - ab[1], toe) if first_left else (ab[1] - ab[0], -toe)
    leg_conf = round(min(1.0, (ratio - 1) * 4, side_conf), 3)
    leg_how = (f"knee hinge, shank/thigh activity {ratio:.2f}; left/right: the left thigh "
               f"abducts {d_ab:+.1f}° more, the left knee faces {d_toe:+.1f}° further left")
    for k, b in ((a1, L + "UpperLeg"), (b1, L + "LowerLeg"), (a2, R + "UpperLeg"),
                 (b2, R + "LowerLeg")):
        out[k], conf[k], how[k] = b, leg_conf, leg_how
    if named_pelvis is None:
        out[pelvis] = "hips"
        conf[pelvis] = round(min(1.0, (hip[ranked[1]] / hip[pelvis] - 1) * 5)
                             if len(ranked) > 1 else 1.0, 3)
        how[pelvis] = f"the thighs move least against it ({np.degrees(hip[pelvis]):.1f}° RMS)"
        rest.remove(pelvis)

    # ---- 3. arms -------------------------------------------------------------------------
    arms = []
    elbow = []
    for a in rest:
        for b in rest:
            if a < b:
                score, axis, share, one, spread = pairs.hinge(a, b)
                vert = abs(float(body(axis)[2]))
                if spread > ELBOW_RANGE_DEG:
                    elbow.append((score * vert, a, b, axis))
    for c in sorted(elbow, key=lambda c: -c[0]):
        if c[0] < 0.5:
            break
        if all(c[1] not in (d[1], d[2]) and c[2] not in (d[1], d[2]) for d in arms):
            arms.append(c)
        if len(arms) == 2:
            break
    taken = {k for c in arms for k in c[1:3]}
    for _, a, b, axis in arms:
        if act[b] < act[a]:
            a, b, axis = b, a, -axis
        # an upper arm and a hand bend like an elbow too when the wrist barely moves: a
        # sensor between them (moving between them, nearer each than they are to each other)
        # is the lower arm
        ab = _rms_rate(D, a, b, dt)
        between = [c for c in rest if c not in taken and act[a] < act[c] < act[b]
                   and _rms_rate(D, a, c, dt) < ab and _rms_rate(D, c, b, dt) < ab]
        if between:
            c = min(between, key=lambda c: _rms_rate(D, a, c, dt))
            axis = pairs.hinge(a, c)[1]
            b = c
        r = act[b] / act[a]
        if r < MIN_ACTIVITY_RATIO:
            refuse("an upper and a lower arm move alike (activity ratio "
                   f"{r:.2f})", "swinging the arms with the elbows bending", [a, b])
        side = "left" if body(axis)[2] < 0 else "right"
        if any(v == side + "UpperArm" for v in out.values()):
            refuse("both elbows bend the same way", "swinging the arms with the elbows "
                   "bending", [a, b])
        out[a], out[b] = side + "UpperArm", side + "LowerArm"
        for k in (a, b):
            conf[k] = round(min(1.0, (r - 1) * 4), 3)
            how[k] = f"elbow hinge about {'-' if side == 'left' else '+'}z, activity ratio {r:.2f}"
        rest.remove(a)
        rest.remove(b)
    # ---- hands, then feet ----------------------------------------------------------------
    # a hand or a foot moves more than the segment it hangs from and least against it (a wrist
    # or an ankle moves less than the elbow or knee above, and far less than any other limb
    # against that segment); hands first, as in walking an arm swings with the other leg
    def distal(parent: int, joint: float, kind: str, tolerance: float, movement: str,
               most: float):
        near = {k: _rms_rate(D, parent, k, dt) for k in rest if act[k] > tolerance * act[parent]}
        best = sorted(near, key=near.get)
        if not best or near[best[0]] > most * joint:
            return  # no sensor there
        if len(best) > 1 and near[best[1]] < FOOT_MARGIN * near[best[0]]:
            refuse(f"two sensors move against the {out[parent]} equally little, like a {kind}",
                   movement, best[:2])
        k = best[0]
        out[k] = out[parent].replace("LowerLeg", "Foot").replace("LowerArm", "Hand")
        conf[k] = round(min(1.0, (near[best[1]] / near[k] - 1) / 0.6) if len(best) > 1
                        else 1.0, 3)
        how[k] = (f"moves least against the {out[parent]} ({near[k]:.2f} rad/s, the joint "
                  f"above {joint:.2f})")
        rest.remove(k)

    for ua in [k for k, v in out.items() if v.endswith("UpperArm")]:
        la = next(k for k, v in out.items() if v == out[ua].replace("Upper", "Lower"))
        distal(la, _rms_rate(D, ua, la, dt), "hand", 0.9, "moving the wrists", HAND_MAX)
    for th, sh in ((a1, b1), (a2, b2)):
        distal(sh, _rms_rate(D, th, sh, dt), "foot", 1.0, "walking a few steps", FOOT_MAX)

    # ---- 4. torso, head, shoulders -------------------------------------------------------
    if rest:
        rate = {k: float(np.sqrt(np.mean(np.sum(Q.body_rates(
            Q.mul(Q.conj(D[:, pelvis]), D[:, k]), dt) ** 2, axis=-1)))) for k in rest}
        ranked = sorted(rest, key=lambda k: rate[k])
        uppers = [k for k, v in out.items() if v.endswith("UpperArm")]
        torso = next((k for k, b in out.items() if b in ("chest", "upperChest")), ranked[0])
        if torso in rest and len(ranked) > 1 and rate[ranked[1]] < 1.1 * rate[ranked[0]]:
            refuse("two sensors move against the pelvis equally like the torso (the same "
                   "rigid body, as a shoulder the arms never lift)", "shrugging and turning "
                   "the head", ranked[:2])
        if torso in rest:
            out[torso] = "upperChest" if len(rest) > 1 or uppers else "chest"
            conf[torso] = round(min(1.0, (rate[ranked[1]] / rate[torso] - 1) * 2)
                                if len(ranked) > 1 else 0.8, 3)
            how[torso] = f"least motion against the pelvis ({rate[torso]:.2f} rad/s)"
            rest.remove(torso)
        for k in list(rest):
            # a shoulder turns with its upper arm's elevation; the head about up
            rv = body(pairs.rv(torso, k))
            e = np.sum(rv * rv, axis=0) / max(np.sum(rv * rv), 1e-12)
            # ... and is carried by the body: a sensor left lying still is no head
            carried = act[k] > 0.5 * act[torso] and _rms_rate(D, torso, k, dt) < act[torso]
            if e[2] > 0.5 and carried:
                out[k], conf[k], how[k] = "head", round(float(e[2]), 3), "turns about up"
                rest.remove(k)
        for k in list(rest):
            near = {u: float(np.sqrt(np.mean(np.sum(pairs.rv(u, k) ** 2, axis=-1))))
                    for u in uppers}
            # a shoulder sits between the trunk and the upper arm: it moves less than the upper
            # arm, and less against the trunk (a hand the wrist rule did not place does not)
            inner = all(act[k] < act[u] and _rms_rate(D, torso, k, dt)
                        < _rms_rate(D, torso, u, dt) for u in uppers)
            if len(near) == 2 and inner:
                u = sorted(near, key=near.get)
                if near[u[1]] < 1.2 * near[u[0]]:
                    refuse("a sensor moves equally with both upper arms", "lifting one arm "
                           "after the other", [k])
                side = "left" if out[u[0]].startswith("left") else "right"
                if side + "Shoulder" in out.values():
                    refuse("two sensors move like the same shoulder", "shrugging",
                           [k] + [j for j, v in out.items() if v == side + "Shoulder"])
                out[k], conf[k], how[k] = side + "Shoulder", 0.7, "moves with the upper arm"
                rest.remove(k)
    if rest:
        refuse("the motion does not say where these sensors are", "walking, swinging the "
               "arms and turning the head", rest)
    for b in set(out.values()):
        twice = [k for k, v in out.items() if v == b]
        if len(twice) > 1:
            refuse(f"the motion places a sensor on the {b}, which a named sensor drives",
                   "naming all the sensors of a limb, or none", twice)
    ids = [sensors[k] for k in sorted(out)]
    return Assignment(bones={sensors[k]: out[k] for k in sorted(out)},
                      confidence={sensors[k]: float(conf[k]) for k in sorted(out)},
                      facing_azimuth_deg=round(float(facing_az), 3) if ids else None,
                      how={sensors[k]: how[k] for k in sorted(out)})


def _rms_rate(D: np.ndarray, i: int, j: int, dt: float) -> float:
    """RMS angular rate (rad/s) of sensor ``j`` against sensor ``i``."""
    w = Q.body_rates(Q.mul(Q.conj(D[:, i]), D[:, j]), dt)
    return float(np.sqrt(np.nanmean(np.sum(w * w, axis=-1))))


def _rms_angle(rv: np.ndarray) -> float:
    """RMS rotation angle (radians) of rotation vectors (N, 3)."""
    return float(np.sqrt(np.mean(np.sum(rv * rv, axis=-1))))


def _bones_for(S: int, known: dict[int, str]) -> list[str]:
    """Bone names (S,) with the known ones filled in (the rest empty)."""
    return [known.get(k, "") for k in range(S)]
