"""Raw accelerometer/gyroscope/magnetometer signals -> orientations, with VQF.

:func:`fuse` turns a :class:`~imurig.raw.RawRecording` into a :class:`~imurig.recording.Recording`
of sensor orientations ``q_GS`` (N, S, 4), w-first, sensor -> earth, in the **ENU** earth frame
(x east, y north, z up; VQF's own), or converted to another earth frame on request.

Filter: D. Laidig and T. Seel, *VQF: Highly accurate IMU orientation estimation with bias
estimation and magnetic disturbance rejection*, Information Fusion 91 (2023) 187-204, through
the ``vqf`` package:

* files (:func:`fuse`, ``offline=True``, the default) use ``vqf.offlineVQF``, the acausal
  variant: it filters forward and backward over the whole recording, so the gyroscope bias
  and the magnetic disturbance state are known from the first sample on;
* the live path (:class:`OnlineFusion`, or ``fuse(..., offline=False)``) uses the causal
  ``vqf.VQF`` class, one sample at a time, as a sensor would run it.

What the wrapper does around VQF, and nothing else:

1. **units**: each signal is converted from its stated unit (:data:`imurig.raw.UNITS`) to
   rad/s, m/s² and µT; implausible magnitudes (an accelerometer reading 1 at rest stated in
   m/s², a gyroscope above 50 rad/s) are refused with the likely unit; values no sensor can
   read, and dead magnetometers, are masked first (:func:`imurig.raw.mask_impossible`);
2. **rate from timestamps**: the sample period is ``(t[-1] - t[0]) / (N - 1)``; when the
   timestamps stray from that uniform grid by more than half a period (gaps, dropped
   samples, irregular sampling) the signals are linearly interpolated onto a uniform grid at
   the median interval, fused there, and the orientations slerped back onto the recording's
   own times (``report.fusion["resampled"]``);
3. **missing samples** (NaN) are bridged by linear interpolation for the filter and come out
   as NaN orientations (the mapper holds the last pose there);
4. **gyroscope bias at rest**: the first still stretch of at least ``min_rest_s`` seconds
   (:func:`rest_mask`: every gyroscope axis varying by less than 1.5 °/s and the
   accelerometer by less than 0.5 m/s², its norm within 10 % of g), trimmed where a slowly
   starting motion shows (:func:`estimate_gyro_bias`), gives the bias, its mean rate, which
   is subtracted before the filter (VQF's own rest detection needs 1.5 s; it then refines
   the bias during motion and later rests);
5. **6-axis or 9-axis** per sensor: ``mag=None`` uses the magnetometer where a sensor has
   one, ``mag=False`` never (heading from the gyroscope only: each sensor then has its own
   arbitrary heading zero, see :mod:`imurig.heading6`), ``mag=True`` requires one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import frames as fr
from . import progress
from . import quat as Q
from .errors import ImuRigError
from .raw import (
    G0,
    IMPOSSIBLE,
    SI,
    RawRecording,
    mask_impossible,
    parse_unit,
    unit_factor,
)
from .recording import Recording

OFFLINE = "vqf.offlineVQF"
ONLINE = "vqf.VQF"
REST_GYR_STD_DEG = 1.5   # °/s: per-axis spread of the gyroscope within a still window
REST_ACC_STD = 0.5       # m/s²: per-axis spread of the accelerometer within a still window
REST_ACC_NORM = 0.10     # relative: |mean acc| within 10 % of g
REST_GYR_MAX_DEG = 5.0   # °/s: a still window's mean rate (bias) is below this


def _vqf():
    try:
        import vqf
    except ImportError:
        raise ImuRigError("fusing raw signals needs the vqf package",
                          fix="pip install 'vqf>=2' (a dependency of imurig)") from None
    return vqf


# --------------------------------------------------------------------------------------------
# time base


#: Largest sample grid the filter runs on, as a multiple of the samples plus a constant:
#: dropped samples and pauses of a few minutes fit, a gap of days (or a broken time stamp)
#: is refused instead of allocating a grid over it.
MAX_GRID_FACTOR = 4
MAX_GRID_EXTRA = 1_000_000


@dataclass(frozen=True)
class TimeBase:
    """How a recording's timestamps are sampled: ``period`` (s), whether they lie on a
    uniform grid (within half a period), and the ``grid`` (K,) the filter runs on."""

    period: float
    uniform: bool
    grid: np.ndarray
    max_deviation: float  # s, largest distance of a timestamp from the uniform grid


def time_base(times, *, source=None) -> TimeBase:
    """The sample grid of ``times`` (N,) seconds (module docstring, step 2)."""
    t = np.asarray(times, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise ImuRigError("a raw recording needs at least two samples", file=source,
                          fix="record longer")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        k = int(np.argmax(~np.isfinite(t[1:]) | (np.diff(t) <= 0))) + 1
        raise ImuRigError(f"the times do not increase at sample {k} ({t[k - 1]:.6g} then "
                          f"{t[k]:.6g} s)", file=source,
                          fix="sort the samples by time and drop repeated ones")
    n = t.size
    mean = (t[-1] - t[0]) / (n - 1)
    dev = float(np.max(np.abs(t - (t[0] + mean * np.arange(n)))))
    if dev <= 0.5 * mean:
        return TimeBase(period=float(mean), uniform=True, grid=t, max_deviation=dev)
    dt = np.diff(t)
    period = float(np.median(dt))
    k = int(min(np.floor((t[-1] - t[0]) / period + 1e-9), 2 ** 62))
    if k + 1 > MAX_GRID_FACTOR * n + MAX_GRID_EXTRA:
        # a long gap would make the filter run over (and allocate) a grid mostly of nothing
        i = int(np.argmax(dt))
        raise ImuRigError(f"the samples jump from t = {t[i]:.6g} s to {t[i + 1]:.6g} s "
                          f"(a gap of {dt[i]:.6g} s after sample {i}): fusing across it at "
                          f"{1 / period:.6g} Hz would run the filter over {k + 1} samples "
                          f"for {n} recorded", file=source,
                          expected=f"gaps that add at most {MAX_GRID_EXTRA} samples or "
                                   f"{MAX_GRID_FACTOR - 1}x the recording",
                          fix="split the recording at the gap and fuse each part")
    grid = t[0] + period * np.arange(k + 1)
    return TimeBase(period=period, uniform=False, grid=grid, max_deviation=dev)


def _interp_columns(t_dst, t_src, x, valid) -> np.ndarray:
    """Linear interpolation of ``x`` (N, 3) known where ``valid`` (N,) onto ``t_dst``."""
    ts = t_src[valid]
    return np.stack([np.interp(t_dst, ts, x[valid, k]) for k in range(x.shape[1])], axis=-1)


def _slerp_onto(grid, period, q_grid, times) -> np.ndarray:
    """Rotations ``q_grid`` (K, 4) on a uniform ``grid`` slerped to ``times`` (N,)."""
    u = (np.asarray(times) - grid[0]) / period
    i = np.clip(np.floor(u).astype(np.int64), 0, len(grid) - 2)
    f = np.clip(u - i, 0.0, 1.0)
    return Q.slerp(q_grid[i], q_grid[i + 1], f)


# --------------------------------------------------------------------------------------------
# rest and bias


def _moving(x, w):
    """Mean and variance of ``x`` (N, k) over windows ``[i, i + w)``, i = 0..N-w."""
    c1 = np.concatenate((np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)))
    c2 = np.concatenate((np.zeros((1, x.shape[1])), np.cumsum(x * x, axis=0)))
    m = (c1[w:] - c1[:-w]) / w
    v = np.maximum((c2[w:] - c2[:-w]) / w - m * m, 0.0)
    return m, v


def rest_mask(gyr, acc, period: float, *, min_rest_s: float = 0.5) -> np.ndarray:
    """(N,) True for samples inside a still window of at least ``min_rest_s`` seconds.

    ``gyr`` (N, 3) rad/s, ``acc`` (N, 3) m/s², ``period`` the sample period (s). A window is
    still when every gyroscope axis has a standard deviation below 1.5 °/s and a mean below
    5 °/s (a bias, not a turn), every accelerometer axis a standard deviation below 0.5 m/s²,
    and the mean specific force a norm within 10 % of g. Missing samples are never still.
    """
    gyr = np.asarray(gyr, float)
    acc = np.asarray(acc, float)
    N = gyr.shape[0]
    w = max(2, int(round(min_rest_s / period)))
    if N < w:
        return np.zeros(N, bool)
    ok_sample = np.all(np.isfinite(gyr), axis=1) & np.all(np.isfinite(acc), axis=1)
    g = np.where(ok_sample[:, None], gyr, 0.0)
    a = np.where(ok_sample[:, None], acc, 0.0)
    mg, vg = _moving(g, w)
    ma, va = _moving(a, w)
    nbad = np.convolve((~ok_sample).astype(float), np.ones(w), "valid")
    still = (np.all(np.sqrt(vg) < np.deg2rad(REST_GYR_STD_DEG), axis=1)
             & (np.linalg.norm(mg, axis=1) < np.deg2rad(REST_GYR_MAX_DEG))
             & np.all(np.sqrt(va) < REST_ACC_STD, axis=1)
             & (np.abs(np.linalg.norm(ma, axis=1) / G0 - 1.0) < REST_ACC_NORM)
             & (nbad == 0))
    # a sample is at rest when a still window covers it
    cover = np.convolve(still.astype(float), np.ones(w), "full")[:N]
    return cover > 0


def first_rest(mask) -> tuple[int, int] | None:
    """``(start, stop)`` indices of the first run of True in ``mask`` (N,), or None."""
    m = np.asarray(mask, bool)
    if not m.any():
        return None
    i0 = int(np.argmax(m))
    rest = ~m[i0:]
    i1 = i0 + (int(np.argmax(rest)) if rest.any() else rest.size)
    return i0, i1


def estimate_gyro_bias(gyr, acc, period: float, *, min_rest_s: float = 0.5):
    """Gyroscope bias (3,) rad/s from the first still stretch; returns ``(bias, (start,
    stop) or None)``, zero bias when the recording never rests.

    The stretch is the first run of :func:`rest_mask`, then trimmed where the rate leaves the
    run's median by more than ``max(4 σ, 0.1 °/s)`` for three samples in a row (``σ`` the
    noise from the median absolute deviation): a motion that starts slowly passes the
    variance test of a whole window for a while, and would otherwise bias the estimate.
    The bias is the mean rate over what is left.
    """
    g = np.asarray(gyr, float)
    m = rest_mask(g, acc, period, min_rest_s=min_rest_s)
    win = first_rest(m)
    if win is None:
        return np.zeros(3), None
    i0, i1 = win
    for _ in range(2):
        seg = g[i0:i1]
        med = np.median(seg, axis=0)
        sigma = 1.4826 * np.max(np.median(np.abs(seg - med), axis=0))
        thr = max(4.0 * sigma, np.deg2rad(0.1))
        out = np.any(np.abs(seg - med) > thr, axis=1).astype(int)
        run3 = np.convolve(out, np.ones(3, int), "valid") == 3
        if run3.any():
            i1 = max(i0 + 2, i0 + int(np.argmax(run3)))
    return np.mean(g[i0:i1], axis=0), (i0, i1)


# --------------------------------------------------------------------------------------------
# units


def check_units(raw_si: RawRecording, stated: dict | None = None) -> None:
    """Refuse magnitudes the stated units cannot mean (``raw_si`` already in SI units,
    ``stated`` the units the samples came in, for the message): the median accelerometer
    norm must be 6..14 m/s² (a body at rest or moving reads about g on average) and the
    gyroscope below 50 rad/s (no MEMS gyroscope measures more)."""
    stated = stated or {}
    src = raw_si.source
    acc = np.linalg.norm(raw_si.acc, axis=-1)
    acc = acc[np.isfinite(acc)]
    if acc.size:
        med = float(np.median(acc))
        unit = stated.get("acc", "m/s2")
        if not 6.0 <= med <= 14.0:
            as_read = med / unit_factor("acc", unit)  # the file's own numbers
            guess = next((u for u, lo in (("m/s2", 6.0), ("g", 0.6), ("mg", 600.0))
                          if lo <= as_read <= lo * 14 / 6 and u != unit), None)
            hint = (f"the values look like {guess}: pass --acc-unit {guess}" if guess else
                    "check the accelerometer columns and their unit")
            raise ImuRigError(f"the accelerometer's median magnitude is {med:.4g} m/s² "
                              f"(stated unit {unit}); a body-worn sensor reads about "
                              f"{G0:.2f} m/s²", file=src, expected="about 9.8 m/s² (1 g)",
                              fix=hint)
    gyr = np.linalg.norm(raw_si.gyr, axis=-1)
    gyr = gyr[np.isfinite(gyr)]
    if gyr.size and float(np.max(gyr)) > 50.0:
        raise ImuRigError(f"the gyroscope reaches {np.max(gyr):.4g} rad/s (stated unit "
                          f"{stated.get('gyr', 'rad/s')}); no body-worn gyroscope measures "
                          "that", file=src,
                          expected="below 35 rad/s (2000 °/s)",
                          fix="the values are probably deg/s: pass --gyr-unit deg/s")


def check_stated_units(raw: RawRecording) -> None:
    """:func:`check_units` on ``raw`` in its stated units (converted to SI here), e.g. the
    first second of a live sensor's samples."""
    check_units(raw.to_si(), stated=raw.units)


