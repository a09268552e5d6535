"""Recording: sensor orientations over time in a named earth frame, and reading one.

``q_GS`` (N, S, 4) w-first rotates sensor coordinates into the earth frame ``G``
(``Recording.frame``); a missing sample is a row of NaN. ``bones`` assigns sensor ids to
canonical humanoid bones (see :mod:`imurig.humanoid`).
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import frames as fr
from .errors import FormatError, ImuRigError, MappingError
from .formats import REGISTRY, is_many
from .raw import read_raw
from .reports import ReadOnlyState, ReadReport, freeze, readonly, thaw
from .timeline import Timeline


@dataclass(frozen=True)
class Recording(Timeline, ReadOnlyState):
    """Orientations of S sensors at N instants; immutable (a change is a new one:
    :meth:`with_frame`, :meth:`with_bones`, :meth:`with_report`, :meth:`with_q_GS` or
    :func:`dataclasses.replace`).

    ``times`` (N,) seconds, increasing; ``sensors`` S ids; ``q_GS`` (N, S, 4) unit quaternions
    or NaN rows for missing samples (both arrays read-only); ``frame`` the earth frame G, which
    every maker of a recording names (a reader says why in ``report.frame_source``); ``bones``
    sensor id -> canonical bone; ``source`` the file read; ``report`` what the reader noticed
    (:class:`imurig.reports.ReadReport`: rate and frame sources, samples trimmed, masked or
    renormalised, warnings also emitted as :class:`imurig.validate.ImuRigWarning`, ...).
    """

    times: np.ndarray
    sensors: tuple[str, ...]
    q_GS: np.ndarray
    frame: str
    bones: dict[str, str] = field(default_factory=dict)
    source: str | None = None
    report: ReadReport = field(default_factory=ReadReport)

    def __post_init__(self):
        times = np.asarray(self.times, dtype=np.float64)
        q_GS = np.asarray(self.q_GS, dtype=np.float64)
        sensors = tuple(str(s) for s in self.sensors)
        N, S = times.shape[0], len(sensors)
        if q_GS.shape != (N, S, 4):
            raise ValueError(f"q_GS must be ({N}, {S}, 4), got {q_GS.shape}")
        if not isinstance(self.report, ReadReport):
            raise TypeError("Recording.report must be a ReadReport (imurig.reports)")
        set_ = object.__setattr__
        set_(self, "times", readonly(times))
        set_(self, "q_GS", readonly(q_GS))
        set_(self, "sensors", sensors)
        set_(self, "bones", freeze(dict(self.bones)))
        set_(self, "frame", fr.get(self.frame).name)

    @property
    def valid(self) -> np.ndarray:
        """(N, S) True where a sample is present."""
        return np.all(np.isfinite(self.q_GS), axis=-1)

    def with_q_GS(self, q_GS: np.ndarray, times: np.ndarray | None = None) -> Recording:
        """The same recording with other orientations (and times)."""
        return replace(self, q_GS=q_GS, times=self.times if times is None else times)

    def with_frame(self, frame: str, why: str) -> Recording:
        """The same samples said to be in the earth frame ``frame`` (no rotation: the file's
        frame was another than assumed), ``why`` going to ``report.frame_source``."""
        return replace(self, frame=frame, report=self.report.with_(frame_source=why))

    def with_bones(self, bones: dict[str, str]) -> Recording:
        """The same recording with the sensor -> bone assignment ``bones``."""
        return replace(self, bones=bones)

    def with_report(self, report: ReadReport | None = None, **changes) -> Recording:
        """The same recording with another report, or its report with ``changes``."""
        return replace(self, report=(report or self.report).with_(**changes))

    def with_warning(self, message: str) -> Recording:
        """The same recording with ``message`` added to its report's warnings and emitted as
        an :class:`imurig.validate.ImuRigWarning`."""
        from .validate import ImuRigWarning

        warnings.warn(message, ImuRigWarning, stacklevel=2)
        return replace(self, report=self.report.with_warning(message))

    def summary(self) -> dict:
        """Plain-data description for ``imurig info``: what was read and what the reader
        noticed (rate and frame sources, samples trimmed, masked or renormalised, warnings)."""
        v = self.valid
        m = self.report
        sensors = {}
        for i, s in enumerate(self.sensors):
            d = {"bone": self.bones.get(s), "missing": int((~v[:, i]).sum())}
            for key in ("masked", "renormalised", "trimmed"):
                if getattr(m, key).get(s):
                    d[key] = thaw(getattr(m, key)[s])
            sensors[s] = d
        out = {"source": self.source}
        if m.format:
            out["format"] = m.format
        out["frame"] = self.frame
        if m.frame_source:
            out["frame_source"] = m.frame_source
        out.update(frames=self.n_frames, rate_hz=round(self.rate, 3))
        if m.rate_source:
            out["rate_source"] = m.rate_source
        out["duration_s"] = round(self.duration, 3)
        for key in ("aligned_on", "packets_lost", "magnetic_check"):
            if getattr(m, key):
                out[key] = getattr(m, key)
        out["sensors"] = sensors
        if m.warnings:
            out["warnings"] = list(m.warnings)
        return out


def read_sensor_map(path) -> tuple[dict[str, str], str | None]:
    """Read a sensor map: TOML (optional ``frame = "..."`` and a ``[sensors]`` table
    ``"<id>" = "<bone>"``) or OpenSense's ``myIMUMappings.xml`` (``.xml``: device id ->
    ``<body>_imu``, bodies turned into bones by :data:`imurig.io.opensense.BODY_TO_BONE`).
    Returns (id -> bone, frame or None). TOML bone names are checked by
    :func:`resolve_bones`, which knows the line of each entry."""
    ids, frame, _ = _read_map(path)
    return ids, frame


def _read_map(path) -> tuple[dict[str, str], str | None, str | None]:
    """(id -> bone, frame, trial prefix) of a TOML or XML map file."""
    path = Path(path)
    read_map = REGISTRY.map_reader(path.suffix)
    if read_map is not None:  # another tool's map format (OpenSense XML)
        ids, prefix = read_map(path)
        return ids, None, prefix
    from .validate import regular_file

    regular_file(path)  # a FIFO or /dev/zero as --map would never end
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError("map file not found", file=path,
                          fix="check the path given to --map") from None
    except (UnicodeDecodeError, OSError) as e:
        raise FormatError(f"cannot read the map file: {e}", file=path,
                          fix="give a UTF-8 TOML or an OpenSense XML map") from None
    except tomllib.TOMLDecodeError as e:
        raise FormatError(f"not valid TOML: {e}", file=path,
                          expected='frame = "xsens-nwu" and a [sensors] table of '
                                   '"<id>" = "<bone>"', fix="fix the syntax") from None
    sensors = data.get("sensors", {})
    if not isinstance(sensors, dict) or not all(isinstance(v, str) for v in sensors.values()):
        raise FormatError("[sensors] must map sensor ids to bone names", file=path,
                          expected='[sensors]\n"00B4D7D4" = "rightUpperArm"',
                          fix="write one line per sensor: \"<id>\" = \"<bone>\"")
    frame = data.get("frame")
    if frame is not None:
        try:
            fr.get(frame)
        except ImuRigError as e:
            raise FormatError(e.message, file=path, line=_line_of(path, "frame"),
                              expected=e.expected, fix=e.fix) from None
    return {str(k): v for k, v in sensors.items()}, frame, None


def _line_of(path, key: str) -> int | None:
    try:
        for i, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
            if line.strip().strip('"').startswith(key):
                return i
    except OSError:
        pass
    return None


def resolve_bones(sensors, sensor_map: dict[str, str] | None = None,
                  map_file=None) -> dict[str, str]:
    """Assign canonical bones to sensor ids: the map first, else the id itself when it names
    a segment (:func:`imurig.humanoid.bone_of`: ``pelvis``, ``RightArm``, ``right_forearm``,
    ``femur_r_imu``...). Map entries are read with the same table. Unknown bone names in the
    map raise :class:`MappingError` with the map file and line; a bone named by two ids is
    given to neither (the map's choice wins over a name)."""
    from .humanoid import BONES, bone_of

    out: dict[str, str] = {}
    for sid, bone in (sensor_map or {}).items():
        canon = bone_of(bone)
        if canon is None:
            raise MappingError(f"unknown bone {bone!r} for sensor {sid!r}", file=map_file,
                               line=_line_of(map_file, sid) if map_file else None,
                               expected="a humanoid bone name: " + ", ".join(BONES),
                               fix="use one of the listed names (Unity HumanBodyBones "
                                   "spelling, e.g. rightUpperArm) or a common spelling "
                                   "(pelvis, RightForeArm, femur_r, T8)")
        out[sid] = canon
    taken = set(out.values())
    named: dict[str, list[str]] = {}
    for sid in sensors:
        if sid not in out and (b := bone_of(sid)) is not None and b not in taken:
            named.setdefault(b, []).append(sid)
    for b, sids in named.items():
        if len(sids) == 1:  # "Pelvis" and "hips" both present: neither is guessed
            out[sids[0]] = b
    return out


def _read_file(path, *, fuse, mag, units, rate, quat_order, trial_prefix,
               frame) -> Recording:
    """Read ``path`` (file, folder, glob or list) with the registered reader that claims it:
    a reader of orientations, or a raw one through the fusion when the input holds raw
    signals only (or ``fuse`` asks for them)."""
    many = is_many(path)
    if not many and not Path(path).exists():
        raise FormatError("recording not found", file=path, fix="check the path")
    found = REGISTRY.claimants(path)
    raw = [r for r in found if r.holds == "raw"]
    orient = [r for r in found if r.holds == "orientations"]
    if raw and fuse is not False and (fuse or not orient):
        rec = REGISTRY.fuse(read_raw(path, acc_unit=units.get("acc"),
                                     gyr_unit=units.get("gyr"), mag_unit=units.get("mag"),
                                     rate=rate), mag=mag)
        return rec if rec.report.fused_from else rec.with_report(fused_from=raw[0].name)
    reader = orient[0] if orient else REGISTRY.folder_reader("orientations") if many else None
    if reader is not None:
        return reader(path, rate=rate, quat_order=quat_order, frame=frame,
                      trial_prefix=trial_prefix if many else None)
    if raw:
        raise FormatError("the file holds raw accelerometer/gyroscope signals "
                          f"({raw[0].describe}) and no orientations", file=path,
                          fix="leave fuse unset (or True) to fuse them into orientations")
    raise FormatError(f"unknown recording format {Path(path).suffix.lower()!r}", file=path,
                      expected=REGISTRY.readers_text() + " (see docs/formats.md)",
                      fix="convert the file to one of these")


def read_recording(path, *, frame: str | None = None, sensor_map=None,
                   rate: float | None = None, quat_order: str | None = None,
                   fuse: bool | None = None, mag: bool | None = None,
                   units: dict[str, str] | None = None) -> Recording:
    """Read a recording; the reader follows from what ``path`` is and holds: the registered
    reader that claims it (:mod:`imurig.formats`).

    ``path``: a file (CSV/TSV table or imurig CSV, :mod:`imurig.io.table`; Xsens MT Manager
    ``.txt``, :mod:`imurig.io.xsens`; OpenSense ``.sto``, :mod:`imurig.io.opensense`; APDM
    ``.csv``, :mod:`imurig.io.apdm`), a folder or glob of Xsens exports, or a list of files.
    ``frame`` overrides the file's earth frame; ``sensor_map`` a TOML or OpenSense XML path
    (its trial prefix selects a folder's files) or a dict id -> bone; ``rate`` (Hz) for files
    that do not say; ``quat_order`` (``"wxyz"``/``"xyzw"``) for tables with numbered
    quaternion columns. Returns ``q_GS`` (N, S, 4) w-first; ``report`` holds what the reader
    noticed (:class:`imurig.reports.ReadReport`, :meth:`Recording.summary`), warnings also go
    out as
    :class:`imurig.validate.ImuRigWarning`.

    Raw accelerometer/gyroscope(/magnetometer) files (:func:`imurig.raw.raw_kind`: native raw
    CSV, RepoIMU, BROAD, Xsens exports without orientation columns) are fused into
    orientations with :func:`imurig.fusion.fuse` (``mag`` None = use the magnetometer when
    present; ``units`` e.g. ``{"gyr": "deg/s"}``); ``fuse=True`` fuses an Xsens export that
    also has the device's own orientations, ``fuse=False`` refuses raw-only files. Live
    session files (``imurig live --record``)
    are read as they were recorded.
    """
    map_frame = map_file = prefix = None
    if isinstance(sensor_map, str) and sensor_map.strip().lower() == "auto":
        sensor_map = None  # the mapper finds the segments from the motion (imurig.assign)
    if isinstance(sensor_map, (str, Path)):
        map_file = sensor_map
        sensor_map, map_frame, prefix = _read_map(sensor_map)
    rec = _read_file(path, fuse=fuse, mag=mag, units=units or {}, rate=rate,
                     quat_order=quat_order, trial_prefix=prefix, frame=frame or map_frame)
    if rate is not None and not rec.report.rate_given:
        rec = rec.with_warning(f"--rate {rate:g} ignored: {rec.source} has its own time stamps")
    if frame or map_frame:
        rec = rec.with_frame(frame or map_frame,
                             "given (--frame)" if frame else f"map file {map_file}")
    mapped = resolve_bones(rec.sensors, sensor_map, map_file)
    taken = set(mapped.values())
    rec = rec.with_bones({**{s: b for s, b in rec.bones.items() if b not in taken}, **mapped})
    if sensor_map:
        missing = [s for s in sensor_map if s not in rec.sensors]
        if missing:
            rec = rec.with_report(map_ids_not_in_recording=missing)
    return rec
