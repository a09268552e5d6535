"""What a step found, as frozen values: a reader (:class:`ReadReport`, collected with a
:class:`ReportBuilder`), a rig's file (:class:`RigSource`), the T-pose normalisation of a rig
(:class:`TposeReport`), the heading of a retarget (:class:`HeadingReport`), a re-alignment
(:class:`AlignReport`), a retarget (:class:`RetargetReport`) and an animation read from a file
(:class:`ClipReport`); and the helpers the frozen Recording, RawRecording, Skeleton and
Animation share (:func:`readonly`, :class:`ReadOnlyState`).

Each is a frozen dataclass: a field is never reassigned, and the mappings and sequences it
holds are made read-only when it is built (:class:`FrozenDict`, tuples), so a report handed to
two callers stays what its producer wrote. A changed report is a new one (``with_*`` methods,
:func:`dataclasses.replace`). ``lines()`` gives the text the command line prints;
``as_dict()`` plain data for JSON.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any


class FrozenDict(dict):
    """A dict that refuses changes (a report's mapping). Compares and serialises (JSON,
    pickle, deepcopy) as a dict."""

    __slots__ = ()

    def _refuse(self, *args, **kwargs):
        raise TypeError("a report's mapping is read-only: build a new report "
                        "(dataclasses.replace or its with_* methods)")

    __setitem__ = __delitem__ = _refuse
    clear = pop = popitem = setdefault = update = __ior__ = _refuse  # type: ignore[assignment]

    def __reduce__(self):
        return (FrozenDict, (dict(self),))

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


def freeze(value):
    """``value`` with every dict turned into a :class:`FrozenDict` and every list, tuple or
    set into a tuple, recursively (arrays and other objects are kept as they are)."""
    if isinstance(value, dict):
        return value if isinstance(value, FrozenDict) and all(
            _is_frozen(v) for v in value.values()) else \
            FrozenDict({k: freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple, set, frozenset)) and not hasattr(value, "_fields"):
        return tuple(freeze(v) for v in value)
    return value


def _is_frozen(v) -> bool:
    if isinstance(v, dict):
        return isinstance(v, FrozenDict) and all(_is_frozen(x) for x in v.values())
    if isinstance(v, list):
        return False
    if isinstance(v, tuple):
        return all(_is_frozen(x) for x in v)
    return True


def readonly(a):
    """A read-only view of the array ``a`` (the caller's array stays writable)."""
    v = a.view()
    v.flags.writeable = False
    return v


class ReadOnlyState:
    """For the frozen values (Recording, RawRecording, Skeleton, Animation): one unpickled or
    deep-copied gets its arrays back as read-only views, as the constructor made them."""

    def __setstate__(self, state: dict) -> None:
        for k, v in state.items():
            object.__setattr__(self, k, readonly(v) if hasattr(v, "flags") else v)


def thaw(value):
    """Plain data from a frozen value: FrozenDict -> dict, tuple -> list, a report -> its
    :meth:`as_dict` (for JSON and for the comments of a written file)."""
    if isinstance(value, _Report):
        return value.as_dict()
    if isinstance(value, dict):
        return {k: thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [thaw(v) for v in value]
    return value


class _Report:
    """Shared behaviour: fields frozen on construction, ``as_dict`` of the fields set."""

    _keep: tuple[str, ...] = ()  # fields holding objects kept as they are (a glTF document)

    def __post_init__(self):
        for f in fields(self):
            if f.name not in self._keep:
                v = getattr(self, f.name)
                fv = freeze(v)
                if fv is not v:
                    object.__setattr__(self, f.name, fv)

    def as_dict(self) -> dict:
        """The fields that are set (not None, not empty) as plain data."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in self._keep or v is None or (v == () or v == {}) \
                    or v is False and f.default is False:
                continue
            out[f.name] = thaw(v)
        return out

    def lines(self) -> list[str]:  # pragma: no cover - each report writes its own
        return []


def _names(seq) -> str:
    return ", ".join(map(str, seq))


# --------------------------------------------------------------------------------------------
# reading a recording
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReadReport(_Report):
    """What a reader of a recording checked, repaired and assumed (``Recording.report``,
    ``RawRecording.report``); every field is optional.

    Common to readers: ``format`` the reader's name; ``rate_source`` where the rate came from
    and ``rate_given`` True when it was the caller's (``--rate``); ``frame_source`` why the
    earth frame is the one it is, ``frame_stated`` whether the file said; ``aligned_on`` what
    the sensors' samples were aligned on; ``delimiter`` a table's (``"comma"``, ...); ``files``
    sensor -> file read; ``header`` the file's ``key: value`` header lines; ``warnings`` the
    messages also emitted as
    :class:`imurig.validate.ImuRigWarning`; per sensor: ``trimmed`` (samples and seconds cut
    at the start and end), ``missing`` samples, ``masked`` and ``renormalised`` (counts by
    reason), ``magnetic_north_deg`` (the magnetometer's north against the frame's) and
    ``magnetic_check`` the verdict; ``packets_lost``; ``map_ids_not_in_recording`` sensor ids
    of the map the recording lacks.

    Fusion (:func:`imurig.fusion.fuse`): ``fused_from`` the raw reader, ``fusion`` the
    filter's report, ``heading_zero`` per sensor what its heading 0 is. Heading offsets
    (:func:`imurig.heading6.apply_offsets`): ``heading6`` and ``facing_azimuth_deg``.

    Format-specific: ``orientation`` (Xsens: sensor -> ``quaternion``/``matrix``/``euler``,
    or one kind for one file), ``index_start`` (Xsens raw), ``time_origin_us`` (APDM),
    ``rate_hz`` and ``info`` (BROAD), ``units_source``, ``unit_overrides``, ``held_fraction``,
    ``imu_rate_hz``, ``imu_samples``, ``reference`` (raw readers), ``live_samples`` (live
    session files), ``synthesis`` (the parameters of :func:`imurig.synth.synthesize`).
    """

    format: str | None = None
    rate_source: str | None = None
    rate_given: bool = False
    frame_source: str | None = None
    frame_stated: bool | None = None
    aligned_on: str | None = None
    delimiter: str | None = None
    files: dict = field(default_factory=dict)
    header: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    trimmed: dict = field(default_factory=dict)
    missing: dict = field(default_factory=dict)
    masked: dict = field(default_factory=dict)
    renormalised: dict = field(default_factory=dict)
    magnetic_north_deg: dict = field(default_factory=dict)
    magnetic_check: str | None = None
    packets_lost: int | None = None
    map_ids_not_in_recording: tuple[str, ...] = ()
    fused_from: str | None = None
    fusion: dict | None = None
    heading_zero: dict = field(default_factory=dict)
    heading6: dict | None = None
    facing_azimuth_deg: float | None = None
    orientation: Any = None
    index_start: int | None = None
    time_origin_us: float | None = None
    rate_hz: float | None = None
    info: dict = field(default_factory=dict)
    units_source: str | None = None
    unit_overrides: dict = field(default_factory=dict)
    held_fraction: dict = field(default_factory=dict)
    imu_rate_hz: dict = field(default_factory=dict)
    imu_samples: str | None = None
    reference: str | None = None
    live_samples: int | None = None
    synthesis: dict | None = None

    def with_(self, **changes) -> ReadReport:
        """A copy with ``changes`` (field -> value)."""
        return replace(self, **changes)

    def with_warning(self, *messages: str) -> ReadReport:
        """A copy with ``messages`` added to :attr:`warnings` (not emitted: see
        :func:`imurig.validate.warn`)."""
        return replace(self, warnings=self.warnings + tuple(messages)) if messages else self

    def lines(self) -> list[str]:
        """What the reader noticed, one line each, for the command line."""
        out = []
        if self.format:
            out.append(f"format: {self.format}" + (f" (fused from {self.fused_from})"
                                                   if self.fused_from else ""))
        if self.rate_source:
            out.append(f"rate: {self.rate_source}")
        if self.frame_source:
            out.append(f"earth frame: {self.frame_source}")
        for key in ("aligned_on", "packets_lost", "magnetic_check"):
            if getattr(self, key):
                out.append(f"{key.replace('_', ' ')}: {getattr(self, key)}")
        for key in ("trimmed", "masked", "renormalised", "missing"):
            for s, v in getattr(self, key).items():
                text = _names(f"{k} {n}" for k, n in v.items()) if isinstance(v, dict) else v
                out.append(f"{key} {s}: {text}")
        if self.map_ids_not_in_recording:
            out.append("map ids not in the recording: " + _names(self.map_ids_not_in_recording))
        out.extend(f"warning: {w}" for w in self.warnings)
        return out


class ReportBuilder:
    """Collects a :class:`ReadReport` while a reader works (the checks of
    :mod:`imurig.validate` add to it); :meth:`build` returns the frozen report. Field names
    are checked, so a misspelt key fails where it is written."""

    _FIELDS = None
    # what a check leaves for a later one (validate.check_earth_frame -> check_north)
    _SCRATCH = frozenset({"magnetic_frame"})

    def __init__(self, **initial):
        if ReportBuilder._FIELDS is None:
            ReportBuilder._FIELDS = {f.name for f in fields(ReadReport)} | self._SCRATCH
        self._values: dict = {}
        self.set(**initial)

    def set(self, **values) -> ReportBuilder:
        bad = set(values) - self._FIELDS
        if bad:
            raise TypeError(f"ReadReport has no field {', '.join(sorted(bad))}")
        self._values.update(values)
        return self

    def get(self, name: str, default=None):
        return self._values.get(name, default)

    def __contains__(self, name: str) -> bool:
        return name in self._values

    def pop(self, name: str, default=None):
        """Remove and return ``name`` (``default`` when unset)."""
        return self._values.pop(name, default)

    def warn(self, message: str) -> None:
        """Add a warning (:func:`imurig.validate.warn` also emits it)."""
        self._values.setdefault("warnings", []).append(message)

    def per_sensor(self, name: str, sensor: str) -> dict:
        """The (mutable, until :meth:`build`) per-sensor mapping ``name[sensor]``."""
        self.set(**{name: self._values.get(name, {})})
        return self._values[name].setdefault(sensor, {})

    def put(self, name: str, sensor: str, value) -> None:
        """``name[sensor] = value`` for a per-sensor field."""
        self.set(**{name: self._values.get(name, {})})
        self._values[name][sensor] = value

    def merge(self, report: ReadReport | ReportBuilder) -> None:
        """Take ``report``'s warnings and per-sensor findings (another file of the same
        recording)."""
        other = report._values if isinstance(report, ReportBuilder) else report.as_dict()
        for w in other.get("warnings", ()):
            self.warn(w)
        for key in ("trimmed", "missing", "masked", "renormalised", "magnetic_north_deg"):
            for s, v in other.get(key, {}).items():
                self.put(key, s, v)
        if "magnetic_frame" in other and "magnetic_frame" not in self._values:
            self.set(magnetic_frame=other["magnetic_frame"])

    def build(self, **more) -> ReadReport:
        """The frozen report of everything collected, plus ``more``."""
        self.set(**more)
        return ReadReport(**{k: v for k, v in self._values.items() if k not in self._SCRATCH})


# --------------------------------------------------------------------------------------------
# rigs
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TposeReport(_Report):
    """How a rig's rest pose was brought to the canonical T-pose (:func:`imurig.tpose.normalise`):
    ``reference`` the pose it started from (``"rest pose"``, ``"frame 0"``, ...),
    ``reference_kind`` its kind (:meth:`imurig.skeleton.Skeleton.pose_kind`: ``"T-pose"``,
    ``"A-pose"``, ...) and ``reference_arm_elevation_deg``, ``corrected_deg`` humanoid bone ->
    swing applied (degrees, the non-zero ones)."""

    reference: str = "rest"
    reference_kind: str = "T-pose"
    reference_arm_elevation_deg: float | None = None
    corrected_deg: dict = field(default_factory=dict)

    @property
    def is_tpose(self) -> bool:
        """True when the reference pose was already a T-pose."""
        return self.reference_kind == "T-pose"

    def lines(self, what: str = "rig") -> list[str]:
        """A note when the reference pose was not a T-pose (nothing otherwise)."""
        if self.is_tpose:
            return []
        el = self.reference_arm_elevation_deg
        return [f"note: the {what}'s {self.reference} is {self.reference_kind}"
                + (f" (arms at {el:.0f}°)" if el is not None else "")
                + f"; the motion refers to its normalised T-pose (`imurig info "
                  f"{what.upper()}` shows the correction per bone)"]


@dataclass(frozen=True)
class RigSource(_Report):
    """Where a :class:`imurig.skeleton.Skeleton` came from, and what the writers need to
    reproduce the file (``Skeleton.source``).

    ``kind`` ``"gltf"``, ``"bvh"``, ``"builtin"`` (None: made in code); ``path`` the file;
    ``variant`` the built-in rig. glTF: ``document`` the parsed file (:class:`imurig.io.gltf.Doc`,
    read-only: kept so the file is parsed once per run), ``nodes`` the node of each joint,
    ``skin``, ``rest`` (``"bind"``/``"node"``), ``extra_joints`` nodes that joined the
    skeleton, ``root_parent_node`` and ``root_parent_scale``, ``bind_space_node`` and
    ``bind_space``, ``bind_vs_node_position`` (world units) and ``bind_vs_node_deg``, ``vrm``
    the VRM version (or ``"animation"`` for .vrma). ``tpose`` the T-pose normalisation, once
    done (:func:`imurig.tpose.normalise`)."""

    _keep = ("document",)

    kind: str | None = None
    path: str | None = None
    variant: str | None = None
    document: Any = field(default=None, compare=False, repr=False)
    nodes: tuple[int, ...] = ()
    skin: int | None = None
    rest: str | None = None
    extra_joints: tuple[int, ...] = ()
    root_parent_node: int | None = None
    root_parent_scale: float = 1.0
    bind_space_node: int | None = None
    bind_space: str | None = None
    bind_vs_node_position: float | None = None
    bind_vs_node_deg: float | None = None
    vrm: str | None = None
    tpose: TposeReport | None = None

    def with_tpose(self, tpose: TposeReport | None) -> RigSource:
        return replace(self, tpose=tpose)

    def lines(self) -> list[str]:
        out = [f"rig from {self.kind or 'code'}" + (f" {self.path}" if self.path else "")]
        if self.tpose is not None:
            out.extend(self.tpose.lines())
        return out


# --------------------------------------------------------------------------------------------
# retargeting
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HeadingReport(_Report):
    """The heading of a retarget (:func:`imurig.mapping.heading_yaw`): ``heading_from`` how
    it was found, ``facing_azimuth_deg`` the subject's facing at the T-pose (compass azimuth
    in the earth frame), ``character_forward`` (3,) the rig's forward it was turned onto."""

    heading_from: str = ""
    facing_azimuth_deg: float = 0.0
    character_forward: tuple[float, ...] = ()

    def lines(self) -> list[str]:
        return [f"heading from {self.heading_from}, subject faced "
                f"{self.facing_azimuth_deg:.1f}° azimuth"]


