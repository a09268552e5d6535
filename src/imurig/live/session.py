"""A live session: one source, online mappers, sinks, an optional recorder, a status line.

Samples are processed in arrival order, grouped by sample time, and every group that leaves
the mapper calibrated produces one output frame, so a 120 Hz stream gives 120 frames per
second out, none skipped, however the packets were batched on the way.
"""

from __future__ import annotations

import sys
import time
from collections import deque

import numpy as np

from .online import OnlineMapper
from .sinks import VmcSink, WebSocketSink, normalised_humanoid
from .sources import TPOSE, Source


class Session:
    """Wire a :class:`Source` to mappers and sinks. ``rig`` drives the viewer and the
    recorder's frames; VMC always gets the normalised humanoid."""

    def __init__(self, source: Source, bones: dict[str, str], frame: str, *, rig=None,
                 heading="pelvis:+x", vmc: tuple[str, int] | None = None, view_port=None,
                 record=None, still_seconds: float | None = None, tpose_first: bool = False,
                 stale_after: float = 0.5):
        self.source = source
        kw = dict(heading=heading, stale_after=stale_after, still_seconds=still_seconds)
        self.vmc_mapper = OnlineMapper(normalised_humanoid(), bones, frame, **kw) if vmc else None
        self.rig_mapper = OnlineMapper(rig, bones, frame, **kw) if rig is not None else None
        self.mappers = [m for m in (self.vmc_mapper, self.rig_mapper) if m is not None]
        if not self.mappers:
            self.rig_mapper = OnlineMapper(normalised_humanoid(), bones, frame, **kw)
            self.mappers = [self.rig_mapper]
        self.vmc = VmcSink(*vmc) if vmc else None
        self.ws = None
        if view_port is not None and self.rig_mapper is not None:
            self.ws = WebSocketSink(self.rig_mapper.rig.names, port=view_port)
        self.recorder = None
        if record:
            from .recorder import Recorder

            rm = self.rig_mapper
            self.recorder = Recorder(record, frame=frame, bones=bones,
                                     joint_names=rm.rig.names if rm else None)
        self.tpose_first = tpose_first
        self.frames = 0
        self.latency = deque(maxlen=2000)  # seconds from arrival to sent
        self.t0 = time.monotonic()
        self._tpose_pending = False

    def request_tpose(self) -> None:
        """Capture the T-pose at the next sample (HTTP POST, a key, ``/imurig/tpose``)."""
        self._tpose_pending = True

    def step(self) -> int:
        """Process what the source has queued; returns the number of frames emitted."""
        samples = self.source.drain()
        if not samples:
            return 0
        if self.recorder:
            self.recorder.add_samples(samples)
        emitted = 0
        start = 0
        for i in range(1, len(samples) + 1):  # group consecutive samples sharing a time
            if i < len(samples) and samples[i][0] == samples[start][0] \
                    and samples[i][1] != TPOSE:
                continue
            group = samples[start:i]
            start = i
            now = time.monotonic()
            for m in self.mappers:
                if self._tpose_pending or (self.tpose_first and m.mapper is None):
                    m.tpose_requested = True
                m.update(group, now)
            if all(m.mapper is not None for m in self.mappers):
                self._tpose_pending = False
                self._emit(group)
                emitted += 1
        return emitted

    def _emit(self, group) -> None:
        t = group[-1][0]
        if self.vmc is not None:
            self.vmc.send(t, self.vmc_mapper.local())
        if self.rig_mapper is not None and (self.ws or self.recorder):
            local = self.rig_mapper.local()
            if self.ws:
                self.ws.send(t, local)
            if self.recorder:
                root = self.rig_mapper.rig.offsets[int(np.argmax(self.rig_mapper.rig.parents < 0))]
                self.recorder.add_frame(t, root, local)
        self.frames += 1
        self.latency.append(time.monotonic() - max(s[3] for s in group))

    def status(self) -> str:
        """One line: sensors seen, rate per sensor, drops, latency."""
        m = self.mappers[0]
        now = time.monotonic()
        prev_t, prev_c = getattr(self, "_rate_ref", (self.t0, np.zeros_like(m.counts)))
        dt = max(now - prev_t, 1e-9)
        rate = (m.counts - prev_c) / dt
        if dt >= 0.5:  # rates over the last half second or more
            self._rate_ref = (now, m.counts.copy())
        seen = int(np.sum(m.counts > 0))
        rates = " ".join(f"{s}:{r:.0f}" for s, r in zip(m.sensors, rate, strict=True))
        lat = np.array(self.latency) * 1e3 if self.latency else np.array([np.nan])
        silent = m.silent(now)
        state = "calibrated" if m.mapper is not None else "waiting for T-pose"
        return (f"{state} | sensors {seen}/{len(m.sensors)} | Hz {rates} | frames {self.frames}"
                f" | drops malformed {self.source.malformed} late {m.out_of_order} overflow "
                f"{self.source.overflow} unknown {m.unknown} | latency p50 "
                f"{np.nanpercentile(lat, 50):.2f} ms p99 {np.nanpercentile(lat, 99):.2f} ms"
                + (f" | silent: {', '.join(silent)}" if silent and m.mapper is not None else ""))

    def run(self, duration: float | None = None, status_every: float = 0.5, out=sys.stderr,
            stop=None) -> None:
        """Loop until ``duration`` seconds pass, a replay ends, ``stop()`` is true, or Ctrl-C."""
        self.source.start()
        last = 0.0
        try:
            while True:
                if not self.step():
                    # a finished replay ends the session, unless asked to keep serving
                    if self.source.finished and not self.source.queue and duration is None:
                        break
                    time.sleep(0.0005)
                now = time.monotonic()
                if out is not None and now - last >= status_every:
                    out.write("\r" + self.status()[:200])
                    out.flush()
                    last = now
                if duration is not None and now - self.t0 >= duration:
                    break
                if stop is not None and stop():
                    break
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
            if out is not None:
                out.write("\r" + self.status()[:200] + "\n")

    def close(self) -> None:
        self.source.stop()
        for s in (self.vmc, self.ws, self.recorder):
            if s is not None:
                s.close()
