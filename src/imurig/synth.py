"""Synthetic recordings with a known answer: virtual sensors strapped on a motion.

Truth is each segment's world rotation relative to the T-pose, ``D_R(t)`` (N, 4), written in
the body-centred reference frame ``R`` (x forward, y left, z up; see :mod:`imurig.frames`) of
a subject who faces forward. For a motion clip (an :class:`Animation`, e.g. a BVH) it is
:func:`world_deltas`: ``D_W(t) = q_WJ(t) ⊗ q_WJ(T)*`` with ``q_WJ(T)`` the clip skeleton's
canonical T-pose (:meth:`Skeleton.tpose_world`), converted from the clip's frame ``W`` into
``R`` and turned about up so that the clip's own forward (:meth:`Skeleton.facing`) is ``+x``.

A virtual sensor on that segment, for a subject facing compass azimuth ``h`` (clockwise from
north seen from above) in earth frame ``G`` and strapped on with the constant rotation ``M``,
reads

    ``q_GS(t) = C_GR(Y_h ⊗ D_R(t) ⊗ Y_h*) ⊗ q_GB(T) ⊗ M = q_GR ⊗ Y_h ⊗ D_R(t) ⊗ M``

(``C_GR`` the basis change of :func:`frames.convert_quat`, ``q_GR`` the rotation whose matrix is
``C_GR`` (earth frames are right-handed), ``Y_h`` the yaw by ``-h`` about up;
``q_GB(T) = q_GR ⊗ Y_h`` the segment frame at the T-pose: x forward, y left, z up for the
subject facing ``h``). ``M`` uniformly random (``mounting="random"``) or identity
(``"aligned"``: every sensor's +x points forward at the T-pose, so the mapper's default heading
``pelvis:+x`` works).
:func:`virtual_recording` (the seed paper's demo) keeps the older form without ``q_GB(T)``;
with random mountings the two are the same distribution.

Error models (:func:`synthesize`), applied in this order:

* heading drift: ``q_GS <- Z(±r·t) ⊗ q_GS``, a rotation about the earth's up axis at ``r``
  °/min, sign random per sensor (a magnetometer-free heading wandering off);
* drift: ``q_GS <- A_k(r·t) ⊗ q_GS``, a rotation about a random axis ``A_k`` per sensor at
  ``r`` °/min (the linear drift a residual gyro bias leaves after fusion);
* white orientation noise: ``q_GS <- q_GS ⊗ exp(n)``, ``n`` a rotation vector with
  independent per-axis ``σ = X/√3``, so the RMS noise angle ``sqrt(E|n|²)`` is ``X`` degrees
  (the mean angle is ``X·sqrt(8/(3π)) ≈ 0.92 X``);
* dropouts: samples missing (NaN) with probability about ``P``, in bursts of geometric length
  with mean ``L`` samples (``L = 1``: single samples); a sensor's first sample is kept.

Clips that do not start in the T-pose get one prepended (:func:`with_tpose_lead`): ``S``
seconds still, then an eased slerp of every joint's local rotation into the clip's first
frame, so the subject "stands in a T-pose, then moves" as the mapper expects.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from .errors import ImuRigError
from .recording import Recording
from .reports import ReadReport

#: The frame whose axes are the reference frame R's (x forward, y left, z up).
REFERENCE_FRAME = "xsens-nwu"
PAPER_SENSORS = ("hips", "rightUpperArm", "rightLowerArm", "rightHand")
#: The 17 segments of an Xsens MVN suit (pelvis, T8, head, shoulders, upper arms, forearms,
#: hands, upper legs, lower legs, feet) as canonical bones; T8 is ``upperChest``.
FULL_SENSORS = ("hips", "upperChest", "head",
                "leftShoulder", "leftUpperArm", "leftLowerArm", "leftHand",
                "rightShoulder", "rightUpperArm", "rightLowerArm", "rightHand",
                "leftUpperLeg", "leftLowerLeg", "leftFoot",
                "rightUpperLeg", "rightLowerLeg", "rightFoot")
# where a clip lacks a bone, the sensor goes on the nearest one that carries it
_FALLBACK = {"upperChest": ("chest", "spine"), "chest": ("upperChest", "spine")}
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
                     report=ReadReport(format="synthetic",
                                       frame_source=f"synthesised in {F.name}",
                                       synthesis={"heading_deg": heading_deg}))


def expected_world_delta(truth_R: np.ndarray, frame: str, facing: np.ndarray) -> np.ndarray:
    """What a correct mapper produces for ``truth_R`` (N, 4) on a rig in ``frame`` facing
    ``facing``: ``Δ_W = Y ⊗ C_WR(D_R) ⊗ Y*`` with ``Y`` the yaw from the frame's forward to the
    rig's facing."""
    F = fr.get(frame)
    D_W = fr.convert_quat_by(truth_R, F.C_FR)
    Y = Q.from_axis_angle(F.up, V.yaw_between(F.forward, facing, F.up))
    return Q.mul(Q.mul(Y, D_W), Q.conj(Y))


