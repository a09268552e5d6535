"""Error of an animation against a ground truth, per humanoid bone.

Both sides are reduced to the rig-independent truth of :mod:`imurig.synth`: for each
canonical bone ``D_R(t) = Y_f* ⊗ C_RW(q_WJ(t) ⊗ q_WJ(T)*) ⊗ Y_f`` (N, B, 4), the world
rotation relative to the skeleton's canonical T-pose (:meth:`Skeleton.tpose_world`), written
in the reference frame R (x forward, y left, z up) with the character's own forward on +x
(:func:`imurig.synth.world_deltas`). Bones are matched by canonical name, so the truth may
be a CMU BVH and the animation a Mixamo GLB.

If the two worlds differ by a constant rotation ``A`` (``v_anim = A v_truth``, a heading
error, a tilted earth frame), the animation's motions are the truth's conjugated by it:
``D_anim = A ⊗ D_truth ⊗ A*``. Conjugation keeps ``w`` and rotates the vector part, so with
both written ``w >= 0`` the best ``A`` solves Wahba's problem on the vector parts,
``min Σ w_b |v_anim - R_A v_truth|²`` (Kabsch/SVD; ``align="yaw"`` restricts it to a
rotation about up, ``"none"`` skips it). The fit is iteratively reweighted per bone
(``w_b = 1 / mean squared residual``) so bones that do not match at all (those without a
sensor, which follow their parent) do not pull it. The per-frame error of a bone is then
``angle(D_anim ⊗ (A ⊗ D_truth ⊗ A*)*)``; ``A``'s twist about up is the heading error
(counter-clockwise seen from above, degrees).

The truth is resampled to the animation's times by slerp (``offset``: the animation time of
the truth's time 0); animation frames outside the truth's time range are left out.

``tpose_mismatch_deg`` is a different, static check: the angle between each limb segment's
direction (upper arm, forearm, thigh, shank: joint to the next joint) in the two skeletons'
T-poses, in the same frame.
The rotation error measures motion *relative to* each T-pose and is blind to a rig or clip
whose "T-pose" is really an A-pose, arms down or lying down; this shows it.

An IMU's own orientation against a reference system (Vicon, an optical tracker): the constant
rotations between the two earth frames and the sensor and marker frames
(:func:`estimate_constant_rotations`), and the time offset between the two streams
(:func:`estimate_time_offset`), both from the data, as reference-system evaluations do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import frames as fr
from . import quat as Q
from .animation import sample_rotations
from .errors import ImuRigError
from .io.atomic import atomic_path
from .synth import REFERENCE_FRAME, facing_yaw, world_deltas

ALIGN_MODES = ("full", "yaw", "none")
_Z = np.array([0.0, 0.0, 1.0])


@dataclass
class Evaluation:
    """Per-bone angular error of an animation against the truth (module docstring).

    ``times`` (N,) the animation's seconds compared; ``bones`` B canonical names;
    ``error_deg`` (N, B); ``alignment`` (4,) ``A`` in R (animation world <- truth world);
    ``heading_error_deg`` its twist about up; ``fit_weights`` B relative weights of the fit;
    ``tpose_mismatch_deg`` bone -> degrees (segment direction, T-pose vs T-pose);
    ``notes`` what was done (resampling, frames left out); ``bone_set`` which bones were
    compared: ``"driven"`` (those the animation's sensors drove), ``"all"`` (every bone both
    skeletons have) or ``"given"``.
    """

    times: np.ndarray
    bones: list[str]
    error_deg: np.ndarray
    alignment: np.ndarray
    heading_error_deg: float
    align: str = "full"
    fit_weights: np.ndarray | None = None
    tpose_mismatch_deg: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    bone_set: str = "given"

    @property
    def rms_deg(self) -> np.ndarray:
        """(B,) root mean square error over time."""
        return np.sqrt(np.mean(self.error_deg ** 2, axis=0))

    @property
    def p95_deg(self) -> np.ndarray:
        """(B,) 95th percentile over time."""
        return np.percentile(self.error_deg, 95, axis=0)

    @property
    def max_deg(self) -> np.ndarray:
        """(B,) maximum over time."""
        return self.error_deg.max(axis=0)

    @property
    def alignment_angle_deg(self) -> float:
        return float(np.rad2deg(Q.angle(self.alignment)))

    def per_bone(self) -> dict[str, dict[str, float]]:
        """bone -> {rms_deg, p95_deg, max_deg[, tpose_mismatch_deg]}."""
        out = {}
        for k, b in enumerate(self.bones):
            out[b] = {"rms_deg": float(self.rms_deg[k]), "p95_deg": float(self.p95_deg[k]),
                      "max_deg": float(self.max_deg[k])}
            if b in self.tpose_mismatch_deg:
                out[b]["tpose_mismatch_deg"] = self.tpose_mismatch_deg[b]
        return out

    def to_dict(self) -> dict:
        """Plain data for ``--json``."""
        rv = Q.to_rotvec(self.alignment)
        ang = float(np.linalg.norm(rv))
        return {
            "frames": int(self.times.size),
            "time_range_s": [float(self.times[0]), float(self.times[-1])] if self.times.size
            else [],
            "align": self.align,
            "bone_set": self.bone_set,
            "alignment": {"quaternion_wxyz": Q.positive_w(self.alignment).tolist(),
                          "angle_deg": float(np.rad2deg(ang)),
                          "axis_R": (rv / ang).tolist() if ang > 0 else [0.0, 0.0, 1.0],
                          "frame": "R: x forward (the character's), y left, z up",
                          "heading_error_deg": self.heading_error_deg},
            "bones": self.per_bone(),
            "overall": {"rms_deg": float(np.sqrt(np.mean(self.error_deg ** 2))),
                        "max_deg": float(self.error_deg.max()) if self.error_deg.size
                        else 0.0},
            "notes": list(self.notes),
        }

    def table(self) -> str:
        """A plain-text table, one line per bone."""
        lines = [f"{'bone':15s} {'rms°':>10s} {'p95°':>10s} {'max°':>10s} {'T-pose Δdir°':>13s}"]
        for b, r in self.per_bone().items():
            mm = r.get("tpose_mismatch_deg")
            lines.append(f"{b:15s} {r['rms_deg']:10.4g} {r['p95_deg']:10.4g} "
                         f"{r['max_deg']:10.4g} {'' if mm is None else f'{mm:13.1f}'}")
        return "\n".join(lines)


def _yaw_deg(q) -> float:
    """Twist of ``q`` about R's up (z), degrees in [-180, 180)."""
    return float(np.rad2deg(Q.twist_angle(q, np.array([0.0, 0.0, 1.0]))))


