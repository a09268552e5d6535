"""OpenSim models (``.osim``, OpenSim 4 XML): the joints' rotation axes and frames.

Only what joint angles need is read: each joint of the ``<JointSet>`` (``CustomJoint`` with its
``SpatialTransform`` rotations, ``PinJoint`` about z, ``UniversalJoint`` x then y, ``WeldJoint``
none; a ``BallJoint``, ``GimbalJoint`` or ``FreeJoint`` as three body-fixed turns about x, y, z),
which coordinates are locked (held at zero, as OpenSim's IK holds them; not written), the
orientations of its parent and child frames (``PhysicalOffsetFrame`` in ``<frames>``,
body-fixed x-y-z angles) and the functions of the coordinates (``LinearFunction``,
``Constant``, ``SimmSpline``/``NaturalCubicSpline``/``GCVSpline`` as a cubic spline,
``PolynomialFunction``, ``MultiplierFunction``). Geometry, muscles and markers are not read.

The file is untrusted: it is read as text of at most :data:`MAX_BYTES`, a document type
declaration (where entities would be defined) is refused before parsing, and nothing the
file names is opened.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..angles import GROUND, Function, Joint, Model, Turn, frame_orientation
from ..errors import FormatError
from ..validate import regular_file

MAX_BYTES = 64 << 20
_SPLINES = ("SimmSpline", "NaturalCubicSpline", "GCVSpline")
_THREE = ("BallJoint", "GimbalJoint", "FreeJoint")


def _numbers(text, path, what, n=None) -> tuple:
    try:
        v = tuple(float(x) for x in (text or "").split())
    except ValueError:
        raise FormatError(f"{what} is not a list of numbers: {text!r}", file=path,
                          fix="repair the model file") from None
    if n is not None and len(v) != n or not all(np.isfinite(v)):
        raise FormatError(f"{what} should be {n or 'finite'} numbers, got {text!r}", file=path,
                          fix="repair the model file")
    return v


def _function(el, path, where) -> Function:
    """The function element inside a TransformAxis (or a MultiplierFunction)."""
    for f in el:
        tag = f.tag
        if tag == "LinearFunction":
            return Function("linear", _numbers(f.findtext("coefficients"), path,
                                               f"{where}: LinearFunction coefficients", 2))
        if tag == "Constant":
            return Function("constant", _numbers(f.findtext("value"), path,
                                                 f"{where}: Constant value", 1))
        if tag in _SPLINES:
            x = _numbers(f.findtext("x"), path, f"{where}: {tag} x")
            y = _numbers(f.findtext("y"), path, f"{where}: {tag} y")
            if len(x) != len(y) or not x or np.any(np.diff(x) <= 0):
                raise FormatError(f"{where}: {tag} needs as many x as y, x increasing",
                                  file=path, fix="repair the model file")
            return Function("spline", x, y)
        if tag == "PolynomialFunction":
            return Function("polynomial", _numbers(f.findtext("coefficients"), path,
                                                   f"{where}: PolynomialFunction"))
        if tag == "MultiplierFunction":
            inner = f.find("function")
            scale = _numbers(f.findtext("scale"), path, f"{where}: scale", 1)[0]
            g = _function(inner if inner is not None else f, path, where)
            if g.kind == "linear":
                return Function("linear", (g.a[0] * scale, g.a[1] * scale))
            if g.kind == "constant":
                return Function("constant", (g.a[0] * scale,))
            if g.kind == "polynomial":
                return Function("polynomial", tuple(c * scale for c in g.a))
            return Function("spline", g.a, tuple(v * scale for v in g.b))
        if tag in ("function", "FunctionBasedBushingForce"):
            return _function(f, path, where)
    raise FormatError(f"{where}: no function this reader knows",
                      expected="LinearFunction, Constant, SimmSpline, NaturalCubicSpline, "
                               "GCVSpline, PolynomialFunction or MultiplierFunction",
                      file=path, fix="use one of these functions in the joint's transform")


def _body(ref: str) -> str:
    """``/bodyset/femur_r`` or ``femur_r`` -> ``femur_r``; ``/ground`` -> ``ground``."""
    return ref.strip().rstrip("/").split("/")[-1]


def _frame(joint_el, ref, path, name):
    """(body, orientation quaternion) of a joint's parent or child frame socket."""
    ref = (ref or "").strip()
    for f in joint_el.findall("./frames/PhysicalOffsetFrame"):
        if f.get("name") == ref:
            body = _body(f.findtext("socket_parent") or "")
            o = _numbers(f.findtext("orientation") or "0 0 0", path,
                         f"joint {name}: frame {ref} orientation", 3)
            return body, frame_orientation(*o)
    if not ref:
        raise FormatError(f"joint {name} names no parent or child frame", file=path,
                          fix="an OpenSim 4 model names socket_parent_frame and "
                              "socket_child_frame")
    return _body(ref), (1.0, 0.0, 0.0, 0.0)


