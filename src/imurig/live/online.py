"""The online mapper: the offline :class:`imurig.mapping.Mapper`, fed one frame at a time.

It keeps the latest ``q_GS`` of every assigned sensor (S, 4), captures the T-pose on demand or
after the performer has stood still, and maps the current state to local rotations
``q_PJ`` (J, 4) with the very same code as ``imurig retarget``.
"""

from __future__ import annotations

import numpy as np

from .. import quat as Q
from ..errors import MappingError
from ..mapping import DEFAULT_HEADING, Heading, Mapper, assign_sensors, heading_yaw
from ..skeleton import Skeleton
from .sources import TPOSE


class OnlineMapper:
    """State of a live session (see module docstring).

    ``bones`` sensor id -> canonical bone; ``frame`` the earth frame of the incoming
    quaternions; ``stale_after`` seconds without a sample before a sensor counts as silent
    (it holds its last pose meanwhile); ``still_seconds`` enables the automatic T-pose once
    every sensor has stayed within ``still_deg`` of where it was for that long.
    """

    def __init__(self, rig: Skeleton, bones: dict[str, str], frame: str, *,
                 heading=DEFAULT_HEADING, interpolate: bool = False,
                 stale_after: float = 0.5, still_seconds: float | None = None,
                 still_deg: float = 3.0):
        self.rig = rig
        ids = list(bones)
        _, joints, names, bone_list, self.report = assign_sensors(ids, bones, rig)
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
        self.still_cos = np.cos(np.deg2rad(still_deg) / 2)
        self.anchor = np.full((S, 4), np.nan)
        self.anchor_t = np.full(S, np.inf)
        self.mapper: Mapper | None = None
        self.tpose_requested = False
        self.tpose_time: float | None = None

    # -- input --------------------------------------------------------------------------
    def update(self, samples, now: float) -> int:
        """Take ``(t, id, q_GS, arrival)`` samples; returns how many were used. Samples older
        than the sensor's latest are out of order and dropped; unknown ids are counted."""
        used = 0
        for t, sid, q, _ in samples:  # per packet, not per frame of an array
            if sid == TPOSE:
                self.tpose_requested = True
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
                if not np.isfinite(self.anchor[k, 0]) or \
                        abs(np.dot(self.anchor[k], q)) < self.still_cos:
                    self.anchor[k] = q
                    self.anchor_t[k] = now
        if self.tpose_requested and self.complete:
            self.capture_tpose(now)
        elif self.still_seconds is not None and self.mapper is None and self.complete \
                and now - np.max(self.anchor_t) >= self.still_seconds:
            self.capture_tpose(now)
        return used

    @property
    def complete(self) -> bool:
        """Every assigned sensor has sent at least one sample."""
        return bool(np.all(np.isfinite(self.q[:, 0])))

    def silent(self, now: float) -> list[str]:
        """Sensors that have sent nothing for ``stale_after`` seconds (holding their pose)."""
        return [s for s, t in zip(self.sensors, self.last_seen, strict=True)
                if now - t > self.stale_after]

    # -- calibration --------------------------------------------------------------------
    def capture_tpose(self, now: float | None = None) -> dict:
        """Take the current orientations as the T-pose; returns the heading report."""
        if not self.complete:
            lack = [s for s, q in zip(self.sensors, self.q, strict=True) if not np.isfinite(q[0])]
            raise MappingError("cannot take the T-pose before every sensor has sent a sample",
                               expected="samples from " + ", ".join(lack),
                               fix="switch the sensors on, or remove them from the map")
        q0 = Q.normalize(self.q.copy())
        H, rep = heading_yaw(q0, self.bones, self.heading, self.frame, self.rig.frame,
                             self.rig.facing())
        self.mapper = Mapper.build(self.rig, self.joints, q0, self.frame, H,
                                   interpolate=self.interpolate)
        self.tpose_requested = False
        self.tpose_time = now
        self.report.update(rep)
        return rep

    # -- output -------------------------------------------------------------------------
    def local(self) -> np.ndarray | None:
        """Local rotations ``q_PJ`` (J, 4) of the current state, or None before the T-pose."""
        if self.mapper is None:
            return None
        return self.mapper.local(self.q)

    def world(self) -> np.ndarray | None:
        """World rotations ``q_WJ`` (J, 4) of the current state, or None before the T-pose."""
        if self.mapper is None:
            return None
        return self.mapper.world(self.q)
