"""Root motion of an animation against a truth clip: the hips' path, foot skate, the floor.

Both sides are written in the reference frame R of :mod:`imurig.synth` (x the character's
forward, y left, z up; :func:`imurig.synth.facing_yaw`), the truth turned by the constant
rotation ``A`` the rotation evaluation found (:func:`imurig.evaluate.evaluate`) and scaled by
the leg-length ratio ``s = L_character / L_subject`` (``L`` hip joint to ankle joint in each
skeleton's T-pose, :func:`hip_to_ankle`): a character with longer legs takes longer steps
with the same rotations. The hip's height above the floor would add the ankle's height,
which makes no stride: on CMU walking it read the characters 4-7 % shorter-stepping than
they walk (a least-squares fit of the path's scale gives 0.93-0.99 with it, 1.00-1.05 hip to
ankle; ``docs/accuracy.md``).

* **Hips path error**: ``|h(t) - h(t0) - s A (h_truth(t) - h_truth(t0))|`` (3-D), its worst
  moment as a % of the distance the scaled truth's hips travel horizontally.
* **Foot skate**: the truth's stances per contact point of a foot (heel, ball; the point within
  :data:`STANCE_HEIGHT` leg lengths of its own low level and slower than
  :data:`STANCE_SPEED` leg lengths per second for at least :data:`STANCE_MIN_S`); for each,
  the animation's same point's horizontal slide, its farthest distance from where it was at
  the stance's first frame.
* **Floor**: the animation's lowest contact point against the character's floor, per frame
  (above > 0, below < 0). The truth's stances are found against each point's own low level
  (its height's 2nd percentile), so a clip whose feet touch down on other points than its
  T-pose suggests is judged on its stances all the same.

Lengths are in centimetres at the character's scale: its world units are taken as metres when
its leg is 0.5-1.5 long, centimetres when 50-150, else it is scaled to a 0.9 m leg (a toy- or
giant-sized rig: the report says so).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import frames as fr
from . import quat as Q
from .errors import ImuRigError
from .rootmotion import contact_points, foot_geometry
from .synth import REFERENCE_FRAME, facing_yaw

STANCE_HEIGHT = 0.03   # leg lengths above the truth's floor
STANCE_SPEED = 0.15    # leg lengths per second
STANCE_MIN_S = 0.1
HUMAN_LEG_M = 0.9


@dataclass(frozen=True)
class RootEvaluation:
    """Result of :func:`evaluate_root` (module docstring); lengths in cm at the character's
    scale (``scale_note`` how the character's units were read)."""

    path_error_pct: float          # worst moment, % of the distance travelled
    path_error_cm: np.ndarray      # (N,) per frame
    distance_cm: float
    leg_ratio: float
    skate_cm: np.ndarray           # (n_stances,) slide per truth stance
    stance_points: tuple[str, ...]  # the contact point of each stance
    stance_start_s: tuple[float, ...]  # and when it began (animation time)
    floor_cm: np.ndarray           # (N,) lowest contact point above the floor
    scale_note: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def skate_median_cm(self) -> float:
        return float(np.median(self.skate_cm)) if self.skate_cm.size else float("nan")

    @property
    def skate_max_cm(self) -> float:
        return float(self.skate_cm.max()) if self.skate_cm.size else float("nan")

    def on_floor_fraction(self, within_cm: float = 1.5) -> float:
        """Fraction of frames whose lowest contact point is within ``within_cm`` of the
        floor."""
        return float(np.mean(np.abs(self.floor_cm) <= within_cm))

    @property
    def deepest_cm(self) -> float:
        """How far below the floor the lowest point went (cm, >= 0)."""
        return float(max(0.0, -self.floor_cm.min()))

    def to_dict(self) -> dict:
        return {"path_error_pct": self.path_error_pct,
                "path_error_max_cm": float(self.path_error_cm.max()),
                "distance_cm": self.distance_cm, "leg_ratio": self.leg_ratio,
                "stances": int(self.skate_cm.size),
                "skate_median_cm": self.skate_median_cm, "skate_max_cm": self.skate_max_cm,
                "on_floor_1.5cm_fraction": self.on_floor_fraction(),
                "below_floor_max_cm": self.deepest_cm, "scale": self.scale_note,
                "notes": list(self.notes)}

    def lines(self) -> list[str]:
        return [f"hips path error {self.path_error_pct:.2f}% of {self.distance_cm:.0f} cm "
                f"travelled (worst moment; truth scaled by {self.leg_ratio:.3g})",
                f"foot skate over {self.skate_cm.size} stances: median "
                f"{self.skate_median_cm:.2f} cm, worst {self.skate_max_cm:.2f} cm",
                f"lowest foot within 1.5 cm of the floor on {100 * self.on_floor_fraction():.1f}%"
                f" of frames, at most {self.deepest_cm:.2f} cm below it",
                f"lengths in cm: {self.scale_note}"]


def cm_per_unit(leg: float) -> tuple[float, str]:
    """Centimetres per world unit of a character with leg length ``leg``, and how it was
    decided (module docstring)."""
    if 0.5 <= leg <= 1.5:
        return 100.0, "the character's units read as metres"
    if 50 <= leg <= 150:
        return 1.0, "the character's units read as centimetres"
    return 100.0 * HUMAN_LEG_M / leg, (f"the character (leg {leg:.3g} units) scaled to a "
                                       f"{HUMAN_LEG_M} m leg")


def hip_to_ankle(sk) -> float:
    """The leg length the path is scaled by: hip joint to ankle joint in the T-pose, the mean
    of both legs (world units). The thigh and shank make the stride; the ankle's height above
    the floor (a shoe, a thick sole) does not lengthen it."""
    p = sk.positions(sk.tpose_local())
    h = sk.humanoid
    return float(np.mean([np.linalg.norm(p[h[s + "UpperLeg"]] - p[h[s + "Foot"]])
                          for s in ("left", "right")]))


def _in_R(v_W: np.ndarray, sk) -> np.ndarray:
    v = fr.convert_vectors(v_W, sk.frame, REFERENCE_FRAME)
    return Q.rotate(Q.conj(facing_yaw(sk)), v)


def _world_points(anim, geo) -> np.ndarray:
    """The contact points (N, K, 3) in W with the animation's root translation."""
    sk = anim.skeleton
    P = contact_points(sk, geo, anim.local)
    rest = sk.root_parent_position + Q.rotate(sk.root_parent, sk.offsets[geo.root])
    moved = sk.root_parent_position + Q.rotate(sk.root_parent, anim.root_translation)
    return P + (moved - rest)[:, None]


def _runs(mask: np.ndarray, min_len: int) -> list[tuple[int, int]]:
    on = np.concatenate(([False], mask, [False])).astype(int)
    d = np.diff(on)
    return [(a, b) for a, b in zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0], strict=True)
            if b - a >= min_len]


