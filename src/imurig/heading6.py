"""Heading without a magnetometer: each sensor's heading zero from a T-pose and a squat.

**The problem.** A 6-axis sensor (gyroscope + accelerometer) knows "up" but not north: its
fused orientation is ``q'_s(t) = Z(ψ_s) ⊗ q_s(t)``, the true ``q_s`` (sensor -> a common earth
frame G) turned by an unknown yaw ``ψ_s`` about G's up axis, different for every sensor and
slowly drifting. The mapper's ``Δ'_s = q'_s(t) ⊗ q'_s(t0)* = Z(ψ_s) ⊗ Δ_s ⊗ Z(ψ_s)*`` is the
true motion conjugated by that yaw: its rotation axis is turned by ``ψ_s`` about up, so with
``ψ_s = 90°`` a knee bend (about the body's left-right axis) plays as abduction (about the
forward axis). One T-pose fixes mounting and inclination but not ``ψ_s``: nothing in a still
pose depends on heading.

**The second pose: a squat.** From the T-pose the performer squats: knees forward, hips back
and down, trunk leaning forward, arms kept straight out to the sides (they stay in the T
relative to the trunk), heels lifted off the floor; holds it for a second. Every segment then
turns about the *body's lateral axis* ``L`` (pointing to the performer's left), in a sense
fixed by anatomy (:data:`SQUAT`): the thighs flex (rotation about ``-L``: the knee comes up
and forward), everything else tips forward about ``+L`` (shanks with the knees ahead of the
ankles, pelvis, trunk, head, the arms carried by the trunk, the feet when the heels rise).
Why this pose and not another:

* it exercises exactly the axis whose confusion is the failure (knee and hip flexion), on
  the segments where it matters most (thighs and shanks), and also moves trunk and arms;
* it needs no alignment of anything with anything: no wall, no compass, no "face north";
* its axis is horizontal, so the heading is observable (a motion about the vertical, such as
  arms swung from the T to the front, is unchanged by a yaw conjugation and tells nothing);
* everyone can do it, and it can be repeated mid-session.

Alternatives accepted by :func:`estimate_offsets`: ``pose="bend"`` (a forward bend with the
knees straight and arms in the T: trunk, head and arms only; the legs get their offsets from
the pelvis), or any table ``{bone: +1 | -1 | None}``.

**Closed form.** With ``m1`` and ``m2`` the mean orientations of sensor s over the T-pose and
the squat windows, ``Δ'_s = m2 ⊗ m1*`` has rotation vector ``r'_s = Z(ψ_s) r_s``, and the true
``r_s`` points along ``σ_b L`` (``σ_b = ±1`` from the table). Let ``h_s`` be the horizontal
part of ``r'_s`` (``r' - (r'·u) u``, ``u`` up); then

    ``ψ_s = atan2(((e × h_s) · u), e · h_s)``,  ``e = σ_b ℓ``,

the signed angle about up from the expected axis to the measured one, where ``ℓ`` is the
earth frame's *left* axis. This puts every sensor in one frame in which the performer faces
the earth frame's forward (north) at the calibration: the corrected orientations
``Z(ψ_s)* ⊗ q'_s`` are the true ones up to one common yaw, which the mapper's heading
absorbs (pass ``heading=0``, the subject's azimuth in the corrected frame: :func:`retarget`
does). Exact for a pure rotation about ``L``: a rotation part about the vertical (a thigh
turning out) does not bias ``ψ_s``; a part about the forward axis (knees falling in or out
by ``α`` while flexing by ``θ``) biases it by about ``atan(α/θ)``.

**Uncertainty** (``sigma``, 1-σ, radians): ``sqrt(σ_2² + (σ_1/|h_s|)²)``, where ``σ_2`` is the
circular spread of the per-sample estimates over the squat window (each sample against the
T-pose mean) and ``σ_1`` the RMS angle of the T-pose samples about their mean, turned into a
heading angle through the lever ``|h_s|``, the horizontal rotation in radians. It is a
per-sample (not a standard-error) figure, so it also covers sway within the windows; the
model error of an impure squat (previous paragraph) is not in it. A segment whose horizontal
rotation is below ``min_rotation_deg`` (15°) is *not observed*: it takes the offset of its
nearest observed ancestor (feet with the heels down take the shank's), reported as such.

**Yaw reset** (:func:`reset_yaw`): later in the session the performer stands in the T-pose
again, facing forward. Each sensor's corrected T-pose orientation ``c_s`` from the calibration
is known, so the new offset is the yaw that best maps it onto the new measurement
``m_r``: the twist about up of ``A = m_r ⊗ c_s*``, ``ψ_s = 2 atan2(A_v · u, A_w)`` (which
maximises ``|⟨Z(ψ), A⟩|``: the least-squares yaw). The tilt left over is reported as the pose
mismatch; an arm held a little forward of the calibration T is a rotation about the vertical
and goes straight into that arm's offset (as in any T-pose reset). A full re-estimate at a
second squat is :func:`estimate_offsets` again, appended with :meth:`HeadingOffsets.extend`.

**Use by the mapper.** :func:`apply_offsets` returns a :class:`Recording` whose ``q_GS`` are
corrected, so :func:`imurig.mapping.retarget` needs no change: ``retarget(apply_offsets(rec,
off), rig, heading=0.0, tpose=...)``, or :func:`retarget` here, which does exactly that.
Between estimates the offsets hold (``blend="step"``, causal) or ramp linearly
(``blend="linear"``, for files: heading drift is slow and close to linear).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from .errors import MappingError
from .recording import Recording
from .window import indices as window_indices

#: The squat (module docstring): +1 rotation about the performer's left axis, -1 about the
#: right axis, None no rotation to speak of.
SQUAT: dict[str, int | None] = {
    "hips": +1, "spine": +1, "chest": +1, "upperChest": +1, "neck": +1, "head": +1,
    "leftShoulder": +1, "leftUpperArm": +1, "leftLowerArm": +1, "leftHand": +1,
    "rightShoulder": +1, "rightUpperArm": +1, "rightLowerArm": +1, "rightHand": +1,
    "leftUpperLeg": -1, "leftLowerLeg": +1, "leftFoot": +1, "leftToes": None,
    "rightUpperLeg": -1, "rightLowerLeg": +1, "rightFoot": +1, "rightToes": None,
}
#: A forward bend with straight knees, arms in the T: the legs do not move.
BEND: dict[str, int | None] = {b: (s if not any(k in b for k in ("Leg", "Foot", "Toes"))
                                   else None) for b, s in SQUAT.items()}
POSES = {"squat": SQUAT, "bend": BEND}
MIN_ROTATION_DEG = 15.0


# --------------------------------------------------------------------------------------------
# yaw algebra: in :mod:`imurig.quat` and :mod:`imurig.vec`, named here for the procedure's API

yaw_quat = Q.yaw_about
twist_angle = Q.twist_angle
best_yaw = Q.best_yaw
yaw_onto = Q.yaw_onto


def _circ_std(a) -> float:
    """Circular standard deviation (radians) of angles ``a``."""
    a = np.asarray(a, float)
    if a.size < 2:
        return 0.0
    R = np.abs(np.mean(np.exp(1j * a)))
    return float(np.sqrt(max(-2.0 * np.log(max(R, 1e-300)), 0.0)))


# --------------------------------------------------------------------------------------------
# offsets


@dataclass
class HeadingOffsets:
    """Per-sensor heading offsets over a session.

    ``yaw`` (K, S) radians: estimate k says the sensor's measured earth frame is the common
    one turned by ``Z(yaw)`` about up (``q' = Z(yaw) ⊗ q``), valid from ``times[k]`` (s);
    ``sigma`` (K, S) its 1-σ uncertainty (radians, NaN when not observed); ``observed``
    (K, S); ``kinds`` ``"two-pose"`` or ``"reset"`` per estimate; ``details`` per estimate,
    per sensor, the numbers behind it (degrees); ``reference`` (S, 4) the corrected T-pose
    orientations of the calibration (what a reset is measured against); ``frame`` the earth
    frame of the recording the offsets belong to.
    """

    sensors: list[str]
    frame: str
    times: np.ndarray
    yaw: np.ndarray
    sigma: np.ndarray
    observed: np.ndarray
    reference: np.ndarray
    kinds: list[str] = field(default_factory=list)
    details: list[dict] = field(default_factory=list)

    @property
    def up(self) -> np.ndarray:
        return fr.get(self.frame).up

    def extend(self, other: HeadingOffsets) -> HeadingOffsets:
        """These estimates followed by ``other``'s (same sensors; a later re-estimate)."""
        if other.sensors != self.sensors or fr.get(other.frame) != fr.get(self.frame):
            raise MappingError("the offsets belong to different sensors or frames",
                               fix="estimate both from the same recording")
        order = np.argsort(np.concatenate((self.times, other.times)), kind="stable")
        cat = {k: np.concatenate((getattr(self, k), getattr(other, k)))[order]
               for k in ("times", "yaw", "sigma", "observed")}
        return replace(self, **cat, kinds=[(self.kinds + other.kinds)[i] for i in order],
                       details=[(self.details + other.details)[i] for i in order])

    def yaw_at(self, times, blend: str = "step") -> np.ndarray:
        """Offsets (N, S) radians at ``times`` (N,): the latest estimate (``"step"``), or a
        linear ramp between consecutive estimates (``"linear"``); before the first estimate
        the first, after the last the last."""
        t = np.asarray(times, float)
        if blend == "step":
            k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, None)
            return self.yaw[k]
        if blend == "linear":
            y = np.unwrap(self.yaw, axis=0)
            return Q.wrap_angle(np.stack([np.interp(t, self.times, y[:, s])
                                   for s in range(y.shape[1])], axis=-1))
        raise MappingError(f"unknown blend {blend!r}", expected="step or linear",
                           fix="use blend='step' (live) or 'linear' (files)")

    def summary(self) -> dict:
        """Plain data (degrees) for reports and ``Recording.report.heading6``."""
        out = []
        for k in range(len(self.times)):
            out.append({
                "time_s": round(float(self.times[k]), 4), "kind": self.kinds[k],
                "sensors": {s: {"yaw_deg": round(float(np.rad2deg(self.yaw[k, j])), 3),
                                "sigma_deg": (None if not np.isfinite(self.sigma[k, j]) else
                                              round(float(np.rad2deg(self.sigma[k, j])), 3)),
                                "observed": bool(self.observed[k, j]),
                                **self.details[k].get(s, {})}
                            for j, s in enumerate(self.sensors)}})
        return {"frame": self.frame, "estimates": out}

    def table(self, last: bool = False) -> str:
        """A text table of the estimates, one line per sensor and estimate (``last``: only
        the latest estimate)."""
        lines = ["time_s  kind      sensor            yaw_deg  sigma_deg  note"]
        for k in range(len(self.times) - 1 if last else 0, len(self.times)):
            for j, s in enumerate(self.sensors):
                d = self.details[k].get(s, {})
                sig = self.sigma[k, j]
                note = d.get("inherited_from")
                note = f"not observed: from {note}" if note else (
                    f"rotation {d['horizontal_deg']:.0f}° about horizontal"
                    if "horizontal_deg" in d else
                    f"pose mismatch {d.get('pose_mismatch_deg', 0):.1f}°")
                lines.append(f"{self.times[k]:6.2f}  {self.kinds[k]:8s}  {s:16s}"
                             f"  {np.rad2deg(self.yaw[k, j]):7.2f}  "
                             + (f"{np.rad2deg(sig):9.2f}" if np.isfinite(sig) else "        -")
                             + f"  {note}")
        return "\n".join(lines)


