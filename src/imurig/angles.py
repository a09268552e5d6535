"""Joint angles from segment orientations: a model's coordinates (OpenSim) and ISB angles.

Frames: ``G`` OpenSim's ground (:mod:`imurig.frames` ``opensim``: x forward, y up, z the
subject's right), ``B`` a body (segment), ``F``/``M`` a joint's frames fixed in its parent
and child body. Quaternions as in :mod:`imurig.quat` (w first, ``q_AC = q_AB ⊗ q_BC``).

**Segment orientations.** The mapper (:mod:`imurig.mapping`) gives each sensored segment's
rotation since the calibration pose, ``Δ_G(t)``, turned so that the subject faced +x then.
As OpenSense's IMUPlacer does, the subject is taken to stand at that moment in the model's
default pose (all coordinates zero), so a body's orientation is
``q_GB(t) = Δ_G(t) ⊗ q_GB(default)`` (:func:`segments_from_animation`,
:meth:`Model.default_world`).

**Model coordinates.** A joint turns its child ``C`` in its parent ``P`` by
``q_PC(x) = q_PF ⊗ R(x) ⊗ q_CM*`` where ``R(x) = rot(a1, f1(x)) ⊗ rot(a2, f2(x)) ⊗
rot(a3, f3(x))`` is OpenSim's CustomJoint spatial transform (body-fixed: each axis turns with
the rotations before it; ``f`` a linear, constant or spline function of the coordinates), a
PinJoint one rotation about z, a UniversalJoint x then y. Between two bodies whose
orientations are known (or the ground), the coordinates of the joints on the path are those
that best reproduce the measured relative rotation (:func:`coordinates`): exact Euler angles
for three orthogonal axes each driven by its own coordinate, else a damped Gauss-Newton
least-squares fit (a hinge with coupled rotations such as the Rajagopal knee, the ankle and
subtalar pins between the tibia and the calcaneus). Coordinates no sensor determines (the
pelvis translations, the toes, the arms without arm sensors) are reported, never guessed.

**ISB angles** (:func:`isb_angles`): the joint coordinate systems of Wu et al. 2002 (lower
limb, pelvis, trunk; the knee's is Grood & Suntay's) and 2005 (upper limb), on segment frames
that are x anterior, y superior, z right at the calibration pose. Each is a Cardan (ZXY:
flexion about the parent's z, the floating axis, axial rotation about the child's y) or, for
the shoulder, Euler (YXY) decomposition of ``q_PC``, signed so that flexion, adduction,
internal rotation, dorsiflexion, inversion and pronation are positive on both sides. The
pelvis in the lab is rotation-obliquity-tilt (YXZ, Baker 2001: its tilt and obliquity do not
change sign when the subject turns round); positive: anterior tilt, the right side up, the
right side forward (turning left).

**Gait cycles** (:func:`heel_strikes`, :func:`gait_cycles`): heel strikes are the first
minimum of the shank's (or the foot's) sagittal angular rate after each mid-swing peak
(Aminian et al. 2002); strides between two heel strikes of one side are resampled to 0-100 %
of the cycle, mean and SD per angle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import euler
from . import frames as fr
from . import quat as Q

GROUND = "ground"
DEG = 180.0 / np.pi

#: humanoid bone -> the body its sensor moves in the Rajagopal and gait models (the sensor
#: on the lower arm sits at the wrist, on the radius, which turns with pronation)
BONE_TO_BODY: dict[str, str] = {
    "hips": "pelvis", "chest": "torso", "upperChest": "torso", "spine": "torso",
    **{f"{s}{b}": f"{body}_{s[0]}" for s in ("right", "left") for b, body in (
        ("UpperLeg", "femur"), ("LowerLeg", "tibia"), ("Foot", "calcn"), ("Toes", "toes"),
        ("UpperArm", "humerus"), ("LowerArm", "radius"), ("Hand", "hand"))},
}


# --- the model --------------------------------------------------------------------------


@dataclass(frozen=True)
class Function:
    """An OpenSim function of one coordinate: ``linear`` (slope, intercept), ``constant``
    (value,), ``spline`` (knots x, values y: the FMM cubic spline), ``polynomial`` (coefficients,
    highest power first)."""

    kind: str
    a: tuple = ()
    b: tuple = ()

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, float)
        if self.kind == "linear":
            return self.a[0] * x + self.a[1]
        if self.kind == "constant":
            return np.full_like(x, self.a[0])
        if self.kind == "polynomial":
            return np.polyval(self.a, x)
        return _spline(self.a, self.b)(x)

    def derivative(self, x) -> np.ndarray:
        """d f / d x at ``x`` (a spline's by central differences of 1e-7)."""
        x = np.asarray(x, float)
        if self.kind == "linear":
            return np.full_like(x, self.a[0])
        if self.kind == "constant":
            return np.zeros_like(x)
        if self.kind == "polynomial":
            return np.polyval(np.polyder(self.a), x) if len(self.a) > 1 else np.zeros_like(x)
        f = _spline(self.a, self.b)
        return (f(x + 1e-7) - f(x - 1e-7)) / 2e-7

    def inverse_slope(self) -> float | None:
        """1/slope of a linear function (how a turned angle becomes the coordinate)."""
        return 1.0 / self.a[0] if self.kind == "linear" and self.a[0] != 0 else None


_SPLINES: dict = {}


def _spline(x, y):
    key = (x, y)
    if key not in _SPLINES:
        _SPLINES[key] = _fmm_spline(np.array(x, float), np.array(y, float))
    return _SPLINES[key]


def _fmm_spline(x: np.ndarray, y: np.ndarray):
    """The cubic spline of Forsythe, Malcolm & Moler (Computer Methods for Mathematical
    Computations, 1977), which OpenSim's SimmSpline is: at each end the third derivative of
    the cubic through the four end points. Returns ``f(v)``, straight beyond the ends."""
    n = x.size
    if n < 2:
        return lambda v: np.full_like(np.asarray(v, float), y[0] if n else 0.0)
    if n < 4:  # too few points for the end condition: the straight line through the ends
        return lambda v: np.interp(v, x, y) if n == 2 else np.polyval(np.polyfit(x, y, 2), v)
    d = np.diff(x)
    slope = np.diff(y) / d
    b = np.empty(n)
    c = np.empty(n)
    b[0], b[-1] = -d[0], -d[-1]
    b[1:-1] = 2.0 * (d[:-1] + d[1:])
    c[1:-1] = np.diff(slope)
    c[0] = c[2] / (x[3] - x[1]) - c[1] / (x[2] - x[0])
    c[-1] = c[-2] / (x[-1] - x[-3]) - c[-3] / (x[-2] - x[-4])
    c[0] = c[0] * d[0] ** 2 / (x[3] - x[0])
    c[-1] = -c[-1] * d[-1] ** 2 / (x[-1] - x[-4])
    for i in range(1, n):  # the tridiagonal system, off-diagonals d
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[-1] /= b[-1]
    for i in range(n - 2, -1, -1):
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    lin = np.empty(n)
    cub = np.empty(n)
    lin[:-1] = slope - d * (c[1:] + 2.0 * c[:-1])
    lin[-1] = slope[-1] + d[-1] * (c[-2] + 2.0 * c[-1])
    cub[:-1] = np.diff(c) / d
    cub[-1] = cub[-2]
    c *= 3.0

    def f(v):
        v = np.asarray(v, float)
        i = np.clip(np.searchsorted(x, v, side="right") - 1, 0, n - 1)
        h = v - x[i]
        out = y[i] + h * (lin[i] + h * (c[i] + h * cub[i]))
        # beyond the knots the straight line of the end slope, as SimmSpline does
        out = np.where(v < x[0], y[0] + (v - x[0]) * lin[0], out)
        return np.where(v > x[-1], y[-1] + (v - x[-1]) * lin[-1], out)

    return f


@dataclass(frozen=True)
class Turn:
    """One rotation of a joint: about ``axis`` (3,) of the frame turned so far, by
    ``function(coordinate)`` radians (no coordinate: a constant)."""

    axis: tuple
    coordinate: str | None
    function: Function


@dataclass(frozen=True)
class Joint:
    """``q_PC(x) = q_PF ⊗ R(x) ⊗ q_CM*`` (module docstring); ``q_PF`` (4,) the joint's frame
    in the parent body, ``q_CM`` (4,) in the child body."""

    name: str
    parent: str
    child: str
    q_PF: tuple
    q_CM: tuple
    turns: tuple

    @property
    def coordinates(self) -> tuple[str, ...]:
        """The coordinates the joint's rotations depend on, in order of first use."""
        return tuple(dict.fromkeys(t.coordinate for t in self.turns
                                   if t.coordinate and t.function.kind != "constant"))

    def rotation(self, values: dict[str, np.ndarray], n: int) -> np.ndarray:
        """``q_PC`` (n, 4) for the coordinate values (radians, each (n,) or scalar)."""
        q = np.broadcast_to(np.asarray(self.q_PF, float), (n, 4))
        for t in self.turns:
            x = values.get(t.coordinate, 0.0) if t.coordinate else 0.0
            ang = np.broadcast_to(t.function(x), (n,))
            q = Q.mul(q, Q.from_axis_angle(np.asarray(t.axis, float), ang))
        return Q.mul(q, Q.conj(np.asarray(self.q_CM, float)))


@dataclass(frozen=True)
class Model:
    """A model's joints (a tree rooted at the ground) and its coordinates, in file order."""

    name: str
    joints: tuple
    coordinates: tuple  # every coordinate of the model
    rotational: frozenset = field(default_factory=frozenset)  # those that are angles
    locked: frozenset = field(default_factory=frozenset)  # held at zero by the model

    def joint_of(self, body: str) -> Joint | None:
        """The joint whose child is ``body``."""
        return next((j for j in self.joints if j.child == body), None)

    @property
    def bodies(self) -> tuple[str, ...]:
        return tuple(j.child for j in self.joints)

    def default_world(self) -> dict[str, np.ndarray]:
        """``q_GB`` (4,) of every body with all coordinates at zero."""
        out = {GROUND: Q.identity()}
        todo = list(self.joints)
        while todo:
            left = [j for j in todo if j.parent not in out]
            if len(left) == len(todo):
                break  # bodies not connected to the ground: left out
            for j in todo:
                if j.parent in out:
                    out[j.child] = Q.mul(out[j.parent], j.rotation({}, 1)[0])
            todo = left
        return out


def frame_orientation(x, y, z) -> tuple:
    """OpenSim's frame orientation: body-fixed x-y-z angles (radians)."""
    return tuple(euler.from_euler([x, y, z], "XYZ"))


def _lin(s=1.0):
    return Function("linear", (float(s), 0.0))


def _custom(name, parent, child, coords, axes=((0, 0, 1), (1, 0, 0), (0, 1, 0)),
            signs=(1, 1, 1), orient=(0.0, 0.0, 0.0)):
    q = frame_orientation(*orient)
    return Joint(name, parent, child, q, q, tuple(
        Turn(a, c, _lin(s)) for a, c, s in zip(axes, coords, signs, strict=True)))


def _pin(name, parent, child, coord, orient, sign=1.0):
    q = frame_orientation(*orient)
    return Joint(name, parent, child, q, q, (Turn((0, 0, 1), coord, _lin(sign)),))


def _rajagopal() -> Model:
    """The Rajagopal et al. 2015 full-body model's joints (their axes, rotation orders and
    frame orientations, and the knee's coupled rotations, as the model defines them)."""
    knee_x = (0, 0.174533, 0.349066, 0.523599, 0.698132, 0.872665, 1.0472, 1.22173, 1.39626,
              1.5708, 1.74533, 1.91986, 2.0944)
    knee_z = (0, 0.0126809, 0.0226969, 0.0296054, 0.0332049, 0.0335354, 0.0308779, 0.0257548,
              0.0189295, 0.011407, 0.00443314, -0.00050475, -0.0016782)
    knee_y = (0, 0.059461, 0.109399, 0.150618, 0.18392, 0.210107, 0.229983, 0.24435,
              0.254012, 0.25977, 0.262428, 0.262788, 0.261654)
    joints = [_custom("ground_pelvis", GROUND, "pelvis",
                      ("pelvis_tilt", "pelvis_list", "pelvis_rotation"))]
    for s, m in (("r", 1.0), ("l", -1.0)):
        joints.append(_custom(f"hip_{s}", "pelvis", f"femur_{s}",
                              (f"hip_flexion_{s}", f"hip_adduction_{s}", f"hip_rotation_{s}"),
                              signs=(1, m, m)))
        kq = frame_orientation(-1.64157 * m, 1.44618 * m, 1.5708)
        k = f"knee_angle_{s}"
        joints.append(Joint(f"walker_knee_{s}", f"femur_{s}", f"tibia_{s}", kq, kq, (
            Turn((m, 0, 0), k, _lin()), Turn((0, 0, 1), k, Function("spline", knee_x, knee_z)),
            Turn((0, 1, 0), k, Function("spline", knee_x, tuple(m * v for v in knee_y))))))
        joints.append(_pin(f"ankle_{s}", f"tibia_{s}", f"talus_{s}", f"ankle_angle_{s}",
                           (0.175895 * m, -0.105208 * m, 0.0186622)))
        joints.append(_pin(f"subtalar_{s}", f"talus_{s}", f"calcn_{s}", f"subtalar_angle_{s}",
                           (-1.76819 * m, 0.906223 * m, 1.8196)))
        joints.append(_pin(f"mtp_{s}", f"calcn_{s}", f"toes_{s}", f"mtp_angle_{s}",
                           (-3.14159, 0.619901 * m, 0.0)))
    joints.append(_custom("back", "pelvis", "torso",
                          ("lumbar_extension", "lumbar_bending", "lumbar_rotation")))
    for s, m in (("r", 1.0), ("l", -1.0)):
        joints.append(_custom(f"acromial_{s}", "torso", f"humerus_{s}",
                              (f"arm_flex_{s}", f"arm_add_{s}", f"arm_rot_{s}"),
                              signs=(1, m, m)))
        joints.append(_pin(f"elbow_{s}", f"humerus_{s}", f"ulna_{s}", f"elbow_flex_{s}",
                           (-0.0228627 * m, 0.228018 * m, 0.0051689)))
        joints.append(_pin(f"radioulnar_{s}", f"ulna_{s}", f"radius_{s}", f"pro_sup_{s}",
                           (-1.56884 * m, 0.056428 * m, 1.53614)))
        joints.append(_custom(f"radius_hand_{s}", f"radius_{s}", f"hand_{s}",
                              (f"wrist_flex_{s}", f"wrist_dev_{s}"),
                              axes=((1, 0, 0), (0, 1, 0)), signs=(1, 1),
                              orient=(-1.5708 * m, 0.0, -1.5708 * m)))
    coords = [c for j in joints for c in j.coordinates]
    coords[3:3] = ["pelvis_tx", "pelvis_ty", "pelvis_tz"]
    rot = frozenset(c for c in coords if c not in ("pelvis_tx", "pelvis_ty", "pelvis_tz"))
    return Model("Rajagopal 2015", tuple(joints), tuple(coords), rot)


RAJAGOPAL = _rajagopal()


# --- segments from an animation -----------------------------------------------------------


def segments_from_animation(anim, bones=None) -> dict[str, np.ndarray]:
    """``q_GB`` (N, 4) per humanoid bone that a sensor drove (or ``bones``), in OpenSim's
    ground: each bone's world rotation from the neutral pose, ``q_WJ(t) ⊗ q_WJ(N)*``,
    written in the ``opensim`` frame. The neutral pose ``N`` is the models' default: upright,
    arms at the sides (:func:`imurig.calibpose.pose_world`, the N-pose); in it every segment
    is aligned with the ground. A subject who calibrated in a T-pose (the mapper tells the
    pose from the elbows) so shows the arms abducted 90° then, as they were."""
    from .calibpose import pose_world

    sk = anim.skeleton
    bones = list(bones if bones is not None else (anim.driven_bones or sk.humanoid))
    world = anim.world()
    ref = pose_world(sk, "n")
    C = fr.matrix("opensim", sk.frame)
    out = {}
    for b in bones:
        j = sk.humanoid.get(b)
        if j is None:
            continue
        delta_W = Q.mul(world[:, j], Q.conj(ref[j]))
        out[b] = fr.convert_quat_by(delta_W, C)
    return out


def bodies_of(segments: dict[str, np.ndarray], model: Model) -> dict[str, np.ndarray]:
    """Segment orientations keyed by bone -> keyed by the model's body, turned into the
    body's default orientation: ``q_GB = Δ_G ⊗ q_GB(default)``."""
    default = model.default_world()
    out: dict[str, np.ndarray] = {}
    for bone in ("hips", *THORAX, *BONE_TO_BODY):
        body = BONE_TO_BODY.get(bone)
        if bone in segments and body in default and body not in out:
            out[body] = Q.mul(segments[bone], default[body])
    return out


# --- model coordinates --------------------------------------------------------------------


@dataclass(frozen=True)
class Coordinates:
    """``values`` (N, K) of the ``names`` the sensors determine (radians for rotational
    coordinates), ``undetermined`` the model's other coordinates, ``residual_deg`` per chain
    (child body -> RMS angle between the measured and the model's relative rotation)."""

    names: tuple
    values: np.ndarray
    undetermined: tuple
    residual_deg: dict
    locked: tuple = ()  # the model's locked coordinates: held at zero, not written


def _chains(model: Model, known) -> list[tuple[str, str, list[Joint]]]:
    """(top body, bottom body, joints from top to bottom) between two known bodies."""
    out = []
    for body in model.bodies:
        if body not in known:
            continue
        path, b = [], body
        while True:
            j = model.joint_of(b)
            if j is None:
                path = None
                break
            path.insert(0, j)
            b = j.parent
            if b == GROUND or b in known:
                break
        if path:
            out.append((b, body, path))
    return out


def _chain_rotation(path, x: np.ndarray, names) -> np.ndarray:
    vals = {c: x[:, i] for i, c in enumerate(names)}
    q = Q.identity((x.shape[0],))
    for j in path:
        q = Q.mul(q, j.rotation(vals, x.shape[0]))
    return q


def _joint_euler(j: Joint, q_PC: np.ndarray) -> np.ndarray | None:
    """The angles (N, 3) about a joint's own three turn axes, in their order, of ``q_PC``
    (the intrinsic Euler angles in the joint's frames), or None when its turns are not
    three orthogonal axes."""
    if len(j.turns) != 3:
        return None
    A = np.array([t.axis for t in j.turns], float)
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    if not np.allclose(A @ A.T, np.eye(3), atol=1e-9):
        return None
    s = np.sign(np.linalg.det(A))
    M = np.column_stack((A[0], A[1], s * A[2]))  # a proper rotation: e_i -> the axes
    q_M = Q.from_matrix(M)
    R = Q.mul(Q.mul(Q.conj(np.asarray(j.q_PF)), q_PC), np.asarray(j.q_CM))
    ang = euler.continuous_euler(euler.to_euler(Q.mul(Q.mul(Q.conj(q_M), R), q_M), "XYZ"),
                                 "XYZ")
    ang[:, 2] *= s
    return ang


def _primary(j: Joint, q_PC: np.ndarray) -> tuple[str, np.ndarray] | None:
    """(coordinate, values) of a joint's first turn when it is linear in its coordinate:
    the angle about the joint's primary axis (flexion for the hip, knee, shoulder, back;
    tilt for the pelvis) measured directly, the first of :func:`_joint_euler`."""
    t = j.turns[0] if j.turns else None
    if t is None or t.coordinate is None or t.function.inverse_slope() is None:
        return None
    ang = _joint_euler(j, q_PC)
    if ang is None:
        return None
    return t.coordinate, (ang[:, 0] - t.function.a[1]) * t.function.inverse_slope()


def _euler_closed_form(j: Joint, q_PC: np.ndarray):
    """Exact coordinates of a joint whose three turns are orthogonal axes each linear in its
    own coordinate (hip, pelvis, back, shoulder); None when the joint is not such."""
    turns = j.turns
    if len({t.coordinate for t in turns}) != 3 or any(
            t.function.inverse_slope() is None for t in turns):
        return None
    ang = _joint_euler(j, q_PC)
    if ang is None:
        return None
    return np.column_stack([(ang[:, i] - t.function.a[1]) * t.function.inverse_slope()
                            for i, t in enumerate(turns)])


def _twist_start(j: Joint, q_PC: np.ndarray) -> np.ndarray:
    """A hinge's starting value: the twist of ``q_PC`` about its first linear axis."""
    t = next((t for t in j.turns if t.function.inverse_slope() is not None), None)
    if t is None:
        return np.zeros(q_PC.shape[0])
    R = Q.mul(Q.mul(Q.conj(np.asarray(j.q_PF)), q_PC), np.asarray(j.q_CM))
    a = np.asarray(t.axis, float) / np.linalg.norm(t.axis)
    ang = 2.0 * np.arctan2(R[:, 1:] @ a, R[:, 0])
    return (Q.wrap_angle(ang) - t.function.a[1]) * t.function.inverse_slope()


def _fit(path, names, q_meas: np.ndarray, x0: np.ndarray, iters: int = 30) -> np.ndarray:
    """Least-squares coordinates: damped Gauss-Newton on the rotation vector of
    ``q_model(x)* ⊗ q_meas``, every frame at once (finite-difference Jacobian)."""
    x = x0.copy()
    K = len(names)
    h = 1e-6
    lam = 1e-6
    for _ in range(iters):
        r = Q.to_rotvec(Q.mul(Q.conj(_chain_rotation(path, x, names)), q_meas))  # (N, 3)
        Jm = np.empty(r.shape + (K,))
        for k in range(K):
            xk = x.copy()
            xk[:, k] += h
            rk = Q.to_rotvec(Q.mul(Q.conj(_chain_rotation(path, xk, names)), q_meas))
            Jm[..., k] = (rk - r) / h
        JtJ = np.einsum("nik,nil->nkl", Jm, Jm) + lam * np.eye(K)
        step = np.linalg.solve(JtJ, -np.einsum("nik,ni->nk", Jm, r)[..., None])[..., 0]
        x += step
        if np.max(np.abs(step)) < 1e-12:
            break
    return x


def coordinates(model: Model, bodies: dict[str, np.ndarray], *, joint: bool = True,
                primary_held: bool = True) -> Coordinates:
    """The model's coordinates that the known body orientations ``bodies`` (body -> q_GB
    (N, 4), ground known) determine: per chain between two known bodies, the coordinates of
    its joints (module docstring). A chain with more than three rotational coordinates (a
    sensored thigh with no pelvis sensor: six) determines none of them. ``joint``: then all
    of them at once, the best fit of every known body together (:func:`_fit_all`, as
    OpenSense's IMU inverse kinematics weighs each sensor equally), else each chain alone
    (a body's own chain reproduced exactly where its joint has three axes).
    ``primary_held``: the primary angle of a joint between two known bodies (the hip's and
    the knee's flexion, the pelvis tilt, the lumbar extension: its first turn) is the angle
    its two segments show about that axis, never traded against other sensors' errors; the
    joint fit then finds the rest (adduction, axial rotation, the ankle and subtalar). The
    model driven by the coordinates so shows exactly the measured flexions, and the axial
    rotations, which a thigh sensor measures worst (soft tissue), follow the shank."""
    if not bodies:
        raise ValueError("no body orientation given")
    n = next(iter(bodies.values())).shape[0]
    known = dict(bodies)
    found: dict[str, np.ndarray] = {}
    held: dict[str, np.ndarray] = {}
    residual = {}
    for top, bottom, path in _chains(model, known):
        names = tuple(dict.fromkeys(c for j in path for c in j.coordinates))
        if not names or len(names) > 3 or any(c in found for c in names):
            continue
        q_top = Q.identity((n,)) if top == GROUND else known[top]
        q_meas = Q.mul(Q.conj(q_top), known[bottom])
        x = _euler_closed_form(path[0], q_meas) if len(path) == 1 else None
        primary = _primary(path[0], q_meas) if len(path) == 1 else None
        if primary is not None:
            held[primary[0]] = primary[1]
        if x is None:
            x = (_twist_start(path[0], q_meas)[:, None] if len(names) == 1
                 else np.zeros((n, len(names))))
            if not joint:  # else the joint fit below starts from here
                x = _fit(path, names, q_meas, x)
        err = Q.angle(Q.mul(Q.conj(_chain_rotation(path, x, names)), q_meas))
        residual[bottom] = float(np.sqrt(np.mean(err ** 2)) * DEG)
        for i, c in enumerate(names):
            found[c] = np.unwrap(x[:, i])
    for c in model.locked & set(found):  # the model holds it: zero, as OpenSim's IK does
        found[c] = np.zeros(n)
        held[c] = found[c]
    names = tuple(c for c in model.coordinates if c in found)
    values = np.column_stack([found[c] for c in names]) if names else np.zeros((n, 0))
    if primary_held and held:  # a hinge's flexion exactly as its two segments measure it
        for c, v in held.items():
            found[c] = np.unwrap(v)
        values = np.column_stack([found[c] for c in names])
    if joint and names:
        targets = {b: q for b, q in known.items() if b in residual}
        free = [i for i, c in enumerate(names)
                if not (primary_held and c in held or c in model.locked)]
        values = _fit_all(model, names, targets, values, free)
        fk = set_coordinates(model, dict(zip(names, values.T, strict=True)), n)
        residual = {b: float(np.sqrt(np.mean(Q.angle(Q.mul(Q.conj(fk[b]), q)) ** 2)) * DEG)
                    for b, q in targets.items()}
    keep = [i for i, c in enumerate(names) if c not in model.locked]
    return Coordinates(tuple(names[i] for i in keep), values[:, keep],
                       tuple(c for c in model.coordinates
                             if c not in found and c not in model.locked),
                       residual, tuple(c for c in model.coordinates if c in model.locked))


def _fit_all(model: Model, names, targets: dict, x0: np.ndarray, free=None,
             iters: int = 40):
    """The coordinates ``free`` (indices into ``names``; default all) at once, the others
    held at ``x0``: Gauss-Newton on the rotation vectors between every known body's measured
    and modelled orientation (equal weights, as an IMU IK does), every frame at once. The
    Jacobian comes from the turn axes in the world (:func:`_pose`: a coordinate turns each
    body below it about them) through the logarithm's (:func:`_left_jacobian_inverse`)."""
    x = x0.copy()
    n = x.shape[0]
    free = list(range(x.shape[1])) if free is None else list(free)
    if not free:
        return x
    col = {names[i]: k for k, i in enumerate(free)}
    bodies = list(targets)
    meas = np.stack([targets[b] for b in bodies], axis=1)  # (n, B, 4)
    joints = [j for j in model.joints if any(_descends(model, b, j) for b in bodies)]
    below = {j.name: [k for k, b in enumerate(bodies) if _descends(model, b, j)]
             for j in joints}
    K = len(free)
    for _ in range(iters):
        world, axes = _pose(joints, dict(zip(names, x.T, strict=True)), n)
        q_model = np.stack([world[b] for b in bodies], axis=1)
        r = Q.to_rotvec(Q.mul(Q.conj(q_model), meas))  # (n, B, 3)
        omega = np.zeros((n, len(bodies), K, 3))  # d(world turn of body) / d coordinate
        for j in joints:
            for coord, w in axes[j.name]:
                if coord in col:
                    omega[:, below[j.name], col[coord]] += w[:, None]
        # r = log(E), E = q_model* ⊗ q_meas: a turn dθ of the model about the world axis ω
        # turns E by -u dθ on the left, u = q_model* ω q_model, so r by -J_l⁻¹(r) u dθ
        u = Q.rotate(Q.conj(q_model)[:, :, None], omega)  # (n, B, K, 3)
        Jm = -_left_jacobian_inverse(r[:, :, None], u)
        Jm = Jm.transpose(0, 1, 3, 2).reshape(n, -1, K)
        JtJ = np.einsum("nik,nil->nkl", Jm, Jm) + 1e-9 * np.eye(K)
        step = np.linalg.solve(JtJ, -np.einsum("nik,ni->nk", Jm, r.reshape(n, -1))[..., None])
        x[:, free] += step[..., 0]
        # rad (6e-5°): with residuals of a few degrees (soft tissue, a hinge for a knee)
        # Gauss-Newton gains about a digit every two steps, so this costs ~13 of them
        if np.max(np.abs(step)) < 1e-6:
            break
    return x


def _left_jacobian_inverse(r: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``J_l⁻¹(r) u`` for rotation vectors ``r`` (..., 3): how ``log(exp(ε) exp(r))`` moves
    with ``ε`` along ``u``: ``u - ½ r×u + (1/θ² - (1 + cos θ)/(2θ sin θ)) r×(r×u)``."""
    th = np.linalg.norm(r, axis=-1, keepdims=True)
    small = th < 1e-6
    ts = np.where(small, 1.0, th)
    k = np.where(small, 1.0 / 12.0,
                 1.0 / ts ** 2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    rxu = np.cross(np.broadcast_to(r, u.shape), u)
    return u - 0.5 * rxu + k * np.cross(np.broadcast_to(r, u.shape), rxu)


def _descends(model: Model, body: str, joint: Joint) -> bool:
    """Whether ``joint`` lies on the path from the ground to ``body``."""
    b = body
    while b != GROUND:
        j = model.joint_of(b)
        if j is None:
            return False
        if j is joint:
            return True
        b = j.parent
    return False


def _pose(joints, values: dict[str, np.ndarray], n: int):
    """Forward kinematics along ``joints`` (parents first): ``q_GB`` (n, 4) per body, and
    per joint its turns' (coordinate, world axis (n, 3) times the function's slope)."""
    world = {GROUND: Q.identity((n,))}
    axes = {}
    for j in joints:
        q = Q.mul(world[j.parent], np.asarray(j.q_PF, float))
        out = []
        for t in j.turns:
            a = np.asarray(t.axis, float)
            x = values.get(t.coordinate, np.zeros(n)) if t.coordinate else np.zeros(n)
            if t.coordinate and t.function.kind != "constant":
                out.append((t.coordinate, Q.rotate(q, a) * t.function.derivative(x)[:, None]))
            q = Q.mul(q, Q.from_axis_angle(a, np.broadcast_to(t.function(x), (n,))))
        world[j.child] = Q.mul(q, Q.conj(np.asarray(j.q_CM, float)))
        axes[j.name] = out
    return world, axes


def set_coordinates(model: Model, values: dict[str, np.ndarray], n: int) -> dict:
    """Forward kinematics: ``q_GB`` (n, 4) of every body for the coordinate ``values``
    (radians; the others zero)."""
    out = {GROUND: Q.identity((n,))}
    for j in model.joints:  # parents precede children in a model's joint list
        if j.parent in out:
            out[j.child] = Q.mul(out[j.parent], j.rotation(values, n))
    return out


# --- ISB angles ---------------------------------------------------------------------------

#: ISB joint -> (parent bone or ground, child bone, sequence, angle names with their sign on
#: the right side; the left side's are mirrored, :func:`isb_joints`)
_ISB = (
    # the pelvis in the lab: rotation, obliquity, tilt (Baker 2001), so that tilt and
    # obliquity are the pelvis's own whichever way the subject walks
    ("pelvis", GROUND, "hips", "YXZ", (("pelvis_rotation", 1), ("pelvis_obliquity", -1),
                                        ("pelvis_tilt", -1))),
    ("trunk", "hips", "chest", "ZXY", (("trunk_flexion", -1), ("trunk_lateral_bending", 1),
                                       ("trunk_axial_rotation", 1))),
)
_ISB_SIDED = (
    ("hip", "hips", "UpperLeg", "ZXY", (("hip_flexion", 1), ("hip_adduction", 1),
                                        ("hip_internal_rotation", 1))),
    ("knee", "UpperLeg", "LowerLeg", "ZXY", (("knee_flexion", -1), ("knee_adduction", 1),
                                             ("knee_internal_rotation", 1))),
    ("ankle", "LowerLeg", "Foot", "ZXY", (("ankle_dorsiflexion", 1), ("ankle_inversion", 1),
                                          ("ankle_internal_rotation", 1))),
    ("shoulder", "chest", "UpperArm", "YXY", (("shoulder_plane_of_elevation", 1),
                                              ("shoulder_elevation", -1),
                                              ("shoulder_internal_rotation", 1))),
    ("elbow", "UpperArm", "LowerArm", "ZXY", (("elbow_flexion", 1), ("elbow_adduction", 1),
                                              ("forearm_pronation", 1))),
    ("wrist", "LowerArm", "Hand", "ZXY", (("wrist_flexion", 1), ("wrist_ulnar_deviation", 1),
                                          ("wrist_internal_rotation", 1))),
)


#: the bones a trunk sensor may sit on, the thorax's first (T8, the sternum's level)
THORAX = ("upperChest", "chest", "spine")


def isb_joints() -> list[tuple[str, str, str, str, tuple]]:
    """(joint, parent bone or ground, child bone, sequence, ((angle, sign), ...)) for every
    ISB joint, sided ones with ``_r``/``_l`` names and the left side's signs mirrored."""
    out = list(_ISB)
    for side, s in (("right", "r"), ("left", "l")):
        for name, parent, child, seq, angs in _ISB_SIDED:
            p = parent if parent in ("hips", "chest") else side + parent
            m = 1 if s == "r" else -1
            # the mirror through the sagittal plane (z -> -z) turns the sign of the
            # rotations about x and y, not about z
            out.append((f"{name}_{s}", p, side + child, seq,
                        tuple((f"{a}_{s}", sg * (m if seq[i] in "XY" else 1))
                              for i, (a, sg) in enumerate(angs))))
    return out


def isb_angles(segments: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """ISB joint angles in degrees (N,) for every joint whose two segments are known
    (``segments``: humanoid bone -> q_GB (N, 4), segment frames x anterior, y superior,
    z right at the calibration pose). ``shoulder_plane_of_elevation`` is undefined with the
    arm at the side (elevation 0: gimbal lock), as in Wu et al. 2005."""
    if not segments:
        return {}
    n = next(iter(segments.values())).shape[0]
    thorax = next((b for b in THORAX if b in segments), None)
    if thorax is not None:  # the trunk's segment, wherever its sensor sits
        segments = {**segments, "chest": segments[thorax]}
    out = {}
    for _, parent, child, seq, angs in isb_joints():
        if child not in segments or (parent != GROUND and parent not in segments):
            continue
        q_P = Q.identity((n,)) if parent == GROUND else segments[parent]
        q_PC = Q.mul(Q.conj(q_P), segments[child])
        a = euler.to_euler(q_PC, seq)
        if seq in euler.TAIT_BRYAN:
            a = euler.continuous_euler(a, seq)
        elif angs[1][1] < 0:  # elevation is minus the middle angle: the other branch of the
            # three, (a + π, -b, c + π), gives it positive
            a = Q.wrap_angle(a + np.array([np.pi, 0.0, np.pi])) * np.array([1.0, -1.0, 1.0])
        for i, (name, sign) in enumerate(angs):
            out[name] = sign * np.unwrap(a[:, i]) * DEG
    return out


def coordinates_deg(c: Coordinates, model: Model) -> dict[str, np.ndarray]:
    """The coordinates as a dict, rotational ones in degrees (OpenSim's .mot convention)."""
    return {name: c.values[:, i] * (DEG if name in model.rotational else 1.0)
            for i, name in enumerate(c.names)}


# --- gait cycles --------------------------------------------------------------------------


def sagittal_rate(times: np.ndarray, q_GB: np.ndarray) -> np.ndarray:
    """Angular rate (rad/s, (N,)) of a segment about its own mediolateral axis z (positive:
    the distal end swings forward), at each sample (central differences)."""
    w = Q.body_rates(q_GB, np.diff(times))[:, 2]
    mid = 0.5 * (times[1:] + times[:-1])
    return np.interp(times, mid, w)


def heel_strikes(times: np.ndarray, rate: np.ndarray, *, min_swing: float = 1.5,
                 window: float = 0.5) -> np.ndarray:
    """Times (s) of heel strikes from a shank's or foot's sagittal angular rate
    (:func:`sagittal_rate`): the first negative minimum (else the lowest value) within
    ``window`` s after each mid-swing peak (a maximum above ``min_swing`` rad/s and above
    half the 95th percentile of the rate, peaks at least 0.5 s apart). The rate is smoothed
    over 40 ms first."""
    from scipy.signal import find_peaks

    dt = float(np.median(np.diff(times)))
    k = max(1, int(round(0.04 / dt)))
    w = np.convolve(rate, np.ones(k) / k, mode="same")
    height = max(min_swing, 0.5 * float(np.percentile(w, 95)))
    peaks, _ = find_peaks(w, height=height, distance=max(1, int(0.5 / dt)))
    out = []
    span = max(2, int(round(window / dt)))
    for p in peaks:
        if p + span > w.size:
            break  # the recording ends before the strike could be seen
        seg = w[p:p + span]
        mins, _ = find_peaks(-seg)
        mins = mins[seg[mins] < 0]  # the strike stops the forward swing: the rate turns
        out.append(times[p + (mins[0] if mins.size else int(np.argmin(seg)))])
    return np.array(out)


@dataclass(frozen=True)
class GaitCycles:
    """Per angle: ``mean`` and ``sd`` (101,) over the strides at 0, 1, ..., 100 % of the
    cycle, and ``strides`` the (start, end) times used; ``side`` the foot whose strides."""

    percent: np.ndarray
    mean: dict
    sd: dict
    strides: dict
    count: dict


def strides_of(strikes: np.ndarray, tolerance: float = 0.25) -> list[tuple[float, float]]:
    """Consecutive heel strikes of one foot as strides, those whose duration is within
    ``tolerance`` of the median (a turn or a pause is left out)."""
    if len(strikes) < 2:
        return []
    d = np.diff(strikes)
    med = np.median(d)
    return [(float(a), float(b)) for a, b, x in zip(strikes[:-1], strikes[1:], d, strict=True)
            if abs(x - med) <= tolerance * med]


#: angles that are a heading in the lab: each stride's curve is taken about its own trend
HEADINGS = ("pelvis_rotation",)


def gait_cycles(times: np.ndarray, angles: dict[str, np.ndarray],
                strikes: dict[str, np.ndarray], skip: float = 0.0) -> GaitCycles:
    """Mean ± SD curves per angle over normalised strides: a ``_r`` angle over the right
    foot's strides (``strikes["r"]``), ``_l`` over the left's, the others over the right's
    (or the left's when the right has none). Strides starting before ``skip`` s are left
    out. A heading (:data:`HEADINGS`) is taken relative to each stride's walking direction:
    its mean, less the turn from the stride's start to its end spread evenly over it (a
    walk turns from one stride to the next, and within one on a curve)."""
    pct = np.linspace(0.0, 100.0, 101)
    sides = {s: [x for x in strides_of(np.asarray(strikes.get(s, ())))
                 if x[0] >= times[0] + skip] for s in ("r", "l")}
    mean, sd, used, count = {}, {}, {}, {}
    for name, y in angles.items():
        side = name[-1] if name[-2:] in ("_r", "_l") else ("r" if sides["r"] else "l")
        st = sides[side]
        if not st:
            continue
        curves = np.array([np.interp(a + pct / 100.0 * (b - a), times, y) for a, b in st])
        if name in HEADINGS:  # about the stride's walking direction: a cycle ends where it
            # began, so what it turned from start to end is the walk's curve, spread evenly
            curves -= (curves[:, -1:] - curves[:, :1]) * (pct / 100.0)
            curves -= curves.mean(axis=1, keepdims=True)
        mean[name] = curves.mean(axis=0)
        sd[name] = curves.std(axis=0, ddof=1) if len(st) > 1 else np.zeros_like(pct)
        used[name] = side
        count[name] = len(st)
    return GaitCycles(pct, mean, sd, {s: tuple(v) for s, v in sides.items()}, count)