def earth_to(q_ES, frame: str) -> np.ndarray:
    """``q_GS = q_GE ⊗ q_ES``: orientations sensor -> ENU re-expressed in the earth frame
    ``frame`` (``enu``, ``xsens-nwu`` or ``ned``). Only the earth frame changes; the sensor's
    axes stay the IMU's physical ones (unlike :func:`imurig.frames.convert_quat`, which
    re-expresses both sides of a rotation)."""
    F = fr.get(frame)
    if F.name not in fr.EARTH_FRAMES:
        raise ImuRigError(f"{F.name} is not an earth frame", expected=", ".join(fr.EARTH_FRAMES),
                          fix="fuse into enu, xsens-nwu or ned (convert the animation later "
                              "with --target-frame)")
    if F.name == "enu":
        return np.asarray(q_ES, float)
    return Q.mul(Q.from_matrix(fr.matrix(F, "enu")), q_ES)


# --------------------------------------------------------------------------------------------
# offline fusion


def _mag_choice(raw: RawRecording, mag: bool | None) -> np.ndarray:
    has = raw.has_mag
    if mag is None:
        return has
    if mag:
        if not has.all():
            lack = [s for s, h in zip(raw.sensors, has, strict=True) if not h]
            raise ImuRigError("9-axis fusion asked (--mag) but sensor(s) " + ", ".join(lack)
                              + " have no magnetometer samples", file=raw.source,
                              fix="fuse without the magnetometer (--no-mag) and use the "
                                  "two-pose heading procedure (imurig.heading6)")
        return has
    return np.zeros_like(has)