def evaluate_root(anim, truth, *, alignment=None, offset: float = 0.0,
                  start: float | None = None) -> RootEvaluation:
    """Root motion of :class:`Animation` ``anim`` against ``truth`` (module docstring);
    ``alignment`` the constant rotation ``A`` (4,) in R (default identity), ``offset`` the
    animation time of the truth's time 0, ``start`` the animation time from which to compare
    (default the first common frame; a synthesised truth's T-pose lead moves the legs with
    the hips held, which no walk does: start at the clip, ``Synthesis.offset``)."""
    geo_a, geo_t = foot_geometry(anim.skeleton), foot_geometry(truth.skeleton)
    for g, who in ((geo_a, "animation"), (geo_t, "truth")):
        if isinstance(g, str):
            raise ImuRigError(f"the {who}'s root motion cannot be judged: {g}",
                              fix="compare root motion of humanoid rigs with legs and feet")
    if geo_a.labels != geo_t.labels:
        keep = [x for x in geo_a.labels if x in geo_t.labels]
    else:
        keep = list(geo_a.labels)
    ka = [geo_a.labels.index(x) for x in keep]
    kt = [geo_t.labels.index(x) for x in keep]
    t_truth = truth.times + offset
    sel = (anim.times >= t_truth[0] - 1e-9) & (anim.times <= t_truth[-1] + 1e-9)
    if start is not None:
        sel &= anim.times >= start - 1e-9
    if sel.sum() < 2:
        raise ImuRigError("the animation and the truth overlap by fewer than two frames",
                          fix="give the animation time of the truth's first frame with --offset")
    times = anim.times[sel]
    A = Q.identity() if alignment is None else np.asarray(alignment, float)
    s = hip_to_ankle(anim.skeleton) / hip_to_ankle(truth.skeleton)
    cm, note = cm_per_unit(geo_a.leg_length)
    hips_a = anim.positions()[sel][:, anim.skeleton.humanoid["hips"]]
    hips_t = truth.positions()[:, truth.skeleton.humanoid["hips"]]
    hips_t = np.stack([np.interp(times, t_truth, hips_t[:, k]) for k in range(3)], axis=-1)
    ha = _in_R(hips_a - hips_a[0], anim.skeleton)
    ht = s * Q.rotate(A, _in_R(hips_t - hips_t[0], truth.skeleton))
    err = np.linalg.norm(ha - ht, axis=-1) * cm
    dist = float(np.linalg.norm(np.diff(ht[:, :2], axis=0), axis=-1).sum()) * cm
    notes = []
    if dist <= 0:
        notes.append("the truth's hips do not travel: the path error is left at 0 %")
    pct = float(100.0 * err.max() / dist) if dist > 0 else 0.0
    # foot skate over the truth's stances
    Pt = _world_points(truth, geo_t)[:, kt]
    Pt = np.stack([np.stack([np.interp(times, t_truth, Pt[:, k, c]) for c in range(3)], -1)
                   for k in range(len(kt))], axis=1)
    Pa = _world_points(anim, geo_a)[sel][:, ka]
    up_t, up_a = geo_t.up, geo_a.up
    ht_pts = Pt @ up_t
    # each point's own low level: a clip's feet need not touch its floor at their T-pose
    # points (a foot that rests on its toes, a skeleton whose ankles sit lower)
    floor_t = np.percentile(ht_pts, 2, axis=0)
    vel = np.diff(Pt, axis=0)
    vel = vel - (vel @ up_t)[..., None] * up_t
    speed = np.linalg.norm(vel, axis=-1) / np.diff(times)[:, None]
    speed = np.concatenate((speed[:1], speed))
    rate = (times.size - 1) / (times[-1] - times[0])
    planted = (ht_pts - floor_t < STANCE_HEIGHT * geo_t.leg_length) \
        & (speed < STANCE_SPEED * geo_t.leg_length)
    skates, labels, starts = [], [], []
    Pa_h = Pa - (Pa @ up_a)[..., None] * up_a
    for k, label in enumerate(keep):
        if not geo_a.on_foot[ka[k]]:  # skate is the feet's: a walk's knee is slow at its lowest
            continue
        for a, b in _runs(planted[:, k], max(2, int(round(STANCE_MIN_S * rate)))):
            slide = np.linalg.norm(Pa_h[a:b, k] - Pa_h[a, k], axis=-1).max()
            skates.append(float(slide) * cm)
            labels.append(label)
            starts.append(float(times[a]))
    floor_cm = ((Pa @ up_a).min(axis=1) - geo_a.floor) * cm
    return RootEvaluation(path_error_pct=pct, path_error_cm=err, distance_cm=dist,
                          leg_ratio=float(s), skate_cm=np.array(skates),
                          stance_points=tuple(labels), stance_start_s=tuple(starts),
                          floor_cm=floor_cm, scale_note=note,
                          notes=tuple(notes))
