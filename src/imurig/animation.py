"""Animation: a skeleton's local rotations over time, and saving it to a file."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import frames as fr
from . import quat as Q
from .errors import ImuRigError
from .skeleton import Skeleton


@dataclass
class Animation:
    """Motion of a :class:`Skeleton`.

    ``times`` (N,) seconds; ``local`` (N, J, 4) ``q_PJ`` w-first in the skeleton's frame;
    ``root_translation`` (N, 3) position of the root joint in its parent's coordinates;
    ``report`` what the mapper noticed (held samples, heading used, ...).
    """

    skeleton: Skeleton
    times: np.ndarray
    local: np.ndarray
    root_translation: np.ndarray | None = None
    report: dict = field(default_factory=dict)

    def __post_init__(self):
        self.times = np.asarray(self.times, dtype=np.float64)
        self.local = np.asarray(self.local, dtype=np.float64)
        N, J = self.times.shape[0], self.skeleton.n_joints
        if self.local.shape != (N, J, 4):
            raise ValueError(f"local rotations must be ({N}, {J}, 4), got {self.local.shape}")
        if self.root_translation is None:
            roots = np.nonzero(self.skeleton.parents < 0)[0]
            self.root_translation = np.tile(self.skeleton.offsets[roots[0]], (N, 1))
        self.root_translation = np.asarray(self.root_translation, dtype=np.float64)

    @property
    def n_frames(self) -> int:
        return self.times.shape[0]

    @property
    def fps(self) -> float:
        """Mean frame rate (frames per second) from the time stamps."""
        if self.n_frames < 2:
            return 30.0
        return float((self.n_frames - 1) / (self.times[-1] - self.times[0]))

    def world(self) -> np.ndarray:
        """World rotations ``q_WJ`` (N, J, 4)."""
        return self.skeleton.fk(self.local)

    def positions(self) -> np.ndarray:
        """World joint positions (N, J, 3)."""
        return self.skeleton.positions(self.local, self.root_translation)

    def world_relative_to_rest(self) -> np.ndarray:
        """``q_WJ(t) ⊗ q_WJ(rest)*`` (N, J, 4): each bone's world motion since the rest pose."""
        return Q.mul(self.world(), Q.conj(self.skeleton.rest_world())[None])

    def in_frame(self, name: str) -> Animation:
        """The same motion written in another named frame (rig converted along)."""
        if fr.get(name).name == fr.get(self.skeleton.frame).name:
            return self
        C = fr.matrix(name, self.skeleton.frame)
        return replace(
            self,
            skeleton=self.skeleton.in_frame(name),
            local=fr.convert_quat_by(self.local, C),
            root_translation=self.root_translation @ C.T,
        )

    def save(self, path, **options) -> Path:
        """Write the animation; the format follows the extension (.bvh, .glb, .gltf, .csv;
        .fbx through Blender when ``blender`` is on PATH).

        Refuses to overwrite the file the rig was loaded from.
        """
        path = Path(path)
        src = self.skeleton.source.get("path")
        if src and Path(src).resolve() == path.resolve():
            raise ImuRigError(f"refusing to overwrite the input file {path}",
                              file=path, fix="choose another output name with -o")
        ext = path.suffix.lower()
        if ext == ".bvh":
            from .io.bvh import write_bvh
            write_bvh(self, path, **options)
        elif ext in (".glb", ".gltf", ".vrm"):
            from .io.gltf import write_glb
            write_glb(self, path, **options)
        elif ext == ".csv":
            from .io.csv import write_animation_csv
            write_animation_csv(self, path, **options)
        elif ext == ".fbx":
            from .io.fbx import write_fbx
            write_fbx(self, path, **options)
        else:
            raise ImuRigError(f"cannot write {path.name}: unknown output format {ext!r}",
                              file=path, expected=".bvh, .glb or .csv",
                              fix="give -o a file name ending in .bvh, .glb or .csv")
        return path