# --------------------------------------------------------------------------------------------
# clips
# --------------------------------------------------------------------------------------------
def load_clip(path, *, animation=-1, rig=None):
    """A motion clip (.bvh, a .glb/.gltf/.vrm animation or a .vrma) as an :class:`Animation` whose
    skeleton carries the rig loader's T-pose normalisation (:func:`imurig.rigs.load_rig`:
    ``tpose_correction``, e.g. frame 0 as the reference of a Bandai clip lying along +x).

    ``animation`` picks the glTF clip; ``rig`` (a spec for ``load_rig``) reads a glTF
    animation onto another rig. Raises :class:`ImuRigError` for a missing or unknown file.
    """
    from .rigs import load_rig

    path = Path(path)
    if not path.exists():
        raise ImuRigError("motion file not found", file=path, fix="check the path")
    ext = path.suffix.lower()
    if ext == ".bvh":
        from .io.bvh import read_bvh
        anim = read_bvh(path)
        sk = load_rig(path, require_humanoid=False) if rig is None else load_rig(rig)
        if sk.names != anim.skeleton.names:
            raise ImuRigError("the rig does not have the BVH file's joints", file=path,
                              fix="read the BVH file without --rig")
        return replace(anim, skeleton=sk) if rig is None else _bvh_onto_rig(anim, sk)
    if ext in (".glb", ".gltf", ".vrm"):
        from .io.gltf import read_gltf_animation
        sk = load_rig(path if rig is None else rig, require_humanoid=False)
        return read_gltf_animation(path, rig=sk, animation=animation)
    if ext == ".vrma":  # a VRM Animation: its own skeleton (a T-pose) and its first clip
        from .io.vrma import read_vrma
        return read_vrma(path, rig=load_rig(path, require_humanoid=False))
    raise ImuRigError(f"cannot read a motion from {path.name}", file=path,
                      expected=".bvh, .glb, .gltf, .vrm or .vrma",
                      fix="give a BVH or glTF motion file")


def _bvh_onto_rig(anim, sk):
    """A BVH's motion posed on the rig ``sk`` with the same joints. The file's channels are
    each bone's world motion since an axis-aligned rest (:func:`imurig.io.bvh.write_bvh`), not
    the rig's local rotations (a glTF rig has rest rotations of its own, and its own frame):
    ``q_WJ = (q_WJ(t) ⊗ q_WJ(rest)*)_file ⊗ q_WJ(rest)_rig``, the root where the file puts it."""
    a = anim.in_frame(sk.frame)
    q_WJ = Q.mul(a.world_relative_to_rest(), sk.rest_world()[None])
    root = int(np.nonzero(sk.parents < 0)[0][0])
    p_W = a.positions()[:, root]
    root_P = Q.rotate(Q.conj(sk.root_parent), p_W - sk.root_parent_position)
    return replace(anim, skeleton=sk, local=sk.local_from_world(q_WJ), root_translation=root_P)


# --------------------------------------------------------------------------------------------
# sensors on a clip
# --------------------------------------------------------------------------------------------
def _canonical(name: str) -> str | None:
    from .humanoid import bone_of

    return bone_of(name)