def _window_quats(rec: Recording, win: np.ndarray, what: str):
    """Per sensor, the valid samples of the window and their mean: lists of (n_s, 4), (S, 4)."""
    q = rec.q_GS[win]
    ok = np.all(np.isfinite(q), axis=-1)
    samples, means = [], []
    for j, s in enumerate(rec.sensors):
        qs = q[ok[:, j], j]
        if qs.shape[0] == 0:
            raise MappingError(f"sensor {s!r} has no valid sample in the {what} window",
                               file=rec.source, fix=f"choose another {what} window")
        samples.append(qs)
        means.append(Q.mean(qs, axis=0))
    return samples, np.stack(means)


def _pose_table(pose) -> dict:
    if isinstance(pose, dict):
        return pose
    try:
        return POSES[str(pose).lower()]
    except KeyError:
        raise MappingError(f"unknown second pose {pose!r}",
                           expected="squat, bend, or a table {bone: +1 | -1 | None}",
                           fix="use pose='squat' (docs/fusion.md describes it)") from None


def estimate_offsets(rec: Recording, tpose, second, *, pose="squat",
                     bones: dict[str, str] | None = None,
                     min_rotation_deg: float = MIN_ROTATION_DEG) -> HeadingOffsets:
    """Each sensor's heading offset from a T-pose and a second pose (module docstring).

    ``rec`` the 6-axis orientations (any earth frame); ``tpose`` and ``second`` a time (s) or
    a window ``(t0, t1)`` / ``"t0:t1"`` of each pose, held still; ``pose`` ``"squat"``,
    ``"bend"`` or a table ``{bone: +1 | -1 | None}`` of the rotation sense about the
    performer's left axis; ``bones`` sensor id -> canonical bone (default ``rec.bones``).
    Returns a :class:`HeadingOffsets` with one ``"two-pose"`` estimate valid from the start
    of the T-pose window.
    """
    w1 = window_indices(rec.times, tpose, "T-pose")
    w2 = window_indices(rec.times, second, "second-pose")
    s1, m1 = _window_quats(rec, w1, "T-pose")
    s2, m2 = _window_quats(rec, w2, "second-pose")
    return solve_two_pose(s1, m1, s2, m2, list(rec.sensors),
                          dict(rec.bones if bones is None else bones), rec.frame,
                          float(rec.times[w1[0]]), pose=pose,
                          min_rotation_deg=min_rotation_deg, source=rec.source)


