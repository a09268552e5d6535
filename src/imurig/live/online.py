"""The online mapper: the offline :class:`imurig.mapping.Mapper`, fed one frame at a time.

It keeps the latest ``q_GS`` of every assigned sensor (S, 4), captures the T-pose on demand or
after the performer has stood still, and maps the current state to local rotations
``q_PJ`` (J, 4) with the very same code as ``imurig retarget``.

:class:`LiveHeading6` runs the two-pose heading procedure of :mod:`imurig.heading6` (T-pose,
then a squat) on a ring buffer of recent orientations, for 6-axis sensors; the mapper then
corrects every sensor's heading zero (:meth:`OnlineMapper.set_heading_offsets`).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .. import frames as fr
from .. import quat as Q
from ..errors import ImuRigError, MappingError
from ..heading6 import HeadingOffsets, estimate_offsets, reset_yaw
from ..mapping import DEFAULT_HEADING, Heading, Mapper, assign_sensors, heading_yaw
from ..reports import HeadingReport
from ..skeleton import Skeleton
from .sources import CONTROL_IDS, TPOSE


class Stillness:
    """Per sensor, since when (``t``, any clock) it has stayed within ``deg`` of an anchor
    orientation; :attr:`since` is the latest of those times (``inf`` until every sensor has
    been seen)."""

    def __init__(self, n: int, deg: float = 3.0):
        self.cos = np.cos(np.deg2rad(deg) / 2)
        self.anchor = np.full((n, 4), np.nan)
        self.anchor_t = np.full(n, np.inf)

    def add(self, k: int, q, t: float) -> None:
        """Sensor ``k`` reads ``q`` (4,) at ``t``: a new anchor when it left the old one."""
        if not np.isfinite(self.anchor[k, 0]) or abs(np.dot(self.anchor[k], q)) < self.cos:
            self.anchor[k] = q
            self.anchor_t[k] = t

    def clear(self) -> None:
        self.anchor[:] = np.nan
        self.anchor_t[:] = np.inf

    @property
    def since(self) -> float:
        return float(np.max(self.anchor_t))


class OnlineMapper:
    """State of a live session (see module docstring).

    ``bones`` sensor id -> canonical bone; ``frame`` the earth frame of the incoming
    quaternions; ``stale_after`` seconds without a sample before a sensor counts as silent
    (it holds its last pose meanwhile); ``still_seconds`` enables the automatic T-pose once
    every sensor has stayed within ``still_deg`` of where it was for that long;
    ``free_limbs`` the pose of the joints no sensor drives, as ``imurig retarget
    --free-limbs`` (:func:`imurig.freelimbs.reference_world`); ``pose`` the pose stood at the
    capture, ``"t"``, ``"n"`` or ``"a"`` (:mod:`imurig.calibpose`).
    """

    def __init__(self, rig: Skeleton, bones: dict[str, str], frame: str, *,
                 heading=DEFAULT_HEADING, interpolate: bool = False,
                 stale_after: float = 0.5, still_seconds: float | None = None,
                 still_deg: float = 3.0, free_limbs: str = "relaxed", pose: str = "t"):
        from .. import calibpose
        from ..freelimbs import reference_world

        self.rig = rig
        ids = list(bones)
        _, joints, names, bone_list, self.report = assign_sensors(ids, bones, rig)
        try:
            self.reference, _ = reference_world(rig, joints, free_limbs)
        except ValueError as e:
            raise ImuRigError(str(e), fix="use --free-limbs relaxed, rest or tpose") from None
        self.pose = calibpose.parse(pose)
        if self.pose == "auto":  # a live capture has no motion yet to read the pose from
            raise ImuRigError("a live T-pose capture cannot tell the pose from the motion",
                              expected="--pose t, n or a", fix="say the pose stood, e.g. --pose n")
        if self.pose != "t":
            self.reference = calibpose.pose_world(rig, self.pose, self.reference,
                                                  calibpose.driven_sides(rig, joints))
        self.sensors = names
        self.bones = bone_list
        self.joints = joints
        self.index = {s: k for k, s in enumerate(names)}
        self.frame = frame
        self.heading = Heading.parse(heading)
        self.interpolate = interpolate
        S = len(names)
        self.q = np.full((S, 4), np.nan)
        self.last_t = np.full(S, -np.inf)    # sample time of the latest sample per sensor
        self.last_seen = np.full(S, -np.inf)  # arrival
        self.counts = np.zeros(S, int)
        self.out_of_order = 0
        self.unknown = 0
        self.stale_after = stale_after
        self.still_seconds = still_seconds
        self.still = Stillness(S, still_deg)
        self.mapper: Mapper | None = None
        self.tpose_requested = False
        self.tpose_time: float | None = None
        self.captures = 0  # T-pose captures so far (a re-reference by heading offsets is not one)
        self.up = fr.get(frame).up
        self.notes: list[str] = []  # what the session should say (a refused T-pose)
        self._refused = False  # a T-pose was refused since the last capture
        self.yaw: np.ndarray | None = None  # (S,) heading offsets ψ_s (radians) or None
        self._unyaw: np.ndarray | None = None  # (S, 4) Z(ψ_s)*

    # -- input --------------------------------------------------------------------------
    def update(self, samples, now: float) -> int:
        """Take ``(t, id, q_GS, arrival)`` samples; returns how many were used. Samples older
        than the sensor's latest are out of order and dropped; unknown ids are counted."""
        used = 0
        for t, sid, q, _ in samples:  # per packet, not per frame of an array
            if sid == TPOSE:
                self.tpose_requested = True
                continue
            if sid in CONTROL_IDS:  # squat / reset requests: the session's business
                continue
            k = self.index.get(sid)
            if k is None:
                self.unknown += 1
                continue
            if t <= self.last_t[k]:
                self.out_of_order += 1
                continue
            self.q[k] = q
            self.last_t[k] = t
            self.last_seen[k] = now
            self.counts[k] += 1
            used += 1
            if self.still_seconds is not None and self.mapper is None:
                self.still.add(k, q, now)
        if self.tpose_requested and self.complete:
            self._capture(now)
        elif self.still_seconds is not None and self.mapper is None and self.complete \
                and now - self.still.since >= self.still_seconds:
            self._capture(now)
        return used

    def _capture(self, now: float) -> None:
        """A requested or automatic T-pose capture during the stream. One the mapping refuses
        (a hips sensor that cannot give the facing, ...) is not taken and the request lapses
        (a still spell starts over): the first reason since the last capture goes to
        :attr:`notes` for the session to say; samples keep being taken."""
        try:
            self.capture_tpose(now)
        except ImuRigError as e:
            self.tpose_requested = False
            self.still.clear()
            if not self._refused:
                self._refused = True
                self.notes.append(f"T-pose not taken: {e}")
        else:
            self._refused = False

    @property
    def complete(self) -> bool:
        """Every assigned sensor has sent at least one sample."""
        return bool(np.all(np.isfinite(self.q[:, 0])))

    def silent(self, now: float) -> list[str]:
        """Sensors that have sent nothing for ``stale_after`` seconds (holding their pose)."""
        return [s for s, t in zip(self.sensors, self.last_seen, strict=True)
                if now - t > self.stale_after]

    # -- calibration --------------------------------------------------------------------
    def capture_tpose(self, now: float | None = None) -> HeadingReport:
        """Take the current orientations as the T-pose; returns the heading report. Heading
        offsets in use are dropped: a new T-pose starts the two-pose procedure over."""
        if not self.complete:
            lack = [s for s, q in zip(self.sensors, self.q, strict=True) if not np.isfinite(q[0])]
            raise MappingError("cannot take the T-pose before every sensor has sent a sample",
                               expected="samples from " + ", ".join(lack),
                               fix="switch the sensors on, or remove them from the map")
        self.yaw = self._unyaw = None
        rep = self._build(Q.normalize(self.q.copy()), self.heading)
        self.tpose_requested = False
        self.tpose_time = now
        self.captures += 1
        return rep

    def set_heading_offsets(self, yaw, q0_GS=None) -> HeadingReport | None:
        """From now on map ``Z(ψ_s)* ⊗ q_GS`` instead of ``q_GS`` (``yaw`` (S,) the offsets
        ψ_s in radians, as :func:`imurig.heading6.apply_offsets`). With ``q0_GS`` (S, 4), the
        *corrected* T-pose orientations, the mapping is re-referenced on them with heading 0
        (the performer faces the corrected frame's forward, as :func:`imurig.heading6.retarget`
        does) and the heading report returned; without, only the offsets change (a yaw
        reset)."""
        yaw = np.asarray(yaw, np.float64)
        if yaw.shape != (len(self.sensors),):
            raise MappingError(f"{yaw.size} heading offsets for {len(self.sensors)} sensors",
                               fix="estimate the offsets on this session's sensors")
        self.yaw = yaw.copy()
        self._unyaw = Q.conj(Q.yaw_about(self.up, yaw))
        if q0_GS is None:
            return None
        return self._build(Q.normalize(np.array(q0_GS, np.float64)), Heading(degrees=0.0))

    def _build(self, q0: np.ndarray, heading: Heading) -> HeadingReport:
        H, rep = heading_yaw(q0, self.bones, heading, self.frame, self.rig.frame,
                             self.rig.facing())
        self.mapper = Mapper.build(self.rig, self.joints, q0, self.frame, H,
                                   interpolate=self.interpolate, reference=self.reference)
        self.report = self.report.with_heading(rep)
        return rep

    def corrected(self) -> np.ndarray:
        """The current ``q_GS`` (S, 4), heading offsets applied when there are any."""
        return self.q if self._unyaw is None else Q.mul(self._unyaw, self.q)

    # -- output -------------------------------------------------------------------------
    def local(self) -> np.ndarray | None:
        """Local rotations ``q_PJ`` (J, 4) of the current state, or None before the T-pose."""
        if self.mapper is None:
            return None
        return self.mapper.local(self.corrected())

    def world(self) -> np.ndarray | None:
        """World rotations ``q_WJ`` (J, 4) of the current state, or None before the T-pose."""
        if self.mapper is None:
            return None
        return self.mapper.world(self.corrected())