def _turns(el, kind, name, path) -> tuple:
    coords = [c.get("name") for c in el.findall("./coordinates/Coordinate")]
    if kind == "CustomJoint":
        st = el.find("SpatialTransform")
        if st is None:
            raise FormatError(f"CustomJoint {name} has no SpatialTransform", file=path,
                              fix="repair the model file")
        out = []
        for k in (1, 2, 3):
            ax = st.find(f"./TransformAxis[@name='rotation{k}']")
            if ax is None:
                continue
            axis = _numbers(ax.findtext("axis"), path, f"joint {name} rotation{k} axis", 3)
            if np.linalg.norm(axis) == 0:
                raise FormatError(f"joint {name} rotation{k} has a zero axis", file=path,
                                  fix="repair the model file")
            names = (ax.findtext("coordinates") or "").split()
            fn = _function(ax, path, f"joint {name} rotation{k}")
            if len(names) > 1:
                raise FormatError(f"joint {name} rotation{k} depends on {len(names)} "
                                  "coordinates", expected="one coordinate per rotation",
                                  file=path, fix="joint angles handle one coordinate per axis")
            out.append(Turn(tuple(np.asarray(axis) / np.linalg.norm(axis)),
                            names[0] if names else None, fn))
        return tuple(out)
    unit = Function("linear", (1.0, 0.0))
    axes = {"PinJoint": ((0, 0, 1),), "UniversalJoint": ((1, 0, 0), (0, 1, 0)),
            "WeldJoint": ()}.get(kind, ((1, 0, 0), (0, 1, 0), (0, 0, 1)))
    return tuple(Turn(a, c, unit) for a, c in zip(axes, coords, strict=False))


def read_osim(path) -> Model:
    """The joints of an OpenSim 4 model (module docstring) as an :class:`angles.Model`."""
    path = Path(path)
    if regular_file(path) is None:
        raise FormatError("model file not found", file=path, fix="check the path of --model")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise FormatError(f"the model file is {size / 1e6:.0f} MB", file=path,
                          expected=f"at most {MAX_BYTES >> 20} MB", fix="is this an .osim file?")
    raw = path.read_bytes()
    head = raw[:4096].lower()
    if b"<!doctype" in raw.lower() or b"<!entity" in head:
        raise FormatError("the model declares a document type (entities), which imurig "
                          "does not expand", file=path, fix="remove the <!DOCTYPE ...> block")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as e:
        raise FormatError(f"not valid XML: {e}", file=path, line=e.position[0],
                          fix="fix the XML syntax") from None
    model = root.find("Model") if root.tag == "OpenSimDocument" else root
    if model is None or model.tag != "Model":
        raise FormatError("no <Model> element", file=path, expected="an OpenSim 4 .osim file",
                          fix="give the model file (.osim)")
    js = model.find("./JointSet/objects")
    if js is None:
        raise FormatError("no <JointSet> (an OpenSim 3 model keeps its joints in the bodies)",
                          file=path, expected="an OpenSim 4 model",
                          fix="open and save the model in OpenSim 4 to convert it")
    joints, coords, rot, locked = [], [], set(), set()
    for el in js:
        name = el.get("name") or el.tag
        for c in el.findall("./coordinates/Coordinate"):
            coords.append(c.get("name"))
            if (c.findtext("locked") or "").strip().lower() == "true":
                locked.add(c.get("name"))
        parent, q_PF = _frame(el, el.findtext("socket_parent_frame"), path, name)
        child, q_CM = _frame(el, el.findtext("socket_child_frame"), path, name)
        turns = _turns(el, el.tag, name, path)
        rot.update(t.coordinate for t in turns if t.coordinate)
        joints.append(Joint(name, GROUND if parent == "ground" else parent, child, q_PF, q_CM,
                            turns))
    if not joints:
        raise FormatError("the model has no joints", file=path, fix="give a model with joints")
    # parents before children, as forward kinematics walks them
    order, placed, todo = [], {GROUND}, list(joints)
    while todo:
        ready = [j for j in todo if j.parent in placed]
        if not ready:
            break
        for j in ready:
            order.append(j)
            placed.add(j.child)
        todo = [j for j in todo if j not in ready]
    order += todo
    return Model(model.get("name") or path.stem, tuple(order), tuple(coords), frozenset(rot),
                 frozenset(locked))
