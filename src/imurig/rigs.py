"""Rigs: the two built-in characters and :func:`load_rig` for files.

The built-in humanoid stands in a T-pose in the glTF frame (y up, faces +z, its left is +x),
meters. Two variants share the geometry but not the bone axes (the seed paper's
"Modeling A" and "Modeling B"):

* ``a``: every joint frame aligned with the world (rest world rotation = identity).
* ``b``: every joint frame has its +y along the bone towards its child and an arbitrary,
  different roll about it, as many DCC exports do; local axes differ from ``a`` everywhere.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from . import quat as Q
from .errors import RigError
from .reports import RigSource
from .skeleton import Skeleton

# joint, parent, rest world position (x left, y up, z forward)
_LAYOUT = (
    ("hips", None, (0.0, 1.00, 0.0)),
    ("spine", "hips", (0.0, 1.10, -0.01)),
    ("chest", "spine", (0.0, 1.24, -0.01)),
    ("upperChest", "chest", (0.0, 1.37, -0.01)),
    ("neck", "upperChest", (0.0, 1.50, 0.0)),
    ("head", "neck", (0.0, 1.60, 0.01)),
    ("leftShoulder", "upperChest", (0.03, 1.45, 0.0)),
    ("leftUpperArm", "leftShoulder", (0.17, 1.45, 0.0)),
    ("leftLowerArm", "leftUpperArm", (0.45, 1.45, 0.0)),
    ("leftHand", "leftLowerArm", (0.71, 1.45, 0.0)),
    ("rightShoulder", "upperChest", (-0.03, 1.45, 0.0)),
    ("rightUpperArm", "rightShoulder", (-0.17, 1.45, 0.0)),
    ("rightLowerArm", "rightUpperArm", (-0.45, 1.45, 0.0)),
    ("rightHand", "rightLowerArm", (-0.71, 1.45, 0.0)),
    ("leftUpperLeg", "hips", (0.09, 0.95, 0.0)),
    ("leftLowerLeg", "leftUpperLeg", (0.09, 0.52, 0.0)),
    ("leftFoot", "leftLowerLeg", (0.09, 0.08, -0.02)),
    ("leftToes", "leftFoot", (0.09, 0.02, 0.12)),
    ("rightUpperLeg", "hips", (-0.09, 0.95, 0.0)),
    ("rightLowerLeg", "rightUpperLeg", (-0.09, 0.52, 0.0)),
    ("rightFoot", "rightLowerLeg", (-0.09, 0.08, -0.02)),
    ("rightToes", "rightFoot", (-0.09, 0.02, 0.12)),
)
_TIPS = {"head": (0.0, 0.22, 0.0), "leftHand": (0.17, 0.0, 0.0),
         "rightHand": (-0.17, 0.0, 0.0), "leftToes": (0.0, 0.0, 0.07),
         "rightToes": (0.0, 0.0, 0.07)}
BUILTIN = {"a": "imurig-modeling-a", "b": "imurig-modeling-b"}


def _bone_axes(names, parents, pos) -> np.ndarray:
    """Variant b: +y along the bone to the first child (or tip), roll = 37° × joint index."""
    J = len(names)
    out = np.empty((J, 4))
    for j in range(J):
        kids = [c for c in range(J) if parents[c] == j]
        d = (pos[kids[0]] - pos[j]) if kids else np.asarray(_TIPS[names[j]])
        q_along = Q.between_vectors(np.array([0.0, 1.0, 0.0]), d)
        roll = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.deg2rad(37.0 * (j + 1)))
        out[j] = Q.mul(q_along, roll)
    return out


def builtin_rig(variant: str = "a") -> Skeleton:
    """The procedural humanoid, ``variant`` ``"a"`` or ``"b"`` (module docstring)."""
    v = variant.lower().removeprefix("builtin:").removeprefix("modeling-")
    if v not in BUILTIN:
        raise RigError(f"no built-in rig {variant!r}", expected="'a' or 'b'",
                       fix="use --rig a, --rig b or a rig file")
    names = [n for n, _, _ in _LAYOUT]
    parents = np.array([-1 if p is None else names.index(p) for _, p, _ in _LAYOUT])
    pos = np.array([p for _, _, p in _LAYOUT])
    J = len(names)
    world = Q.identity(J) if v == "a" else _bone_axes(names, parents, pos)
    parent_world = np.where((parents < 0)[:, None], Q.identity(), world[parents])
    rest_local = Q.mul(Q.conj(parent_world), world)
    delta = pos - np.where((parents < 0)[:, None], 0.0, pos[parents])
    offsets = Q.rotate(Q.conj(parent_world), delta)
    tips = {names.index(n): Q.rotate(Q.conj(world[names.index(n)]), np.array(t))
            for n, t in _TIPS.items()}
    return Skeleton(names=names, parents=parents, rest_local=rest_local, offsets=offsets,
                    frame="gltf", humanoid={n: i for i, n in enumerate(names)},
                    end_sites=tips, name=BUILTIN[v],
                    source=RigSource(kind="builtin", variant=v))


RIG_EXTENSIONS = (".glb", ".gltf", ".vrm", ".vrma", ".bvh")
REST_CHOICES = ("auto", "bind", "node", "zero", "frame0")


def load_rig(spec, *, require_humanoid: bool = True, humanoid_map=None, rest: str = "auto",
             normalise: bool = True) -> Skeleton:
    """A rig from a built-in name (``a``, ``b``) or a file (.glb, .gltf, .vrm, .vrma, .bvh),
    with its humanoid map and its T-pose normalisation (:mod:`imurig.tpose`).

    ``humanoid_map``: a TOML file (``[bones] leftUpperArm = "Arm_L"``) or a dict canonical
    bone -> joint name that overrides the detected map (:func:`apply_humanoid_map`).
    ``rest``: the pose that is normalised into the T-pose. ``"auto"``: a glTF skin's bind pose
    (its inverse bind matrices); a BVH's zero rotation pose, unless that is not upright (a
    Bandai clip lies along +x), then the clip's frame 0. ``"bind"``/``"node"`` (glTF) pick the
    bind or the node pose, ``"zero"``/``"frame0"`` (BVH) the zero pose or frame 0. For BVH the
    skeleton's rest stays the zero pose either way, so exported channels keep the file's
    meaning; frame 0 only becomes the reference that is normalised. ``normalise=False`` skips
    the normalisation (``tpose_correction`` None).

    Raises :class:`RigError` when the rig has no recognisable humanoid (the bones the mapper
    needs) and ``require_humanoid`` is set; the error lists the joints and carries a map file
    that would fix it (``error.map_file``).
    """
    if rest not in REST_CHOICES:
        raise RigError(f"unknown rest pose {rest!r}", expected=", ".join(REST_CHOICES),
                       fix="use --rest auto, or bind/node for glTF, zero/frame0 for BVH")
    sk, reference, ref_name = _read(spec, rest)
    if humanoid_map is not None:
        sk = apply_humanoid_map(sk, humanoid_map)
    if require_humanoid:
        from .humanoid import missing_required
        lack = missing_required(sk.humanoid)
        if lack:
            raise unmappable(sk, lack)
    if normalise and sk.humanoid:
        from .tpose import normalise as tpose_normalise
        sk = tpose_normalise(sk, reference, reference=ref_name)
    return sk


def _read(spec, rest: str):
    """(skeleton, reference pose local rotations or None, its name) for a rig spec."""
    s = str(spec)
    if s.lower().removeprefix("builtin:").removeprefix("modeling-") in BUILTIN:
        return builtin_rig(s), None, "rest"
    path = Path(s)
    if not path.exists():
        raise RigError("rig file not found", file=path,
                       fix="give a .glb/.gltf/.vrm/.bvh file, or 'a' / 'b' for a built-in rig")
    ext = path.suffix.lower()
    if ext in (".glb", ".gltf", ".vrm"):
        from .io.gltf import read_gltf_rig
        if rest in ("zero", "frame0"):
            raise RigError(f"rest={rest!r} is for BVH files", file=path,
                           fix="use bind or node for glTF rigs")
        mode = "node" if rest == "node" else "bind"
        return read_gltf_rig(path, rest=mode), None, mode + " pose"
    if ext == ".vrma":
        from .io.vrma import read_vrma_rig
        return read_vrma_rig(path), None, "node pose"
    if ext == ".bvh":
        return _read_bvh(path, rest)
    raise RigError(f"unknown rig format {ext!r}", file=path,
                   expected=", ".join(RIG_EXTENSIONS),
                   fix="export the character as glTF binary (.glb) or BVH")


def _read_bvh(path: Path, rest: str):
    from .io.bvh import read_bvh, read_bvh_skeleton

    if rest in ("bind", "node"):
        raise RigError(f"rest={rest!r} is for glTF files", file=path,
                       fix="use zero or frame0 for BVH rigs")
    if rest == "zero":
        return read_bvh_skeleton(path), None, "zero pose"
    sk = read_bvh_skeleton(path)
    if rest == "auto" and sk.rest_pose_kind() != "not upright":
        return sk, None, "zero pose"
    anim = read_bvh(path)
    if anim.n_frames == 0:
        if rest == "frame0":
            raise RigError("rest='frame0' needs a motion frame, the file has none", file=path,
                           fix="use rest='zero'")
        return sk, None, "zero pose"
    return anim.skeleton, anim.local[0], "frame 0"


# --------------------------------------------------------------------------------------------
# humanoid map files
# --------------------------------------------------------------------------------------------
def read_humanoid_map(path) -> dict[str, str]:
    """Canonical bone -> joint name from a TOML file with a ``[bones]`` table."""
    import tomllib

    from .validate import regular_file

    path = Path(path)
    regular_file(path)  # a FIFO or a device would never end
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise RigError(f"cannot read the humanoid map: {e.strerror or e}", file=path,
                       fix="check the path of --humanoid-map") from None
    except UnicodeDecodeError as e:
        raise RigError(f"the humanoid map is not UTF-8 text (byte {e.start})", file=path,
                       fix="give a TOML text file (`imurig info RIG --write-humanoid-map F` "
                           "writes a template)") from None
    except tomllib.TOMLDecodeError as e:
        raise RigError(f"the humanoid map is not valid TOML ({e})", file=path,
                       expected='[bones] then lines like leftUpperArm = "Arm_L"',
                       fix="repair the file (`imurig info RIG --write-humanoid-map F` writes "
                           "a template)") from None
    bones = data.get("bones")
    if not isinstance(bones, dict) or not all(isinstance(v, str) for v in bones.values()):
        raise RigError("the humanoid map has no [bones] table of names", file=path,
                       expected='[bones] then lines like leftUpperArm = "Arm_L"',
                       fix="put the bone lines under a [bones] header")
    return dict(bones)


def apply_humanoid_map(sk: Skeleton, humanoid_map) -> Skeleton:
    """``sk`` with the bones of ``humanoid_map`` (TOML path or dict canonical bone -> joint
    name) replacing the detected ones; an empty name removes a bone."""
    from .humanoid import BONES

    where = None
    if not isinstance(humanoid_map, dict):
        where = Path(humanoid_map)
        humanoid_map = read_humanoid_map(where)
    by_lower = {b.lower(): b for b in BONES}
    out = dict(sk.humanoid)
    for bone, joint in humanoid_map.items():
        b = by_lower.get(str(bone).lower())
        if b is None:
            raise RigError(f"the humanoid map names an unknown bone {bone!r}", file=where,
                           expected="one of " + ", ".join(BONES),
                           fix="use the canonical bone names (Unity HumanBodyBones / VRM)")
        if not joint:
            out.pop(b, None)
            continue
        if joint not in sk.names:
            raise RigError(f"the humanoid map gives {b} = {joint!r}, but the rig has no such "
                           "joint", file=where, expected="one of: " + ", ".join(sk.names),
                           fix="copy the joint name exactly as listed")
        out[b] = sk.names.index(joint)
    joints = list(out.values())
    dup = sorted({sk.names[j] for j in joints if joints.count(j) > 1})
    if dup:
        raise RigError("the humanoid map puts several bones on joint(s) " + ", ".join(dup),
                       file=where, fix="give every bone its own joint")
    return replace(sk, humanoid={b: out[b] for b in BONES if b in out})


def humanoid_map_text(sk: Skeleton) -> str:
    """A TOML humanoid map for ``sk``: the bones found filled in, the missing ones as
    commented lines to complete, and the rig's joints listed for reference."""
    from .humanoid import BONES, REQUIRED

    lines = [f"# humanoid map for {sk.name}: canonical bone = joint name",
             f"# pass it with: imurig retarget ... --rig RIG --humanoid-map {sk.name}.toml",
             "# joints of the rig: " + ", ".join(sk.names), "", "[bones]"]
    for b in BONES:
        if b in sk.humanoid:
            lines.append(f'{b} = "{sk.names[sk.humanoid[b]]}"')
        else:
            need = "REQUIRED" if b in REQUIRED else "optional"
            lines.append(f'# {b} = ""  # {need}: fill in a joint name and remove the "#"')
    return "\n".join(lines) + "\n"


def unmappable(sk: Skeleton, missing: list[str]) -> RigError:
    """The error for a rig without the required humanoid bones: lists its joints and carries
    the map file that would fix it (``error.map_file``, TOML text)."""
    src = sk.source.path
    text = humanoid_map_text(sk)
    err = RigError(
        ("no recognisable humanoid" if not sk.humanoid else "humanoid incomplete")
        + ": required bone(s) " + ", ".join(missing) + f" not found among the rig's "
        f"{sk.n_joints} joints: " + ", ".join(sk.names),
        file=src,
        expected="joint names of a known scheme (Mixamo, VRM, CMU, Unreal, Daz, ...) or a "
                 "humanoid map",
        fix=f"write a humanoid map (`imurig info {src or sk.name} --write-humanoid-map "
            f"{sk.name}.toml` writes this one) and pass --humanoid-map {sk.name}.toml:\n"
            + "\n".join("    " + ln for ln in text.splitlines()))
    err.map_file = text
    return err
