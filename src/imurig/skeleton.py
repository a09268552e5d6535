"""Skeleton: joints, hierarchy, rest pose, forward kinematics, facing.

Frames: ``W`` is the rig's world (a named frame of :mod:`imurig.frames`, ``Skeleton.frame``),
``P`` a joint's parent, ``J`` the joint. The root joint's parent frame is ``root_parent``
(``q_W,root``: e.g. a glTF armature node's world rotation; identity for BVH).

* ``rest_local[j]`` is ``q_PJ`` at rest, ``offsets[j]`` the position of J in P's coordinates
  (world units, scale baked in), so that ``p_WJ = p_WP + rotate(q_WP, offsets[j])``.
* Forward kinematics composes ``q_WJ = q_WP ⊗ q_PJ`` down the hierarchy for all frames at
  once: one Python step per joint, vectorised over time.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import frames as fr
from . import quat as Q
from . import vec as V
from .errors import RigError
from .reports import ReadOnlyState, RigSource, freeze, readonly


@dataclass(frozen=True)
class Skeleton(ReadOnlyState):
    """A rig's joint hierarchy and rest pose (see the module docstring for frames); immutable
    (a change is a new one: :meth:`in_frame`, :meth:`with_source`, :func:`dataclasses.replace`;
    the arrays are read-only).

    Attributes: ``names`` (J,), ``parents`` (J,) int with -1 for roots and parents before
    children, ``rest_local`` (J, 4) ``q_PJ``, ``offsets`` (J, 3), ``frame`` the world frame
    name, ``humanoid`` canonical bone -> joint index, ``root_parent`` (4,) ``q_W,root-parent``,
    ``root_parent_position`` (3,), ``end_sites`` joint index -> (3,) tip offset (for BVH),
    ``source`` where it came from and what the writers need to reproduce the original file
    (:class:`imurig.reports.RigSource`: ``kind``, ``path``, the glTF ``document``...),
    ``tpose_correction`` (J, 4) or None: world-frame rotations ``c_j`` that bring the rest pose
    to the canonical T-pose, ``q_WJ(T) = c_j ⊗ q_WJ(rest)`` (None: the rest pose is one).
    """

    names: list[str]
    parents: np.ndarray
    rest_local: np.ndarray
    offsets: np.ndarray
    frame: str  # named by every maker of a rig: there is no default world frame
    humanoid: dict[str, int] = field(default_factory=dict)
    root_parent: np.ndarray = field(default_factory=lambda: Q.identity())
    root_parent_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    name: str = "rig"
    source: RigSource = field(default_factory=RigSource)
    tpose_correction: np.ndarray | None = None

    def __post_init__(self):
        if not isinstance(self.source, RigSource):
            raise TypeError("Skeleton.source must be a RigSource (imurig.reports)")
        set_ = object.__setattr__
        set_(self, "names", tuple(self.names))
        set_(self, "parents", readonly(np.asarray(self.parents, dtype=np.int64)))
        set_(self, "rest_local",
             readonly(Q.normalize(np.asarray(self.rest_local, dtype=np.float64))))
        set_(self, "offsets", readonly(np.asarray(self.offsets, dtype=np.float64)))
        set_(self, "root_parent",
             readonly(Q.normalize(np.asarray(self.root_parent, dtype=np.float64))))
        set_(self, "root_parent_position",
             readonly(np.asarray(self.root_parent_position, dtype=np.float64)))
        set_(self, "humanoid", freeze(dict(self.humanoid)))
        set_(self, "end_sites", freeze({int(j): readonly(np.asarray(v, dtype=np.float64))
                                        for j, v in self.end_sites.items()}))
        if self.tpose_correction is not None:
            set_(self, "tpose_correction",
                 readonly(np.asarray(self.tpose_correction, dtype=np.float64)))
        J = len(self.names)
        if self.parents.shape != (J,) or self.rest_local.shape != (J, 4) \
                or self.offsets.shape != (J, 3):
            raise RigError(
                f"skeleton {self.name!r}: inconsistent sizes (names {J}, parents "
                f"{self.parents.shape}, rest_local {self.rest_local.shape}, offsets "
                f"{self.offsets.shape})")
        for j, p in enumerate(self.parents):
            if p >= j:
                raise RigError(f"skeleton {self.name!r}: joint {self.names[j]!r} comes before "
                               "its parent; joints must be in topological order")
        fr.get(self.frame)

    # -- queries ---------------------------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Joint index of a joint name or a canonical humanoid bone name."""
        if name in self.humanoid:
            return self.humanoid[name]
        try:
            return self.names.index(name)
        except ValueError:
            raise RigError(f"rig {self.name!r} has no joint or humanoid bone {name!r}",
                           expected="one of: " + ", ".join(sorted(self.humanoid) or self.names),
                           fix="check the bone name or the rig's humanoid map "
                               "(`imurig info RIG`)") from None

    def bone_of_joint(self) -> dict[int, str]:
        """Joint index -> canonical humanoid bone name."""
        return {j: b for b, j in self.humanoid.items()}

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    # -- kinematics ------------------------------------------------------------------------
    def fk(self, local: np.ndarray) -> np.ndarray:
        """World rotations ``q_WJ`` (..., J, 4) from local rotations ``q_PJ`` (..., J, 4)."""
        q_PJ = np.asarray(local, dtype=np.float64)
        q_WJ = np.empty_like(q_PJ)
        for j, p in enumerate(self.parents):
            q_WP = self.root_parent if p < 0 else q_WJ[..., p, :]
            q_WJ[..., j, :] = Q.mul(q_WP, q_PJ[..., j, :])
        return q_WJ

    def local_from_world(self, world: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`fk`: ``q_PJ = q_WP* ⊗ q_WJ`` for ``(..., J, 4)``."""
        q_WJ = np.asarray(world, dtype=np.float64)
        q_WP = np.empty_like(q_WJ)
        roots = self.parents < 0
        q_WP[..., roots, :] = self.root_parent
        q_WP[..., ~roots, :] = q_WJ[..., self.parents[~roots], :]
        return Q.mul(Q.conj(q_WP), q_WJ)

    def positions(self, local: np.ndarray, root_translation=None) -> np.ndarray:
        """World joint positions ``(..., J, 3)``; ``root_translation`` (..., 3) replaces the
        root's offset (in the root parent's coordinates) when given."""
        q_PJ = np.asarray(local, dtype=np.float64)
        q_WJ = self.fk(q_PJ)
        p_WJ = np.empty(q_PJ.shape[:-1] + (3,))
        for j, p in enumerate(self.parents):
            if p < 0:
                off_P = self.offsets[j] if root_translation is None else root_translation
                p_WJ[..., j, :] = self.root_parent_position + Q.rotate(self.root_parent, off_P)
            else:
                p_WJ[..., j, :] = p_WJ[..., p, :] + Q.rotate(q_WJ[..., p, :], self.offsets[j])
        return p_WJ

    def rest_world(self) -> np.ndarray:
        """Rest world rotations ``q_WJ(rest)`` (J, 4)."""
        return self.fk(self.rest_local)

    def tpose_world(self) -> np.ndarray:
        """World rotations ``q_WJ(T)`` (J, 4) of the canonical T-pose the mapper refers to."""
        rest = self.rest_world()
        if self.tpose_correction is None:
            return rest
        return Q.mul(self.tpose_correction, rest)

    def tpose_local(self) -> np.ndarray:
        """Local rotations (J, 4) of the canonical T-pose."""
        return self.local_from_world(self.tpose_world())

    def rest_positions(self) -> np.ndarray:
        """Rest world positions (J, 3)."""
        return self.positions(self.rest_local)

    # -- facing and pose kind -------------------------------------------------------------
    def facing(self) -> np.ndarray:
        """The character's forward (3,) in its world frame, from the geometry of the pose the
        mapper refers to (:meth:`tpose_world`; the rest pose when there is no correction);
        see :meth:`facing_of`."""
        pose = self.rest_local if self.tpose_correction is None else self.tpose_local()
        return self.facing_of(self.positions(pose))

    def facing_of(self, positions: np.ndarray) -> np.ndarray:
        """Forward (3,) of a pose with joint positions ``positions`` (J, 3) in W.

        ``left`` is the right-to-left vector between the upper legs (or the upper arms, or
        the shoulders), ``forward = left × up`` in the right-handed reference frame, projected
        horizontal. Falls back to the frame's conventional forward when the rig has no sides.
        """
        F = fr.get(self.frame)
        pos = np.asarray(positions, float)
        left = None
        for lb, rb in (("leftUpperLeg", "rightUpperLeg"), ("leftUpperArm", "rightUpperArm"),
                       ("leftShoulder", "rightShoulder")):
            if lb in self.humanoid and rb in self.humanoid:
                d = pos[self.humanoid[lb]] - pos[self.humanoid[rb]]
                d = V.horizontal(d, F.up)
                if np.linalg.norm(d) > 1e-9:
                    left = d / np.linalg.norm(d)
                    break
        if left is None:
            return F.forward
        C_RW = F.C_FR.T  # reference <- W
        fwd_R = np.cross(C_RW @ left, np.array([0.0, 0.0, 1.0]))
        fwd = F.C_FR @ fwd_R
        return fwd / np.linalg.norm(fwd)

    def arm_elevation_deg(self, local: np.ndarray | None = None) -> float | None:
        """Mean elevation of the upper-arm -> hand vectors above horizontal (degrees; 0 in a
        T-pose, about -45 in an A-pose, -90 arms down) in the pose ``local`` (J, 4) (default
        the rest pose); None without arms."""
        up = fr.get(self.frame).up
        pos = self.positions(self.rest_local if local is None else local)
        el = []
        for side in ("left", "right"):
            a, h = self.humanoid.get(side + "UpperArm"), self.humanoid.get(side + "Hand")
            if a is None or h is None:
                continue
            d = pos[h] - pos[a]
            if np.linalg.norm(d) > 0:
                el.append(np.rad2deg(np.arcsin(np.clip(np.dot(d, up) / np.linalg.norm(d),
                                                       -1, 1))))
        return float(np.mean(el)) if el else None

    def pose_kind(self, local: np.ndarray | None = None) -> tuple[str, float | None]:
        """Kind of the pose ``local`` (J, 4) (default the rest pose) and its arm elevation:
        ``"T-pose"``, ``"A-pose"``, ``"arms down"``, ``"arms up"``, ``"not upright"`` (the
        hips -> head vector more than 37° from up, e.g. a Bandai BVH at zero rotation) or
        ``"unknown"``."""
        local = self.rest_local if local is None else local
        el = self.arm_elevation_deg(local)
        h, t = self.humanoid.get("hips"), self.humanoid.get("head")
        if h is not None and t is not None:
            pos = self.positions(local)
            d = pos[t] - pos[h]
            if np.linalg.norm(d) > 0 and \
                    np.dot(d, fr.get(self.frame).up) < 0.8 * np.linalg.norm(d):
                return "not upright", el
        if el is None:
            return "unknown", el
        if abs(el) <= 10:
            return "T-pose", el
        if el > 10:
            return "arms up", el
        return ("A-pose" if el > -65 else "arms down"), el

    def rest_pose_kind(self) -> str:
        """:meth:`pose_kind` of the rest pose."""
        return self.pose_kind()[0]

    def with_source(self, source: RigSource) -> Skeleton:
        """The same rig with another :class:`imurig.reports.RigSource`."""
        return replace(self, source=source)

    # -- frames ----------------------------------------------------------------------------
    def in_frame(self, name: str) -> Skeleton:
        """The same rig with every rotation and offset written in another named frame."""
        if fr.get(name).name == fr.get(self.frame).name:
            return self
        C = fr.matrix(name, self.frame)
        return replace(
            self,
            rest_local=fr.convert_quat_by(self.rest_local, C),
            offsets=self.offsets @ C.T,
            root_parent=fr.convert_quat_by(self.root_parent, C),
            root_parent_position=C @ self.root_parent_position,
            end_sites={j: C @ v for j, v in self.end_sites.items()},
            frame=fr.get(name).name,
            tpose_correction=None if self.tpose_correction is None
            else fr.convert_quat_by(self.tpose_correction, C),
        )

    def summary(self) -> dict:
        """Plain-data description for ``imurig info``."""
        F = fr.get(self.frame)
        fwd = self.facing()
        axis = "".join(
            ("+" if c > 0 else "-") + "xyz"[i] for i, c in enumerate(fwd) if abs(c) > 0.9
        ) or np.array2string(fwd, precision=2)
        return {
            "name": self.name,
            "joints": self.n_joints,
            "frame": F.name,
            "humanoid_bones": len(self.humanoid),
            "facing": axis,
            "rest_pose": self.rest_pose_kind(),
            "arm_elevation_deg": None if self.arm_elevation_deg() is None
            else round(self.arm_elevation_deg(), 1),
            "source": self.source.kind or "built-in",
        }
