"""A session that stalls: the live output skips the samples that waited too long (the latency
recovers), the recording keeps every one of them, in order."""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial.transform import Rotation

from imurig.live.recorder import read_live_samples
from imurig.live.session import Session
from imurig.live.sources import MAX_AGE, Source

RATE = 50.0


class Feed(Source):
    """A source the test fills by hand (never started), with the live default max_age."""

    trusted_times = True  # the test's own clock: no sender clock to check

    def _run(self):  # pragma: no cover - not started
        pass


def test_stale_samples_are_skipped_live_and_kept_in_the_take(tmp_path):
    n, stalled = 200, 60  # the first 60 samples waited longer than MAX_AGE
    t = np.arange(n) / RATE
    q = Rotation.from_rotvec(np.outer(np.sin(t), [0.3, 0.2, 1.0])).as_quat(scalar_first=True)
    src = Feed()
    assert src.max_age == MAX_AGE
    take = tmp_path / "take.csv"
    session = Session(src, {"p": "hips", "c": "chest"}, "enu", heading=0.0, record=take,
                      tpose_first=True)
    now = time.monotonic()
    arrival = np.where(np.arange(n) < stalled, now - 10 * MAX_AGE, now)
    src._push([(float(t[i]), sid, q[i], float(arrival[i])) for i in range(n)
               for sid in ("p", "c")])
    try:
        while session.step():
            pass
    finally:
        session.close()
    # live: the stale samples were dropped (and counted), the rest made frames
    assert src.overflow == 2 * stalled
    assert 0 < session.frames <= n - stalled
    # the take: every sample of both sensors, in time order, with its orientation
    got = read_live_samples(take)
    np.testing.assert_allclose(got.times, t, atol=1e-6)
    for sid in ("p", "c"):
        col = got.sensors.index(sid)
        assert got.valid[:, col].all()
        np.testing.assert_allclose(np.abs(np.sum(got.q_GS[:, col] * q, axis=-1)), 1.0,
                                   atol=1e-7)
