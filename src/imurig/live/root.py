"""Root motion on the live path: :class:`imurig.rootmotion.RootMotion` (the causal stance
logic the offline retarget runs over a whole take) fed the output frames as they come, per
mapper, and with ``--root legs`` the foot locking by leg IK of :class:`imurig.footlock.
FootLock` after it, as ``imurig retarget --root legs`` does: the same classes, so a live take's
root and foot-locked rotations are the offline ones.

``mode`` as ``imurig retarget --root``: ``"legs"`` (needs sensors on both thighs and shanks;
refused at the start otherwise; the feet locked), ``"fixed"`` (the root at its rest offset,
the old behaviour) or ``"auto"`` (the root from the legs when those sensors are mapped, else
fixed with the reason in :attr:`LiveRoot.why`; the sensors' rotations untouched, as offline).
Neither stepper looks at a future frame (:data:`imurig.rootmotion.LATENCY_FRAMES` = 0,
:attr:`imurig.footlock.FootLock.latency_frames` = 0), so root motion and foot locking add no
frame of latency, only their computing time (``python -m bench.live_root``,
docs/performance.md).

No frame stops a session: a frame whose root or rotations cannot be computed (a non-finite
pose, time or result) keeps the last good root, planted flags and foot-locked rotations and
counts in :attr:`LiveRoot.errors`; the steppers take it as no news and go on after it.
"""

from __future__ import annotations

import numpy as np

from ..errors import ImuRigError
from ..footlock import FootLock
from ..rootmotion import ROOT_MODES, RootMotion, legs_driven, planted_feet

MODES = ("auto",) + ROOT_MODES


class LiveRoot:
    """The root of one mapper's rig (``skeleton``, the canonical ``bones`` its sensors drive)
    in session mode ``mode``; :meth:`steps` gives each frame's root translation, planted feet
    and the rotations to send (foot-locked in mode ``"legs"``, :attr:`lock`)."""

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
        # the legs keep both planted feet put, as imurig retarget --root legs (auto: the
        # sensors' rotations untouched, as offline)
        self.lock = FootLock(skeleton, params=self.motion.params) \
            if mode == "legs" and self.motion is not None else None
        self.root = self.rest.copy()
        self.planted = np.zeros(2, bool)
        self.local = None  # the last good foot-locked rotations (J, 4)

    @property
    def moving(self) -> bool:
        return self.motion is not None

    def reset(self) -> None:
        """A new T-pose: the character stands again where it stood at rest."""
        if self.motion is not None:
            self.motion.reset()
        if self.lock is not None:
            self.lock.reset()
        self.root = self.rest.copy()
        self.planted[:] = False
        self.local = None

    def steps(self, times: np.ndarray, local: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Root translations (n, 3), planted flags (n, 2) and the local rotations to send
        (n, J, 4) of ``n`` frames in time order (``times`` (n,), ``local`` (n, J, 4)), as one
        chunk (the stance logic's forward kinematics vectorised). The rotations are ``local``
        itself unless the feet are locked (mode ``"legs"``); a frame that cannot be computed
        (a non-finite pose or time, or output) gives the last good root, flags and rotations
        and counts in :attr:`errors`."""
        local = np.asarray(local, float)
        n = len(times)
        if self.motion is None:
            return np.tile(self.root, (n, 1)), np.zeros((n, 2), bool), local
        t = np.asarray(times, float)
        try:
            # both steppers take a non-finite frame as no news and go on after it
            r = self.motion.step(local, t)
            roots = r.root_translation
            planted = planted_feet(self.motion.geometry, r.weights)
            out = local if self.lock is None else \
                self.lock.step(local, t, r, roots)[0]
        except (ValueError, FloatingPointError):
            self.errors += n
            return (np.tile(self.root, (n, 1)), np.tile(self.planted, (n, 1)),
                    local if self.lock is None or self.local is None
                    else np.tile(self.local, (n, 1, 1)))
        good = np.isfinite(t) & np.isfinite(local).all(axis=(1, 2)) \
            & np.isfinite(roots).all(axis=1) & np.isfinite(out).all(axis=(1, 2))
        if good.all():
            self.root, self.planted = roots[-1].copy(), planted[-1].copy()
            if self.lock is not None:
                self.local = out[-1].copy()
            return roots, planted, out
        roots, planted = roots.copy(), planted.copy()
        if self.lock is not None:
            out = out.copy()
        for i in range(n):  # a bad frame holds what the last good one gave
            if good[i]:
                self.root, self.planted = roots[i].copy(), planted[i].copy()
                if self.lock is not None:
                    self.local = out[i].copy()
                continue
            self.errors += 1
            roots[i], planted[i] = self.root, self.planted
            if self.lock is not None and self.local is not None:
                out[i] = self.local
        return roots, planted, out

    def step(self, t: float, local: np.ndarray) -> np.ndarray:
        """The root translation (3,) for local rotations ``local`` (J, 4) at sample time
        ``t``; also sets :attr:`planted` (left, right) and :attr:`local` (the foot-locked
        rotations, mode ``"legs"``)."""
        roots, _, _ = self.steps(np.array([t], float), np.asarray(local, float)[None])
        return roots[0]
