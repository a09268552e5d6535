"""What the viewer page shows, as plain data (``/config.json``), and the files it may load.

:func:`build_scene` reads the files named on the command line with imurig's own readers (for
the joint names, the humanoid map and the facing; the page itself loads the meshes and clips
with three.js' loaders), allows them on a :class:`~imurig.viewer.server.Site` under opaque
URLs and writes the scene description.

Sensors (``recording``): each sensor is drawn on the bone it is assigned to, as a small box
whose orientation is the sensor's *measured* orientation brought into the character's world,
``q_WS(t) = H ⊗ C_WG ⊗ q_GS(t)`` (``C_WG`` the earth frame -> glTF basis change as a
rotation, ``H`` the heading yaw the mapper uses, :func:`imurig.mapping.heading_yaw`). The
mounting ``q_BS`` is never estimated: since the mapper moves the bone by
``Δ_W = q_WS(t) ⊗ q_WS(t0)*``, a box drawn this way rides rigidly on its retargeted bone and
keeps, relative to it, the random orientation it was strapped on with (the seed paper's
Fig. 3). Its position is the middle of the bone (joint to child joint).

Quaternions in the config are glTF/three.js order ``[x, y, z, w]``; rotations are in the glTF
frame (y up), which is also the BVH frame imurig and three.js read BVH files in.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import frames as fr
from .. import quat as Q
from .. import window
from ..errors import FormatError, ImuRigError
from ..mapping import DEFAULT_HEADING
from .ground import clip_ground, ground_info
from .server import Site

GLTF_EXT = (".glb", ".vrm", ".gltf")
ERROR_KEYS = ("rms", "p95", "max")
LAYOUTS = ("side", "overlay")


@dataclass
class SceneOptions:
    """Everything ``imurig view`` / ``imurig render`` pass besides the files."""

    rig: str | None = None            # rig for a CSV animation
    recording: str | None = None      # sensor recording to draw as boxes
    sensor_map: str | None = None     # TOML map for the recording
    frame: str | None = None          # earth frame of the recording, if the file does not say
    heading: str = DEFAULT_HEADING    # as `imurig retarget --heading`
    tpose: str | None = None          # as `imurig retarget --tpose`
    errors: str | None = None         # `imurig evaluate --json` output
    layout: str = "side"
    animation: str | None = None      # glTF animation index or name (default: the last)
    show: dict = field(default_factory=dict)  # grid, skeleton, axes, sensors, ui


def _xyzw(q: np.ndarray, decimals: int = 6) -> list:
    return np.round(Q.to_xyzw(q), decimals).tolist()


def _gltf_json(path: Path) -> dict:
    """The JSON of a .glb/.vrm/.gltf file (only the JSON is decoded: quick), read by the same
    guarded reader as the rig loader."""
    from ..io.gltf_file import read_json

    return read_json(path)[0]


def _gltf_animation_index(path: Path, choice: str | None,
                          g: dict | None = None) -> tuple[int | None, list[str]]:
    g = _gltf_json(path) if g is None else g
    for item in list(g.get("buffers", [])) + list(g.get("images", [])):
        uri = item.get("uri") if isinstance(item, dict) else None
        if uri and not uri.startswith("data:"):
            raise ImuRigError(
                f"{path.name} refers to the external file {uri!r}; the viewer serves "
                "only the files named on the command line", file=path,
                expected="a .glb/.vrm file, or a .gltf with embedded (data:) buffers",
                fix="export the character as glTF binary (.glb)")
    names = [(a.get("name") if isinstance(a, dict) else None) or f"animation_{i}"
             for i, a in enumerate(g.get("animations", []))]
    if not names:
        if choice is not None:
            raise ImuRigError(f"{path.name} has no animations", file=path,
                              fix="drop --animation, or export the file with its clips")
        return None, names
    if choice is None:
        return len(names) - 1, names
    if choice in names:
        return names.index(choice), names
    try:
        k = int(choice)
    except ValueError:
        k = None
    if k is None or not -len(names) <= k < len(names):
        raise ImuRigError(f"no animation {choice!r} in {path.name}", file=path,
                          expected="an index in 0.." + str(len(names) - 1) + " or one of: "
                          + ", ".join(names), fix="pass one of the names or indices listed")
    return k % len(names), names


def _looks_like_recording(path: Path) -> bool:
    for line in path.read_text(encoding="utf-8-sig", errors="replace").splitlines():
        s = line.strip()
        if s and not s.startswith("#"):
            return ".px" not in s
    return False


def _rig_info(sk) -> dict:
    """Joint names (imurig's), glTF node indices, humanoid map and facing of a skeleton."""
    nodes = sk.source.nodes if sk.source.kind == "gltf" else None
    pos = sk.rest_positions()
    height = float(np.ptp(pos @ fr.get(sk.frame).up)) if sk.n_joints > 1 else 1.0
    return {
        "joints": [{"name": n, "node": None if nodes is None else int(nodes[j])}
                   for j, n in enumerate(sk.names)],
        "humanoid": {b: sk.names[j] for b, j in sk.humanoid.items()},
        "facing": np.round(sk.facing(), 6).tolist(),
        "restHeight": height,
    }


def sensor_boxes(rec, sk, heading: str, tpose=None) -> list[dict]:
    """Per sensor on a bone of ``sk``: the bone, the joint to place the box towards and the
    box orientations ``q_WS(t) = H ⊗ C_WG ⊗ q_GS(t)`` (module docstring) as [x, y, z, w]
    (None for a missing sample)."""
    from ..mapping import Heading, heading_yaw, motion_heading

    bones = [rec.bones.get(s) for s in rec.sensors]
    on_rig = [i for i, b in enumerate(bones) if b in sk.humanoid]
    if not on_rig:
        return []
    C = fr.matrix(sk.frame, rec.frame)
    if np.linalg.det(C) < 0:  # a left-handed world: boxes cannot be drawn as rotations in it
        return []
    # the T-pose the way the mapper takes it, so that the boxes ride on the retargeted bones
    q0, _ = window.tpose_reference(rec.q_GS[:, on_rig], rec.valid[:, on_rig], rec.times,
                                   tpose, [rec.sensors[i] for i in on_rig], rec.source)
    on_bones = [bones[i] for i in on_rig]
    # the heading found as retarget finds it (from the motion with "auto"), so that a
    # recording without --heading draws its boxes on the animation retarget made of it
    q_GS, _ = window.fill_missing(rec.q_GS[:, on_rig])
    heading, found = motion_heading(Heading.parse(heading), q_GS, q0, on_bones, rec)
    H, _ = heading_yaw(q0, on_bones, heading, rec.frame, sk.frame, sk.facing(), found)
    c = Q.from_matrix(C)
    q_WS = Q.mul(Q.mul(H, c)[None, None], rec.q_GS)  # (N, S, 4); NaN rows stay NaN
    out = []
    for i in on_rig:
        j = sk.humanoid[bones[i]]
        kids = sk.children(j)
        human = set(sk.humanoid.values())
        tip = next((k for k in kids if k in human), kids[0] if kids else None)
        qs = _xyzw(q_WS[:, i])
        qs = [None if any(map(math.isnan, v)) else v for v in qs]
        out.append({"id": rec.sensors[i], "bone": bones[i], "joint": sk.names[j],
                    "tip": None if tip is None else sk.names[tip], "q": qs})
    return out


def read_errors(path) -> dict[str, dict[str, float]]:
    """Per-bone errors in degrees from ``imurig evaluate --json``: the ``"bones"`` object of
    that file (``{bone: {"rms_deg", "p95_deg", "max_deg", ...}}``), or a plain mapping
    ``{bone: {"rms": deg, "p95": deg, "max": deg}}``. Returns ``{bone: {rms, p95, max}}``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FormatError("error file not found", file=path, fix="check the --errors path") \
            from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg})", file=path, line=e.lineno,
                          fix="pass the output of `imurig evaluate --json`") from None
    except (OSError, UnicodeDecodeError, RecursionError) as e:  # a folder, binary, deep JSON
        raise FormatError(f"cannot read the error file ({type(e).__name__}: "
                          f"{getattr(e, 'strerror', None) or e})", file=path,
                          fix="pass the output of `imurig evaluate --json`") from None
    if isinstance(data, dict):
        for key in ("bones", "per_bone"):
            if isinstance(data.get(key), dict):
                data = data[key]
                break
    schema = ('{"bones": {"rightUpperArm": {"rms_deg": 1.2, "p95_deg": 2.0, "max_deg": 3.1}, '
              '...}} or {"rightUpperArm": {"rms": 1.2, "p95": 2.0, "max": 3.1}, ...}')
    if not isinstance(data, dict) or not data:
        raise FormatError("expected a JSON object mapping bones to errors", file=path,
                          expected=schema, fix="pass the output of `imurig evaluate --json`")

    def number(v, k):
        x = v.get(k, v.get(k + "_deg")) if isinstance(v, dict) else None
        ok = isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
        return float(x) if ok else None

    out = {}
    for bone, v in data.items():
        vals = {k: number(v, k) for k in ERROR_KEYS}
        if None in vals.values():
            raise FormatError(f"bone {bone!r}: expected numbers rms, p95 and max (degrees)",
                              file=path, expected=schema,
                              fix="pass the output of `imurig evaluate --json`")
        out[str(bone)] = vals
    return out


def _model(site: Site, spec: str, opts: SceneOptions, tmp: Path) -> tuple[dict, object]:
    """Allow one FILE on the site; return its config entry and its skeleton."""
    from ..io.gltf import read_gltf_rig
    from ..io.gltf_mesh import load

    path = Path(spec)
    if not path.is_file():
        raise ImuRigError("file not found", file=path, fix="check the path")
    ext = path.suffix.lower()
    entry = {"name": path.name}
    if ext == ".vrma":
        sk = _vrma(site, path, opts, tmp, entry)
    elif ext in GLTF_EXT:
        doc = load(path)  # parsed and checked once, for the clips and the rig
        index, names = _gltf_animation_index(path, opts.animation, doc.gltf)
        sk = _try_rig(lambda: read_gltf_rig(doc))
        entry.update(kind="gltf", url=site.add_file(path), animation=index, clips=names)
        if sk is not None and index is not None:
            entry.update(clip_ground(path, animation=index))
    elif ext == ".bvh":
        from ..io.bvh import read_bvh_skeleton

        sk = read_bvh_skeleton(path)
        entry.update(kind="bvh", url=site.add_file(path), animation=0, clips=["bvh"])
        entry.update(clip_ground(path))
    elif ext == ".csv":
        if _looks_like_recording(path):
            raise ImuRigError(
                f"{path.name} is a sensor recording, not an animation", file=path,
                expected="an animation CSV written by `imurig retarget ... -o anim.csv`",
                fix="retarget it first (imurig retarget REC.csv --rig RIG -o anim.glb) and "
                    "view the result with --recording REC.csv to draw the sensors")
        if not opts.rig:
            raise ImuRigError(f"{path.name} is an animation CSV: it needs the rig it was made "
                              "for", file=path, fix="add --rig RIG (a .glb/.vrm/.bvh file or "
                                                     "a built-in rig a / b)")
        from ..io.csv import read_animation_csv
        from ..rigs import load_rig

        anim = read_animation_csv(path, load_rig(opts.rig, require_humanoid=False))
        glb = tmp / f"{len(list(tmp.iterdir()))}-{path.stem}.glb"
        anim.save(glb)
        doc = load(glb)
        sk = read_gltf_rig(doc)
        entry.update(kind="gltf", url=site.add_bytes(glb.read_bytes(), glb.name),
                     animation=len(_gltf_animation_index(glb, None, doc.gltf)[1]) - 1,
                     clips=["imurig"],
                     rig=Path(str(opts.rig)).name, **ground_info(anim))
    else:
        raise ImuRigError(f"cannot view {path.name}: unknown format {ext!r}", file=path,
                          expected=".glb, .vrm, .gltf, .bvh or an animation .csv (with --rig)",
                          fix="export the character as .glb, or view the BVH")
    if sk is not None:
        entry.update(_rig_info(sk))
    else:
        entry.update(joints=[], humanoid={}, facing=[0.0, 0.0, 1.0], restHeight=None)
    return entry, sk


def _vrma(site: Site, path: Path, opts: SceneOptions, tmp: Path, entry: dict):
    """A VRM Animation: played by three-vrm in the page on ``--rig``'s VRM character, or
    without ``--rig`` on its own skeleton with a capsule body. Fills ``entry``; returns the
    skeleton whose joints the page reports."""
    from dataclasses import replace

    from ..animation import Animation
    from ..io.gltf import read_gltf_rig
    from ..io.gltf_mesh import load
    from ..io.vrm_write import vrm_version
    from ..io.vrma import read_vrma

    if opts.rig is None:
        anim = read_vrma(path)
        sk = anim.skeleton
        body = replace(sk, source=type(sk.source)())  # no file of its own: a capsule body
        anim = Animation(skeleton=body, times=anim.times, local=anim.local,
                         root_translation=anim.root_translation, report=anim.report)
        glb = tmp / f"{len(list(tmp.iterdir()))}-{path.stem}.glb"
        anim.save(glb)
        doc = load(glb)
        entry.update(kind="gltf", url=site.add_bytes(glb.read_bytes(), glb.name),
                     animation=len(doc.items("animations")) - 1, clips=["vrma"],
                     **ground_info(anim))
        return read_gltf_rig(doc)
    rig = Path(str(opts.rig))
    sk = read_gltf_rig(rig) if rig.suffix.lower() == ".vrm" and rig.is_file() else None
    if sk is None or vrm_version(sk) is None:
        raise ImuRigError(f"{path.name} is a VRM Animation: it plays on a VRM character",
                          file=path, expected="--rig a .vrm file (VRM 0.x or 1.0)",
                          fix="give --rig model.vrm, or leave --rig out to see the motion on "
                              "its own skeleton")
    root = int(np.nonzero(sk.parents < 0)[0][0])
    entry.update(kind="vrm", url=site.add_file(rig), vrma=site.add_file(path),
                 vrmaName=path.name, rig=rig.name, animation=0, clips=["vrma"], floor=None,
                 rootJoint=sk.names[root], feet=[], contact=None)
    return sk


def _try_rig(read):
    from ..errors import RigError

    try:
        return read()
    except RigError:
        return None  # a glTF without a skin is still worth looking at; no bones, no sensors


def build_scene(site: Site, files: list[str], opts: SceneOptions) -> dict:
    """Allow ``files`` (one or two) on ``site``, set its ``/config.json`` and return it."""
    if not 1 <= len(files) <= 2:
        raise ImuRigError(f"{len(files)} files given", expected="one or two files",
                          fix="view one character, or two side by side / overlaid")
    if opts.layout not in LAYOUTS:
        raise ImuRigError(f"unknown layout {opts.layout!r}", expected=" or ".join(LAYOUTS),
                          fix="use --layout side or --layout overlay")
    rec = None
    if opts.recording:
        from ..mapping import recording_bones
        from ..recording import read_recording

        auto = (opts.sensor_map or "").strip().lower() == "auto"
        rec = read_recording(opts.recording, frame=opts.frame,
                             sensor_map=None if auto else opts.sensor_map)
        # no map and no sensor named after a segment: the segments found from the motion,
        # as retarget finds them
        rec = rec.with_bones(recording_bones(rec, "auto" if auto else None, opts.tpose)[0])
    models = []
    with tempfile.TemporaryDirectory(prefix="imurig-view-") as tmp:
        for spec in files:
            entry, sk = _model(site, spec, opts, Path(tmp))
            entry["sensors"] = [] if rec is None or sk is None else \
                sensor_boxes(rec, sk, opts.heading, opts.tpose)
            models.append(entry)
    errors = None
    if opts.errors:
        errors = {"bones": read_errors(opts.errors), "model": len(models) - 1,
                  "source": Path(opts.errors).name}
    config = {
        "title": " vs ".join(m["name"] for m in models),
        "models": models,
        "sensorTimes": None if rec is None else
        np.round(rec.times - rec.times[0], 6).tolist(),
        "recording": None if rec is None else Path(opts.recording).name,
        "errors": errors,
        "layout": opts.layout,
        "show": {"grid": True, "skeleton": False, "axes": False, "sensors": True, "ui": True,
                 "follow": True, "contact": True, "path": True, **opts.show},
    }
    site.set_config(config)
    return config
