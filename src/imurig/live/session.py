"""A live session: one source, online mappers, sinks, an optional recorder, a status line.

Samples are processed in arrival order, grouped by sample time, and every group that leaves
the mapper calibrated produces one output frame, so a 120 Hz stream gives 120 frames per
second out, none skipped, however the packets were batched on the way.

Raw samples (accelerometer, gyroscope, optional magnetometer) are first fused into ``q_GS``
in the session's earth frame by :class:`RawFusion` (one causal VQF per sensor); from there on
they are orientation samples like any other: mapped, recorded, sent.

With ``squat=True`` (6-axis sensors: each has its own heading zero) the session runs the
two-pose heading procedure (:class:`imurig.live.online.LiveHeading6`): after the T-pose the
performer squats and holds; at the squat capture the per-sensor heading offsets are estimated
from the last second before each capture, printed, and applied to every later sample, and the
mappers are re-referenced on the corrected T-pose with heading 0. Until then frames go out as
before, with the 6-axis error (the status line says "waiting for squat"): the receivers stay
connected and the operator sees the stream is live. A yaw reset re-aligns the offsets at a
repeated T-pose. The recorder keeps the uncorrected samples, as they arrived.

No packet stops a session (docs/live.md, "Robustness"): the source drops malformed packets
and, after a flood, the backlog (:class:`imurig.live.sources.Source`); sample times that jump
are re-based on the sensor's own clock (:class:`imurig.live.clock.SenderClocks`); raw samples
that cannot be fused (no ``--rate``) are dropped and counted, with one message; ids outside
the map are counted, and at most :data:`MAX_EXTRA_IDS` of them are recorded.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque

import numpy as np

from ..errors import ImuRigError
from ..mapping import DEFAULT_HEADING
from .clock import SenderClocks
from .online import LiveHeading6, OnlineMapper
from .root import LiveRoot
from .sinks import VmcSink, WebSocketSink, normalised_humanoid
from .sources import CONTROL_IDS, ID_RULE, REQUEST_IDS, SQUAT, RawSample, Source, valid_id

MAX_EXTRA_IDS = 16  # ids outside the map kept in a recording (a flood of ids is only counted)
BATCH = 1024  # samples per step: the status and the requests stay live through a backlog


class RawFusion:
    """The raw stage of a session: :class:`RawSample` payloads -> ``q_GS`` (4,) sensor ->
    ``frame`` (an earth frame), through one :class:`imurig.fusion.OnlineFusion` made at the
    first raw sample; ``rate`` (Hz, required then), ``units`` and ``mag`` as there.

    Per sensor, a sample not newer than its last fused one is dropped and counted ``late``
    (feeding it would integrate its rate twice); with ``mag=True`` one without a magnetometer
    is dropped and counted ``no_mag``; ids outside ``known`` are not fused (the mapper counts
    them unknown). Without ``rate``, or in a session frame that is no earth frame, raw samples
    cannot be fused: they are dropped and counted ``unfused``, as are samples the filter
    gives no orientation for (a sensor's first samples, when no sensor could read them).
    After about a second of a sensor's samples its units are checked
    (:func:`imurig.fusion.check_stated_units`) and, when the packets carry the sender's time
    stamps, ``rate`` is checked against them: off by more than 10 % (the filter would turn
    every motion by the wrong angle), or units that do not fit, and that sensor is refused:
    its later raw samples are dropped and counted ``unfused`` too. Each reason is put once in
    :attr:`notes` for the session to say: a stream never stops the session.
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
        self.why_unfused = self._why_unfused()
        self.unfused = 0
        self.refused: dict[str, str] = {}  # sensor -> why its raw samples are not fused
        self.notes: list[str] = []  # what the session should say (each reason once)
        self.late = 0
        self.no_mag = 0
        self.fused = 0
        self.sensors: dict[str, str] = {}  # sensor -> "9D" / "6D"
        self._last_t: dict[str, float] = {}
        self._probe: dict[str, list] = {}  # sensor -> [times, stamped, acc, gyr] until checked
        self._checked: set[str] = set()

    def _why_unfused(self) -> str | None:
        """Why raw samples cannot be fused in this session (None: they can)."""
        from .. import frames as fr

        if self.rate is None:
            return ("raw packets (accelerometer, gyroscope) arrive but the sensors' sample "
                    "rate is not known: they are dropped (counted unfused in the status)\n"
                    "  fix: restart with --rate and the raw sensors' sample rate in Hz (the "
                    "filter, VQF, runs at a fixed period)")
        if self.frame not in fr.EARTH_FRAMES:
            return (f"raw sensors are fused into an earth frame, but the session's frame is "
                    f"{self.frame}: raw packets are dropped (counted unfused in the status)\n"
                    f"  fix: pass --frame enu (or {', '.join(fr.EARTH_FRAMES)}), or set the "
                    "map file's frame to one of them")
        return None

    def _filter(self):
        if self.fusion is None:
            from ..fusion import OnlineFusion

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
            if self.why_unfused is not None or sid in self.refused:
                if self.unfused == 0 and self.why_unfused is not None:
                    self.notes.append(self.why_unfused)
                self.unfused += 1
                out[i] = None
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
                # no orientation yet: a sensor's first samples were ones no sensor can read
                good = np.all(np.isfinite(q_GS), axis=1)
                for i, q, ok in zip(idx, q_GS.tolist(), good, strict=True):
                    out[i] = (samples[i][0], sid, tuple(q), samples[i][3]) if ok else None
                self.fused += int(good.sum())
                self.unfused += int(good.size - good.sum())
                if has or sid not in self.sensors:
                    self.sensors[sid] = "9D" if has else self.sensors.get(sid, "6D")
                if sid not in self._checked and good.any():
                    kept = [i for i, ok in zip(idx, good, strict=True) if ok]
                    self._probe_add(sid, [samples[i][0] for i in kept],
                                    [samples[i][0] != samples[i][3] for i in kept], acc[good],
                                    gyr[good])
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
            try:
                self._check(sid, np.array(p[0]), all(p[1]), np.concatenate(p[2]),
                            np.concatenate(p[3]))
            except ImuRigError as e:
                self.refused[sid] = str(e)
                self.notes.append(f"{e}\n  raw sensor {sid!r} is no longer fused (its samples "
                                  "are counted unfused); restart with the fix")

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


def latency_text(latency) -> str:
    """``p50 X ms p99 Y ms`` of the latencies so far (seconds), ``–`` before the first frame
    (no percentile of nothing, and no numpy warning on the terminal)."""
    if not latency:
        return "–"
    p50, p99 = np.percentile(np.asarray(latency, float) * 1e3, [50, 99])
    return f"p50 {p50:.2f} ms p99 {p99:.2f} ms"


class Session:
    """Wire a :class:`Source` to mappers and sinks. ``rig`` drives the viewer and the
    recorder's frames; VMC always gets the normalised humanoid. ``rate``, ``units`` and
    ``mag`` configure the fusion of raw samples (:class:`RawFusion`); the recorder keeps
    their fused orientations.

    ``squat`` enables the two-pose heading procedure (module docstring): the squat is
    captured on :meth:`request_squat` (a key, ``POST /squat``, ``/imurig/squat``, ``{"squat":
    true}``) or, with ``squat_still`` seconds, once the performer has held a still squat that
    long; ``heading_window`` (s) is how much of the stream before each capture is averaged.
    :meth:`request_reset` is the yaw reset. What the procedure has to say (the offsets, a
    refused request) goes to :attr:`messages` (and the terminal in :meth:`run`)."""

    def __init__(self, source: Source, bones: dict[str, str], frame: str, *, rig=None,
                 heading=DEFAULT_HEADING, vmc: tuple[str, int] | None = None, view_port=None,
                 record=None, still_seconds: float | None = None, tpose_first: bool = False,
                 stale_after: float = 0.5, rate: float | None = None,
                 units: dict | None = None, mag: bool | None = None, squat: bool = False,
                 squat_still: float | None = None, heading_window: float = 1.0,
                 root: str = "auto", free_limbs: str = "relaxed", pose: str = "t"):
        bad = [s for s in bones if not valid_id(s)]
        if bad:
            raise ImuRigError(f"sensor id {bad[0]!r} cannot be streamed or recorded",
                              expected=ID_RULE, fix="rename the sensor in the map file")
        self.source = source
        kw = dict(heading=heading, stale_after=stale_after, still_seconds=still_seconds,
                  free_limbs=free_limbs, pose=pose)
        self.vmc_mapper = OnlineMapper(normalised_humanoid(), bones, frame, **kw) if vmc else None
        self.rig_mapper = OnlineMapper(rig, bones, frame, **kw) if rig is not None else None
        self.mappers = [m for m in (self.vmc_mapper, self.rig_mapper) if m is not None]
        if not self.mappers:
            self.rig_mapper = OnlineMapper(normalised_humanoid(), bones, frame, **kw)
            self.mappers = [self.rig_mapper]
        # root motion per mapper (live/root.py): VMC's humanoid and the rig walk alike
        self.roots = [LiveRoot(m.rig, m.bones, root) for m in self.mappers]
        self.vmc = VmcSink(*vmc) if vmc else None
        self.ws = None
        if view_port is not None and self.rig_mapper is not None:
            rig = self.rig_mapper.rig
            self.ws = WebSocketSink(rig.names, port=view_port,
                                    root_scale=rig.source.root_parent_scale or 1.0)
        self.recorder = None
        if record:
            from .recorder import Recorder

            rm = self.rig_mapper
            self.recorder = Recorder(record, frame=frame, bones=bones,
                                     joint_names=rm.rig.names if rm else None)
        known = set().union(*(m.index for m in self.mappers))
        self.raw = RawFusion(frame, known, rate=rate, units=units, mag=mag)
        # a replayed file's times are what was recorded; a sender's are checked as a clock
        self.clocks = None if source.trusted_times else SenderClocks(known)
        self.extra_ids: set[str] = set()  # ids outside the map that are recorded
        self.tpose_first = tpose_first
        self.frames = 0
        self.latency = deque(maxlen=2000)  # seconds from arrival to sent
        self.sent_at = deque(maxlen=2000)  # time.monotonic() of each of those frames
        self.t0 = time.monotonic()
        self._tpose_pending = False
        self.still_seconds = still_seconds
        self.messages: deque[str] = deque(maxlen=200)  # what the session said, latest last
        self._outbox: deque[str] = deque(maxlen=200)     # ... not printed yet
        why = next((r.why for r in self.roots if r.why and root != "fixed"), None)
        if why:  # --root auto without leg sensors: said once, the session goes on in place
            self.say(f"root fixed at its rest position: {why}")
        self.heading6 = None
        self._squat_pending = self._reset_pending = False
        if squat or squat_still is not None:
            # one buffer over every mapper's sensors (a rig may lack bones VMC has)
            ids = list(dict.fromkeys(s for m in self.mappers for s in m.sensors))
            self.heading6 = LiveHeading6(ids, bones, frame, window=heading_window,
                                         auto_seconds=squat_still)
            self._cols = [np.array([ids.index(s) for s in m.sensors]) for m in self.mappers]
            self._state = np.full((len(ids), 4), np.nan)

    def say(self, text: str) -> None:
        """A message for the operator (kept in :attr:`messages`, printed by :meth:`run`)."""
        self.messages.append(text)
        self._outbox.append(text)

    def request_tpose(self) -> None:
        """Capture the T-pose at the next sample (HTTP POST, a key, ``/imurig/tpose``)."""
        self._tpose_pending = True

    def request_squat(self) -> str | None:
        """Capture the squat at the next sample (a key, ``POST /squat``, ``/imurig/squat``);
        returns None when accepted, else why not (also said)."""
        h = self.heading6
        why = ("the squat step needs the two-pose heading procedure: start imurig live "
               "with --squat" if h is None else
               "squat requested before the T-pose: stand in the T-pose and capture it first "
               "(t + Enter, POST /tpose), then squat, hold, and capture the squat"
               if h.tpose is None or self._tpose_pending else None)
        if why is None:
            self._squat_pending = True
        else:
            self.say(why)
        return why

    def request_reset(self) -> str | None:
        """Reset the heading offsets at the next sample, the performer standing in the T-pose
        again (a key, ``POST /reset``, ``/imurig/reset``); None when accepted, else why not."""
        h = self.heading6
        why = ("a heading reset needs the two-pose heading procedure: start imurig live "
               "with --squat" if h is None else
               "nothing to reset yet: capture the T-pose and the squat first"
               if h.offsets is None else None)
        if why is None:
            self._reset_pending = True
        else:
            self.say(why)
        return why

    def step(self) -> int:
        """Process what the source has queued; returns the number of frames emitted."""
        samples = self.source.drain(BATCH)
        self._record_stale()
        if not samples:
            return 0
        if self.clocks is not None:
            samples = self.clocks.apply(samples)
        samples = self.raw.process(samples)  # raw signals -> q_GS; the rest as it came
        while self.raw.notes:
            self.say(self.raw.notes.pop(0))
        if self.recorder:
            self.recorder.add_samples(self._recorded(samples))
        emitted = 0
        frames: list[tuple] = []  # taken, sent by _send at the end (or before a new T-pose)
        start = 0
        for i in range(1, len(samples) + 1):  # group consecutive samples sharing a time
            if i < len(samples) and samples[i][0] == samples[start][0] \
                    and samples[i][1] not in REQUEST_IDS \
                    and samples[start][1] not in CONTROL_IDS:
                continue
            group = samples[start:i]
            start = i
            if group[0][1] in CONTROL_IDS:  # a squat / reset packet, in stream order
                (self.request_squat if group[0][1] == SQUAT else self.request_reset)()
                self._heading_step(group)
                continue
            now = time.monotonic()
            captures = [m.captures for m in self.mappers]
            used = 0
            for m, r in zip(self.mappers, self.roots, strict=True):
                if self._tpose_pending or (self.tpose_first and m.mapper is None):
                    m.tpose_requested = True
                before = m.captures
                used += m.update(group, now)
                if m.captures != before:  # a new T-pose: stand again where the rest is
                    self._send(frames)  # ... after the frames before it walked on
                    frames.clear()
                    r.reset()
                    if m is self.mappers[0] and self.heading6 is None:  # one line per T-pose
                        self.say("T-pose captured: " + "; ".join(m.report.heading.lines()))
                while m.notes:  # each mapper refuses the same T-pose: said once
                    note = m.notes.pop(0)
                    if note not in list(self.messages)[-len(self.mappers):]:
                        self.say(note)
            if self.heading6 is not None:
                self._heading_step(group, captures)
            if all(m.mapper is not None for m in self.mappers):
                self._tpose_pending = False
                if used:  # a request, unknown ids or late samples alone change no pose
                    frames.append(self._take(group))
                    emitted += 1
        self._send(frames)
        return emitted

    def _record_stale(self) -> None:
        """Record the samples the source dropped as stale while the session stalled (older
        than those just drained, so the take stays in time order): the live output skips
        them, the take does not."""
        stale = self.source.take_stale()
        if not stale or not self.recorder:
            return
        if self.clocks is not None:
            stale = self.clocks.apply(stale)
        self.recorder.add_samples(self._recorded(self.raw.process(stale)))

    def _recorded(self, samples) -> list[tuple]:
        """``samples`` but those of ids outside the map beyond the first
        :data:`MAX_EXTRA_IDS` (a take stays small and readable whatever ids arrive)."""
        known, extra = self.raw.known, self.extra_ids
        keep = []
        for s in samples:
            sid = s[1]
            if sid not in known and sid not in extra:
                if s[2] is None or len(extra) >= MAX_EXTRA_IDS:
                    continue
                extra.add(sid)
            keep.append(s)
        return keep

    def _heading_step(self, group, captures=None) -> None:
        """The two-pose procedure after a group: buffer the sensors' latest orientations,
        note a T-pose capture, take a requested (or, automatically, a held) squat or reset."""
        h = self.heading6
        if h is None:
            return
        times = [s[0] for s in group if s[1] not in REQUEST_IDS]
        if times:  # a request alone carries its arrival time, not a sample time
            for cols, m in zip(self._cols, self.mappers, strict=True):
                self._state[cols] = m.q
            h.add(max(times), self._state)
        if captures is not None and any(m.captures != c for m, c in
                                        zip(self.mappers, captures, strict=True)):
            h.mark_tpose(self.still_seconds)
            self._squat_pending = self._reset_pending = False
            self.say("T-pose captured: now squat (knees forward, hips back, arms out in the "
                     "T, heels up) and hold it, then capture the squat (s + Enter, POST "
                     "/squat)" + (f", or hold it still for {h.auto_seconds:g} s"
                                  if h.auto_seconds is not None else ""))
        if self._squat_pending:
            self._squat_pending = False
            self._heading_apply(h.capture_squat, "squat not taken")
        elif self._reset_pending:
            self._reset_pending = False
            self._heading_apply(h.reset, "heading reset not done")
        else:
            self._heading_apply(h.squat_due, None)

    def _heading_apply(self, estimate, failed: str | None) -> None:
        """Run ``estimate`` (a :class:`LiveHeading6` step) and hand new offsets to the
        mappers; an :class:`ImuRigError` becomes a message (``failed`` its lead), not a stop."""
        h = self.heading6
        before = h.offsets
        try:
            off = estimate()
        except ImuRigError as e:
            if failed is not None:
                self.say(f"{failed}: {e}")
            return
        if off is None or off is before:
            return
        reset = off.kinds[-1] == "reset"
        for cols, m in zip(self._cols, self.mappers, strict=True):
            # a squat re-references on the corrected T-pose means (what the offline
            # heading6.retarget does with the same window); a reset only turns the offsets
            m.set_heading_offsets(off.yaw[-1][cols], None if reset else off.reference[cols])
        if reset:
            self.say("heading reset (the T-pose again, facing forward), degrees:\n" + h.table())
        else:
            ta, tb = h.tpose[0], h.squat_times
            self.say(f"heading offsets from the T-pose ({ta[0]:.2f}-{ta[-1]:.2f} s) and the "
                     f"squat ({tb[0]:.2f}-{tb[-1]:.2f} s), degrees; the output is corrected "
                     "from now on:\n" + h.table())

    def _consumers(self, m) -> tuple[bool, bool]:
        """Whether VMC, and the viewer or the recorder, get mapper ``m``'s frames."""
        return (m is self.vmc_mapper and self.vmc is not None,
                m is self.rig_mapper and bool(self.ws or self.recorder))

    def _take(self, group) -> tuple:
        """The frame ``group`` makes: its time, its newest arrival and the local rotations of
        every mapper someone gets frames of (None for the others, never asked)."""
        local = [m.local() if any(self._consumers(m)) else None for m in self.mappers]
        return group[-1][0], max(s[3] for s in group), local

    def _send(self, frames: list[tuple]) -> None:
        """Root motion (and foot locking, --root legs) over the step's frames at once (one
        chunk per mapper: after a backlog the stance logic's forward kinematics runs
        vectorised), then each frame, its feet locked, to the sinks, in order."""
        if not frames:
            return
        times = np.array([f[0] for f in frames], float)
        for k, (m, r) in enumerate(zip(self.mappers, self.roots, strict=True)):
            vmc, rig = self._consumers(m)
            if not (vmc or rig):  # nobody gets this mapper's frames, in the whole session
                continue
            local = np.stack([f[2][k] for f in frames])
            roots, planted, local = r.steps(times, local)  # feet locked with --root legs
            for i, f in enumerate(frames):
                t = f[0]
                if vmc:
                    self.vmc.send(t, local[i], roots[i] if r.moving else None)
                if rig:
                    if self.ws:
                        self.ws.send(t, local[i], root=roots[i] if r.moving else None,
                                     contact=planted[i].tolist() if r.moving else None)
                    if self.recorder:
                        self.recorder.add_frame(t, roots[i], local[i])
        now = time.monotonic()
        for f in frames:
            self.frames += 1
            self.latency.append(now - f[1])
            self.sent_at.append(now)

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
        silent = m.silent(now)
        state = self._state_text(m)
        src = self.source.status_text()  # a tracker server's devices: before the long parts
        return (f"{state} | sensors {seen}/{len(m.sensors)}" + (f" | {src}" if src else "")
                + f" | Hz {rates} | frames {self.frames}"
                + (f" | fused {len(self.raw.sensors)} raw at {self.raw.rate:g} Hz"
                   if self.raw.sensors else "")
                + f" | drops malformed {self.source.malformed} late "
                f"{m.out_of_order + self.raw.late} overflow {self.source.overflow} unknown "
                f"{m.unknown}" + (f" no-mag {self.raw.no_mag}" if self.raw.no_mag else "")
                + (f" unfused {self.raw.unfused}" if self.raw.unfused else "")
                + (f" errors {self.source.errors}" if self.source.errors else "")
                + (f" vmc-failed {self.vmc.failed}" if self.vmc and self.vmc.failed else "")
                + (f" | clock resets {self.clocks.rebased}" if self.clocks and
                   self.clocks.rebased else "")
                + " | latency " + latency_text(self.latency)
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
                if out is not None:
                    self._print_messages(out)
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
                self._print_messages(out)
                out.write("\r" + self.status()[:200] + "\n")

    def _state_text(self, m: OnlineMapper) -> str:
        """Where the calibration stands, for the status line."""
        h = self.heading6
        if m.mapper is None:
            return "waiting for T-pose"
        if h is None:
            return "calibrated"
        if h.offsets is None:
            return "waiting for squat"
        resets = f", {h.resets} reset{'s' * (h.resets > 1)}" if h.resets else ""
        return f"calibrated (T-pose + squat{resets})"

    def _print_messages(self, out) -> None:
        """Messages not printed yet, each below the status line (which stays as it was)."""
        while self._outbox:
            out.write("\n" + self._outbox.popleft() + "\n")
            out.flush()

    def close(self) -> None:
        self.source.stop()
        for s in (self.vmc, self.ws, self.recorder):
            if s is not None:
                s.close()
