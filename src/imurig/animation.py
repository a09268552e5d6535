"""Animation: a skeleton's local rotations over time, and saving it to a file."""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import frames as fr
from . import quat as Q
from .errors import ImuRigError
from .formats import REGISTRY
from .reports import ClipReport, ReadOnlyState, RetargetReport, readonly
from .skeleton import Skeleton

MAX_RESAMPLED_FRAMES = 50_000_000  # a day at 500 Hz: beyond it the time stamps are wrong


def sample_rotations(times_src, q_src, times_dst) -> np.ndarray:
    """Rotations ``q_src`` (N, ..., 4) at ``times_src`` (N,) slerped to ``times_dst`` (M,);
    times outside the source range take the first or last sample. Returns (M, ..., 4)."""
    t = np.asarray(times_src, float)
    u_t = np.asarray(times_dst, float)
    q = Q.asquat(q_src)
    if t.size == 1:
        return np.repeat(q, u_t.size, axis=0)
    i = np.clip(np.searchsorted(t, u_t, side="right") - 1, 0, t.size - 2)
    u = np.clip((u_t - t[i]) / (t[i + 1] - t[i]), 0.0, 1.0)
    u = u.reshape(u.shape + (1,) * (q.ndim - 2))
    return Q.slerp(q[i], q[i + 1], u)


@dataclass(frozen=True)
class Animation(ReadOnlyState):
    """Motion of a :class:`Skeleton`; immutable (a change is a new one: :meth:`with_report`,
    :meth:`at`, :meth:`in_frame`, :func:`dataclasses.replace`).

    ``times`` (N,) seconds; ``local`` (N, J, 4) ``q_PJ`` w-first in the skeleton's frame;
    ``root_translation`` (N, 3) position of the root joint in its parent's coordinates (the
    three arrays read-only); ``report`` what made it found: the mapper's
    :class:`imurig.reports.RetargetReport` (held samples, heading used, ...) or a reader's
    :class:`imurig.reports.ClipReport`.
    """

    skeleton: Skeleton
    times: np.ndarray
    local: np.ndarray
    root_translation: np.ndarray | None = None
    report: RetargetReport | ClipReport = field(default_factory=ClipReport)

    def __post_init__(self):
        times = np.asarray(self.times, dtype=np.float64)
        local = np.asarray(self.local, dtype=np.float64)
        N, J = times.shape[0], self.skeleton.n_joints
        if local.shape != (N, J, 4):
            raise ValueError(f"local rotations must be ({N}, {J}, 4), got {local.shape}")
        if not isinstance(self.report, (RetargetReport, ClipReport)):
            raise TypeError("Animation.report must be a RetargetReport or a ClipReport "
                            "(imurig.reports)")
        rt = self.root_translation
        if rt is None:
            roots = np.nonzero(self.skeleton.parents < 0)[0]
            rt = np.tile(self.skeleton.offsets[roots[0]], (N, 1))
        set_ = object.__setattr__
        set_(self, "times", readonly(times))
        set_(self, "local", readonly(local))
        set_(self, "root_translation", readonly(np.asarray(rt, dtype=np.float64)))

    def with_report(self, report: RetargetReport | ClipReport) -> Animation:
        """The same motion with another report."""
        return replace(self, report=report)

    @property
    def n_frames(self) -> int:
        return self.times.shape[0]

    @property
    def driven_bones(self) -> list[str] | None:
        """The canonical bones the recording's sensors drove (the mapper's report, or what a
        file written by imurig recorded), None when unknown (e.g. a motion-capture clip).
        :mod:`imurig.evaluate` compares these by default: the others only follow them."""
        bones = self.report.driven_bones
        if isinstance(self.report, RetargetReport) and not self.report.sensors:
            return None
        return None if bones is None else list(bones)

    @property
    def fps(self) -> float:
        """Mean frame rate (frames per second) from the time stamps."""
        if self.n_frames < 2:
            return 30.0
        return float((self.n_frames - 1) / (self.times[-1] - self.times[0]))

    def at(self, times) -> Animation:
        """The motion at ``times`` (M,): local rotations slerped, the root translation
        interpolated linearly (both held at the ends). A new :class:`Animation`, same
        skeleton."""
        times = np.asarray(times, dtype=np.float64)
        local = sample_rotations(self.times, self.local, times)
        rt = np.stack([np.interp(times, self.times, self.root_translation[:, k])
                       for k in range(3)], axis=-1)
        return Animation(skeleton=self.skeleton, times=times, local=local, root_translation=rt,
                         report=self.report)

    def resample(self, rate: float) -> Animation:
        """The motion on a uniform grid of ``rate`` Hz from the first time stamp to the last
        (for fixed-rate formats such as BVH when the time stamps have gaps or jitter)."""
        rate = float(rate)
        if not (np.isfinite(rate) and rate > 0):
            raise ImuRigError(f"the resampling rate must be a positive number of Hz, got {rate}",
                              fix="give a rate such as --resample 60")
        if self.n_frames < 2:
            return self.at(self.times)
        span = float(self.times[-1] - self.times[0])
        n = int(np.floor(span * rate + 1e-6)) + 1
        if not np.isfinite(span) or n > MAX_RESAMPLED_FRAMES:
            raise ImuRigError(f"resampling {span:.4g} s at {rate:g} Hz would make {n:.3g} frames",
                              expected=f"at most {MAX_RESAMPLED_FRAMES} frames",
                              fix="check the recording's time stamps, or give a lower rate")
        return self.at(self.times[0] + np.arange(n) / rate)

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
        """Write the animation; the writer registered for the extension writes it
        (:mod:`imurig.formats`: .bvh, .glb/.gltf/.vrm, .csv; .fbx through Blender when
        ``blender`` is on PATH); an unknown extension raises :class:`FormatError`.

        Refuses to overwrite the file the rig was loaded from (by inode: a hard or symbolic
        link to it too). The write is atomic (:mod:`imurig.io.atomic`).
        """
        path = Path(path)
        src = self.skeleton.source.path
        if src and os.path.exists(src) and os.path.exists(path) and os.path.samefile(src, path):
            raise ImuRigError(f"refusing to overwrite the input file {path}",
                              file=path, fix="choose another output name with -o")
        REGISTRY.writer(path).write(self, path, **options)
        return path
