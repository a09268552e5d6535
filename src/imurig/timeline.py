"""Timeline: frame count, duration and rate of anything sampled at ``times`` (seconds).

Shared by :class:`imurig.recording.Recording` and :class:`imurig.raw.RawRecording`, so that
neither module imports the other for it.
"""

from __future__ import annotations

import numpy as np


class Timeline:
    """Frame count, duration and mean rate of anything with ``times`` (N,) in seconds."""

    times: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.times.shape[0]

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def rate(self) -> float:
        """Mean sample rate in Hz (from the timestamps)."""
        return (self.n_frames - 1) / self.duration if self.duration > 0 else 0.0
