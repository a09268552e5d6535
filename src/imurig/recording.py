"""Recording: sensor orientations over time in a named earth frame, and reading one.

``q_GS`` (N, S, 4) w-first rotates sensor coordinates into the earth frame ``G``
(``Recording.frame``); a missing sample is a row of NaN. ``bones`` assigns sensor ids to
canonical humanoid bones (see :mod:`imurig.humanoid`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import frames as fr
from .errors import FormatError, MappingError


@dataclass
class Recording:
    """Orientations of S sensors at N instants.

    ``times`` (N,) seconds, increasing; ``sensors`` S ids; ``q_GS`` (N, S, 4) unit quaternions
    or NaN rows for missing samples; ``frame`` the earth frame G; ``bones`` sensor id ->
    canonical bone; ``source`` the file read; ``meta`` anything the reader noticed.
    """

    times: np.ndarray
    sensors: list[str]
    q_GS: np.ndarray
    frame: str = "xsens-nwu"
    bones: dict[str, str] = field(default_factory=dict)
    source: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.times = np.asarray(self.times, dtype=np.float64)
        self.q_GS = np.asarray(self.q_GS, dtype=np.float64)
        self.sensors = list(self.sensors)
        N, S = self.times.shape[0], len(self.sensors)
        if self.q_GS.shape != (N, S, 4):
            raise ValueError(f"q_GS must be ({N}, {S}, 4), got {self.q_GS.shape}")
        self.frame = fr.get(self.frame).name

    @property
    def valid(self) -> np.ndarray:
        """(N, S) True where a sample is present."""
        return np.all(np.isfinite(self.q_GS), axis=-1)

    @property
    def n_frames(self) -> int:
        return self.times.shape[0]

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if self.n_frames else 0.0

    @property
    def rate(self) -> float:
        """Mean sample rate in Hz."""
        return (self.n_frames - 1) / self.duration if self.duration > 0 else 0.0

    def summary(self) -> dict:
        """Plain-data description for ``imurig info``."""
        v = self.valid
        return {
            "source": self.source,
            "frame": self.frame,
            "frames": self.n_frames,
            "rate_hz": round(self.rate, 3),
            "duration_s": round(self.duration, 3),
            "sensors": {s: {"bone": self.bones.get(s), "missing": int((~v[:, i]).sum())}
                        for i, s in enumerate(self.sensors)},
        }


def read_sensor_map(path) -> tuple[dict[str, str], str | None]:
    """Read a TOML map file: optional ``frame = "..."`` and a ``[sensors]`` table
    ``"<id>" = "<bone>"``. Returns (id -> bone, frame or None). Bone names are checked by
    :func:`resolve_bones`, which knows the line of each entry."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError("map file not found", file=path,
                          fix="check the path given to --map") from None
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
        fr.get(frame)
    return {str(k): v for k, v in sensors.items()}, frame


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
    """Assign canonical bones to sensor ids: the map first, else the id itself when it is a
    canonical bone name (case-insensitive). Unknown bone names in the map raise
    :class:`MappingError` with the map file and line."""
    from .humanoid import BONES

    lower = {b.lower(): b for b in BONES}
    out: dict[str, str] = {}
    for sid, bone in (sensor_map or {}).items():
        canon = lower.get(bone.lower())
        if canon is None:
            raise MappingError(f"unknown bone {bone!r} for sensor {sid!r}", file=map_file,
                               line=_line_of(map_file, sid) if map_file else None,
                               expected="a humanoid bone name: " + ", ".join(BONES),
                               fix="use one of the listed names (Unity HumanBodyBones "
                                   "spelling, e.g. rightUpperArm)")
        out[sid] = canon
    for sid in sensors:
        if sid not in out and sid.lower() in lower:
            out[sid] = lower[sid.lower()]
    return out


def read_recording(path, *, frame: str | None = None, sensor_map=None) -> Recording:
    """Read a recording file (format from its extension and content).

    ``frame`` overrides the file's earth frame; ``sensor_map`` is a TOML path or a dict
    id -> bone. Native CSV: see :func:`imurig.io.csv.read_recording_csv`.
    """
    path = Path(path)
    if not path.exists():
        raise FormatError("recording not found", file=path, fix="check the path")
    map_frame = None
    map_file = None
    if isinstance(sensor_map, (str, Path)):
        map_file = sensor_map
        sensor_map, map_frame = read_sensor_map(sensor_map)
    ext = path.suffix.lower()
    if ext in (".csv", ".tsv", ".txt"):
        from .io.csv import read_recording_csv
        rec = read_recording_csv(path)
    else:
        raise FormatError(f"unknown recording format {ext!r}", file=path,
                          expected="a .csv recording (see docs/formats.md)",
                          fix="convert the file to the native CSV layout")
    if frame or map_frame:
        rec.frame = fr.get(frame or map_frame).name
    rec.bones = resolve_bones(rec.sensors, sensor_map, map_file)
    if sensor_map:
        missing = [s for s in sensor_map if s not in rec.sensors]
        if missing:
            rec.meta["map_ids_not_in_recording"] = missing
    return rec