def fuse(raw: RawRecording, *, mag: bool | None = None, offline: bool = True,
         rest_bias: bool = True, min_rest_s: float = 0.5, frame: str = "enu",
         params: dict | None = None) -> Recording:
    """Orientations of ``raw``'s sensors (module docstring) as a :class:`Recording`.

    ``mag``: None uses each sensor's magnetometer when it has one, False fuses 6-axis,
    True requires 9-axis; ``offline`` chooses ``vqf.offlineVQF`` (acausal, default) or the
    causal ``vqf.VQF``; ``rest_bias`` subtracts the gyroscope bias of the first still
    stretch of ``min_rest_s`` seconds; ``frame`` the output earth frame (ENU, VQF's own,
    by default); ``params`` VQF parameters (``VQFParams`` names, e.g. ``{"tauAcc": 3.0}``).

    Returns ``q_GS`` (N, S, 4) w-first sensor -> ``frame`` at ``raw.times``, NaN where the
    accelerometer or gyroscope sample was missing. ``report.fusion`` reports the filter,
    the mode of each sensor (``"9D"``/``"6D"``), the period, whether the signals were
    resampled, the bias found at rest (°/s) and where, and the fraction of samples with a
    magnetic disturbance; ``report.heading_zero`` says per sensor whether its heading is
    magnetic north (9D) or arbitrary (6D).
    """
    vqf = _vqf()
    si = mask_impossible(raw).to_si()
    check_units(si, stated=raw.units)
    use_mag = _mag_choice(si, mag)
    tb = time_base(si.times, source=raw.source)
    N, S = si.n_frames, len(si.sensors)
    q_ES = np.full((N, S, 4), np.nan)  # sensor -> VQF's ENU earth frame E
    rep: dict = {"filter": OFFLINE if offline else ONLINE, "earth_frame": fr.get(frame).name,
                 "period_s": tb.period, "rate_hz": 1.0 / tb.period, "resampled": not tb.uniform,
                 "units_in": dict(raw.units), "mode": {}, "gyro_bias_deg_s": {},
                 "rest_window_s": {}, "mag_disturbed_fraction": {}, "bridged_samples": {}}
    if not tb.uniform:
        rep["timestamp_deviation_s"] = tb.max_deviation
    valid = si.valid
    for k, s in enumerate(progress.bar(si.sensors, desc="fuse", unit="sensor")):
        ok = valid[:, k]
        if ok.sum() < 2:
            raise ImuRigError(f"sensor {s!r} has fewer than two complete accelerometer+"
                              "gyroscope samples", file=raw.source,
                              fix="remove the sensor or fix its columns")
        gyr_S = _interp_columns(tb.grid, si.times, si.gyr[:, k], ok)
        acc_S = _interp_columns(tb.grid, si.times, si.acc[:, k], ok)
        mag_S = None
        if use_mag[k]:
            okm = np.all(np.isfinite(si.mag[:, k]), axis=-1)
            mag_S = _interp_columns(tb.grid, si.times, si.mag[:, k], okm)
        bias = np.zeros(3)
        if rest_bias:
            bias, win = estimate_gyro_bias(gyr_S, acc_S, tb.period, min_rest_s=min_rest_s)
            rep["rest_window_s"][s] = None if win is None else [
                round(float(tb.grid[win[0]]), 4), round(float(tb.grid[win[1] - 1]), 4)]
        rep["gyro_bias_deg_s"][s] = np.round(np.rad2deg(bias), 5).tolist()
        gyr_S = np.ascontiguousarray(gyr_S - bias)
        acc_S = np.ascontiguousarray(acc_S)
        mag_S = None if mag_S is None else np.ascontiguousarray(mag_S)
        if offline:
            res = vqf.offlineVQF(gyr_S, acc_S, mag_S, tb.period, dict(params or {}))
        else:
            res = vqf.VQF(tb.period, **(params or {})).updateBatch(gyr_S, acc_S, mag_S)
        qk_ES = res["quat9D"] if mag_S is not None else res["quat6D"]  # on the uniform grid
        rep["mode"][s] = "9D" if mag_S is not None else "6D"
        if mag_S is not None:
            rep["mag_disturbed_fraction"][s] = round(float(np.mean(res["magDistDetected"])), 4)
        if not tb.uniform:  # back at the samples' own times
            qk_ES = _slerp_onto(tb.grid, tb.period, qk_ES, si.times)
        q_ES[:, k] = np.where(ok[:, None], qk_ES, np.nan)
        if (~ok).any():
            rep["bridged_samples"][s] = int((~ok).sum())
    q_ES = Q.continuous(Q.normalize(np.where(np.isfinite(q_ES), q_ES, 1.0)), axis=0)
    q_ES = np.where(valid[..., None], q_ES, np.nan)
    q_GS = earth_to(q_ES, frame)
    F = fr.get(frame)
    report = si.report.with_(
        frame_source="the fusion's ENU (gravity up; north from the magnetometers where used)"
        if F.name == "enu" else f"the fusion's ENU turned into {F.name} (frame={frame!r})",
        fusion=rep, heading_zero={s: ("magnetic north" if rep["mode"][s] == "9D" else
                                      "arbitrary (6-axis): use imurig.heading6")
                                  for s in si.sensors})
    return Recording(times=si.times, sensors=si.sensors, q_GS=q_GS, frame=fr.get(frame).name,
                     bones=raw.bones, source=raw.source, report=report)