def _kabsch(Bm: np.ndarray, mode: str) -> np.ndarray:
    """Rotation matrix R maximising tr(Rᵀ B) (mode full) or about z only (mode yaw)."""
    if mode == "none":
        return np.eye(3)
    scale = np.abs(Bm).sum()
    if not scale > 0:
        return np.eye(3)
    if mode == "yaw":
        psi = np.arctan2(Bm[1, 0] - Bm[0, 1], Bm[0, 0] + Bm[1, 1])
        c, s = np.cos(psi), np.sin(psi)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    # a whisker of identity decides directions the data leave free (e.g. one motion axis)
    U, _, Vt = np.linalg.svd(Bm + 1e-12 * scale * np.eye(3))
    d = np.sign(np.linalg.det(U @ Vt))
    return U @ np.diag([1.0, 1.0, d]) @ Vt


def fit_alignment(d_anim, d_truth, *, align: str = "full", fit=None,
                  iterations: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best constant ``A`` (4,) with ``d_anim ≈ A ⊗ d_truth ⊗ A*`` for (N, B, 4) arrays in R.

    ``fit`` (B,) bool selects the bones the fit may use (default all). Returns ``A``, the
    per-frame error (N, B) in radians, and the final relative bone weights (B,).
    """
    if align not in ALIGN_MODES:
        raise ImuRigError(f"unknown alignment {align!r}", expected=" or ".join(ALIGN_MODES),
                          fix="use --align full, yaw or none")
    da = Q.positive_w(np.asarray(d_anim, float))
    dt = Q.positive_w(np.asarray(d_truth, float))
    B = da.shape[1]
    use = np.ones(B, bool) if fit is None else np.asarray(fit, bool)
    w = use.astype(float)
    A = Q.identity()
    for _ in range(max(1, iterations) if align != "none" else 1):
        pred = Q.mul(Q.mul(A, dt), Q.conj(A))
        sgn = np.where(np.sum(da * pred, axis=-1) < 0, -1.0, 1.0)  # q/-q near 180°
        va = da[..., 1:] * sgn[..., None]
        Bm = np.einsum("b,nbi,nbj->ij", w, va, dt[..., 1:])
        A = Q.from_matrix(_kabsch(Bm, align))
        err = Q.angle_between(da, Q.mul(Q.mul(A, dt), Q.conj(A)))
        ms = np.mean(err ** 2, axis=0)
        w = np.where(use, 1.0 / np.maximum(ms, 1e-24), 0.0)
        if w.max() > 0:
            w = w / w.max()
    err = Q.angle_between(da, Q.mul(Q.mul(A, dt), Q.conj(A)))
    return A, err, w


def compare(times, d_anim, d_truth, bones, *, align: str = "full", fit_bones=None,
            notes=None) -> Evaluation:
    """:class:`Evaluation` of ``d_anim`` against ``d_truth``, both ``D_R`` (N, B, 4) at
    ``times`` (N,) for canonical ``bones`` (B); ``fit_bones`` limits the alignment fit."""
    bones = list(bones)
    fit = None if fit_bones is None else np.array([b in set(fit_bones) for b in bones])
    if fit is not None and not fit.any():
        raise ImuRigError("none of the fit bones is compared", expected="some of "
                          + ", ".join(bones), fix="name bones both animations have")
    A, err, w = fit_alignment(d_anim, d_truth, align=align, fit=fit)
    return Evaluation(times=np.asarray(times, float), bones=bones, error_deg=np.rad2deg(err),
                      alignment=Q.positive_w(A), heading_error_deg=_yaw_deg(A), align=align,
                      fit_weights=w, notes=list(notes or []))


def common_bones(a, b) -> list[str]:
    """Canonical bones both skeletons have, in :data:`imurig.humanoid.BONES` order."""
    from .humanoid import BONES

    return [x for x in BONES if x in a.humanoid and x in b.humanoid]


#: Segments whose direction a T-pose fixes (arms horizontal, legs down), with the child
#: bone whose joint ends them.
LIMBS = {f"{s}{a}": f"{s}{b}" for s in ("left", "right")
         for a, b in (("UpperArm", "LowerArm"), ("LowerArm", "Hand"),
                      ("UpperLeg", "LowerLeg"), ("LowerLeg", "Foot"))}


def tpose_directions(skeleton, bones) -> dict[str, np.ndarray]:
    """Unit direction (3,) in R (character forward = +x) of each limb segment (:data:`LIMBS`,
    joint to the child's joint) among ``bones`` in the skeleton's canonical T-pose. Where the
    end joint does not hang below the segment (RobotExpressive's IK feet are children of the
    root) the segment's end site is used, or, without one, it is left out."""
    sk = skeleton
    pos_W = sk.positions(sk.tpose_local())
    world_W = sk.tpose_world()
    Y = Q.conj(facing_yaw(sk))
    out = {}
    for b in bones:
        c = LIMBS.get(b)
        if c is None or c not in sk.humanoid or b not in sk.humanoid:
            continue
        j = sk.humanoid[b]
        k = sk.humanoid[c]
        while k >= 0 and k != j:
            k = sk.parents[k]
        if k >= 0:
            d_W = pos_W[sk.humanoid[c]] - pos_W[j]
        elif j in sk.end_sites and not sk.children(j):
            d_W = Q.rotate(world_W[j], sk.end_sites[j])
        else:
            continue
        d = fr.convert_vectors(d_W, sk.frame, REFERENCE_FRAME)
        if np.linalg.norm(d) > 1e-9:
            out[b] = Q.rotate(Y, d / np.linalg.norm(d))
    return out


def tpose_mismatch(anim_skeleton, truth_skeleton, bones, A=None) -> dict[str, float]:
    """bone -> angle (degrees) between the segment's T-pose direction in the animation's
    skeleton and in the truth's (turned by ``A``): 0 when both T-poses agree."""
    da = tpose_directions(anim_skeleton, bones)
    dt = tpose_directions(truth_skeleton, bones)
    A = Q.identity() if A is None else A
    out = {}
    for b in da:
        if b in dt:
            c = np.clip(np.dot(da[b], Q.rotate(A, dt[b])), -1.0, 1.0)
            out[b] = float(np.rad2deg(np.arccos(c)))
    return out


def evaluate(anim, truth, *, bones=None, fit_bones=None, align: str = "full",
             offset: float = 0.0) -> Evaluation:
    """Evaluate :class:`Animation` ``anim`` against :class:`Animation` ``truth``.

    ``bones`` the canonical bones to compare: by default those the animation's sensors drove
    (:attr:`Animation.driven_bones`; a bone without a sensor only follows one, and its error
    says more about the rig than about the mapping), else, or with ``"all"``, every bone both
    have; ``fit_bones`` those the alignment may use (default: ``bones``, reweighted);
    ``offset`` the animation time at which the truth's time 0 falls. The truth is slerped to
    the animation's times.
    """
    have = common_bones(anim.skeleton, truth.skeleton)
    driven = anim.driven_bones if bones is None else None
    bone_set = "given"
    if (isinstance(bones, str) and bones == "all") or (bones is None and driven is None):
        bones, bone_set = have, "all"
    elif bones is None:
        bones, bone_set = [b for b in have if b in driven], "driven"
        if not bones:
            raise ImuRigError("none of the bones the animation's sensors drove ("
                              + ", ".join(driven) + ") is in the truth",
                              expected="some of " + ", ".join(have),
                              fix="compare other bones with --bones (or --bones all)")
    else:
        lack = [b for b in bones if b not in have]
        if lack:
            raise ImuRigError("bone(s) " + ", ".join(lack) + " not in both animations",
                              expected="some of " + ", ".join(have),
                              fix="compare bones both skeletons have (`imurig info`)")
        bones = list(bones)
    if not bones:
        raise ImuRigError("the animation and the truth share no humanoid bone",
                          expected="two humanoid skeletons",
                          fix="check both files' bone maps with `imurig info`")
    t_truth = truth.times + offset
    sel = (anim.times >= t_truth[0] - 1e-9) & (anim.times <= t_truth[-1] + 1e-9)
    notes = []
    if not sel.any():
        raise ImuRigError(
            f"the animation ({anim.times[0]:.3f}..{anim.times[-1]:.3f} s) and the truth "
            f"({t_truth[0]:.3f}..{t_truth[-1]:.3f} s with offset {offset:g}) do not overlap",
            fix="give the animation time of the truth's first frame with --offset")
    if not sel.all():
        notes.append(f"{int((~sel).sum())} of {sel.size} animation frames lie outside the "
                     "truth's time range and are left out")
    times = anim.times[sel]
    d_anim = world_deltas(anim, bones)[sel]
    d_truth_src = world_deltas(truth, bones)
    same = t_truth.size == times.size and np.allclose(t_truth, times, rtol=0, atol=1e-6)
    if same:
        d_truth = d_truth_src
        notes.append("truth and animation share their frame times: no resampling")
    else:
        d_truth = sample_rotations(t_truth, d_truth_src, times)
        notes.append(f"truth resampled by slerp from {t_truth.size} frames "
                     f"({truth.fps:.4g} Hz) to the animation's {times.size} frames "
                     f"({anim.fps:.4g} Hz)")
    ev = compare(times, d_anim, d_truth, bones, align=align, fit_bones=fit_bones, notes=notes)
    ev.bone_set = bone_set
    ev.tpose_mismatch_deg = tpose_mismatch(anim.skeleton, truth.skeleton, bones, ev.alignment)
    return ev


def _csv_frame(path: Path) -> str | None:
    with open(path, encoding="utf-8") as f:
        for line in f:
            s = line.strip()
            if not s.startswith("#"):
                return None
            key, sep, value = s[1:].partition(":")
            if sep and key.strip().lower() == "frame":
                return value.strip()
    return None


def load_animation(path, *, rig=None, animation=-1):
    """An :class:`Animation` from a .bvh, .glb/.gltf/.vrm or (with ``rig``) a retarget .csv,
    its skeleton T-pose-normalised as :func:`imurig.rigs.load_rig` does it.

    ``rig`` a rig spec for :func:`imurig.rigs.load_rig` (needed for CSV; for glTF, which rig
    to read the animation onto, default the file's own); ``animation`` the glTF clip.
    """
    from .synth import load_clip

    path = Path(path)
    if path.suffix.lower() != ".csv":
        return load_clip(path, animation=animation, rig=rig)
    if not path.exists():
        raise ImuRigError("animation file not found", file=path, fix="check the path")
    if rig is None:
        raise ImuRigError("a CSV animation needs the rig it was made for", file=path,
                          fix="pass --rig RIG (the one given to imurig retarget)")
    from .io.csv import read_animation_csv
    from .rigs import load_rig
    sk = load_rig(rig)
    frame = _csv_frame(path)
    if frame:
        sk = sk.in_frame(frame)
    return read_animation_csv(path, sk)


def error_figure(ev: Evaluation, *, title: str | None = None):
    """The figure of :func:`plot_errors` (a matplotlib ``Figure``, Agg canvas): error over time
    per bone, the legend right of the axes, the title wrapped to fit the figure's width."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ImuRigError("plotting needs matplotlib, which is not installed",
                          fix="pip install 'imurig[plot]' (or pip install matplotlib)") from None
    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=90)
    order = np.argsort(-ev.rms_deg)
    cmap = plt.get_cmap("tab20")
    for i, k in enumerate(order):
        ax.plot(ev.times, ev.error_deg[:, k], lw=0.9, color=cmap(i % 20),
                label=f"{ev.bones[k]} ({ev.rms_deg[k]:.3g}° rms)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angular error (°)")
    compared = {"driven": "the bones the sensors drove", "all": "every bone both have"}
    text = title or (f"error per bone ({compared.get(ev.bone_set, 'the bones given')}) after "
                     f"removing a {ev.alignment_angle_deg:.3g}° constant rotation (heading "
                     f"{ev.heading_error_deg:+.3g}°)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    _fit_title(fig, ax, text)
    return fig


def _fit_title(fig, ax, text: str) -> None:
    """Set ``text`` as the axes title, wrapped onto more lines until it fits the figure (the
    legend beside the axes leaves them narrow), then lay the figure out again."""
    import textwrap

    width = len(text)
    while True:
        t = ax.set_title("\n".join(textwrap.wrap(text, width)), fontsize=10)
        fig.tight_layout()
        box = t.get_window_extent(fig.canvas.get_renderer())
        if (box.x0 >= 0 and box.x1 <= fig.bbox.width) or width <= 20:
            return
        cx = 0.5 * (box.x0 + box.x1)  # centred over the axes: room on both sides of cx
        room = 2.0 * min(cx, fig.bbox.width - cx)
        width = max(20, min(width - 1, int(width * room / box.width * 0.95)))


def plot_errors(ev: Evaluation, path, *, title: str | None = None) -> Path:
    """:func:`error_figure` written as a PNG, atomically; needs matplotlib (``imurig[plot]``)."""
    fig = error_figure(ev, title=title)  # first: it says when matplotlib is missing
    import matplotlib.pyplot as plt

    path = Path(path)
    with atomic_path(path) as part:  # the temporary name ends in path's: matplotlib's format
        fig.savefig(part, bbox_inches="tight")  # the legend beside the axes is kept whole
    plt.close(fig)
    return path


# --------------------------------------------------------------------------------------------
# comparing an IMU's orientation with a reference system (Vicon, optical)


def estimate_constant_rotations(q_est, q_ref, mask=None, *, iterations: int = 200,
                                tol: float = 1e-12):
    """The constant rotations ``E`` and ``B`` (each (4,)) with ``q_ref ≈ E ⊗ q_est ⊗ B``.

    ``q_est`` (N, 4) an IMU's orientation (sensor S -> earth G), ``q_ref`` (N, 4) a reference
    system's (marker body M -> its world V, or relative to its start pose); ``E`` = ``q_VG``
    relates the two earth frames, ``B`` = ``q_SM`` the sensor and marker frames. Estimated from
    the data as reference-system evaluations do (e.g. BROAD's): alternately ``E`` the rotation
    mean of ``q_ref ⊗ B* ⊗ q_est*`` and ``B`` that of ``q_est* ⊗ E* ⊗ q_ref``
    (:func:`imurig.quat.mean`, chordal least squares) until neither changes by more than
    ``tol``, starting from ``B = identity``. ``mask`` (N,) restricts the samples (NaN rows are
    skipped). Returns ``(E, B, iterations used)``.
    """
    a = Q.asquat(q_est)
    r = Q.asquat(q_ref)
    sel = np.all(np.isfinite(a), axis=-1) & np.all(np.isfinite(r), axis=-1)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    if sel.sum() < 3:
        raise ImuRigError("fewer than three samples to align the estimate with the reference",
                          fix="check that both have valid samples at the same times")
    a, r = a[sel], r[sel]
    B = Q.IDENTITY.copy()
    E = Q.IDENTITY.copy()
    it = 0
    while it < iterations:
        it += 1
        E_new = Q.mean(Q.mul(Q.mul(r, Q.conj(B)[None]), Q.conj(a)), axis=0)
        B_new = Q.mean(Q.mul(Q.mul(Q.conj(a), Q.conj(E_new)[None]), r), axis=0)
        change = max(float(Q.angle_between(E, E_new)), float(Q.angle_between(B, B_new)))
        E, B = E_new, B_new
        if change < tol:
            break
    return E, B, it


@dataclass(frozen=True)
class TimeOffset:
    """Result of :func:`estimate_time_offset`: ``offset_s`` (the IMU stream lags the
    reference by this much), the peak ``score`` (1 = the angular rates agree exactly up to a
    constant rotation), and the whole curve (``lags_s`` (K,), ``scores`` (K,)) to check that
    the peak is unique."""

    offset_s: float
    score: float
    lags_s: np.ndarray
    scores: np.ndarray
    n_samples: int


def _reference_rates(times, q, masked):
    """Body angular rate (M-1, 3) rad/s of ``q`` (M, 4) between consecutive rows, at the
    midpoint times; pairs with a NaN or ``masked`` row are dropped."""
    ok = np.all(np.isfinite(q), axis=-1) & ~masked
    i = np.nonzero(ok[:-1] & ok[1:])[0]
    w = Q.body_rates(np.where(ok[:, None], q, Q.IDENTITY), np.diff(times))  # bad rows: dropped
    return 0.5 * (times[i] + times[i + 1]), w[i]


def estimate_time_offset(times_imu, gyr, times_ref, q_ref, *, max_offset_s: float = 0.2,
                         step_s: float = 0.001, mask_ref=None) -> TimeOffset:
    """The time offset between an IMU stream and a reference orientation, from the data.

    ``times_imu`` (N,) s and ``gyr`` (N, 3) the gyroscope (rad/s, sensor axes S, bias
    subtracted or not: a bias of a few °/s does not move the peak); ``times_ref`` (M,) s and
    ``q_ref`` (M, 4) w-first the reference orientation of the same body (marker frame M ->
    any fixed frame). Several sensors on one clock: ``gyr`` (N, S, 3) and ``q_ref``
    (M, S, 4), one common offset. NaN rows are skipped; ``mask_ref`` (M,) or (M, S) True
    leaves reference rows out (e.g. :func:`imurig.io.repoimu.reference_gaps`).

    The reference's body rate ``ω_M`` comes from consecutive rows (``2 log(q_i* ⊗ q_i+1) /
    Δt``, at the midpoints); the gyroscope measures ``ω_S = R_SM ω_M`` with an unknown
    constant sensor -> marker rotation. For each candidate lag ``L`` (every ``step_s`` in
    ``±max_offset_s``) the gyroscope is interpolated linearly at ``t + L`` and the best
    rotation between the two vector series is fitted (Wahba/Kabsch: the nuclear norm of
    ``Σ ω_S(t + L) ω_M(t)ᵀ``, reflection excluded); the score is that fit's correlation,
    ``Σ‖H‖* / Σ √(Σ|ω_S|² Σ|ω_M|²)``, 1 when the series agree up to the rotation. Using
    the vectors rather than the speed ``|ω|`` keeps the sign of a swing, so the peak is
    sharp. The peak is refined by a parabola through its neighbours.

    ``offset_s`` > 0: the IMU lags, an event at reference time ``τ`` appears in the IMU
    stream at ``τ + offset_s``: the IMU at ``t + offset_s`` compares with the reference at
    ``t`` (IMU times minus ``offset_s`` are on the reference clock).
    """
    ti = np.asarray(times_imu, float)
    tr = np.asarray(times_ref, float)
    g = np.asarray(gyr, float)
    q = np.asarray(q_ref, float)
    if g.ndim == 2:
        g, q = g[:, None], q[:, None]
    if g.ndim != 3 or g.shape[-1] != 3 or q.shape[-1] != 4 or q.ndim != 3 \
            or g.shape[0] != ti.size or q.shape[0] != tr.size or g.shape[1] != q.shape[1]:
        raise ImuRigError(f"shapes do not match: times_imu {ti.shape}, gyr {g.shape}, "
                          f"times_ref {tr.shape}, q_ref {q.shape}",
                          expected="gyr (N, 3) or (N, S, 3) at times_imu (N,); q_ref (M, 4) "
                                   "or (M, S, 4) at times_ref (M,)",
                          fix="pass one gyroscope per reference body, each with its times")
    if not (max_offset_s > 0 and 0 < step_s <= max_offset_s):
        raise ImuRigError(f"max_offset_s={max_offset_s!r}, step_s={step_s!r}: need "
                          "0 < step_s <= max_offset_s", fix="e.g. max_offset_s=0.2, "
                                                           "step_s=0.001")
    S = g.shape[1]
    m = np.zeros(q.shape[:2], bool) if mask_ref is None else np.asarray(mask_ref, bool)
    if m.ndim == 1:
        m = np.repeat(m[:, None], S, axis=1)
    lags = np.arange(-max_offset_s, max_offset_s + 0.5 * step_s, step_s)
    series = []
    for s in range(S):
        ok = np.all(np.isfinite(g[:, s]), axis=-1)
        tm, w = _reference_rates(tr, q[:, s], m[:, s])
        if ok.sum() < 2:
            continue
        t_imu, g_s = ti[ok], g[ok, s]
        keep = (tm - max_offset_s >= t_imu[0]) & (tm + max_offset_s <= t_imu[-1])
        if keep.sum() >= 10:
            series.append((t_imu, g_s, tm[keep], w[keep]))
    if not series:
        raise ImuRigError("fewer than ten reference rates overlap the gyroscope by more "
                          f"than ±{max_offset_s} s", fix="check that the two streams cover "
                          "the same motion, or give a smaller max_offset_s")
    scores = np.zeros(lags.size)
    for k, L in enumerate(lags):
        num = den = 0.0
        for t_imu, g_s, tm, w in series:
            x = np.stack([np.interp(tm + L, t_imu, g_s[:, c]) for c in range(3)], axis=-1)
            U, sv, Vt = np.linalg.svd(x.T @ w)
            num += sv[0] + sv[1] + np.sign(np.linalg.det(U @ Vt)) * sv[2]
            den += np.sqrt(np.sum(x * x) * np.sum(w * w))
        scores[k] = num / den if den > 0 else 0.0
    i = int(np.argmax(scores))
    if i in (0, lags.size - 1):
        raise ImuRigError(f"the best time offset is at the edge of the search "
                          f"({lags[i]:+.3f} s): the true one may lie outside ±{max_offset_s} s",
                          fix="give a larger max_offset_s")
    off = float(lags[i])
    c0, c1, c2 = scores[i - 1:i + 2]  # the peak is inside the search (checked above)
    curv = c0 - 2 * c1 + c2
    if curv < 0:
        off += float(0.5 * (c0 - c2) / curv * step_s)
    return TimeOffset(offset_s=off, score=float(scores[i]), lags_s=lags, scores=scores,
                      n_samples=int(sum(s[2].size for s in series)))
