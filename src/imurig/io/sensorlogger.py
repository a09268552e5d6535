"""Sensor Logger (iOS, Android) exports: ``Orientation.csv`` quaternions, or the raw
accelerometer, gyroscope and magnetometer files, as Sensor Logger's documentation describes them
(tszheichoi/awesome-sensor-logger: ``UNITS.md``, ``COORDINATES.md``, ``README.md`` "JSON").

* Every file has ``time`` (UTC epoch nanoseconds) and ``seconds_elapsed``, then the sensor's
  columns, named: ``Orientation.csv`` ``qx, qy, qz, qw`` (and ``roll, pitch, yaw``);
  ``Gyroscope.csv`` ``x, y, z`` (rad/s); ``TotalAcceleration.csv`` (Android: with gravity) or
  ``Accelerometer.csv`` (without gravity) plus ``Gravity.csv`` ``x, y, z`` (m/s²);
  ``Magnetometer.csv`` ``x, y, z`` (µT). ``Metadata.csv`` names the device (``device name``)
  and the ``platform``.
* The JSON export is one file: an array of records ``{"sensor": "Orientation", "time": "...",
  "qx": "...", ...}`` (numbers as strings), all the sensors' records in one array.
* Frames. The orientation is given in the ``x-north-z-vertical`` reference frame (x north, z
  up: ``xsens-nwu``). Accelerations: Android reports the applied force (a phone flat on a table
  reads gravity as +z), iOS the inertial force (-z): all three axes differ in sign between the
  platforms unless the app's "Standardise Units & Frames" setting was on (which converts iOS
  to Android's convention). The raw reader turns an iOS export without it to Android's
  convention, the specific force the fusion expects; the gyroscope agrees on both.

Times are seconds from the earliest sample of the export (its epoch start is kept in the
report, ``time_origin_us``). Several phones are read from a list of exports (folders or
files), one sensor each, named by their ``device name`` (else their folder). The raw signals
are taken at the gyroscope's times, the accelerations and the magnetometer interpolated onto
them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..formats import REGISTRY
from ..raw import RawRecording
from ..recording import Recording
from ..reports import ReportBuilder
from ..validate import check_times, clean_quaternions, regular_file
from .named_csv import hold_onto, read_named_csv
from .table import sorted_union

FRAME = "xsens-nwu"
MAX_JSON = 1 << 30  # bytes of a JSON export read at once
XYZ = {"t": ("time",), "x": ("x",), "y": ("y",), "z": ("z",)}
QUAT = {"t": ("time",), "qw": ("qw",), "qx": ("qx",), "qy": ("qy",), "qz": ("qz",)}
FIX = ("give a Sensor Logger export: the unzipped folder (with Orientation.csv, or "
       "Gyroscope.csv and TotalAcceleration.csv) or its .json file")


class _Export:
    """One phone's export: a folder of CSV files, or a JSON file of records."""

    def __init__(self, path):
        self.path = Path(path)
        p = self.path
        if p.is_file() and p.suffix.lower() == ".csv":
            p = p.parent
        self.folder = p if p.is_dir() else None
        self.records: dict[str, list[dict]] | None = None
        if self.folder is None:
            self.records = _json_records(self.path)
        self.notes = ReportBuilder()

    def has(self, sensor: str) -> bool:
        if self.folder is not None:
            return (self.folder / f"{sensor}.csv").is_file()
        return bool(self.records.get(sensor))

    def table(self, sensor: str, columns: dict) -> tuple[dict[str, np.ndarray], str]:
        """The named columns of one sensor, times in epoch seconds; and where they came from."""
        if self.folder is not None:
            f = self.folder / f"{sensor}.csv"
            cols, lines = read_named_csv(f, self.notes, columns, required=tuple(columns),
                                         what=f"{sensor}.csv", fix=FIX)
            where = str(f)
        else:
            rows = self.records.get(sensor, [])
            try:
                cols = {k: np.array([float(r[n[0]]) for r in rows]) for k, n in columns.items()}
            except (KeyError, TypeError, ValueError, OverflowError):
                raise FormatError(f"a {sensor} record lacks one of "
                                  f"{', '.join(n[0] for n in columns.values())} or it is not "
                                  "a number", file=self.path, fix=FIX) from None
            lines = np.arange(1, len(rows) + 1)
            where = f"{self.path} ({sensor})"
        cols["t"] = cols["t"] * 1e-9
        check_times(cols["t"], file=where, lines=lines)
        cols["_lines"] = lines
        return cols, where

    def metadata(self) -> dict[str, str]:
        """``device name``, ``platform``, ``standardisation`` of ``Metadata.csv`` (or the
        JSON's ``Metadata`` record), lower-case keys; {} when absent."""
        if self.folder is None:
            rec = (self.records.get("Metadata") or [{}])[0]
            return {str(k).lower(): str(v) for k, v in rec.items()}
        f = self.folder / "Metadata.csv"
        try:
            regular_file(f)
            lines = f.read_text(encoding="utf-8", errors="replace").splitlines()[:2]
        except (OSError, FormatError):
            return {}
        if len(lines) < 2:
            return {}
        import csv

        head, row = list(csv.reader(lines[:1]))[0], list(csv.reader(lines[1:2]))[0]
        return {h.strip().lower(): v.strip() for h, v in zip(head, row, strict=False)}

    def name(self) -> str:
        name = self.metadata().get("device name") or (
            self.folder.name if self.folder is not None else self.path.stem)
        return "".join(c for c in name if c.isprintable() and c not in ',"')[:64] or "phone"