def sensor_bones(spec="full", skeleton=None) -> tuple[list[str], list[str]]:
    """Canonical bones that carry a virtual sensor, and notes on what was changed.

    ``spec``: ``"paper"`` (:data:`PAPER_SENSORS`), ``"full"`` (:data:`FULL_SENSORS`), or a
    comma-separated list (or sequence) of bone names, case-insensitive, with the Xsens
    segment names ``pelvis``, ``T8``, ``RightForeArm``... accepted. With ``skeleton`` (the
    clip's), bones it lacks move to a neighbour that carries them (T8 on ``chest`` when the
    clip has no ``upperChest``) or are dropped, each with a note. Raises :class:`ImuRigError`
    for an unknown name or when no bone is left.
    """
    from .humanoid import BONES

    if isinstance(spec, str) and spec.strip().lower() == "paper":
        wanted = list(PAPER_SENSORS)
    elif isinstance(spec, str) and spec.strip().lower() == "full":
        wanted = list(FULL_SENSORS)
    else:
        items = spec.split(",") if isinstance(spec, str) else list(spec)
        wanted = []
        for item in (i for i in items if str(i).strip()):
            b = _canonical(str(item))
            if b is None:
                raise ImuRigError(f"unknown sensor position {str(item).strip()!r}",
                                  expected="paper, full, or bone names: " + ", ".join(BONES),
                                  fix="use canonical bone names (rightUpperArm) or Xsens "
                                      "segments (pelvis, T8, RightForeArm)")
            wanted.append(b)
    notes: list[str] = []
    out: list[str] = []
    have = None if skeleton is None else skeleton.humanoid
    for b in dict.fromkeys(wanted):
        if have is None or b in have:
            out.append(b)
            continue
        alt = next((a for a in _FALLBACK.get(b, ()) if a in have and a not in wanted), None)
        if alt is not None:
            out.append(alt)
            notes.append(f"the clip has no {b}: its sensor goes on {alt}")
        else:
            notes.append(f"the clip has no {b}: no sensor there")
    out = list(dict.fromkeys(out))
    if not out:
        raise ImuRigError("none of the sensor positions exists in the clip",
                          expected="bones among " + ", ".join(sorted(have or ())),
                          fix="choose sensors on bones the clip has (`imurig info CLIP`)")
    return out, notes


def facing_yaw(skeleton) -> np.ndarray:
    """``Y_f`` (4,) in R: the yaw about up taking R's forward (+x) onto the skeleton's own
    forward (:meth:`Skeleton.facing`, converted from its frame into R)."""
    f = fr.convert_vectors(skeleton.facing(), skeleton.frame, REFERENCE_FRAME)
    up = np.array([0.0, 0.0, 1.0])
    return Q.from_axis_angle(up, V.yaw_between(np.array([1.0, 0.0, 0.0]), f, up))


def world_deltas(anim, bones, *, yaw=None) -> np.ndarray:
    """Truth ``D_R`` (N, B, 4) of canonical ``bones`` of ``anim`` (module docstring).

    ``D_W = q_WJ(t) ⊗ q_WJ(T)*`` in the animation's frame, converted into R and turned by
    ``Y_f*`` (``D_R = Y_f* ⊗ C_RW(D_W) ⊗ Y_f``, :func:`facing_yaw`), so that the subject faces
    +x whatever the rig's or clip's convention. Rig-independent: two rigs doing the same
    motion give the same ``D_R`` whatever their bone axes. ``yaw``: ``Y_f`` (4,) when the
    caller has it already (it depends on the skeleton only).
    """
    sk = anim.skeleton
    idx = [sk.humanoid[b] for b in bones]
    world = anim.world()[:, idx]
    D_W = Q.mul(world, Q.conj(sk.tpose_world()[idx])[None])
    D_R = fr.convert_quat(D_W, sk.frame, REFERENCE_FRAME)
    Y = facing_yaw(sk) if yaw is None else np.asarray(yaw, float)
    return Q.mul(Q.mul(Q.conj(Y), D_R), Y)


