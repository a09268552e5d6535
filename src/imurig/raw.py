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
HDF5) and :func:`is_raw` says whether a file holds raw signals rather than orientations.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .errors import FormatError, ImuRigError
from .recording import Timeline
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


@dataclass
class RawRecording(Timeline):
    """Raw samples of S sensors at N instants (module docstring).

    ``times`` (N,) seconds, increasing; ``sensors`` S ids; ``acc``, ``gyr``, ``mag``
    (N, S, 3) float64 in sensor coordinates with NaN for missing samples; ``units`` the unit of
    each signal (``{"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}``, names of :data:`UNITS`);
    ``bones`` sensor id -> canonical bone; ``source`` the file read; ``meta`` anything the
    reader noticed.
    """

    times: np.ndarray
    sensors: list[str]
    acc: np.ndarray
    gyr: np.ndarray
    mag: np.ndarray | None = None
    units: dict[str, str] = field(default_factory=lambda: dict(SI))
    bones: dict[str, str] = field(default_factory=dict)
    source: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.times = np.asarray(self.times, dtype=np.float64)
        self.sensors = [str(s) for s in self.sensors]
        N, S = self.times.shape[0], len(self.sensors)
        if self.mag is None:
            self.mag = np.full((N, S, 3), np.nan)
        for name in SIGNALS:
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (N, S, 3):
                raise ValueError(f"{name} must be ({N}, {S}, 3), got {v.shape}")
            setattr(self, name, v)
        units = dict(SI)
        units.update(self.units or {})
        self.units = {k: parse_unit(k, units[k]) for k in SIGNALS}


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
        states no unit or a wrong one); no value changes. Overrides are noted in ``meta``."""
        units = dict(self.units)
        meta = dict(self.meta)
        for kind, u in (("acc", acc), ("gyr", gyr), ("mag", mag)):
            if u is None:
                continue
            u = parse_unit(kind, u)
            if u != units[kind]:
                meta.setdefault("unit_overrides", {})[kind] = f"{units[kind]} -> {u}"
            units[kind] = u
        return replace(self, units=units, meta=meta)

    def to_si(self) -> RawRecording:
        """A copy in m/s², rad/s and µT (arbitrary magnetometer units stay as they are)."""
        out = {}
        units = {}
        for kind in SIGNALS:
            f = unit_factor(kind, self.units[kind])
            out[kind] = getattr(self, kind) * (1.0 if f is None else f)
            units[kind] = self.units[kind] if f is None else SI[kind]
        return replace(self, acc=out["acc"], gyr=out["gyr"], mag=out["mag"], units=units,
                       meta=dict(self.meta))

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
                       bones={s: b for s, b in self.bones.items() if s in sensors},
                       meta=dict(self.meta))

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
# reading any raw file

_HDF5 = (".hdf5", ".h5", ".hdf")


def _head(path: Path, n: int = 8192) -> str:
    try:
        with open(path, "rb") as f:
            data = f.read(n)
    except OSError:
        return ""
    for enc in ("utf-8-sig", "latin-1"):
        try:
            return data.decode(enc)
        except UnicodeDecodeError:
            continue
    return ""


def raw_kind(path) -> str | None:
    """Which raw format ``path`` holds: ``"broad"`` (HDF5), ``"repoimu"``, ``"xsens"``
    (an MT Manager export with ``Gyr_*`` columns, or a folder of them), ``"csv"`` (the native
    raw CSV) or None when it holds no raw signals (e.g. an orientation recording)."""
    p = Path(path)
    if p.is_dir():
        txt = sorted(f for f in p.iterdir() if f.suffix.lower() == ".txt")
        return "xsens" if txt and any(raw_kind(f) == "xsens" for f in txt[:1]) else None
    regular_file(p)  # a FIFO or a device would block or never end below
    if p.suffix.lower() in _HDF5:
        return "broad"
    head = _head(p)
    if not head:
        return None
    first = head.lstrip().split("\n", 1)[0]
    if first.startswith("Time (s)") and "IMU Gyroscope" in first:
        return "repoimu"
    if "Gyr_X" in head and ("Acc_X" in head):
        return "xsens"
    low = head.lower()
    if ".gyr_x" in low and ".acc_x" in low:
        return "csv"
    return None


def is_raw(path) -> bool:
    """True when ``path`` holds raw accelerometer/gyroscope signals (:func:`raw_kind`)."""
    try:
        return raw_kind(path) is not None
    except OSError:
        return False


def read_raw(paths, *, acc_unit: str | None = None, gyr_unit: str | None = None,
             mag_unit: str | None = None, rate: float | None = None) -> RawRecording:
    """Read raw signals from one file, a folder or a list of files of one format.

    Formats (:func:`raw_kind`): native raw CSV (:func:`imurig.io.raw_csv.read_raw_csv`),
    Xsens MT Manager exports (:func:`imurig.io.xsens_raw.read_xsens_raw`; several files are
    several sensors), RepoIMU CSV (:func:`imurig.io.repoimu.read_repoimu`; several segment
    files are several sensors), BROAD HDF5 (:func:`imurig.io.broad.read_broad`). The
    ``*_unit`` arguments state the units when the file does not (or override it); ``rate``
    (Hz) is for Xsens exports without an update rate.
    """
    items = list(paths) if isinstance(paths, (list, tuple)) else [paths]
    if not items:
        raise ImuRigError("no raw file given", fix="name a raw recording")
    for p in items:
        if regular_file(p, folder_ok=True) is None and not any(c in str(p) for c in "*?["):
            raise FormatError("file not found", file=p, fix="check the path")
    kinds = {raw_kind(p) if Path(p).exists() else "xsens" for p in items}
    if None in kinds:
        bad = next(p for p in items if Path(p).exists() and raw_kind(p) is None)
        raise FormatError("no raw accelerometer/gyroscope signals found", file=bad,
                          expected="a native raw CSV (time,<sensor>.acc_x,...,<sensor>.gyr_x,"
                                   "...), an Xsens export with Acc_X/Gyr_X columns, a RepoIMU "
                                   "CSV or a BROAD .hdf5 file",
                          fix="give a raw file (orientation recordings need no fusion: pass "
                              "them to `imurig retarget` directly)")
    if len(kinds) > 1:
        raise FormatError("the files are of different raw formats: " + ", ".join(sorted(kinds)),
                          file=items[0], fix="give files of one format")
    kind = kinds.pop()
    if kind == "csv":
        if len(items) > 1:
            raise FormatError("a native raw CSV holds all sensors: give one file",
                              file=items[1], fix="pass one .csv")
        from .io.raw_csv import read_raw_csv
        raw = read_raw_csv(items[0], acc_unit=acc_unit, gyr_unit=gyr_unit, mag_unit=mag_unit)
        return raw
    if kind == "xsens":
        from .io.xsens_raw import read_xsens_raw
        raw = read_xsens_raw(items if len(items) > 1 else items[0], rate=rate)
    elif kind == "repoimu":
        from .io.repoimu import read_repoimu
        raw = read_repoimu(items)
    else:
        if len(items) > 1:
            raise FormatError("a BROAD file holds one trial: give one file", file=items[1],
                              fix="pass one .hdf5")
        from .io.broad import read_broad
        raw = read_broad(items[0])
    return raw.with_units(acc=acc_unit, gyr=gyr_unit, mag=mag_unit)
