"""A live session: one source, online mappers, sinks, an optional recorder, a status line.

Samples are processed in arrival order, grouped by sample time, and every group that leaves
the mapper calibrated produces one output frame, so a 120 Hz stream gives 120 frames per
second out, none skipped, however the packets were batched on the way.

Raw samples (accelerometer, gyroscope, optional magnetometer) are first fused into ``q_GS``
in the session's earth frame by :class:`RawFusion` (one causal VQF per sensor); from there on
they are orientation samples like any other: mapped, recorded, sent.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque

import numpy as np

from ..errors import ImuRigError
from .online import OnlineMapper
from .sinks import VmcSink, WebSocketSink, normalised_humanoid
from .sources import TPOSE, RawSample, Source


class RawFusion:
    """The raw stage of a session: :class:`RawSample` payloads -> ``q_GS`` (4,) sensor ->
    ``frame`` (an earth frame), through one :class:`imurig.fusion.OnlineFusion` made at the
    first raw sample; ``rate`` (Hz, required then), ``units`` and ``mag`` as there.

    Per sensor, a sample not newer than its last fused one is dropped and counted ``late``
    (feeding it would integrate its rate twice); with ``mag=True`` one without a magnetometer
    is dropped and counted ``no_mag``; ids outside ``known`` are not fused (the mapper counts
    them unknown). After about a second of a sensor's samples its units are checked
    (:func:`imurig.fusion.check_stated_units`) and, when the packets carry the sender's time
    stamps, ``rate`` is checked against them: off by more than 10 % raises
    :class:`ImuRigError` (the filter would turn every motion by the wrong angle).
    """

    CHECK_S = 1.0      # seconds of samples per sensor before the unit and rate checks
    RATE_TOL = 0.10

    def __init__(self, frame: str, known, *, rate: float | None = None,
                 units: dict | None = None, mag: bool | None = None):
        from .. import frames as fr
        from ..raw import SI, parse_unit

        self.frame = fr.get(frame).name
        self.known = set(known)
        if rate is not None and not (math.isfinite(rate) and rate > 0):
            raise ImuRigError(f"--rate {rate!r} is not a positive number",
                              fix="give the raw sensors' sample rate in Hz, e.g. --rate 100")
        self.rate = rate
        self.units = {k: parse_unit(k, v) for k, v in {**SI, **(units or {})}.items()}
        self.mag = mag
        self.fusion = None
        self.late = 0
        self.no_mag = 0
        self.fused = 0
        self.sensors: dict[str, str] = {}  # sensor -> "9D" / "6D"
        self._last_t: dict[str, float] = {}
        self._probe: dict[str, list] = {}  # sensor -> [times, stamped, acc, gyr] until checked
        self._checked: set[str] = set()

    def _filter(self):
        if self.fusion is None:
            from .. import frames as fr
            from ..fusion import OnlineFusion

            if self.rate is None:
                raise ImuRigError("raw packets (accelerometer, gyroscope) arrived but the "
                                  "sensors' sample rate is not known",
                                  expected="--rate HZ",
                                  fix="pass --rate with the raw sensors' sample rate in Hz "
                                      "(the filter, VQF, runs at a fixed period)")
            if self.frame not in fr.EARTH_FRAMES:
                raise ImuRigError(f"raw sensors are fused into an earth frame, but the "
                                  f"session's frame is {self.frame}",
                                  expected=", ".join(fr.EARTH_FRAMES),
                                  fix="pass --frame enu (or xsens-nwu, ned), or set the map "
                                      "file's frame to one of them")
            self.fusion = OnlineFusion(self.rate, units=dict(self.units), mag=self.mag,
                                       frame=self.frame)
        return self.fusion

    def process(self, samples: list[tuple]) -> list[tuple]:
        """``samples`` with every raw payload replaced by its fused ``q_GS`` (order kept;
        dropped samples left out). Each sensor's samples of the batch go through VQF in one
        call per run of equal magnetometer presence."""
        raw = [i for i, s in enumerate(samples) if isinstance(s[2], RawSample)]
        if not raw:
            return samples
        out: list = list(samples)
        runs: dict[str, list[tuple[bool, list[int]]]] = {}
        for i in raw:
            t, sid, r, arrival = samples[i]
            if sid not in self.known:
                out[i] = (t, sid, None, arrival)  # passed on for the mapper to count
                continue
            if t <= self._last_t.get(sid, -math.inf):
                self.late += 1
                out[i] = None
                continue
            if self.mag is True and r.mag is None:
                self.no_mag += 1
                out[i] = None
                continue
            self._last_t[sid] = t
            has = r.mag is not None and self.mag is not False
            seq = runs.setdefault(sid, [])
            if seq and seq[-1][0] == has:
                seq[-1][1].append(i)
            else:
                seq.append((has, [i]))
        fusion = self._filter() if runs else None  # ids outside the map need no rate
        for sid, seq in runs.items():
            for has, idx in seq:
                acc = np.array([samples[i][2].acc for i in idx], dtype=np.float64)
                gyr = np.array([samples[i][2].gyr for i in idx], dtype=np.float64)
                mag = np.array([samples[i][2].mag for i in idx], dtype=np.float64) \
                    if has else None
                q_GS = fusion.update_batch(sid, gyr, acc, mag)
                for i, q in zip(idx, q_GS.tolist(), strict=True):
                    out[i] = (samples[i][0], sid, tuple(q), samples[i][3])
                self.fused += len(idx)
                if has or sid not in self.sensors:
                    self.sensors[sid] = "9D" if has else self.sensors.get(sid, "6D")
                if sid not in self._checked:
                    self._probe_add(sid, [samples[i][0] for i in idx],
                                    [samples[i][0] != samples[i][3] for i in idx], acc, gyr)
        return [s for s in out if s is not None]

    def _probe_add(self, sid, times, stamped, acc, gyr) -> None:
        p = self._probe.setdefault(sid, [[], [], [], []])
        p[0].extend(times)
        p[1].extend(stamped)
        p[2].append(acc)
        p[3].append(gyr)
        if len(p[0]) >= max(10, round(self.rate * self.CHECK_S)):
            del self._probe[sid]
            self._checked.add(sid)
            self._check(sid, np.array(p[0]), all(p[1]), np.concatenate(p[2]),
                        np.concatenate(p[3]))

    def _check(self, sid, times, stamped, acc, gyr) -> None:
        from ..fusion import check_stated_units
        from ..raw import RawRecording

        n = times.size
        check_stated_units(RawRecording(np.arange(n) / self.rate, [sid], acc[:, None],
                                        gyr[:, None], units=dict(self.units),
                                        source=f"live sensor {sid}"))
        if not stamped:  # arrival times say nothing about the sample period
            return
        dt = np.diff(times)
        # both the mean (robust to bursts) and the median interval (robust to lost
        # packets) must disagree before the stated rate is called wrong
        rates = np.array([(n - 1) / (times[-1] - times[0]), 1.0 / np.median(dt)])
        if np.all(np.abs(rates / self.rate - 1.0) > self.RATE_TOL):
            raise ImuRigError(f"raw sensor {sid!r} sends about {rates[1]:.4g} Hz by its time "
                              f"stamps, but --rate is {self.rate:g} Hz",
                              expected=f"time stamps in seconds, {1 / self.rate:.4g} s apart",
                              fix=f"pass --rate {rates[1]:.4g}, or fix the sensor's time "
                                  "stamps (seconds)")


class Session:
    """Wire a :class:`Source` to mappers and sinks. ``rig`` drives the viewer and the
    recorder's frames; VMC always gets the normalised humanoid. ``rate``, ``units`` and
    ``mag`` configure the fusion of raw samples (:class:`RawFusion`); the recorder keeps
    their fused orientations."""

    def __init__(self, source: Source, bones: dict[str, str], frame: str, *, rig=None,
                 heading="pelvis:+x", vmc: tuple[str, int] | None = None, view_port=None,
                 record=None, still_seconds: float | None = None, tpose_first: bool = False,
                 stale_after: float = 0.5, rate: float | None = None,
                 units: dict | None = None, mag: bool | None = None):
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
        known = set().union(*(m.index for m in self.mappers))
        self.raw = RawFusion(frame, known, rate=rate, units=units, mag=mag)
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
        samples = self.raw.process(samples)  # raw signals -> q_GS; the rest as it came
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
                + (f" | fused {len(self.raw.sensors)} raw at {self.raw.rate:g} Hz"
                   if self.raw.sensors else "")
                + f" | drops malformed {self.source.malformed} late "
                f"{m.out_of_order + self.raw.late} overflow {self.source.overflow} unknown "
                f"{m.unknown}" + (f" no-mag {self.raw.no_mag}" if self.raw.no_mag else "")
                + " | latency p50 "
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