class LiveHeading6:
    """The two-pose heading procedure (:mod:`imurig.heading6`) in a live session.

    ``sensors`` the ids, ``bones`` id -> canonical bone, ``frame`` the earth frame of the
    6-axis ``q_GS``. The session feeds :meth:`add` the latest orientation of every sensor
    (S, 4) at each sample time; a ring buffer keeps the last ``window`` seconds (sample time).
    :meth:`mark_tpose` freezes that window as the T-pose when the mapper captures one;
    :meth:`capture_squat` estimates the offsets from it and the last ``window`` seconds after
    it (the held squat) with :func:`imurig.heading6.estimate_offsets`; :meth:`reset` re-aligns
    them at a repeated T-pose (:func:`imurig.heading6.reset_yaw`).

    ``auto_seconds`` enables the automatic squat capture: once every sensor has stayed within
    ``still_deg`` for that long after the T-pose, the still pose is tried as the squat and
    taken when at least half of the sensors turned enough about a horizontal axis to be
    observed (a still T-pose or a half-hearted pose is not); each still spell is tried once.
    """

    def __init__(self, sensors, bones: dict[str, str], frame: str, *, window: float = 1.0,
                 pose="squat", auto_seconds: float | None = None, still_deg: float = 3.0):
        if not (math.isfinite(window) and window > 0):
            raise MappingError(f"heading window {window!r} s is not a positive number",
                               fix="hold each pose about a second: window=1.0")
        self.sensors = list(sensors)
        self.bones = {s: bones[s] for s in self.sensors if s in bones}
        self.frame = fr.get(frame).name
        self.window = float(window)
        self.pose = pose
        self.auto_seconds = auto_seconds
        self._times: deque[float] = deque()
        self._q: deque[np.ndarray] = deque()
        self.tpose: tuple[np.ndarray, np.ndarray] | None = None  # (n,) times, (n, S, 4)
        self.offsets: HeadingOffsets | None = None
        self.resets = 0
        self.squat_times: np.ndarray | None = None  # sample times of the squat window used
        self.still = Stillness(len(self.sensors), still_deg)
        self._tried = -math.inf

    @property
    def waiting(self) -> bool:
        """A T-pose is captured and the squat is not."""
        return self.tpose is not None and self.offsets is None

    @property
    def yaw(self) -> np.ndarray | None:
        """The current offsets ψ_s (S,) radians, or None before the squat."""
        return None if self.offsets is None else self.offsets.yaw[-1]

    def add(self, t: float, q_GS) -> None:
        """The latest ``q_GS`` (S, 4) of every sensor (NaN rows: not seen yet) at sample time
        ``t``; a time not after the last one replaces the last row (same instant, or a sender
        clock behind the others) so that the buffer's times keep increasing."""
        q = np.array(q_GS, np.float64)
        if self._times and t <= self._times[-1]:
            self._q[-1] = q
        else:
            self._times.append(float(t))
            self._q.append(q)
            while self._times[0] < t - 2.0 * self.window:  # bounded: a margin over a window
                self._times.popleft()
                self._q.popleft()
        if self.auto_seconds is not None and self.waiting:
            for k in np.nonzero(np.isfinite(q[:, 0]))[0]:
                self.still.add(k, q[k], self._times[-1])

    def recent(self, seconds: float, after: float = -math.inf):
        """Times (n,) and ``q_GS`` (n, S, 4) of the last ``seconds`` of the buffer, only those
        after ``after``."""
        if not self._times:
            return np.zeros(0), np.zeros((0, len(self.sensors), 4))
        t = np.array(self._times)
        sel = np.nonzero((t > t[-1] - seconds) & (t > after))[0]
        if sel.size == 0:
            return t[sel], np.zeros((0, len(self.sensors), 4))
        return t[sel], np.stack([self._q[i] for i in sel])

    def mark_tpose(self, seconds: float | None = None) -> None:
        """The mapper has just captured the T-pose: keep the last ``seconds`` (default the
        window) as the T-pose window; offsets in use are dropped (the procedure starts over)."""
        t, q = self.recent(self.window if seconds is None else min(seconds, self.window))
        self.tpose = (t, q) if t.size else None
        self.offsets = None
        self.resets = 0
        self.still.clear()
        self._tried = -math.inf

    def _recording(self, *parts):
        from ..recording import Recording

        t = np.concatenate([p[0] for p in parts])
        q = np.concatenate([p[1] for p in parts])
        return Recording(t, self.sensors, q, frame=self.frame, bones=self.bones,
                         source="live session")

    def _estimate(self, seconds: float) -> HeadingOffsets:
        if self.tpose is None:
            raise MappingError("the squat was requested before the T-pose",
                               fix="stand in the T-pose and capture it first (t + Enter, "
                                   "POST /tpose, or --tpose still:N), then squat and hold")
        ta = self.tpose[0]
        tb, qb = self.recent(seconds, after=ta[-1])
        if tb.size == 0:
            raise MappingError("no samples since the T-pose to take the squat from",
                               fix="squat, hold it for a second, then capture the squat")
        rec = self._recording(self.tpose, (tb, qb))
        off = estimate_offsets(rec, (ta[0], ta[-1]), (tb[0], tb[-1]), pose=self.pose)
        self.squat_times = tb
        return off

    def capture_squat(self) -> HeadingOffsets:
        """Estimate the offsets from the T-pose window and the last ``window`` seconds (the
        held squat); raises :class:`MappingError` when that cannot be done."""
        self.offsets = self._estimate(self.window)
        return self.offsets

    def squat_due(self) -> HeadingOffsets | None:
        """In the automatic mode, the offsets when the performer has just held a squat for
        ``auto_seconds`` (class docstring), else None."""
        if self.auto_seconds is None or not self.waiting or not self._times:
            return None
        since = self.still.since
        if self._times[-1] - since < self.auto_seconds or since <= self._tried:
            return None
        self._tried = since
        try:
            off = self._estimate(min(self.window, self.auto_seconds))
        except MappingError:
            return None
        if 2 * int(off.observed[0].sum()) < len(self.sensors):
            return None
        self.offsets = off
        return off

    def reset(self) -> HeadingOffsets:
        """Re-align the offsets at a T-pose held over the last ``window`` seconds (the
        performer facing forward as at the calibration)."""
        if self.offsets is None:
            raise MappingError("there are no heading offsets to reset yet",
                               fix="capture the T-pose and then the squat first; a reset "
                                   "re-aligns them later in the session")
        t, q = self.recent(self.window, after=self.tpose[0][-1])
        if t.size == 0:
            raise MappingError("no samples to take the reset T-pose from",
                               fix="stand in the T-pose for a second, then reset")
        self.offsets = reset_yaw(self._recording((t, q)), self.offsets, (t[0], t[-1]))
        self.resets += 1
        return self.offsets

    def table(self) -> str:
        """The latest estimate of the offsets as text (:meth:`HeadingOffsets.table`)."""
        return self.offsets.table(last=True)
