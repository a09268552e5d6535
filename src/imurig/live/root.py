"""Root motion on the live path: :class:`imurig.rootmotion.RootMotion` (the causal stance
logic the offline retarget runs over a whole take) fed one output frame at a time, per mapper.

``mode`` as ``imurig retarget --root``: ``"legs"`` (needs sensors on both thighs and shanks;
refused at the start otherwise), ``"fixed"`` (the root at its rest offset, the old
behaviour) or ``"auto"`` (legs when those sensors are mapped, else fixed with the reason in
:attr:`LiveRoot.why`). The causal logic looks at no future frame
(:data:`imurig.rootmotion.LATENCY_FRAMES` = 0), so root motion adds no frame of latency, only
its computing time (``python -m bench.live_root``, docs/performance.md).

No frame stops a session: a frame whose root cannot be computed (a non-finite pose, a time
that goes backwards) keeps the last root and counts in :attr:`LiveRoot.errors`.
"""

from __future__ import annotations

import numpy as np

from ..errors import ImuRigError
from ..rootmotion import ROOT_MODES, RootMotion, legs_driven

MODES = ("auto",) + ROOT_MODES
PLANTED = 0.5  # a foot is planted while one of its contact points has this much weight


class LiveRoot:
    """The root of one mapper's rig (``skeleton``, the canonical ``bones`` its sensors drive)
    in session mode ``mode``; :meth:`step` gives each frame's root translation."""

    def __init__(self, skeleton, bones, mode: str = "auto"):
        if mode not in MODES:
            raise ImuRigError(f"unknown root mode {mode!r}", expected=", ".join(MODES),
                              fix="use --root legs, --root fixed or --root auto")
        self.skeleton = skeleton
        self.rest = skeleton.offsets[int(np.nonzero(skeleton.parents < 0)[0][0])].copy()
        self.motion = None
        self.why = None if mode != "fixed" else "--root fixed"
        self.errors = 0
        if mode != "fixed":
            why = legs_driven(bones)
            if why is None:
                try:
                    self.motion = RootMotion(skeleton)
                except ValueError as e:  # the rig's feet do not hang from its legs
                    why = f"the rig {skeleton.name!r}: {e}"
            if why is not None and mode == "legs":
                raise ImuRigError(f"--root legs: {why}",
                                  fix="add the leg sensors to the map, or use --root fixed")
            self.why = why
        self.root = self.rest.copy()
        self.planted = np.zeros(2, bool)

    @property
    def moving(self) -> bool:
        return self.motion is not None

    def reset(self) -> None:
        """A new T-pose: the character stands again where it stood at rest."""
        if self.motion is not None:
            self.motion.reset()
        self.root = self.rest.copy()
        self.planted[:] = False

    def steps(self, times: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Root translations (n, 3) and planted flags (n, 2) of ``n`` frames in time order
        (``times`` (n,), ``local`` (n, J, 4)): one chunk for the stance logic when every frame
        is finite (its forward kinematics vectorised), else frame by frame."""
        n = len(times)
        if self.motion is None:
            return np.tile(self.root, (n, 1)), np.zeros((n, 2), bool)
        if np.all(np.isfinite(times)) and np.all(np.isfinite(local)):
            r = self.motion.step(local, np.asarray(times, float))
            if np.all(np.isfinite(r.root_translation)):
                side = self.motion.geometry.side
                planted = np.stack([r.weights[:, side == k].max(axis=1) >= PLANTED
                                    for k in range(2)], axis=1)
                self.root, self.planted = r.root_translation[-1].copy(), planted[-1].copy()
                return r.root_translation, planted
            self.errors += 1  # a non-finite root from finite frames: hold the last good one
            return np.tile(self.root, (n, 1)), np.zeros((n, 2), bool)
        roots, planted = np.empty((n, 3)), np.zeros((n, 2), bool)
        for i in range(n):
            roots[i] = self.step(float(times[i]), local[i])
            planted[i] = self.planted
        return roots, planted

    def step(self, t: float, local: np.ndarray) -> np.ndarray:
        """The root translation (3,) for local rotations ``local`` (J, 4) at sample time
        ``t``; also sets :attr:`planted` (left, right)."""
        if self.motion is None:
            return self.root
        try:
            if not (np.isfinite(t) and np.all(np.isfinite(local))):
                raise ValueError("a non-finite frame")
            r = self.motion.step(local, float(t))
            root = r.root_translation[0]
            if not np.all(np.isfinite(root)):
                raise ValueError("a non-finite root")
        except (ValueError, FloatingPointError):
            self.errors += 1
            return self.root
        side = self.motion.geometry.side
        self.planted = np.array([r.weights[0, side == k].max() >= PLANTED for k in range(2)])
        self.root = root
        return root