@dataclass(frozen=True)
class AlignReport(_Report):
    """Headings re-aligned on a window of the recording (``retarget(align=...)``):
    ``window_s`` (start, end) seconds, per sensor ``heading_change_deg`` and
    ``tilt_mismatch_deg``."""

    window_s: tuple[float, float] = (0.0, 0.0)
    heading_change_deg: dict = field(default_factory=dict)
    tilt_mismatch_deg: dict = field(default_factory=dict)

    def lines(self) -> list[str]:
        ch, tilt = self.heading_change_deg, self.tilt_mismatch_deg
        out = ["headings re-aligned at {:.2f}-{:.2f} s (change per sensor, degrees): ".format(
            *self.window_s) + ", ".join(f"{s} {v:+.1f}" for s, v in ch.items())]
        if tilt:
            worst = max(tilt, key=tilt.get)
            out.append(f"pose at alignment vs calibration: tilts differ up to "
                       f"{tilt[worst]:.1f}° ({worst}); a tilt is posture or mounting, not "
                       "heading, and stays")
        return out


@dataclass(frozen=True)
class RetargetReport(_Report):
    """What :func:`imurig.mapping.retarget` found (``Animation.report``).

    ``heading`` (:class:`HeadingReport`); ``sensors`` sensor -> ``{"bone", "held_samples"}``
    (missing samples held at the last valid pose); ``tpose_frames`` (first, last) sample of
    the T-pose reference, ``tpose_recording`` the calibration file when it was another;
    ``align`` (:class:`AlignReport`) or None; ``frame`` the output's frame;
    ``unmapped_sensors`` sensors without a bone, ``bones_not_in_rig`` bones the rig lacks;
    ``rig_tpose`` the rig's T-pose normalisation (:class:`TposeReport`) or None;
    ``free_limbs`` the pose of the bones no sensor drives (:func:`imurig.freelimbs.
    reference_world`: ``mode``, ``pose``, ``bones``); ``root_motion`` what root motion did
    (:class:`imurig.rootmotion.RootReport`) or None; ``assignment`` sensor -> ``{"bone",
    "confidence", "how"}`` when the sensors' segments were found from the motion
    (:mod:`imurig.assign`), else None; ``calibration_pose`` the pose stood at the calibration
    and how it was found (:mod:`imurig.calibpose`), None without arm sensors."""

    heading: HeadingReport | None = None
    sensors: dict = field(default_factory=dict)
    tpose_frames: tuple[int, int] | None = None
    tpose_recording: str | None = None
    align: AlignReport | None = None
    frame: str | None = None
    unmapped_sensors: tuple[str, ...] = ()
    bones_not_in_rig: tuple[str, ...] = ()
    rig_tpose: TposeReport | None = None
    free_limbs: dict | None = None
    root_motion: Any = None
    assignment: dict | None = None
    calibration_pose: str | None = None

    @property
    def driven_bones(self) -> tuple[str, ...]:
        """The canonical bones the sensors drove, in sensor order."""
        return tuple(dict.fromkeys(v["bone"] for v in self.sensors.values()))

    @property
    def held(self) -> dict[str, int]:
        """Sensor -> samples held (the non-zero ones)."""
        return {s: v["held_samples"] for s, v in self.sensors.items() if v["held_samples"]}

    def with_heading(self, heading: HeadingReport) -> RetargetReport:
        return replace(self, heading=heading)

    def lines(self) -> list[str]:
        """What the command line prints after a retarget (besides the output line)."""
        out = []
        if self.calibration_pose:
            out.append(f"calibration pose: {self.calibration_pose}")
        if self.assignment:
            out.append("segments found from the motion (confidence): " + ", ".join(
                f"{s} {v['bone']} ({v['confidence']:.2f})" for s, v in self.assignment.items()))
        if self.align is not None:
            out.extend(self.align.lines())
        if self.held:
            out.append("missing samples held at the last valid pose: "
                       + ", ".join(f"{s} {n}" for s, n in self.held.items()))
        for key in ("unmapped_sensors", "bones_not_in_rig"):
            if getattr(self, key):
                out.append(f"{key.replace('_', ' ')}: {_names(getattr(self, key))}")
        if self.root_motion is not None:
            out.extend(self.root_motion.lines())
        return out


@dataclass(frozen=True)
class ClipReport(_Report):
    """What a reader of an animation file noticed (``Animation.report`` of a clip): ``source``
    the file, ``animation`` the animation's name in it, ``driven_bones`` the bones imurig's
    sensors drove when imurig wrote the file, ``frame_count`` (BVH) ``{"declared",
    "found"}`` when they differ, ``non_root_translation`` (BVH) joint -> how far its motion
    moves it from its OFFSET."""

    source: str | None = None
    animation: str | None = None
    driven_bones: tuple[str, ...] | None = None
    frame_count: dict | None = None
    non_root_translation: dict = field(default_factory=dict)

    def lines(self) -> list[str]:
        out = []
        if self.frame_count:
            out.append(f"frames: {self.frame_count['declared']} declared, "
                       f"{self.frame_count['found']} found")
        if self.non_root_translation:
            out.append("joints translated beyond their offset: "
                       + _names(self.non_root_translation))
        return out
