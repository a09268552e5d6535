"""Raw inertial recordings: accelerometer, gyroscope and magnetometer samples before fusion.

A :class:`RawRecording` holds, for S sensors at N instants, the three signals in the sensor's
own axes (the frame ``S`` of :mod:`imurig.quat`):

* ``acc`` (N, S, 3) specific force (what an accelerometer reads: about +9.81 m/s² *up* at rest);
* ``gyr`` (N, S, 3) angular rate of the sensor, in sensor coordinates;
* ``mag`` (N, S, 3) magnetic field, in sensor coordinates; all NaN for a sensor without a
  magnetometer (6-axis).

NaN marks a missing sample. Each signal's unit is stated in ``units`` (see :data:`UNITS`), never
guessed; :meth:`RawRecording.to_si` converts to rad/s, m/s² and µT, the units
:mod:`imurig.fusion` works in. Magnetometers exported as *arbitrary units* (``"a.u."``: Xsens
normalises to the local field, RepoIMU to about 1) stay as they are: the fusion uses only the
field's direction and its norm relative to a reference.

:func:`read_raw` reads any raw file imurig knows (the native raw CSV of
:mod:`imurig.io.raw_csv`, Xsens exports with ``Acc_*``/``Gyr_*`` columns, RepoIMU CSV, BROAD
HDF5) and :func:`is_raw` says whether a file holds raw signals rather than orientations;
:func:`mask_impossible` masks, with a warning, values no sensor can read (every raw reader's
output and every fusion input passes through it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import FormatError, ImuRigError
from .formats import REGISTRY
from .reports import ReadOnlyState, ReadReport, ReportBuilder, freeze, readonly
from .timeline import Timeline
from .validate import regular_file

G0 = 9.80665  #: standard gravity, m/s² per g

#: Units each signal may be stated in: canonical name -> (aliases, factor to the SI unit).
#: The SI units are m/s² (acc), rad/s (gyr) and µT (mag); ``a.u.`` (arbitrary, normalised)
#: is kept as is.
UNITS: dict[str, dict[str, tuple[tuple[str, ...], float | None]]] = {
    "acc": {
        "m/s2": (("m/s2", "m/s^2", "m/s²", "m s-2", "m/s/s", "ms-2", "mps2", "m/s**2"), 1.0),
        "g": (("g", "gee", "g0"), G0),
        "mg": (("mg", "milli-g", "millig"), G0 * 1e-3),
    },
    "gyr": {
        "rad/s": (("rad/s", "rad/sec", "rads", "rad s-1", "rps", "radian/s"), 1.0),
        "deg/s": (("deg/s", "deg/sec", "dps", "°/s", "degree/s", "degrees/s", "deg s-1"),
                  np.pi / 180.0),
    },
    "mag": {
        "uT": (("ut", "µt", "μt", "microtesla", "micro-tesla"), 1.0),
        "nT": (("nt", "nanotesla"), 1e-3),
        "mT": (("mt", "millitesla"), 1e3),
        "gauss": (("gauss", "g", "gs"), 100.0),
        "mG": (("mg", "milligauss", "mgauss"), 0.1),
        "a.u.": (("a.u.", "au", "a.u", "arbitrary", "normalised", "normalized", "1"), None),
    },
}
SI = {"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}
SIGNALS = ("acc", "gyr", "mag")


def parse_unit(kind: str, text: str, *, file=None, line: int | None = None) -> str:
    """The canonical name (a key of ``UNITS[kind]``) of the unit spelled ``text``.

    ``kind`` is ``"acc"``, ``"gyr"`` or ``"mag"``; matching ignores case and blanks except
    that for accelerations ``g`` and for fields ``gauss`` are told apart from ``mg``/``mG``.
    Raises :class:`FormatError` naming the accepted spellings.
    """
    s = "".join(str(text).split())
    table = UNITS[kind]
    for name, (aliases, _) in table.items():
        if s == name or s.lower() in aliases:
            return name
    raise FormatError(f"unknown {kind} unit {text!r}", file=file, line=line,
                      expected=" or ".join(table),
                      fix=f"state the unit as one of {', '.join(table)}"
                          f" (--{kind}-unit on the command line)")


def unit_factor(kind: str, unit: str) -> float | None:
    """Factor from ``unit`` to the SI unit of ``kind`` (None for arbitrary units)."""
    return UNITS[kind][parse_unit(kind, unit)][1]


@dataclass(frozen=True)
class RawRecording(Timeline, ReadOnlyState):
    """Raw samples of S sensors at N instants (module docstring).

    ``times`` (N,) seconds, increasing; ``sensors`` S ids; ``acc``, ``gyr``, ``mag``
    (N, S, 3) float64 in sensor coordinates with NaN for missing samples; ``units`` the unit of
    each signal (``{"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}``, names of :data:`UNITS`);
    ``bones`` sensor id -> canonical bone; ``source`` the file read; ``report`` what the
    reader noticed (:class:`imurig.reports.ReadReport`). Immutable: a change is a new one
    (:meth:`with_units`, :meth:`select`, :func:`dataclasses.replace`).
    """

    times: np.ndarray
    sensors: list[str]
    acc: np.ndarray
    gyr: np.ndarray
    mag: np.ndarray | None = None
    units: dict[str, str] = field(default_factory=lambda: dict(SI))
    bones: dict[str, str] = field(default_factory=dict)
    source: str | None = None
    report: ReadReport = field(default_factory=ReadReport)

    def __post_init__(self):
        set_ = object.__setattr__
        times = np.asarray(self.times, dtype=np.float64)
        set_(self, "times", readonly(times))
        set_(self, "sensors", tuple(str(s) for s in self.sensors))
        N, S = times.shape[0], len(self.sensors)
        if self.mag is None:
            set_(self, "mag", np.full((N, S, 3), np.nan))
        for name in SIGNALS:
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (N, S, 3):
                raise ValueError(f"{name} must be ({N}, {S}, 3), got {v.shape}")
            set_(self, name, readonly(v))
        if not isinstance(self.report, ReadReport):
            raise TypeError("RawRecording.report must be a ReadReport (imurig.reports)")
        units = dict(SI)
        units.update(self.units or {})
        set_(self, "units", freeze({k: parse_unit(k, units[k]) for k in SIGNALS}))
        set_(self, "bones", freeze(dict(self.bones)))


    @property
    def has_mag(self) -> np.ndarray:
        """(S,) True for sensors with at least one magnetometer sample (9-axis)."""
        return np.any(np.all(np.isfinite(self.mag), axis=-1), axis=0)

    @property
    def valid(self) -> np.ndarray:
        """(N, S) True where both accelerometer and gyroscope samples are present."""
        return np.all(np.isfinite(self.acc), axis=-1) & np.all(np.isfinite(self.gyr), axis=-1)

    def with_units(self, *, acc: str | None = None, gyr: str | None = None,
                   mag: str | None = None) -> RawRecording:
        """The same numbers declared in other units (what ``--acc-unit`` does when a file
        states no unit or a wrong one); no value changes. Overrides are noted in
        ``report.unit_overrides``."""
        units = dict(self.units)
        overrides = dict(self.report.unit_overrides)
        for kind, u in (("acc", acc), ("gyr", gyr), ("mag", mag)):
            if u is None:
                continue
            u = parse_unit(kind, u)
            if u != units[kind]:
                overrides[kind] = f"{units[kind]} -> {u}"
            units[kind] = u
        return replace(self, units=units,
                       report=self.report.with_(unit_overrides=overrides))

    def to_si(self) -> RawRecording:
        """A copy in m/s², rad/s and µT (arbitrary magnetometer units stay as they are)."""
        out = {}
        units = {}
        for kind in SIGNALS:
            f = unit_factor(kind, self.units[kind])
            out[kind] = getattr(self, kind) * (1.0 if f is None else f)
            units[kind] = self.units[kind] if f is None else SI[kind]
        return replace(self, acc=out["acc"], gyr=out["gyr"], mag=out["mag"], units=units)

    def select(self, sensors) -> RawRecording:
        """The recording restricted to ``sensors`` (ids, in that order)."""
        idx = []
        for s in sensors:
            if s not in self.sensors:
                raise ImuRigError(f"no sensor {s!r} in the recording", file=self.source,
                                  expected="one of " + ", ".join(self.sensors),
                                  fix="name a sensor the file holds")
            idx.append(self.sensors.index(s))
        return replace(self, sensors=[self.sensors[i] for i in idx], acc=self.acc[:, idx],
                       gyr=self.gyr[:, idx], mag=self.mag[:, idx],
                       bones={s: b for s, b in self.bones.items() if s in sensors})

    def summary(self) -> dict:
        """Plain-data description (for ``imurig info`` and reports)."""
        v = self.valid
        return {"source": self.source, "frames": self.n_frames,
                "rate_hz": round(self.rate, 3), "duration_s": round(self.duration, 3),
                "units": dict(self.units),
                "sensors": {s: {"bone": self.bones.get(s), "magnetometer": bool(m),
                                "missing": int((~v[:, i]).sum())}
                            for i, (s, m) in enumerate(zip(self.sensors, self.has_mag,
                                                           strict=True))}}


# --------------------------------------------------------------------------------------------
# values no sensor can read

#: Largest magnitude (per axis, SI units) a sample may have. Far beyond any body-worn sensor,
#: so that only broken values (a flipped byte, 1e300, inf) trip them and no real motion does:
#: MEMS accelerometers span ±16 g and impact ones ±400 g (1000 g = 9807 m/s²); the widest MEMS
#: gyroscopes ±4000 °/s (200 rad/s ≈ 11 500 °/s); the earth's field is 25-65 µT and
#: magnetometers saturate near ±5 000 µT. Arbitrary magnetometer units (normalised to about
#: 1) share the µT bound, far above their range.
IMPOSSIBLE = {"acc": 1000 * G0, "gyr": 200.0, "mag": 1.0e4}
_NAMES = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}
_SMALLER = {"acc": "mg", "gyr": "deg/s", "mag": "nT"}  # the unit too-large values usually are
MAX_IMPOSSIBLE_FRACTION = 0.1  # more than this many broken samples: the sensor is refused


def mask_impossible(raw: RawRecording) -> RawRecording:
    """``raw`` with the samples no sensor can read masked as missing, each sensor's finding
    told in a warning (``report.warnings``) naming the file, sensor, first sample and fix.

    * an accelerometer or gyroscope value that is infinite or beyond :data:`IMPOSSIBLE`
      masks that instant's accelerometer and gyroscope samples (the filter bridges it, the
      orientation there comes out missing instead of plausible and wrong);
    * such a magnetometer value, or a field of exactly zero (a sensor that sent no reading:
      the earth's field is never zero), masks the magnetometer sample;
    * a magnetometer that reads the very same vector at every sample while the gyroscope
      turns is stuck: all its samples are masked, so the sensor is fused 6-axis.

    More than :data:`MAX_IMPOSSIBLE_FRACTION` of a sensor's samples broken is refused with a
    :class:`FormatError`: the columns or their units are wrong, not a few samples.
    """
    from .validate import warn

    acc, gyr, mag = raw.acc.copy(), raw.gyr.copy(), raw.mag.copy()
    notes = ReportBuilder()
    changed = False
    N = raw.times.shape[0]
    where = f"{raw.source}: " if raw.source else ""
    for k, s in enumerate(raw.sensors):
        bad = {}
        for kind, v in (("acc", acc), ("gyr", gyr), ("mag", mag)):
            f = unit_factor(kind, raw.units[kind]) or 1.0
            with np.errstate(invalid="ignore", over="ignore"):
                bad[kind] = np.any(np.isinf(v[:, k]) | (np.abs(v[:, k]) * f > IMPOSSIBLE[kind]),
                                   axis=-1)
        motion = bad["acc"] | bad["gyr"]
        field_ok = np.all(np.isfinite(mag[:, k]), axis=-1)
        zero = field_ok & np.all(mag[:, k] == 0.0, axis=-1)
        for mask, signals in ((motion, ("acc", "gyr")), (bad["mag"], ("mag",))):
            n = int(mask.sum())
            if not n:
                continue
            i = int(np.argmax(mask))
            kind = signals[0] if bad[signals[0]][i] else signals[-1]
            value = np.asarray(raw.acc if kind == "acc" else raw.gyr if kind == "gyr"
                               else raw.mag)[i, k]
            if n > MAX_IMPOSSIBLE_FRACTION * N:
                raise FormatError(f"sensor {s!r}: {n} of {N} samples hold {_NAMES[kind]} "
                                  f"values no sensor reads (first at sample {i}, t = "
                                  f"{raw.times[i]:.6g} s: {value.tolist()} {raw.units[kind]})",
                                  file=raw.source,
                                  expected=f"|value| <= {IMPOSSIBLE[kind]:g} {SI[kind]}",
                                  fix=f"check the sensor's {_NAMES[kind]} columns and their "
                                      f"unit: if the values are {_SMALLER[kind]}, pass "
                                      f"--{kind}-unit {_SMALLER[kind]}")
            warn(notes, f"{where}sensor {s!r}: {n} sample(s) with {_NAMES[kind]} values "
                       f"no sensor reads (first at sample {i}, t = {raw.times[i]:.6g} s: "
                       f"{value.tolist()} {raw.units[kind]}) masked as missing; fix: check "
                       f"the file's {_NAMES[kind]} columns")
            for sig in signals:
                (acc if sig == "acc" else gyr if sig == "gyr" else mag)[mask, k] = np.nan
            changed = True
        field_ok &= ~bad["mag"]
        stuck = False
        if field_ok.sum() > 1:
            m = mag[field_ok, k]
            turning = np.nanmax(np.abs(gyr[:, k]) * (unit_factor("gyr", raw.units["gyr"])
                                                      or 1.0), initial=0.0) > 0.5
            stuck = bool(np.all(m == m[0]) and turning and not zero[field_ok].all())
        if zero.any() or stuck:
            gone = field_ok if stuck else zero
            what = ("reads the same vector at every sample while the gyroscope turns "
                    "(stuck)" if stuck else
                    f"reads exactly zero in {int(zero.sum())} of {int(field_ok.sum())} samples")
            warn(notes, f"{where}sensor {s!r}: the magnetometer {what}: those samples "
                       "are masked" + (" and the sensor is fused 6-axis"
                                       if gone.sum() == field_ok.sum() else "")
                       + "; fix: check the magnetometer, or fuse with --no-mag")
            mag[gone, k] = np.nan
            changed = True
    if not changed:
        return raw
    return replace(raw, acc=acc, gyr=gyr, mag=mag,
                   report=raw.report.with_warning(*notes.get("warnings", ())))


# --------------------------------------------------------------------------------------------
# reading any raw file

def _reader(path):
    """The registered raw reader that claims ``path`` (file, folder or glob), or None."""
    found = REGISTRY.claimants(path, "raw")
    return found[0] if found else None


def raw_kind(path) -> str | None:
    """Which raw format ``path`` holds, by the name of the registered raw reader that claims
    it (:mod:`imurig.formats`): ``"broad"`` (HDF5), ``"repoimu"``, ``"xsens"`` (an MT Manager
    export with ``Gyr_*`` columns, or a folder of them), ``"csv"`` (the native raw CSV) or
    None when it holds no raw signals (e.g. an orientation recording)."""
    p = Path(path)
    if not p.is_dir():
        regular_file(p)  # a FIFO or a device would block or never end below
    r = _reader(p)
    return r.name if r else None


def is_raw(path) -> bool:
    """True when ``path`` holds raw accelerometer/gyroscope signals (:func:`raw_kind`)."""
    try:
        return raw_kind(path) is not None
    except OSError:
        return False


def read_raw(paths, *, acc_unit: str | None = None, gyr_unit: str | None = None,
             mag_unit: str | None = None, rate: float | None = None) -> RawRecording:
    """Read raw signals from one file, a folder or a list of files of one format.

    Formats (:func:`raw_kind`, the raw readers registered in :mod:`imurig.formats`): native
    raw CSV (:func:`imurig.io.raw_csv.read_raw_csv`), Xsens MT Manager exports
    (:func:`imurig.io.xsens_raw.read_xsens_raw`; several files are several sensors), RepoIMU
    CSV (:func:`imurig.io.repoimu.read_repoimu`; several segment files are several sensors),
    BROAD HDF5 (:func:`imurig.io.broad.read_broad`). The ``*_unit`` arguments state the
    units when the file does not (or override it); ``rate`` (Hz) is for Xsens exports without
    an update rate.
    """
    items = list(paths) if isinstance(paths, (list, tuple)) else [paths]
    if not items:
        raise ImuRigError("no raw file given", fix="name a raw recording")
    for p in items:
        if regular_file(p, folder_ok=True) is None and not any(c in str(p) for c in "*?["):
            raise FormatError("file not found", file=p, fix="check the path")
    readers = [_reader(p) for p in items]
    if None in readers:
        bad = items[readers.index(None)]
        raise FormatError("no raw accelerometer/gyroscope signals found", file=bad,
                          expected=REGISTRY.readers_text("raw"),
                          fix="give a raw file (orientation recordings need no fusion: pass "
                              "them to `imurig retarget` directly)")
    names = sorted({r.name for r in readers})
    if len(names) > 1:
        raise FormatError("the files are of different raw formats: " + ", ".join(names),
                          file=items[0], fix="give files of one format")
    reader = readers[0]
    if len(items) > 1 and not reader.several:
        raise FormatError(f"{reader.describe} holds a whole trial: give one file",
                          file=items[1], fix="pass one file")
    raw = reader(items if len(items) > 1 else items[0], rate=rate, acc_unit=acc_unit,
                 gyr_unit=gyr_unit, mag_unit=mag_unit)
    return mask_impossible(raw.with_units(acc=acc_unit, gyr=gyr_unit, mag=mag_unit))