def solve_two_pose(s1, m1, s2, m2, sensors: list[str], bones: dict[str, str], frame: str,
                   start: float, *, pose="squat", min_rotation_deg: float = MIN_ROTATION_DEG,
                   source=None) -> HeadingOffsets:
    """The two-pose closed form and its uncertainty (module docstring) on arrays: per sensor
    the valid samples ``s1``/``s2`` (lists of (n_s, 4)) of the T-pose and second-pose windows
    and their means ``m1``/``m2`` (S, 4), in earth frame ``frame``; ``sensors`` (S,) ids,
    ``bones`` id -> canonical bone, ``start`` (s) when the estimate becomes valid, ``source``
    the file named in errors. Returns one ``"two-pose"`` estimate."""
    from .humanoid import PARENT

    table = _pose_table(pose)
    F = fr.get(frame)
    up, left = F.up, F.left
    S = len(sensors)
    yaw = np.zeros(S)
    sigma = np.full(S, np.nan)
    observed = np.zeros(S, bool)
    details: dict[str, dict] = {}
    r = Q.to_rotvec(Q.mul(m2, Q.conj(m1)))                     # (S, 3) measured axis × angle
    h = V.horizontal(r, up)
    hmag = np.linalg.norm(h, axis=-1)
    for j, s in enumerate(sensors):
        b = bones.get(s)
        sign = table.get(b) if b else None
        d = {"bone": b, "rotation_deg": round(float(np.rad2deg(np.linalg.norm(r[j]))), 2),
             "horizontal_deg": round(float(np.rad2deg(hmag[j])), 2),
             "vertical_deg": round(float(np.rad2deg(r[j] @ up)), 2)}
        details[s] = d
        if sign is None or hmag[j] < np.deg2rad(min_rotation_deg):
            d["reason"] = ("no bone assigned" if b is None else
                           f"{b} does not turn in this pose" if sign is None else
                           f"turned only {d['horizontal_deg']:.1f}° about a horizontal axis "
                           f"(< {min_rotation_deg:g}°)")
            continue
        e = sign * left
        yaw[j] = V.signed_angle(e, h[j], up)
        # per-sample estimates over the second window, each against the T-pose mean
        rj = Q.to_rotvec(Q.mul(s2[j], Q.conj(m1[j])[None]))
        hj = V.horizontal(rj, up)
        psi_j = V.signed_angle(np.broadcast_to(e, hj.shape), hj, up)
        sig2 = _circ_std(psi_j - yaw[j])
        sig1 = float(np.sqrt(np.mean(Q.angle(Q.mul(s1[j], Q.conj(m1[j])[None])) ** 2)))
        sigma[j] = np.hypot(sig2, sig1 / hmag[j])
        observed[j] = True
        d["spread_second_deg"] = round(float(np.rad2deg(sig2)), 3)
        d["spread_tpose_deg"] = round(float(np.rad2deg(sig1)), 3)
    # segments that did not turn take their nearest observed ancestor's offset
    by_bone = {bones[s]: j for j, s in enumerate(sensors) if s in bones and observed[j]}
    for j, s in enumerate(sensors):
        if observed[j]:
            continue
        b = bones.get(s)
        a = PARENT.get(b) if b else None
        while a is not None and a not in by_bone:
            a = PARENT.get(a)
        if a is not None:
            yaw[j] = yaw[by_bone[a]]
            details[s]["inherited_from"] = a
        elif observed.any():
            z = np.mean(np.exp(1j * yaw[observed]))
            yaw[j] = float(np.angle(z))
            details[s]["inherited_from"] = "mean of the observed sensors"
        else:
            raise MappingError("no sensor turned enough in the second pose to give its "
                               "heading", file=source,
                               fix="check the second-pose window and the sensor-to-bone "
                                   "map; squat deeper (see docs/fusion.md)")
    ref = Q.mul(Q.conj(Q.yaw_about(up, yaw)), m1)
    return HeadingOffsets(sensors=list(sensors), frame=F.name,
                          times=np.array([start]), yaw=yaw[None],
                          sigma=sigma[None], observed=observed[None], reference=ref,
                          kinds=["two-pose"], details=[details])