def _json_records(path: Path) -> dict[str, list[dict]]:
    regular_file(path)
    if path.stat().st_size > MAX_JSON:
        raise FormatError(f"a JSON export of {path.stat().st_size} bytes; at most {MAX_JSON}",
                          file=path, fix="export the recording as zipped CSV")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise FormatError(f"not JSON: {e}"[:200], file=path, fix=FIX) from None
    if not isinstance(data, list) or not all(isinstance(r, dict) for r in data):
        raise FormatError("the JSON export is an array of records", file=path,
                          expected='[{"sensor": "Orientation", "time": "...", ...}, ...]',
                          fix=FIX)
    out: dict[str, list[dict]] = {}
    for r in data:
        out.setdefault(str(r.get("sensor")), []).append(r)
    return out


def _exports(src) -> list[_Export]:
    """One export per item; a folder holding no CSV file but export folders (one per phone)
    stands for them."""
    items = [Path(p) for p in src] if isinstance(src, (list, tuple)) else [Path(src)]
    out = []
    for p in items:
        if p.is_dir() and not any(p.glob("*.csv")):
            subs = sorted(d for d in p.iterdir() if d.is_dir() and any(d.glob("*.csv")))
            out += [_Export(d) for d in subs] or [_Export(p)]
        else:
            out.append(_Export(p))
    return out


def _aligned(per: list[tuple[np.ndarray, np.ndarray]], width: int):
    """Union of the phones' times (from the earliest) and (N, S, width) values, NaN where a
    phone has no sample."""
    t0 = min(t[0] for t, _ in per)
    times = sorted_union([t - t0 for t, _ in per])
    out = np.full((times.size, len(per), width), np.nan)
    for k, (t, v) in enumerate(per):
        out[np.searchsorted(times, t - t0), k] = v
    return times, out, t0


def _unique(names: list[str]) -> list[str]:
    return [n if names.count(n) == 1 else f"{n} {k + 1}" for k, n in enumerate(names)]


def read_sensorlogger(src) -> Recording:
    """The ``Orientation`` of each export (module docstring) as one :class:`Recording`."""
    exports = _exports(src)
    names = _unique([e.name() for e in exports])
    notes = ReportBuilder()
    per, files = [], {}
    for name, e in zip(names, exports, strict=True):
        if not e.has("Orientation"):
            raise FormatError(f"{name}: no Orientation in the export", file=e.path,
                              fix="enable the Orientation sensor in Sensor Logger, or fuse "
                                  "the raw signals (imurig fuse)")
        cols, where = e.table("Orientation", QUAT)
        q = np.stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]], axis=1)
        q = clean_quaternions(q[:, None], [name], file=where, lines=cols["_lines"],
                              notes=notes)[:, 0]
        per.append((cols["t"], q))
        files[name] = where
    times, q_GS, t0 = _aligned(per, 4)
    notes.set(format="sensorlogger", files=files, aligned_on="time (epoch ns)",
              time_origin_us=t0 * 1e6,
              frame_source="Sensor Logger's x-north-z-vertical reference frame")
    return Recording(times=times, sensors=names, q_GS=q_GS, frame=FRAME, source=str(src),
                     report=notes.build())