def is_tpose(anim, frame: int = 0, tol_deg: float = 1e-9) -> tuple[bool, float]:
    """Whether frame ``frame`` of ``anim`` is its skeleton's canonical T-pose: every humanoid
    bone's world rotation within ``tol_deg`` of ``tpose_world()``; returns (yes, max angle°)."""
    sk = anim.skeleton
    idx = list(sk.humanoid.values())
    if not idx or anim.n_frames == 0:
        return False, float("nan")
    w = sk.fk(anim.local[frame])[idx]
    ang = float(np.rad2deg(Q.angle_between(w, sk.tpose_world()[idx])).max())
    return ang <= tol_deg, ang


def clip_slice(anim, start: float = 0.0, duration: float | None = None,
               rate: float | None = None):
    """The part of ``anim`` from ``start`` seconds lasting ``duration`` (default: to the end),
    at ``rate`` Hz (default: the clip's), times starting at 0. Where ``rate`` divides the
    clip's rate the frames are the clip's own (to rounding of the slerp at its ends)."""
    t0 = anim.times[0] + start
    t1 = anim.times[-1] if duration is None else min(anim.times[-1], t0 + duration)
    if rate is None:
        sel = (anim.times >= t0 - 1e-9) & (anim.times <= t1 + 1e-9)
        return replace(anim, times=anim.times[sel] - anim.times[sel][0],
                       local=anim.local[sel], root_translation=anim.root_translation[sel])
    times = t0 + np.arange(0.0, t1 - t0 + 1e-9, 1.0 / rate)
    out = anim.at(times)
    return replace(out, times=out.times - t0)


def with_tpose_lead(anim, still_seconds: float = 1.0, blend_seconds: float = 1.0,
                    pose: str = "t"):
    """``anim`` with a T-pose prepended: ``still_seconds`` still in the skeleton's canonical
    T-pose (:meth:`Skeleton.tpose_local`), then ``blend_seconds`` of an eased slerp
    (smoothstep) of every joint's local rotation into the first frame, at the clip's rate.
    ``pose`` ``"n"`` or ``"a"`` stands in the N- or A-pose instead, the arms turned down from
    the T as the mapper's ``--pose`` expects them (:func:`imurig.calibpose.pose_world`).

    Returns ``(extended animation, offset)``: clip frame ``k`` is at ``offset + times[k]``.
    At least one T-pose sample is always prepended.
    """
    from .animation import Animation

    rate = anim.fps
    K = max(1, int(round((still_seconds + blend_seconds) * rate)))
    t = np.arange(K) / rate
    if blend_seconds > 0:
        u = _ease((t - still_seconds) / blend_seconds)
    else:
        u = np.zeros(K)
    sk = anim.skeleton
    if pose == "t":
        start = sk.tpose_local()
    else:
        from .calibpose import pose_world

        start = sk.local_from_world(pose_world(sk, pose))
    lead = Q.slerp(start[None], anim.local[:1], u[:, None])
    offset = K / rate
    local = Q.continuous(np.concatenate((lead, anim.local), axis=0), axis=0)
    rt = np.concatenate((np.repeat(anim.root_translation[:1], K, axis=0),
                         anim.root_translation), axis=0)
    times = np.concatenate((t, anim.times - anim.times[0] + offset))
    return Animation(skeleton=anim.skeleton, times=times, local=local, root_translation=rt,
                     report=anim.report), offset


# --------------------------------------------------------------------------------------------
# virtual sensors and their errors
# --------------------------------------------------------------------------------------------
def mountings(n: int, kind: str = "random", seed: int = 0) -> np.ndarray:
    """Mounting rotations ``M`` (n, 4): ``"random"`` (uniform, :func:`random_mountings`) or
    ``"aligned"`` (identity: the sensor's axes are the segment's, +x forward at the T-pose)."""
    if kind == "random":
        return random_mountings(n, seed)
    if kind == "aligned":
        return Q.identity(n)
    raise ImuRigError(f"unknown mounting {kind!r}", expected="random or aligned",
                      fix="use --mounting random or --mounting aligned")