# --------------------------------------------------------------------------------------------
# live fusion


def _readable(x, kind: str) -> np.ndarray:
    """(n,) True where every axis of the SI samples ``x`` (n, 3) is finite and within the
    bound of :data:`imurig.raw.IMPOSSIBLE`."""
    with np.errstate(invalid="ignore"):
        return np.all(np.isfinite(x) & (np.abs(x) <= IMPOSSIBLE[kind]), axis=-1)


@dataclass
class OnlineFusion:
    """Causal fusion for the live path: one ``vqf.VQF`` per sensor, fed sample by sample.

    ``rate_hz`` the sensors' sample rate (VQF needs a fixed period; a live source that
    drops packets should feed its last sample again or accept the small error); ``units``
    the units of the incoming signals (``{"acc": "g", "gyr": "deg/s", "mag": "uT"}``, SI by
    default); ``mag`` False ignores magnetometer samples (6-axis), None uses them when sent;
    ``params`` VQF parameters; ``frame`` the earth frame of the returned ``q_GS``; ``bias``
    sensor id -> gyroscope bias (3,) rad/s from a rest before the session (e.g.
    :func:`estimate_gyro_bias` on a calibration file), given to the filter as its initial
    estimate.
    """

    rate_hz: float
    units: dict = field(default_factory=lambda: dict(SI))
    mag: bool | None = None
    params: dict = field(default_factory=dict)
    frame: str = "enu"
    bias: dict = field(default_factory=dict)

    def __post_init__(self):
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ImuRigError(f"the live rate {self.rate_hz!r} is not a positive number",
                              fix="give the sensors' sample rate in Hz")
        units = dict(SI)
        units.update(self.units or {})
        self._f = {}
        for kind in ("acc", "gyr", "mag"):
            f = unit_factor(kind, parse_unit(kind, units[kind]))
            self._f[kind] = 1.0 if f is None else f
        self._filters: dict[str, object] = {}
        self._nine: set[str] = set()
        self.rejected: dict[str, int] = {}  # sensor -> samples not fed (update_batch)
        self._fed: set[str] = set()  # sensors whose filter has had a readable sample
        earth_to(Q.identity(1), self.frame)  # checks the frame

    def _filter(self, sensor: str):
        f = self._filters.get(sensor)
        if f is None:
            f = _vqf().VQF(1.0 / self.rate_hz, **self.params)
            if sensor in self.bias:
                f.setBiasEstimate(np.ascontiguousarray(self.bias[sensor], dtype=float), -1.0)
            self._filters[sensor] = f
        return f

    def update(self, sensor: str, gyr, acc, mag=None) -> np.ndarray:
        """Feed one sample (each (3,), in the stated units); returns ``q_GS`` (4,)."""
        return self.update_batch(sensor, np.reshape(gyr, (1, 3)), np.reshape(acc, (1, 3)),
                                 None if mag is None else np.reshape(mag, (1, 3)))[0]

    def update_batch(self, sensor: str, gyr, acc, mag=None) -> np.ndarray:
        """Feed ``n`` consecutive samples ((n, 3) each); returns ``q_GS`` (n, 4).

        A sample no sensor can read (non-finite, or beyond :data:`imurig.raw.IMPOSSIBLE`) is
        not fed to the filter: its orientation is the filter's last one (the pose holds), and
        it is counted in ``rejected[sensor]``; a broken or all-zero magnetometer sample is
        dropped from that sample only. One such packet can never turn the filter's state."""
        f = self._filter(sensor)
        seen = sensor in self._fed
        with np.errstate(invalid="ignore", over="ignore"):
            g = np.ascontiguousarray(np.asarray(gyr, float) * self._f["gyr"])
            a = np.ascontiguousarray(np.asarray(acc, float) * self._f["acc"])
        m = None
        if mag is not None and self.mag is not False:
            with np.errstate(invalid="ignore", over="ignore"):
                m = np.ascontiguousarray(np.asarray(mag, float) * self._f["mag"])
        elif self.mag is True:
            raise ImuRigError(f"sensor {sensor!r} sent no magnetometer sample but 9-axis "
                              "fusion was asked", fix="send mag values or use mag=None/False")
        ok = _readable(g, "gyr") & _readable(a, "acc")
        self._fed.update([sensor] if ok.any() else [])
        ok_m = None if m is None else _readable(m, "mag") & np.any(m != 0.0, axis=-1)
        # VQF's batch call gives no 9D quaternion without magnetometer samples: a 9D sensor's
        # batch without them goes sample by sample (getQuat9D), as a live packet may omit mag
        if ok.all() and (ok_m is None or ok_m.all()) and (m is not None or
                                                           sensor not in self._nine):
            res = f.updateBatch(g, a, m)
            if m is not None:
                self._nine.add(sensor)
            q = res["quat9D"] if sensor in self._nine else res["quat6D"]
            return earth_to(q, self.frame)
        q = np.empty((g.shape[0], 4))
        for i in range(g.shape[0]):
            if ok[i]:
                mi = m[i:i + 1] if ok_m is not None and ok_m[i] else None
                f.updateBatch(g[i:i + 1], a[i:i + 1], mi)
                if mi is not None:
                    self._nine.add(sensor)
            else:
                self.rejected[sensor] = self.rejected.get(sensor, 0) + 1
            # before its first readable sample a filter knows no orientation
            q[i] = (np.nan if not (ok[:i + 1].any() or seen) else
                    f.getQuat9D() if sensor in self._nine else f.getQuat6D())
        return earth_to(q, self.frame)

    def rest_detected(self, sensor: str) -> bool:
        """Whether VQF currently detects rest for ``sensor``."""
        return bool(self._filter(sensor).getRestDetected())