def reset_yaw(rec: Recording, offsets: HeadingOffsets, window) -> HeadingOffsets:
    """``offsets`` with one more estimate from a repeated T-pose at ``window`` (a time or
    ``(t0, t1)``): the performer stands in the calibration T-pose again, facing forward
    (module docstring). Sensors missing in the window keep their last offset."""
    F = fr.get(rec.frame)
    if F != fr.get(offsets.frame) or list(rec.sensors) != offsets.sensors:
        raise MappingError("the offsets were estimated on other sensors or another frame",
                           file=rec.source, fix="reset with the recording they came from")
    win = window_indices(rec.times, window, "reset")
    return offsets.extend(solve_reset(rec.q_GS[win], offsets, float(rec.times[win[0]])))


def solve_reset(q_GS: np.ndarray, offsets: HeadingOffsets, start: float) -> HeadingOffsets:
    """The yaw reset (module docstring) on arrays: ``q_GS`` (n, S, 4) the samples of the
    repeated T-pose (NaN where missing; a sensor with none keeps its last offset), in the
    sensors and frame of ``offsets``; returns the one ``"reset"`` estimate, valid from
    ``start`` (s), for :meth:`HeadingOffsets.extend`."""
    up = fr.get(offsets.frame).up
    ok = np.all(np.isfinite(q_GS), axis=-1)
    last = offsets.yaw[-1].copy()
    yaw, sigma, obs = last.copy(), np.full(len(last), np.nan), np.zeros(len(last), bool)
    details: dict[str, dict] = {}
    for j, s in enumerate(offsets.sensors):
        qs = q_GS[ok[:, j], j]
        if qs.shape[0] == 0:
            details[s] = {"reason": "no valid sample in the reset window: offset kept"}
            continue
        yaw[j], mismatch, per = Q.yaw_onto(qs, offsets.reference[j], up)
        sigma[j] = _circ_std(per - yaw[j])
        obs[j] = True
        details[s] = {"pose_mismatch_deg": round(float(np.rad2deg(mismatch)), 3),
                      "change_deg": round(float(np.rad2deg(Q.wrap_angle(yaw[j] - last[j]))), 3)}
    return HeadingOffsets(sensors=offsets.sensors, frame=offsets.frame,
                          times=np.array([start]), yaw=yaw[None], sigma=sigma[None],
                          observed=obs[None], reference=offsets.reference, kinds=["reset"],
                          details=[details])


