"""x-IMU3 logged folders: what the x-IMU3 GUI's data logger writes.

A log is a folder holding one folder per device; each device folder holds one CSV file per
message type (x-io's ``ximu3csv`` package reads the same layout, ``DataMessageType.file_name``)
and ``Command.json``, the device's answers to the logger's commands (``ping``: the device's
``name`` and serial number ``sn``). imurig reads

* ``Quaternion.csv``: ``Timestamp (us), W, X, Y, Z``, the orientation of the device relative
  to the Earth (x-IMU3 user manual, "Quaternion message");
* ``Inertial.csv``: ``Timestamp (us)``, gyroscope x, y, z (°/s), accelerometer x, y, z (g);
  ``Magnetometer.csv``: ``Timestamp (us)``, x, y, z (a.u.): the raw signals, fused like any raw
  recording (``imurig fuse``, ``retarget --fuse``); the magnetometer, logged at its own rate,
  is interpolated onto the inertial samples' times.

The Earth frame is x-io's AHRS convention, North-West-Up (``xsens-nwu``). The device's
timestamps are microseconds of its own clock (synchronised across devices by the GUI's
"timestamp" command); the devices' samples are aligned on the union of their times, a device
without a sample at a time holding NaN there. A sensor is named ``<device name> <serial>`` from
``Command.json``, else by its folder. The path read is the log folder, one device folder, or a
list of device folders.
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

FILES = ("Quaternion.csv", "Inertial.csv")
TIME = ("Timestamp (us)", "Timestamp")
QUAT = {"t": TIME, "w": ("W", "Quaternion W"), "x": ("X", "Quaternion X"),
        "y": ("Y", "Quaternion Y"), "z": ("Z", "Quaternion Z")}
INERTIAL = {"t": TIME, **{f"g{a}": (f"Gyroscope {a.upper()} (deg/s)", f"Gyroscope {a.upper()}")
                          for a in "xyz"},
            **{f"a{a}": (f"Accelerometer {a.upper()} (g)", f"Accelerometer {a.upper()}")
               for a in "xyz"}}
MAG = {"t": TIME, **{f"m{a}": (f"{a.upper()} (a.u.)", a.upper(), f"Magnetometer {a.upper()}")
                     for a in "xyz"}}
UNITS = {"acc": "g", "gyr": "deg/s", "mag": "a.u."}
FRAME = "xsens-nwu"
FIX = "give the x-IMU3 GUI's log folder (one folder per device), or one device's folder"


def is_device(path: Path) -> bool:
    return path.is_dir() and any((path / f).is_file() for f in FILES)


def device_folders(src) -> list[Path]:
    """The device folders of a log folder, a device folder or a list of them."""
    items = [Path(p) for p in src] if isinstance(src, (list, tuple)) else [Path(src)]
    out: list[Path] = []
    for p in items:
        if is_device(p):
            out.append(p)
        elif p.is_dir():
            out += sorted(d for d in p.iterdir() if not d.name.startswith(".") and is_device(d))
        elif p.is_file() and is_device(p.parent):  # a file of a device folder
            out.append(p.parent)
    if not out:
        raise FormatError("no x-IMU3 device folder (with Quaternion.csv or Inertial.csv)",
                          file=items[0] if items else None, fix=FIX)
    return list(dict.fromkeys(out))


def device_name(folder: Path) -> str:
    """``name serial`` from ``Command.json``'s ping answer, else the folder's name."""
    cmd = folder / "Command.json"
    try:
        regular_file(cmd)
        if cmd.stat().st_size <= 1 << 20:
            for answer in json.loads(cmd.read_text(encoding="utf-8")):
                ping = answer.get("ping") if isinstance(answer, dict) else None
                if isinstance(ping, dict) and ping.get("name") and ping.get("sn"):
                    name = f"{ping['name']} {ping['sn']}"
                    return "".join(c for c in name if c.isprintable() and c not in ',"')[:64]
    except (OSError, ValueError, FormatError, AttributeError, TypeError):
        pass  # no or a broken Command.json: the folder names the device
    return folder.name


def _times(t_us: np.ndarray, path, lines) -> np.ndarray:
    t = t_us * 1e-6
    check_times(t, file=path, lines=lines, what="timestamp")
    return t


def _names(folders) -> list[str]:
    names = [device_name(f) for f in folders]
    for i, n in enumerate(names):  # two devices of one name (a copied folder): keep both
        if names.count(n) > 1:
            names[i] = f"{n} ({folders[i].name})"
    return names


def read_ximu3(path) -> Recording:
    """The ``Quaternion.csv`` of every device (module docstring) as one :class:`Recording`."""
    folders = device_folders(path)
    notes = ReportBuilder()
    per, files = [], {}
    names = _names(folders)
    for name, folder in zip(names, folders, strict=True):
        f = folder / "Quaternion.csv"
        if not f.is_file():
            raise FormatError(f"device {name!r} has no Quaternion.csv", file=folder,
                              fix="enable the Quaternion message in the device's settings "
                                  "before logging, or fuse its Inertial.csv (imurig fuse)")
        cols, lines = read_named_csv(f, notes, QUAT, required=tuple(QUAT), what="Quaternion.csv",
                                     fix="give the Quaternion.csv the x-IMU3 GUI logged")
        t = _times(cols["t"], f, lines)
        q = np.stack([cols[k] for k in "wxyz"], axis=1)
        q = clean_quaternions(q[:, None], [name], file=f, lines=lines, notes=notes)[:, 0]
        per.append((t, q))
        files[name] = str(f)
    times = sorted_union([t for t, _ in per])
    q_GS = np.full((times.size, len(names), 4), np.nan)
    for k, (t, q) in enumerate(per):
        q_GS[np.searchsorted(times, t), k] = q
    notes.set(format="ximu3", files=files, aligned_on="timestamp (us)",
              frame_source="x-io's AHRS: North-West-Up")
    return Recording(times=times, sensors=names, q_GS=q_GS, frame=FRAME, source=str(path),
                     report=notes.build())


def read_ximu3_raw(path) -> RawRecording:
    """The ``Inertial.csv`` (and ``Magnetometer.csv``) of every device as one
    :class:`RawRecording` in the logged units (°/s, g, a.u.)."""
    folders = device_folders(path)
    notes = ReportBuilder()
    names = _names(folders)
    per, files = [], {}
    for name, folder in zip(names, folders, strict=True):
        f = folder / "Inertial.csv"
        if not f.is_file():
            raise FormatError(f"device {name!r} has no Inertial.csv", file=folder,
                              fix="enable the Inertial message before logging")
        cols, lines = read_named_csv(f, notes, INERTIAL, required=tuple(INERTIAL),
                                     what="Inertial.csv",
                                     fix="give the Inertial.csv the x-IMU3 GUI logged")
        t = _times(cols["t"], f, lines)
        gyr = np.stack([cols[f"g{a}"] for a in "xyz"], axis=1)
        acc = np.stack([cols[f"a{a}"] for a in "xyz"], axis=1)
        mag = np.full_like(acc, np.nan)
        fm = folder / "Magnetometer.csv"
        if fm.is_file():
            mc, mlines = read_named_csv(fm, notes, MAG, required=tuple(MAG),
                                        what="Magnetometer.csv",
                                        fix="give the Magnetometer.csv the x-IMU3 GUI logged")
            tm = _times(mc["t"], fm, mlines)
            mag = hold_onto(tm, np.stack([mc[f"m{a}"] for a in "xyz"], axis=1), t)
        per.append((t, acc, gyr, mag))
        files[name] = str(f)
    times = sorted_union([p[0] for p in per])
    arrays = {k: np.full((times.size, len(names), 3), np.nan) for k in ("acc", "gyr", "mag")}
    for k, (t, acc, gyr, mag) in enumerate(per):
        rows = np.searchsorted(times, t)
        arrays["acc"][rows, k], arrays["gyr"][rows, k], arrays["mag"][rows, k] = acc, gyr, mag
    notes.set(format="ximu3", files=files, aligned_on="timestamp (us)",
              units_source="x-IMU3 CSV headers (deg/s, g, a.u.)")
    return RawRecording(times=times, sensors=names, acc=arrays["acc"], gyr=arrays["gyr"],
                        mag=arrays["mag"], units=dict(UNITS), source=str(path),
                        report=notes.build())


def _sniff(wanted: str):
    def sniff(head: str, path) -> bool:
        p = Path(path)
        if p.is_dir():  # a list of device folders stands for its first
            return (p / wanted).is_file()
        return (p.parent / wanted).is_file() and (
            head.lstrip('"').startswith("Timestamp") or p.name == "Command.json"
            or (p.parent / "Command.json").is_file())
    return sniff


REGISTRY.add_reader("ximu3", read_ximu3, holds="orientations",
                    folders=True, own_folders=True,
                    extensions=(".csv", ".json"), sniff=_sniff("Quaternion.csv"),
                    describe="x-IMU3 GUI log folders (Quaternion.csv per device)")
REGISTRY.add_reader("ximu3", read_ximu3_raw, holds="raw",
                    folders=True, own_folders=True,
                    extensions=(".csv", ".json"), sniff=_sniff("Inertial.csv"),
                    describe="x-IMU3 GUI log folders (Inertial.csv, Magnetometer.csv)")