def sensor_orientations(D_R, mount, frame: str = "xsens-nwu",
                        heading_deg: float = 0.0) -> np.ndarray:
    """``q_GS`` (N, S, 4) of sensors on segments moving by ``D_R`` (N, S, 4) in R, mounted
    with ``mount`` (S, 4), for a subject facing azimuth ``heading_deg`` in the (right-handed)
    earth ``frame``: ``q_GR ⊗ Y_h ⊗ D_R ⊗ M`` (module docstring)."""
    C = fr.get(frame).C_FR
    q_GR = Q.from_matrix(C)
    Y = _rot(_Z, np.deg2rad(-heading_deg))
    q_GB = Q.mul(q_GR, Y)  # segment frame at the T-pose: x forward, y left, z up, facing h
    return Q.mul(Q.mul(q_GB, D_R), np.asarray(mount, float)[None])


def add_noise(q_GS, noise_deg: float, rng) -> np.ndarray:
    """``q_GS ⊗ exp(n)``: white orientation noise of RMS angle ``noise_deg`` (per-axis
    ``σ = noise_deg/√3`` on the rotation vector ``n``), independent per sample and sensor."""
    if noise_deg <= 0:
        return q_GS
    sigma = np.deg2rad(noise_deg) / np.sqrt(3.0)
    n = rng.normal(scale=sigma, size=q_GS.shape[:-1] + (3,))
    return Q.mul(q_GS, Q.from_rotvec(n))


def add_drift(q_GS, times, rate_deg_per_min: float, rng, *, axis_G=None) -> np.ndarray:
    """``R_k(r·t) ⊗ q_GS``: each sensor's earth frame turning at ``rate_deg_per_min`` from
    ``t = times[0]`` about ``axis_G`` (3,) with a random sign per sensor (heading drift when
    ``axis_G`` is up), or about a uniformly random axis per sensor when ``axis_G`` is None."""
    if rate_deg_per_min == 0:
        return q_GS
    S = q_GS.shape[1]
    if axis_G is None:
        axes = rng.normal(size=(S, 3))
        axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    else:
        sign = np.where(rng.random(S) < 0.5, -1.0, 1.0)
        axes = sign[:, None] * np.asarray(axis_G, float)[None] / np.linalg.norm(axis_G)
    ang = np.deg2rad(rate_deg_per_min) / 60.0 * (np.asarray(times) - times[0])  # (N,)
    R = Q.from_rotvec(ang[:, None, None] * axes[None])
    return Q.mul(R, q_GS)


def dropout_mask(shape, rate: float, burst: float, rng) -> np.ndarray:
    """(N, S) True where a sample is missing: bursts start with probability ``rate/burst``
    per sample and last a geometric number of samples with mean ``burst``; row 0 is kept."""
    N, S = shape
    if rate <= 0 or N == 0:
        return np.zeros((N, S), bool)
    burst = max(1.0, float(burst))
    start = rng.random((N, S)) < min(1.0, rate / burst)
    length = rng.geometric(1.0 / burst, size=(N, S))
    end = np.where(start, np.arange(N)[:, None] + length, 0)
    missing = np.arange(N)[:, None] < np.maximum.accumulate(end, axis=0)
    missing[0] = False
    return missing


@dataclass
class Synthesis:
    """What :func:`synthesize` made.

    ``recording`` the virtual sensors (sensor ids = canonical bones); ``truth`` the clip as it
    was recorded (T-pose lead included), an :class:`Animation` on the clip's skeleton with the
    recording's times; ``truth_R`` (N, S, 4) ``D_R`` of the sensored bones; ``offset`` the
    recording time of the clip's first frame; ``mountings`` (S, 4); ``notes``.
    """

    recording: Recording
    truth: object
    truth_R: np.ndarray
    offset: float
    mountings: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def tpose_window(self) -> tuple[float, float]:
        """The still T-pose (seconds) at the start, for ``retarget(tpose=...)``."""
        return (0.0, float(self.recording.report.synthesis.get("tpose_still_s", 0.0)))


