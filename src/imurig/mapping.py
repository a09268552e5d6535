"""The calibration-free mapper (DESIGN.md section 2).

Frames: ``G`` the recording's earth frame, ``S`` a sensor, ``W`` the rig's world, ``J`` a joint.

1. ``Δ_G(t) = q_GS(t) ⊗ q_GS(t0)*`` per sensor: the unknown mounting cancels.
2. ``Δ_W = H ⊗ (C_WG Δ_G C_WGᵀ) ⊗ H*``: basis change G -> W (:mod:`imurig.frames`) and the
   heading yaw ``H`` about W's up that turns the subject's facing at ``t0`` onto the
   character's own forward (:meth:`Skeleton.facing`).
3. ``q_WJ(t) = Δ_W(t) ⊗ q_WJ(T)`` for joints with a sensor, ``q_WJ(T)`` the rig's canonical
   T-pose (:meth:`Skeleton.tpose_world`: its rest pose unless that is not a T-pose); the
   others keep their T-pose rotation relative to their parent (or are interpolated between
   two sensored joints along a chain).
4. ``q_PJ(t) = q_WP(t)* ⊗ q_WJ(t)``.

The subject stands in a T-pose at ``t0``; the rig's reference is its canonical T-pose
(:mod:`imurig.tpose` normalises A-pose and other rest poses when the rig is loaded).

**Heading alignment** (``align``, :func:`align_headings`). A T-pose taken from another
recording (another session, the subject facing another way) brings its own magnetic heading
per sensor: a field distorted differently at another place or facing turns each sensor's
heading by its own few degrees (-10° to +14° between OpenSense's two standing trials), and
step 1 then rotates each segment's motion axis by that error. With ``align`` = a moment of the
recording where the performer stands as at the calibration, every calibration orientation is
turned about up onto the recording's: ``q_GS(t0) <- Z(ψ_s) ⊗ q_GS(t0)``, ``ψ_s`` the
least-squares yaw of ``q_GS(align) ⊗ q_GS(t0)*``. Heading then comes from the recording,
inclination (what gravity fixes: the mounting's tilt) from the calibration. A different
posture between the two (a trunk leaning differently) is not a heading and stays; the report
gives each sensor's tilt mismatch so that it can be seen.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from . import window
from .animation import Animation
from .errors import MappingError
from .footlock import lock_planted_feet
from .freelimbs import MODES as FREE_MODES
from .freelimbs import reference_world
from .recording import Recording, resolve_bones
from .reports import AlignReport, HeadingReport, RetargetReport
from .rootmotion import ROOT_MODES, RootParams, RootReport, legs_driven, root_motion
from .skeleton import Skeleton

_AXIS = re.compile(r"^\s*(?P<bone>[A-Za-z]+)\s*:\s*(?P<vec>[+-]?[xyz]|"
                   r"[-+0-9.eE]+\s*,\s*[-+0-9.eE]+\s*,\s*[-+0-9.eE]+)\s*$")
_UNIT = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
DEFAULT_HEADING = "auto"
CHUNK = 1 << 15  # frames mapped per array operation in retarget


@dataclass(frozen=True)
class Heading:
    """How the subject's facing at the T-pose is found.

    Either ``sensor_axis``: the axis (sensor coordinates) of the ``bone``'s sensor that points
    forward, as in the seed paper (``"pelvis:+x"``, ``"hips:-z"``, ``"hips:0,0.7,0.7"``), or
    ``degrees``: the compass azimuth of the facing in the earth frame, clockwise seen from
    above from the frame's forward axis (north for earth frames: 0 = north, 90 = east).
    """

    bone: str | None = None
    sensor_axis: tuple[float, float, float] | None = None
    degrees: float | None = None
    auto: bool = False  # from the motion (:mod:`imurig.heading_auto`) where there is one

    @classmethod
    def parse(cls, spec) -> Heading:
        if isinstance(spec, Heading):
            return spec
        s = str(spec).strip()
        if s.lower() == "auto":
            return cls(auto=True)
        try:
            deg = float(spec) if isinstance(spec, (int, float)) else float(s)
        except ValueError:
            deg = None
        if deg is not None:
            if not -360.0 <= deg <= 360.0:  # also nan and inf: an azimuth is an angle
                raise MappingError(f"the heading {spec!r} is not a compass azimuth",
                                   expected="degrees from -360 to 360, or a sensor axis such "
                                            "as pelvis:+x",
                                   fix="write e.g. --heading 90")
            return cls(degrees=deg)
        m = _AXIS.match(s)
        if not m:
            raise MappingError(f"cannot read the heading {spec!r}",
                               expected="pelvis:+x (sensor axis pointing forward) or degrees",
                               fix="write e.g. --heading pelvis:+z or --heading 90")
        bone = m["bone"]
        bone = "hips" if bone.lower() in ("pelvis", "hips") else bone
        vec = m["vec"]
        if vec[-1] in "xyz":
            axis = np.array(_UNIT[vec[-1]]) * (-1.0 if vec[0] == "-" else 1.0)
        else:
            axis = np.array([float(c) for c in vec.split(",")])
            if not (np.all(np.isfinite(axis)) and 0 < np.linalg.norm(axis) < np.inf):
                raise MappingError(f"the heading axis {vec!r} is zero or not finite",
                                   fix="give a non-zero axis, e.g. pelvis:0,0.7,0.7")
        return cls(bone=bone, sensor_axis=tuple(axis / np.linalg.norm(axis)))


def align_headings(q0_GS: np.ndarray, q_GS: np.ndarray, up: np.ndarray, names=None,
                   source=None):
    """Turn each calibration orientation about ``up`` onto a recording's (module docstring).

    ``q0_GS`` (S, 4) the T-pose orientations (sensor -> earth G); ``q_GS`` (n, S, 4) the
    recording's samples in the alignment window, NaN where missing; ``up`` (3,) G's up.
    Returns ``Z(ψ_s) ⊗ q0_s`` (S, 4), ``ψ`` (S,) radians and the tilt left between the two
    poses (S,) radians, the angle of ``Z(ψ_s)* ⊗ mean(q_GS) ⊗ q0_s*``. ``names`` (S,)
    and ``source`` name the sensor and file in errors."""
    S = q0_GS.shape[0]
    psi, tilt = np.zeros(S), np.zeros(S)
    for k in range(S):
        qs = q_GS[:, k][np.all(np.isfinite(q_GS[:, k]), axis=-1)]
        if qs.shape[0] == 0:
            raise MappingError(f"sensor {names[k] if names else k} has no valid sample in "
                               "the alignment window", file=source,
                               fix="choose another --align window")
        psi[k], tilt[k], _ = Q.yaw_onto(qs, q0_GS[k], up)
    return Q.mul(Q.yaw_about(up, psi), q0_GS), psi, tilt


def heading_yaw(q0_GS: np.ndarray, sensor_bones: list[str], heading: Heading,
                G: str, W: str, forward_W: np.ndarray,
                found: str = "") -> tuple[np.ndarray, HeadingReport]:
    """Yaw ``H`` (4,) about W's up that turns the subject's facing onto ``forward_W``.

    ``q0_GS`` (S, 4) the T-pose orientations; returns H and a report of the facing found
    (``found``: how the heading was found, when not given).
    """
    FG, FW = fr.get(G), fr.get(W)
    assumed = ""
    if heading.auto:  # no motion to read (a live T-pose, a viewer): the pelvis's +x
        heading, assumed = Heading(bone="hips", sensor_axis=(1.0, 0.0, 0.0)), \
            " (assumed: --heading auto found no motion to read the facing from)"
    if heading.degrees is not None:
        # compass azimuth: clockwise seen from above = negative about up
        yaw = Q.from_axis_angle(FG.up, -np.deg2rad(heading.degrees))
        facing_G = Q.rotate(yaw, FG.forward)
        how = f"{heading.degrees:g}° azimuth (given)"
    else:
        if heading.bone not in sensor_bones:
            raise MappingError(
                f"the heading needs a sensor on {heading.bone!r} and there is none",
                expected="a sensor assigned to " + heading.bone,
                fix=f"add a {heading.bone} sensor to the map, or give the subject's facing "
                    "in degrees with --heading DEG")
        s = sensor_bones.index(heading.bone)
        facing_G = Q.rotate(q0_GS[s], np.asarray(heading.sensor_axis))
        horiz = V.horizontal(facing_G, FG.up)
        if np.linalg.norm(horiz) < 0.5:
            tilt = np.rad2deg(np.arccos(np.clip(np.linalg.norm(horiz), 0, 1)))
            why = (" (--heading auto found no motion to read the facing from, as in a live "
                   "T-pose, and assumed the pelvis sensor's +x points forward)" if assumed
                   else "")
            raise MappingError(
                f"the {heading.bone} sensor's forward axis is {tilt:.0f}° from horizontal at "
                f"the T-pose, so it cannot give the subject's facing{why}",
                expected="the sensor axis that points forward (e.g. pelvis:+z)",
                fix="name the axis that points forward, or give --heading DEG")
        facing_G = horiz / np.linalg.norm(horiz)
        how = (f"{heading.bone} sensor axis {np.round(heading.sensor_axis, 3).tolist()}"
               + assumed)
    C_WG = fr.matrix(W, G)
    # in W's components, so for a left-handed W the sign is the one from_axis_angle applies
    H = Q.from_axis_angle(FW.up, V.yaw_between(C_WG @ facing_G, forward_W, FW.up))
    # compass azimuth: clockwise seen from above
    az = np.rad2deg(-V.signed_angle(FG.forward, facing_G, FG.up)) % 360
    if found:
        how = found if heading.degrees is not None else f"{how} (assumed: {found})"
    return H, HeadingReport(heading_from=how, facing_azimuth_deg=round(float(az), 3),
                            character_forward=np.round(forward_W, 4).tolist())


def recording_bones(recording: Recording, sensor_map=None, tpose=None):
    """Sensor id -> canonical bone as :func:`retarget` takes it: ``sensor_map`` (a dict) over
    the recording's own, or found from the motion when it is ``"auto"`` or when no sensor is
    named and no map given (:func:`_assignment`); returns (bones, the assignment or None)."""
    bones = dict(recording.bones)
    if sensor_map == "auto" or (not sensor_map and not bones):
        assignment = _assignment(recording, tpose, bones)
        return dict(assignment.bones), assignment
    if sensor_map:
        bones.update(resolve_bones(recording.sensors, sensor_map))
    return bones, None


def _assignment(recording: Recording, tpose, known: dict[str, str]):
    """The sensors' segments found from the motion (:func:`imurig.assign.assign`), the
    named ones kept; the calibration is ``tpose`` when it is a time or window of this
    recording, else its first sample."""
    from .assign import assign

    own = tpose is None or isinstance(tpose, (int, float, str)) or (
        isinstance(tpose, tuple) and not any(isinstance(t, Recording) for t in tpose))
    return assign(recording.q_GS, recording.times, recording.sensors, recording.frame,
                  tpose=tpose if own else None, known=known, source=recording.source)


def _calibration_pose(pose, sk: Skeleton, joints, reference, q_GS, q0_GS, bones, G: str):
    """The reference ``q_WJ(ref)`` for the pose stood at the calibration
    (:mod:`imurig.calibpose`) and how it was found; None when no arm carries a sensor (the
    pose then does not matter)."""
    from . import calibpose

    kind = calibpose.parse(pose)
    sides = calibpose.driven_sides(sk, joints)
    if not sides:
        return reference, None
    how = "given"
    if kind == "auto":
        found = calibpose.detect(q_GS, q0_GS, bones, fr.get(G).up)
        kind, how = ("t", "assumed: " + found.why) if found.pose is None else \
            (found.pose, "from " + found.text().split(" (", 1)[1].rstrip(")"))
    if kind != "t":
        reference = calibpose.pose_world(sk, kind, reference, sides)
    return reference, f"{calibpose.NAMES[kind]} ({how})"


def motion_heading(heading: Heading, q_GS, q0_GS, bones, recording: Recording):
    """``--heading auto`` read from the motion, and an explicit pelvis axis checked against
    it (:func:`imurig.heading_auto.decide`); returns the heading to use and how it was
    found (empty when it is the one given)."""
    from .heading_auto import decide

    if not heading.auto and heading.bone is None:
        return heading, ""
    F = fr.get(recording.frame)
    deg, how = decide(heading.auto, heading.bone, heading.sensor_axis, q_GS, q0_GS, bones,
                      F.up, F.forward, recording.source)
    if deg is not None:
        return Heading(degrees=deg), how
    if heading.auto and "hips" not in bones:
        raise MappingError(f"--heading auto cannot find the facing: {how}, and there is no "
                           "pelvis sensor", file=recording.source,
                           fix="walk a few steps in the recording, or give --heading DEG "
                               "(the subject's compass azimuth at the T-pose)")
    if heading.auto:
        return Heading(bone="hips", sensor_axis=(1.0, 0.0, 0.0)), how
    return heading, ""


def _chains(sk: Skeleton, sensored: np.ndarray):
    """For each unsensored joint lying between two sensored joints on a single chain, yield
    (joint, lower sensored ancestor, upper sensored descendant, weight in [0, 1])."""
    J = sk.n_joints
    pos = sk.rest_positions()
    out = []
    for j in range(J):
        if sensored[j]:
            continue
        a = sk.parents[j]
        while a >= 0 and not sensored[a]:
            a = sk.parents[a]
        if a < 0:
            continue
        # descend while the chain is unbranched
        d, path = j, [j]
        while not sensored[d]:
            kids = sk.children(d)
            if len(kids) != 1:
                # spines branch at the upper chest: follow the child whose subtree is sensored
                kids = [k for k in kids if _subtree_has(sk, k, sensored)]
                if len(kids) != 1:
                    d = -1
                    break
            d = kids[0]
            path.append(d)
        if d < 0:
            continue
        length = np.linalg.norm(pos[d] - pos[a])
        w = np.linalg.norm(pos[j] - pos[a]) / length if length > 0 else 0.5
        out.append((j, a, d, float(np.clip(w, 0, 1))))
    return out


def _subtree_has(sk: Skeleton, j: int, mask: np.ndarray) -> bool:
    stack = [j]
    while stack:
        k = stack.pop()
        if mask[k]:
            return True
        stack.extend(sk.children(k))
    return False


def assign_sensors(sensors: list[str], bones: dict[str, str], sk: Skeleton, source=None):
    """Which sensors drive which joints: returns (sensor columns, joint indices, sensor ids,
    bone names, report). Sensors without a bone or whose bone the rig lacks are reported."""
    used = [(i, s, bones[s]) for i, s in enumerate(sensors) if s in bones]
    if not used:
        raise MappingError(
            "no sensor is assigned to a bone", file=source,
            expected="sensor columns named after bones (hips, rightUpperArm, ...) or a map",
            fix="name the columns after bones, or pass --map MAP.toml with a [sensors] table")
    cols, joints, names, bone_list, lacking = [], [], [], [], []
    for i, s, b in used:
        if b not in sk.humanoid:
            lacking.append(b)
            continue
        if sk.humanoid[b] in joints:
            raise MappingError(f"two sensors drive the bone {b!r}", file=source,
                               fix="assign each bone one sensor")
        cols.append(i)
        joints.append(sk.humanoid[b])
        names.append(s)
        bone_list.append(b)
    if not cols:
        raise MappingError("none of the sensors' bones exists in the rig", file=source,
                           expected="bones among " + ", ".join(sorted(sk.humanoid)),
                           fix="check the rig's humanoid map with `imurig info RIG`")
    report = RetargetReport(unmapped_sensors=[s for s in sensors if s not in bones],
                            bones_not_in_rig=lacking)
    return cols, joints, names, bone_list, report


@dataclass(frozen=True)
class Mapper:
    """The mapping of one calibrated session: sensor orientations ``q_GS`` (..., S, 4) in
    earth frame G -> the rig's local rotations ``q_PJ`` (..., J, 4), steps 1-4 of the module
    docstring with everything that does not depend on time precomputed.

    Every joint's world rotation is ``Δ_src(j) ⊗ q_WJ(T)``: its own sensor's ``Δ_W``, that of
    the nearest driven ancestor (a rigid follower), a slerp between two sensors (interpolated
    chains) or identity. Steps 1-3 are linear in ``q_GS``, so for a single source they fold
    into one 4x4 matrix per joint, ``A_j = R(q_WJ(T)) L(H) R(H*) K_WG R(q_GS(t0)*)``
    (``L``/``R`` the quaternion product matrices, ``K_WG`` the basis change): one call is a
    few array operations over all joints and frames, with no Python loop, for the offline
    path and the live one alike.
    """

    skeleton: Skeleton
    A: np.ndarray          # (J, 4, 4) q_GS(src) -> q_WJ for single-source joints
    D: np.ndarray          # (S, 4, 4) q_GS -> Δ_W per sensor (for interpolated joints)
    src_a: np.ndarray      # (J,) index into [identity] + sensors
    src_b: np.ndarray      # (J,) second source for interpolated joints (== src_a otherwise)
    weight: np.ndarray     # (J,) slerp weight from src_a to src_b
    ref_world: np.ndarray  # (J, 4) q_WJ(T)
    ref_local: np.ndarray  # (J, 4) T-pose local rotations
    varying: np.ndarray    # (J,) bool: local rotation changes over time
    need: np.ndarray       # joints whose world rotation the local ones need
    B_all: np.ndarray      # GEMM blocks for all joints
    B_need: np.ndarray     # GEMM blocks for `need`

    @classmethod
    def build(cls, sk: Skeleton, joints, q0_GS: np.ndarray, G: str, H: np.ndarray, *,
              interpolate: bool = False, reference: np.ndarray | None = None) -> Mapper:
        """``joints`` (S,) the joint each sensor drives; ``q0_GS`` (S, 4) its T-pose sample;
        ``reference`` (J, 4) ``q_WJ(ref)`` (default the canonical T-pose; the free limbs'
        pose, :func:`imurig.freelimbs.reference_world`)."""
        J = sk.n_joints
        sensored = np.zeros(J, bool)
        sensored[list(joints)] = True
        sensor_of = {j: k + 1 for k, j in enumerate(joints)}  # 0 is the identity
        chain = {}
        if interpolate:
            chain = {j: (sensor_of[a], sensor_of[d], w) for j, a, d, w in _chains(sk, sensored)}
        src_a, src_b, weight = np.zeros(J, int), np.zeros(J, int), np.zeros(J)
        for j, p in enumerate(sk.parents):  # once per rig, not per frame
            if j in sensor_of:
                src_a[j] = src_b[j] = sensor_of[j]
            elif j in chain:
                src_a[j], src_b[j], weight[j] = chain[j]
            elif p >= 0:
                src_a[j], src_b[j], weight[j] = src_a[p], src_b[p], weight[p]
        C_WG = fr.matrix(sk.frame, G)
        K_WG = np.eye(4)
        K_WG[1:, 1:] = np.linalg.det(C_WG) * C_WG
        H = np.asarray(H, float)
        D = Q.left_matrix(H) @ Q.right_matrix(Q.conj(H)) @ K_WG \
            @ Q.right_matrix(Q.conj(np.asarray(q0_GS, float)))            # (S, 4, 4)
        D = np.concatenate((np.eye(4)[None], D))                          # identity source
        q_WJ_T = sk.tpose_world() if reference is None else np.asarray(reference, float)
        A = Q.right_matrix(q_WJ_T) @ D[src_a]                             # (J, 4, 4)
        # a joint driven like its parent keeps its T-pose local rotation: only the others
        # (and their parents) need computing, so the work grows with sensors, not joints
        par = sk.parents
        varying = np.array([(src_a[j], src_b[j], weight[j]) != (src_a[p], src_b[p], weight[p])
                            if p >= 0 else src_a[j] > 0 or src_b[j] > 0 for j, p in enumerate(par)])
        need = np.unique(np.concatenate((np.nonzero(varying)[0],
                                         par[varying][par[varying] >= 0]))).astype(int)
        return cls(skeleton=sk, A=A, D=D, src_a=src_a, src_b=src_b, weight=weight,
                   ref_world=q_WJ_T, ref_local=sk.local_from_world(q_WJ_T), varying=varying,
                   need=need, B_all=_gemm_blocks(A, src_a, len(D)),
                   B_need=_gemm_blocks(A[need], src_a[need], len(D)))

    def _ext(self, q_GS: np.ndarray) -> np.ndarray:
        """``q_GS`` (..., S, 4) with the identity source in front: (..., 1 + S, 4)."""
        q_GS = np.asarray(q_GS, float)
        one = np.broadcast_to(Q.IDENTITY, q_GS.shape[:-2] + (1, 4))
        return np.concatenate((one, q_GS), axis=-2)

    def delta_W(self, q_GS: np.ndarray) -> np.ndarray:
        """``Δ_W`` (..., S, 4): each sensor's rotation since the T-pose, in the rig's world."""
        return np.einsum("sij,...sj->...si", self.D[1:], q_GS)

    def _world(self, ext_GS: np.ndarray, joints: np.ndarray, B: np.ndarray) -> np.ndarray:
        """``q_WJ`` (..., len(joints), 4) from the extended ``q_GS`` (:meth:`_ext`)."""
        flat = ext_GS.reshape(ext_GS.shape[:-2] + (-1,))
        q_WJ = _product(flat, B).reshape(ext_GS.shape[:-2] + (len(joints), 4))
        mixed = self.src_a[joints] != self.src_b[joints]
        if np.any(mixed):
            js = joints[mixed]
            delta_W = np.einsum("sij,...sj->...si", self.D, ext_GS)
            between = Q.slerp(delta_W[..., self.src_a[js], :], delta_W[..., self.src_b[js], :],
                              self.weight[js])
            q_WJ[..., mixed, :] = Q.mul(between, self.ref_world[js])
        return q_WJ

    def world(self, q_GS: np.ndarray) -> np.ndarray:
        """World rotations ``q_WJ`` (..., J, 4) of every joint."""
        return self._world(self._ext(q_GS), np.arange(self.skeleton.n_joints), self.B_all)

    def local(self, q_GS: np.ndarray) -> np.ndarray:
        """Local rotations ``q_PJ`` (..., J, 4), what a rig file stores."""
        ext_GS = self._ext(q_GS)
        q_WJ = self._world(ext_GS, self.need, self.B_need)  # the joints in `need`, in order
        pos = np.full(self.skeleton.n_joints, -1)
        pos[self.need] = np.arange(len(self.need))
        var = np.nonzero(self.varying)[0]
        par = self.skeleton.parents[var]
        q_WP = np.broadcast_to(self.skeleton.root_parent,
                               q_WJ.shape[:-2] + (len(var), 4)).copy()
        has = par >= 0
        q_WP[..., has, :] = q_WJ[..., pos[par[has]], :]
        q_PJ = np.broadcast_to(self.ref_local, ext_GS.shape[:-2] + self.ref_local.shape).copy()
        q_PJ[..., var, :] = Q.mul(Q.conj(q_WP), q_WJ[..., pos[var], :])
        return q_PJ


def _gemm_blocks(A: np.ndarray, src: np.ndarray, n_src: int) -> np.ndarray:
    """Block matrix ``B`` ((n_src*4), (J*4)) with ``flat(q_ext) @ B = flat(A_j q_src(j))``."""
    J = len(src)
    B = np.zeros((n_src, 4, J, 4))
    B[src, :, np.arange(J), :] = np.swapaxes(A, -1, -2)
    return B.reshape(n_src * 4, J * 4)


#: OpenBLAS multiplies on one thread below m·n·k = 65536·4 and splits a larger product over
#: its threads, with kernels whose sums round differently in the last bit: row blocks below
#: that bound keep every product on the one-thread path, so the mapping (and the bytes of a
#: BVH) do not depend on how many BLAS threads the process has (Dask's workers have one),
#: and on two cores it measured no slower than the single product.
_ONE_THREAD_MNK = 262_144


def _product(flat: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``flat @ B`` for ``flat`` (..., K), in row blocks OpenBLAS keeps on one thread."""
    rows = flat.reshape(-1, flat.shape[-1])
    block = max(1, (_ONE_THREAD_MNK - 1) // max(1, B.shape[0] * B.shape[1]))
    if len(rows) <= block:
        return flat @ B
    out = np.empty((len(rows), B.shape[1]))
    for i in range(0, len(rows), block):
        np.matmul(rows[i:i + block], B, out=out[i:i + block])
    return out.reshape(flat.shape[:-1] + (B.shape[1],))


def retarget(recording: Recording, rig: Skeleton, sensor_map: dict[str, str] | None = None,
             tpose=None, heading=DEFAULT_HEADING, target_frame: str | None = None,
             interpolate: bool = False, align=None, root: str = "auto",
             free_limbs: str = "relaxed", pose: str = "auto",
             root_params: RootParams | None = None) -> Animation:
    """Map a recording onto a rig (module docstring) and return the :class:`Animation`.

    ``recording.q_GS`` (N, S, 4) in earth frame G; ``rig`` a T-pose skeleton; ``sensor_map``
    id -> canonical bone overriding ``recording.bones``, or ``"auto"``: the sensors without a
    bone found from the motion (:mod:`imurig.assign`; also when no sensor has a bone and no
    map is given, the report's ``assignment``); ``tpose`` None (first sample), a time
    in seconds or a window ``(t0, t1)`` / ``"t0:t1"`` averaged with :func:`quat.mean`, or a
    separate calibration :class:`Recording` (its first sample) or ``(Recording, time|window)``;
    ``heading`` a :class:`Heading` spec, default ``"auto"`` (from the knees,
    :mod:`imurig.heading_auto`; ``"pelvis:+x"``: the pelvis sensor's +x points forward at the
    T-pose); ``target_frame`` the frame of the output (default the rig's own);
    ``interpolate`` spreads the motion over unsensored joints between two sensored ones;
    ``align`` a time or window of ``recording`` where the performer stands as at the T-pose:
    each sensor's T-pose heading is re-aligned there (:func:`align_headings`; for a T-pose
    from another session); ``root`` ``"legs"`` (root translation from the legs,
    :mod:`imurig.rootmotion`; needs sensors on both thighs and shanks; planted feet kept put
    by two-bone leg IK where the root alone cannot, :mod:`imurig.footlock`), ``"fixed"`` (the
    root at its rest position) or ``"auto"`` (legs when those sensors exist, the root alone:
    the sensored rotations untouched); ``free_limbs`` the
    pose of bones no sensor drives, ``"relaxed"``, ``"rest"`` or ``"tpose"``
    (:mod:`imurig.freelimbs`); ``pose`` the pose stood at the calibration, ``"t"``, ``"n"``,
    ``"a"`` or ``"auto"`` (from the elbows, :mod:`imurig.calibpose`); ``root_params`` the
    stance detector's :class:`imurig.rootmotion.RootParams` (default its defaults). Missing
    samples hold the last valid pose; the counts are in ``animation.report``.
    """
    if root not in ("auto",) + ROOT_MODES:
        raise MappingError(f"unknown root mode {root!r}", expected="legs, fixed or auto",
                           fix="use --root legs or --root fixed")
    if free_limbs not in FREE_MODES:
        raise MappingError(f"unknown free-limbs mode {free_limbs!r}",
                           expected=", ".join(FREE_MODES), fix="use --free-limbs relaxed")
    sk = rig.in_frame(target_frame) if target_frame else rig
    bones, assignment = recording_bones(recording, sensor_map, tpose)
    cols, joints, names, bone_list, assigned = assign_sensors(recording.sensors, bones, sk,
                                                              recording.source)
    report: dict = {}  # RetargetReport fields, beyond the assignment's
    q_GS, held = window.fill_missing(recording.q_GS[:, cols])
    never = ~np.any(~held, axis=0)
    if np.any(never):
        raise MappingError("sensor(s) " + ", ".join(np.array(names)[never]) + " have no "
                           "valid sample", file=recording.source,
                           fix="remove them from the map or fix the recording")
    calib = recording
    if isinstance(tpose, Recording):
        calib, tpose = tpose, None
    elif isinstance(tpose, tuple) and tpose and isinstance(tpose[0], Recording):
        calib, tpose = tpose[0], tpose[1]
    if calib is recording:
        q0_GS, win = window.tpose_reference(q_GS, ~held, recording.times, tpose, names,
                                         recording.source)
    else:
        missing = [s for s in names if s not in calib.sensors]
        if missing:
            raise MappingError("the T-pose recording has no sensor " + ", ".join(missing),
                               file=calib.source, fix="calibrate with a recording of the "
                                                      "same sensors")
        cal_GS = calib.q_GS[:, [calib.sensors.index(s) for s in names]]
        cal_GS = fr.convert_quat(cal_GS, calib.frame, recording.frame)
        cal_GS, cheld = window.fill_missing(cal_GS)
        q0_GS, win = window.tpose_reference(cal_GS, ~cheld, calib.times, tpose, names,
                                            calib.source)
        report["tpose_recording"] = calib.source
    if align is not None:
        awin = window.indices(recording.times, align, "alignment")
        qa_GS = np.where(held[awin][..., None], np.nan, q_GS[awin])
        q0_GS, psi, tilt = align_headings(q0_GS, qa_GS, fr.get(recording.frame).up, names,
                                          recording.source)
        report["align"] = AlignReport(
            window_s=(float(recording.times[awin[0]]), float(recording.times[awin[-1]])),
            heading_change_deg={s: round(float(np.degrees(p)), 3)
                                for s, p in zip(names, psi, strict=True)},
            tilt_mismatch_deg={s: round(float(np.degrees(t)), 3)
                               for s, t in zip(names, tilt, strict=True)})

    heading, found = motion_heading(Heading.parse(heading), q_GS, q0_GS, bone_list, recording)
    H, report["heading"] = heading_yaw(q0_GS, bone_list, heading, recording.frame, sk.frame,
                                       sk.facing(), found)

    reference, free_report = reference_world(sk, joints, free_limbs)
    reference, report["calibration_pose"] = _calibration_pose(pose, sk, joints, reference,
                                                              q_GS, q0_GS, bone_list,
                                                              recording.frame)
    mapper = Mapper.build(sk, joints, q0_GS, recording.frame, H, interpolate=interpolate,
                          reference=reference)
    q_PJ = np.empty((recording.n_frames, sk.n_joints, 4))
    var = np.nonzero(mapper.varying)[0]
    prev_PJ = None
    for a in range(0, recording.n_frames, CHUNK):  # chunks bound the temporaries' memory
        part_PJ = mapper.local(q_GS[a:a + CHUNK])
        if prev_PJ is not None:  # carry the sign across the chunk boundary
            flip = np.sum(part_PJ[:1, var] * prev_PJ, -1) < 0
            part_PJ[:, var] *= np.where(flip, -1.0, 1.0)[..., None]
        part_PJ[:, var] = Q.continuous(part_PJ[:, var], axis=0)
        prev_PJ = part_PJ[-1:, var]
        q_PJ[a:a + CHUNK] = part_PJ
    report["sensors"] = {s: {"bone": b, "held_samples": int(held[:, k].sum())}
                         for k, (s, b) in enumerate(zip(names, bone_list, strict=True))}
    report["tpose_frames"] = (int(win[0]), int(win[-1]))
    report["frame"] = sk.frame
    if assignment is not None:
        report["assignment"] = {s: {"bone": b, "confidence": assignment.confidence[s],
                                    "how": assignment.how.get(s, "")}
                                for s, b in assignment.bones.items()}
    report["free_limbs"] = free_report
    why = legs_driven(bone_list)
    if root == "legs" and why:
        raise MappingError(f"--root legs: {why}", file=recording.source,
                           fix="add the leg sensors to the map, or use --root fixed")
    root_translation = None
    if root == "fixed" or why:
        report["root_motion"] = RootReport(mode="fixed", why=None if root == "fixed" else why)
    else:
        root_translation, report["root_motion"], steps = root_motion(
            sk, q_PJ, recording.times, params=root_params)
        if root == "legs" and steps is not None:  # the legs keep both planted feet put
            q_PJ, lock = lock_planted_feet(sk, q_PJ, recording.times, root_translation, steps,
                                           params=root_params)
            report["root_motion"] = replace(report["root_motion"], foot_lock=lock)
    return Animation(skeleton=sk, times=recording.times, local=q_PJ,
                     root_translation=root_translation,
                     report=replace(assigned, **report, rig_tpose=sk.source.tpose))
