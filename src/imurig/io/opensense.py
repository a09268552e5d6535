"""OpenSense (OpenSim 4.x): ``.sto`` orientation tables and the IMU mapping XML.

``.sto`` layout::

    DataRate=100.000000          (header lines key=value; an optional first name line)
    DataType=Quaternion
    version=3
    OpenSimVersion=4.1
    endheader
    time<TAB>pelvis_imu<TAB>femur_r_imu ...
    0<TAB>w,x,y,z<TAB>w,x,y,z ...

Each cell is the quaternion ``q_GS`` (w, x, y, z) of the IMU named by the column label
(``<body>_imu``). Earth frame: OpenSense's readers store Xsens data unrotated, in the Xsens
frame (NWU for the exports before 2019: x north, y west, z up); ``sensor_to_opensim_rotations``
(-90° about x, which makes the table y-up, our frame ``opensim``) is applied later, by
IMUPlacer and IMU IK. So a table is read as ``xsens-nwu`` unless its header holds
``imurig_frame=<name>`` (written by :func:`write_sto`) or the caller states the frame
(``--frame opensim`` for a table that was rotated already). The times come from the time
column; ``DataRate`` is checked against them.

Column labels map to humanoid bones through :data:`BODY_TO_BONE` (OpenSim's body names in
the Rajagopal and gait models). ``torso`` becomes ``chest``: OpenSense's torso IMU sits on
the upper trunk and the torso body spans the whole spine, whose upper part is what it
tracks (``--interpolate`` spreads the motion down the rig's spine).

``myIMUMappings.xml`` (``XsensDataReaderSettings``): ``<trial_prefix>`` and, per
``<ExperimentalSensor name="_<device id>">``, the ``<name_in_model>`` (``<body>_imu``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .. import frames as fr
from ..errors import FormatError, ImuRigError, MappingError
from ..formats import REGISTRY
from ..recording import Recording
from ..reports import ReportBuilder
from ..validate import check_times, check_unique, clean_quaternions, warn
from .atomic import atomic_open
from .table import Cursor, parse_block, read_text

_SIDED = {"femur": "UpperLeg", "tibia": "LowerLeg", "calcn": "Foot", "toes": "Toes",
          "humerus": "UpperArm", "ulna": "LowerArm", "radius": "LowerArm", "hand": "Hand"}
#: OpenSim body name -> canonical humanoid bone.
BODY_TO_BONE: dict[str, str] = {
    "pelvis": "hips", "torso": "chest", "head": "head",
    **{f"{b}_{s[0]}": f"{s}{v}" for b, v in _SIDED.items() for s in ("right", "left")},
}
DEFAULT_FRAME = "xsens-nwu"


def body_of_label(label: str) -> str:
    """OpenSim body of an IMU frame name: ``femur_r_imu`` -> ``femur_r``."""
    s = label.strip()
    return s[:-4] if s.lower().endswith("_imu") else s


def bone_of_label(label: str) -> str | None:
    """Canonical bone of an IMU label or body name (``femur_r_imu`` -> ``rightUpperLeg``)."""
    return BODY_TO_BONE.get(body_of_label(label).lower())


def _bones(labels, notes: ReportBuilder) -> dict[str, str]:
    """Label -> bone for the known labels; of two labels on one bone the first wins."""
    out: dict[str, str] = {}
    taken: dict[str, str] = {}
    for lab in labels:
        b = bone_of_label(lab)
        if b is None:
            continue
        if b in taken:
            warn(notes, f"{lab!r} and {taken[b]!r} are both on the {b}; {lab!r} left "
                       "unassigned (map it explicitly to use it)")
            continue
        taken[b] = lab
        out[lab] = b
    return out


def read_sto(path, *, frame: str | None = None) -> Recording:
    """Read an OpenSense orientation table (module docstring) into a :class:`Recording`.

    ``q_GS`` (N, S, 4) w-first per IMU label, in ``frame`` if given, else the header's
    ``imurig_frame``, else ``xsens-nwu``; ``bones`` from the labels.
    """
    path = Path(path)
    notes = ReportBuilder(format="opensense-sto")
    cur = Cursor(read_text(path, notes))
    head: dict[str, tuple[str, int]] = {}
    while (line := cur.next()) is not None:
        s = line.strip()
        if s.lower() == "endheader":
            break
        key, sep, value = s.partition("=")
        if sep:
            head[key.strip().lower()] = (value.strip(), cur.line)
    else:
        raise FormatError("no 'endheader' line", file=path,
                          expected="DataRate=..., DataType=Quaternion, ..., endheader, then "
                                   "the table", fix="is this an OpenSim .sto file?")
    kind = head.get("datatype", ("Quaternion", 0))
    if kind[0].lower() != "quaternion":
        raise FormatError(f"DataType={kind[0]}: the table holds no orientations", file=path,
                          line=kind[1], expected="DataType=Quaternion",
                          fix="give the orientations table (*_orientations.sto)")
    header = None
    while (line := cur.next()) is not None:
        if line.strip():
            header = line
            break
    if header is None:
        raise FormatError("no column labels after 'endheader'", file=path,
                          expected="time<TAB><imu>_imu<TAB>...", fix="write the table")
    hline = cur.line
    cols = [c.strip() for c in header.split("\t")]
    if cols[0].lower() != "time":
        raise FormatError(f"first column is {cols[0]!r}, not 'time'", file=path, line=hline,
                          expected="time<TAB><imu>_imu<TAB>...",
                          fix="OpenSense tables are tab-separated with the time first")
    labels = cols[1:]
    if not labels or not all(labels):
        raise FormatError("empty or missing IMU labels", file=path, line=hline,
                          fix="name every column")
    check_unique(labels, file=path, what="IMU label", line=hline)
    body, first = cur.rest()
    # a cell is "w,x,y,z": with tabs as commas every row is 1 + 4 S numbers
    empty = "\t" + ",".join(["nan"] * 4)
    while "\t\t" in body:
        body = body.replace("\t\t", empty + "\t")
    body = body.replace("\t\n", empty + "\n")
    if body.endswith("\t"):
        body += empty[1:]
    body = body.replace("\t", ",")
    ncols = 1 + 4 * len(labels)
    data, lines = parse_block(body, first, delimiter=",", ncols=ncols, usecols=range(ncols),
                              file=path, cells="numbers (time, then w,x,y,z per IMU)")
    if data.shape[0] == 0:
        raise FormatError("the table has no rows", file=path, line=hline,
                          fix="write some samples")
    times = data[:, 0]
    check_times(times, file=path, lines=lines)
    q = clean_quaternions(data[:, 1:].reshape(-1, len(labels), 4), labels, file=path,
                          lines=lines, notes=notes)
    notes.set(rate_source="time column")
    if "datarate" in head:
        value, line = head["datarate"]
        try:
            stated = float(value)
        except ValueError:
            raise FormatError(f"DataRate={value} is not a number", file=path, line=line,
                              fix="write DataRate=<Hz>") from None
        if times.size > 1:
            actual = (times.size - 1) / (times[-1] - times[0])
            if not np.isclose(actual, stated, rtol=0.01):
                warn(notes, f"{path}:{line}: DataRate={value} but the time column steps at "
                           f"{actual:.4g} Hz; the time column is used")
            else:
                notes.set(rate_source=f"time column (DataRate={value} agrees)")
    if frame is None and "imurig_frame" in head:
        value, line = head["imurig_frame"]
        try:
            frame = fr.get(value).name
        except ImuRigError as e:
            raise FormatError(e.message, file=path, line=line, expected=e.expected,
                              fix=e.fix) from None
        notes.set(frame_source=f"'imurig_frame={value}' (line {line})")
    elif frame is None:
        frame = DEFAULT_FRAME
        notes.set(frame_source="assumed xsens-nwu: OpenSense stores Xsens orientations "
                               "unrotated (pass --frame opensim for a y-up table)")
    else:
        notes.set(frame_source="given")
    notes.set(header={k: v for k, (v, _) in head.items()})
    bones = _bones(labels, notes)
    return Recording(times=times, sensors=labels, q_GS=q, frame=frame, bones=bones,
                     source=str(path), report=notes.build())


def write_sto(rec: Recording, path, *, labels: str = "bodies") -> Path:
    """Write ``rec`` as an OpenSense orientation table (NaN samples as ``nan`` cells).

    ``labels="bodies"`` names each column ``<body>_imu`` from the sensor's bone where
    OpenSim has that body (:data:`BODY_TO_BONE`), else the sensor id; ``"sensors"`` keeps the
    ids. The frame is written as ``imurig_frame=<name>`` (OpenSim ignores unknown keys).
    """
    path = Path(path)
    bone_to_body = {}
    for body, bone in BODY_TO_BONE.items():
        bone_to_body.setdefault(bone, body)
    names = []
    for s in rec.sensors:
        b = rec.bones.get(s)
        names.append(f"{bone_to_body[b]}_imu" if labels == "bodies" and b in bone_to_body
                     else s)
    if len(set(names)) != len(names):
        names = list(rec.sensors)
    rate = rec.rate
    S = len(rec.sensors)
    fmt = "%.10g" + "\t%.16g,%.16g,%.16g,%.16g" * S
    data = np.concatenate((rec.times[:, None], rec.q_GS.reshape(rec.n_frames, 4 * S)), axis=1)
    with atomic_open(path) as f:
        f.write(f"DataRate={rate:.6f}\nDataType=Quaternion\nversion=3\nOpenSimVersion=4.1\n"
                f"imurig_frame={rec.frame}\nendheader\n")
        f.write("\t".join(["time", *names]) + "\n")
        np.savetxt(f, data, fmt=fmt)
    return path


def read_imu_mappings(path) -> tuple[dict[str, str], str | None]:
    """Read OpenSense's ``myIMUMappings.xml``: (device id -> IMU label, trial prefix).

    Device ids lose the leading ``_`` of ``<ExperimentalSensor name="_00B42268">`` so they
    match the ids :func:`imurig.io.xsens.read_xsens` gives. Raises :class:`FormatError` with
    the line for broken XML.
    """
    path = Path(path)
    text = read_text(path, ReportBuilder())
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise FormatError(f"not valid XML: {e}", file=path, line=e.position[0],
                          fix="fix the XML syntax") from None
    except (ValueError, RecursionError) as e:
        raise FormatError(f"not valid XML: {e}", file=path, fix="fix the XML") from None
    settings = root if root.tag == "XsensDataReaderSettings" else root.find(
        ".//XsensDataReaderSettings")
    if settings is None:
        settings = root
    sensors = settings.findall(".//ExperimentalSensor")
    if not sensors:
        raise FormatError("no <ExperimentalSensor> entries", file=path,
                          expected='<ExperimentalSensor name="_<id>"><name_in_model>'
                                   'pelvis_imu</name_in_model></ExperimentalSensor>',
                          fix="list each sensor with its name_in_model")
    out: dict[str, str] = {}
    for el in sensors:
        sid = (el.get("name") or "").strip().lstrip("_")
        label = (el.findtext("name_in_model") or "").strip()
        if not sid or not label:
            raise FormatError("an <ExperimentalSensor> lacks its name or name_in_model",
                              file=path, line=_line_of(text, sid or label or
                                                       "<ExperimentalSensor"),
                              fix='write <ExperimentalSensor name="_<id>"> with '
                                  "<name_in_model>")
        if sid in out:
            raise FormatError(f"sensor {sid!r} appears twice", file=path,
                              line=_line_of(text, sid), fix="list each sensor once")
        out[sid] = label
    prefix = (settings.findtext("trial_prefix") or "").strip() or None
    return out, prefix


def _line_of(text: str, needle: str) -> int | None:
    k = text.find(needle)
    return None if k < 0 else text.count("\n", 0, k) + 1


def sensor_map_from_xml(path) -> tuple[dict[str, str], str | None]:
    """Device id -> canonical bone from ``myIMUMappings.xml``, and its trial prefix.

    Raises :class:`MappingError` naming the line of a body with no humanoid bone.
    """
    ids, prefix = read_imu_mappings(path)
    text = read_text(path, ReportBuilder())
    out = {}
    for sid, label in ids.items():
        bone = bone_of_label(label)
        if bone is None:
            raise MappingError(f"the OpenSim body of {label!r} has no humanoid bone",
                               file=path, line=_line_of(text, label),
                               expected="one of " + ", ".join(f"{b}_imu" for b in
                                                              BODY_TO_BONE),
                               fix="use an IMU on one of the listed bodies, or a TOML map")
        out[sid] = bone
    return out, prefix


REGISTRY.add_reader("opensense", read_sto, holds="orientations", extensions=(".sto",),
                    options=("frame",), describe="OpenSense .sto orientations")
REGISTRY.add_map_reader(".xml", sensor_map_from_xml)