def apply_offsets(rec: Recording, offsets: HeadingOffsets, *, blend: str = "step") -> Recording:
    """A copy of ``rec`` with ``q_GS ← Z(ψ_s(t))* ⊗ q_GS``: every sensor in the common frame
    in which the performer faced the earth frame's forward at the calibration.
    ``report.heading6`` holds the offsets, ``report.facing_azimuth_deg = 0``."""
    if list(rec.sensors) != offsets.sensors:
        missing = [s for s in rec.sensors if s not in offsets.sensors]
        if missing:
            raise MappingError("no heading offset for sensor(s) " + ", ".join(missing),
                               file=rec.source, fix="estimate the offsets on this recording")
        cols = [offsets.sensors.index(s) for s in rec.sensors]
    else:
        cols = slice(None)
    F = fr.get(rec.frame)
    if F != fr.get(offsets.frame):
        raise MappingError(f"offsets in frame {offsets.frame}, recording in {rec.frame}",
                           file=rec.source, fix="estimate the offsets on this recording")
    psi = offsets.yaw_at(rec.times, blend)[:, cols]
    q = Q.mul(Q.conj(Q.yaw_about(F.up, psi)), rec.q_GS)
    return replace(rec, q_GS=q, report=rec.report.with_(
        heading6={**offsets.summary(), "blend": blend}, facing_azimuth_deg=0.0))


def calibrate(rec: Recording, tpose, second, *, pose="squat", resets=(), blend="step",
              bones=None) -> tuple[Recording, HeadingOffsets]:
    """The whole procedure: offsets from ``tpose`` + ``second``, a yaw reset at each window of
    ``resets``, applied to ``rec``. Returns (corrected recording, offsets)."""
    off = estimate_offsets(rec, tpose, second, pose=pose, bones=bones)
    for w in resets:
        off = reset_yaw(rec, off, w)
    return apply_offsets(rec, off, blend=blend), off


def retarget(rec: Recording, rig, offsets: HeadingOffsets, *, blend: str = "step", **kw):
    """:func:`imurig.mapping.retarget` of the corrected recording with ``heading=0`` (the
    performer's facing in the corrected frame); other keywords (``tpose``, ``sensor_map``,
    ``target_frame``, ``interpolate``) pass through."""
    from .mapping import retarget as _retarget

    if "heading" in kw:
        raise MappingError("the heading comes from the offsets here",
                           fix="drop heading=; the two-pose procedure fixes the facing")
    return _retarget(apply_offsets(rec, offsets, blend=blend), rig, heading=0.0, **kw)