def synthesize(anim, sensors="full", *, mounting: str = "random", seed: int = 0,
               frame: str = "xsens-nwu", heading_deg: float = 0.0, noise_deg: float = 0.0,
               drift_deg_per_min: float = 0.0, heading_drift_deg_per_min: float = 0.0,
               dropout_rate: float = 0.0, dropout_burst: float = 1.0,
               tpose_seconds: float = 1.0, blend_seconds: float = 1.0,
               pose: str = "t") -> Synthesis:
    """Virtual sensors on the clip ``anim`` (an :class:`Animation`, e.g. from a BVH file).

    ``sensors`` as :func:`sensor_bones`; ``mounting`` ``"random"`` (seeded by ``seed``) or
    ``"aligned"``; ``frame`` the earth frame G; ``heading_deg`` the subject's compass azimuth.
    Error models as in the module docstring (``noise_deg`` RMS angle, drift rates in °/min,
    ``dropout_rate`` probability, ``dropout_burst`` mean burst length in samples); each has
    its own random stream derived from ``seed``. A T-pose of ``tpose_seconds`` plus a blend of
    ``blend_seconds`` is prepended (:func:`with_tpose_lead`) unless ``tpose_seconds`` is 0 and
    the first frame already is the T-pose; a clip that does not start in one always gets a
    lead. ``pose`` ``"n"`` or ``"a"``: the lead stands in the N- or A-pose (always
    prepended). Returns a :class:`Synthesis`.
    """
    F = fr.get(frame)
    bones, notes = sensor_bones(sensors, anim.skeleton)
    first_is_t, off_deg = is_tpose(anim)
    if tpose_seconds > 0 or not first_is_t or pose != "t":
        if not first_is_t and tpose_seconds <= 0:
            notes.append(f"the clip's first frame is not a T-pose (up to {off_deg:.1f}° off):"
                         " prepended one anyway")
        truth, offset = with_tpose_lead(anim, max(tpose_seconds, 0.0), blend_seconds, pose)
        still = max(tpose_seconds, 0.0)
    else:
        truth, offset, still = anim, 0.0, 0.0
    D = world_deltas(truth, bones)
    M = mountings(len(bones), mounting, seed)
    q = sensor_orientations(D, M, F.name, heading_deg)
    rng = [np.random.default_rng((int(seed), k)) for k in range(4)]
    q = add_drift(q, truth.times, heading_drift_deg_per_min, rng[0], axis_G=F.up)
    q = add_drift(q, truth.times, drift_deg_per_min, rng[1])
    q = add_noise(q, noise_deg, rng[2])
    q = Q.continuous(q, axis=0)
    dropped = dropout_mask(q.shape[:2], dropout_rate, dropout_burst, rng[3])
    # a clip frame with NaN (a broken motion line) is a missing sample too, and counted so
    missing = dropped | ~np.all(np.isfinite(q), axis=-1)
    q = np.where(missing[..., None], np.nan, q)
    broken = int(np.sum(~np.all(np.isfinite(truth.local), axis=(1, 2))))
    if broken:
        notes.append(f"{broken} frame(s) of the clip hold NaN: their samples are missing")
    params = {"clip": anim.skeleton.source.path or anim.skeleton.name,
              "clip_offset_s": offset, "tpose_still_s": still, "pose": pose,
              "heading_deg": heading_deg,
              "mounting": mounting, "seed": seed, "noise_deg": noise_deg,
              "drift_deg_per_min": drift_deg_per_min,
              "heading_drift_deg_per_min": heading_drift_deg_per_min,
              "dropout_rate": dropout_rate, "dropout_burst": dropout_burst,
              "missing_samples": int(missing.sum())}
    rec = Recording(times=truth.times, sensors=bones, q_GS=q, frame=F.name,
                    bones={b: b for b in bones},
                    report=ReadReport(format="synthetic", frame_source=f"synthesised in {F.name}",
                                      synthesis=params))
    return Synthesis(recording=rec, truth=truth, truth_R=D, offset=offset, mountings=M,
                     notes=notes)


def forward_axis(rec: Recording, sensor: str = "hips") -> np.ndarray:
    """The axis (sensor coordinates, (3,)) of ``sensor`` that points at the subject's facing
    at the first sample, for ``retarget(heading="hips:x,y,z")``; needs
    ``report.synthesis["heading_deg"]`` (as :func:`synthesize` writes it)."""
    F = fr.get(rec.frame)
    h = np.deg2rad(float((rec.report.synthesis or {}).get("heading_deg", 0.0)))
    facing_G = Q.rotate(Q.from_axis_angle(F.up, -h), F.forward)
    k = rec.sensors.index(sensor)
    return Q.rotate(Q.conj(rec.q_GS[0, k]), facing_G)