def read_sensorlogger_raw(src) -> RawRecording:
    """Gyroscope, acceleration with gravity and magnetometer of each export, in SI units, in
    Android's sign convention (module docstring)."""
    exports = _exports(src)
    names = _unique([e.name() for e in exports])
    notes = ReportBuilder()
    acc_all, gyr_all, mag_all, files, flipped = [], [], [], {}, []
    for name, e in zip(names, exports, strict=True):
        if not e.has("Gyroscope"):
            raise FormatError(f"{name}: no Gyroscope in the export", file=e.path, fix=FIX)
        g, where = e.table("Gyroscope", XYZ)
        t = g["t"]
        gyr = np.stack([g["x"], g["y"], g["z"]], axis=1)
        if e.has("TotalAcceleration"):
            a, _ = e.table("TotalAcceleration", XYZ)
            acc = hold_onto(a["t"], np.stack([a["x"], a["y"], a["z"]], axis=1), t)
        elif e.has("Accelerometer") and e.has("Gravity"):
            a, _ = e.table("Accelerometer", XYZ)
            gr, _ = e.table("Gravity", XYZ)
            acc = hold_onto(a["t"], np.stack([a["x"], a["y"], a["z"]], axis=1), t) + \
                hold_onto(gr["t"], np.stack([gr["x"], gr["y"], gr["z"]], axis=1), t)
        else:
            raise FormatError(f"{name}: no acceleration with gravity in the export",
                              file=e.path,
                              expected="TotalAcceleration.csv, or Accelerometer.csv and "
                                       "Gravity.csv",
                              fix="enable the Accelerometer and Gravity sensors in Sensor "
                                  "Logger (the fusion needs gravity)")
        meta = e.metadata()
        ios = meta.get("platform", "").lower() == "ios"
        standard = meta.get("standardisation", "").lower() in ("true", "1", "yes", "on")
        if ios and not standard:  # iOS reports the inertial force: Android's sign
            acc = -acc
            flipped.append(name)
        mag = np.full_like(acc, np.nan)
        if e.has("Magnetometer"):
            m, _ = e.table("Magnetometer", XYZ)
            mag = hold_onto(m["t"], np.stack([m["x"], m["y"], m["z"]], axis=1), t)
        acc_all.append((t, acc))
        gyr_all.append((t, gyr))
        mag_all.append((t, mag))
        files[name] = where
    times, acc, t0 = _aligned(acc_all, 3)
    _, gyr, _ = _aligned(gyr_all, 3)
    _, mag, _ = _aligned(mag_all, 3)
    notes.set(format="sensorlogger", files=files, aligned_on="the gyroscope's time (epoch ns)",
              time_origin_us=t0 * 1e6,
              units_source="Sensor Logger's UNITS.md (m/s2, rad/s, uT)"
              + (f"; iOS accelerations turned to Android's sign: {', '.join(flipped)}"
                 if flipped else ""))
    return RawRecording(times=times, sensors=names, acc=acc, gyr=gyr, mag=mag,
                        units={"acc": "m/s2", "gyr": "rad/s", "mag": "uT"}, source=str(src),
                        report=notes.build())


def _sniff(sensor: str):
    def sniff(head: str, path) -> bool:
        p = Path(path)
        if p.is_dir():  # a list of export folders stands for its first
            return (p / f"{sensor}.csv").is_file() and (p / "Metadata.csv").is_file()
        if p.suffix.lower() == ".json":
            return head.lstrip().startswith("[") and '"sensor"' in head and \
                '"seconds_elapsed"' in head
        first = head.split("\n", 1)[0].replace('"', "").lower()
        return (first.startswith("time,seconds_elapsed") or p.name == "Metadata.csv") and \
            ((p.parent / f"{sensor}.csv").is_file()
             or any((d / f"{sensor}.csv").is_file() for d in p.parent.parent.iterdir()
                    if d.is_dir()))
    return sniff


REGISTRY.add_reader("sensorlogger", read_sensorlogger, holds="orientations",
                    folders=True, own_folders=True,
                    extensions=(".csv", ".json"), sniff=_sniff("Orientation"),
                    describe="Sensor Logger exports (Orientation.csv, or the .json export)")
REGISTRY.add_reader("sensorlogger", read_sensorlogger_raw, holds="raw",
                    folders=True, own_folders=True,
                    extensions=(".csv", ".json"), sniff=_sniff("Gyroscope"),
                    describe="Sensor Logger exports (Gyroscope.csv, TotalAcceleration.csv or "
                             "Accelerometer.csv + Gravity.csv, Magnetometer.csv)")
