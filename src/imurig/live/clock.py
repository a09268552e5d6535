"""Sample-time sanity of a live stream: each sensor's times follow its own clock.

A sender's time stamps are trusted only as far as they behave like a clock. Per sensor, a new
time may lie at most :data:`BACK` seconds before the sensor's latest (a reordered packet: the
mapper drops it as late) and at most :data:`AHEAD` seconds further ahead than the time that
passed between the two arrivals. Anything else is a jump of the sender's clock (a reset
to 0 after a reboot, a time stamp far ahead): the sensor's later times are re-based to go on
from its latest time, advanced by the time that passed between the arrivals, and the jump is
counted. Without re-basing a reset would make every later sample "late" (the sensor frozen),
and one time stamp far ahead would do the same.
"""

from __future__ import annotations

BACK = 0.25  # seconds: far more than a network reorders packets by
AHEAD = 1.0  # seconds beyond the time between the arrivals
STEP = 1e-6  # seconds a re-based time is ahead of the previous one at least (kept newer)


class SenderClocks:
    """Re-bases the sample times of the sensors in ``ids`` (the others pass unchanged: they
    are not used, and keeping state for them would let a sender grow it without bound)."""

    def __init__(self, ids):
        self.ids = frozenset(ids)
        self.rebased = 0  # clock jumps re-based
        self._state: dict[str, list[float]] = {}  # id -> [latest t in, latest t out, arrival,
        #                                            offset out - in]

    def apply(self, samples: list[tuple]) -> list[tuple]:
        """``(t, id, payload, arrival)`` samples with ``t`` on each sensor's continued clock."""
        out = []
        state = self._state
        for s in samples:
            t, sid, payload, arrival = s
            st = state.get(sid)
            if st is None:
                if sid in self.ids:
                    state[sid] = [t, t, arrival, 0.0]
                out.append(s)
                continue
            t_in, t_out, seen, offset = st
            waited = max(arrival - seen, 0.0)
            if -BACK <= t - t_in <= waited + AHEAD:
                new = t + offset
            else:  # the clock jumped: go on from the latest time
                new = t_out + max(waited, STEP)
                offset = new - t
                self.rebased += 1
            if new > t_out:  # a late sample leaves the clock as it was (the mapper drops it)
                st[:] = (t, new, arrival, offset)
            out.append(s if new == t else (new, sid, payload, arrival))
        return out
