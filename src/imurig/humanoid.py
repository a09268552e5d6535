"""Canonical humanoid bones and automatic detection of a rig's humanoid map.

Bone names follow Unity ``HumanBodyBones`` / VRM spelling (``hips``, ``leftUpperArm``...);
:data:`BONES` lists them parents first, :data:`PARENT` is the canonical hierarchy and
:data:`REQUIRED` the bones the mapper cannot do without.

:func:`detect` maps canonical bone -> index into a rig's joint names. It is data-driven: every
naming scheme (Mixamo, CMU, Daz, Unreal, ...) is a pair of tables from a *normalised key* to a
bone, and one matcher tries them all and keeps the scheme that finds the most required bones.

Normalising a joint name (:func:`_parse`):

* drop namespaces and paths (``mixamorig:``, ``Armature|``, ``anything:``), a ``#12``
  de-duplication suffix and the prefixes ``mixamorig_``, ``Bip01 ``, ``ValveBiped.``,
  ``m_avg_``;
* find the side: a separate token ``L``/``R``/``Left``/``Right`` anywhere (``UpperArm_L``,
  ``L_Hip``, ``clavicle_l``, ``Foot.L``, ``arm_joint_L_1``), a ``Left``/``Right`` prefix or
  suffix (``LeftArm``, ``HandLeft``) or Daz's one-letter prefix before a capital (``lShldr``);
* lowercase and drop separators: ``UpperArm_L`` -> side ``left``, key ``upperarm``.

A name yields several (side, key) readings, unsided first; each scheme takes the first reading
its tables know. Sided table values are templates (``"UpperArm"`` -> ``leftUpperArm``); a
``None`` value marks a joint the scheme knows but does not map (CMU's ``LHipJoint``). A
:class:`_Chain` value maps joints whose key differs only by digits, in hierarchy order, onto a
run of bones (Unreal ``spine_01..05``, Khronos ``arm_joint_L_1..3``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from .errors import RigError

__all__ = [
    "BONES", "PARENT", "REQUIRED", "SCHEMES", "SEGMENT_NAMES", "SIDED_SEGMENT_NAMES",
    "bone_of", "canonical_parent", "detect", "detect_scheme",
    "missing_required", "from_vrm0", "from_vrm1",
]

# --------------------------------------------------------------------------------------------
# canonical skeleton

#: Canonical bones, parents before children.
BONES: tuple[str, ...] = (
    "hips", "spine", "chest", "upperChest", "neck", "head",
    "leftShoulder", "leftUpperArm", "leftLowerArm", "leftHand",
    "rightShoulder", "rightUpperArm", "rightLowerArm", "rightHand",
    "leftUpperLeg", "leftLowerLeg", "leftFoot", "leftToes",
    "rightUpperLeg", "rightLowerLeg", "rightFoot", "rightToes",
)

_CENTER_PARENT = {"hips": None, "spine": "hips", "chest": "spine", "upperChest": "chest",
                  "neck": "upperChest", "head": "neck"}
_SIDED_PARENT = {"Shoulder": "upperChest", "UpperArm": "Shoulder", "LowerArm": "UpperArm",
                 "Hand": "LowerArm", "UpperLeg": "hips", "LowerLeg": "UpperLeg",
                 "Foot": "LowerLeg", "Toes": "Foot"}
_SIDES = ("left", "right")


def _sided_parent(side: str, p: str) -> str:
    return side + p if p in _SIDED_PARENT else p


#: Canonical hierarchy: bone -> parent bone (``None`` for ``hips``).
PARENT: dict[str, str | None] = {
    **_CENTER_PARENT,
    **{s + b: _sided_parent(s, p) for s in _SIDES for b, p in _SIDED_PARENT.items()},
}
PARENT = {b: PARENT[b] for b in BONES}

#: The bones a rig must have for the mapper to use it, in :data:`BONES` order.
REQUIRED: tuple[str, ...] = tuple(
    b for b in BONES
    if b in ("hips", "spine", "head")
    or b.removeprefix("left").removeprefix("right") in
    ("UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot"))

_TORSO = frozenset({"hips", "spine", "chest", "upperChest"})


def _ancestors(bone: str) -> tuple[str, ...]:
    out = []
    p = PARENT[bone]
    while p is not None:
        out.append(p)
        p = PARENT[p]
    return tuple(out)


_ANCESTORS = {b: _ancestors(b) for b in BONES}
_REQUIRED_ANCESTORS = {b: tuple(a for a in _ANCESTORS[b] if a in REQUIRED) for b in BONES}
_CHILDREN = {b: tuple(c for c in BONES if PARENT[c] == b) for b in BONES}


def canonical_parent(bone: str, present) -> str | None:
    """Nearest ancestor of ``bone`` in the canonical hierarchy that is in ``present``.

    ``present`` is any container of canonical bone names (a set, or a mapping such as the
    result of :func:`detect`). Returns ``None`` when no ancestor is present (always for
    ``hips``). Raises ``KeyError`` for a name that is not a canonical bone.
    """
    if bone not in PARENT:
        raise KeyError(f"{bone!r} is not a canonical humanoid bone; expected one of {BONES}")
    for a in _ANCESTORS[bone]:
        if a in present:
            return a
    return None


def missing_required(mapping) -> list[str]:
    """The :data:`REQUIRED` bones absent from ``mapping`` (bone -> index), in BONES order."""
    return [b for b in REQUIRED if b not in mapping]


# --------------------------------------------------------------------------------------------
# naming schemes (data)


@dataclass(frozen=True)
class _Chain:
    """Joints whose key differs only by digits, ordered root to tip, onto ``bones`` in order.

    With ``spread`` and more joints than bones, the bones go to the first joint, the last
    joint and evenly in between (a 5-joint spine -> joints 1, 3, 5); otherwise the first
    ``len(bones)`` joints are used.
    """

    bones: tuple[str, ...]
    spread: bool = False


@dataclass(frozen=True)
class _Scheme:
    """A naming scheme: unsided key -> bone, and sided key -> bone template (no side)."""

    name: str
    center: Mapping[str, str | None | _Chain]
    sided: Mapping[str, str | None | _Chain]


_LIMB = {"shoulder": "Shoulder", "upperarm": "UpperArm", "lowerarm": "LowerArm",
         "hand": "Hand", "upperleg": "UpperLeg", "lowerleg": "LowerLeg", "foot": "Foot",
         "toes": "Toes"}
_MIXAMO_LIMB = {"shoulder": "Shoulder", "arm": "UpperArm", "forearm": "LowerArm",
                "hand": "Hand", "upleg": "UpperLeg", "leg": "LowerLeg", "foot": "Foot",
                "toebase": "Toes"}

#: The one table of segment names, normalised (lowercase, no separators, no side): unsided
#: word -> bone, read by :func:`bone_of` for sensor ids, column labels and map entries, and
#: the rig detector's last-resort ``generic`` scheme (less :data:`_RIG_AMBIGUOUS`). Common
#: words, anatomy (femur, tibia, humerus...), Xsens MVN (T8, L5), OpenSim (calcn, torso),
#: Unreal (thigh, calf, clavicle), SMPL (hip, knee, ankle, collar, elbow, wrist for the
#: segment below the joint), Mixamo (UpLeg, Leg, Arm, ForeArm) and Unity (canonical).
SEGMENT_NAMES: dict[str, str | None] = {
    "hips": "hips", "hip": "hips", "pelvis": "hips", "waist": "hips", "root": "hips",
    "spine": "spine", "abdomen": "spine", "l5": "spine", "lowerback": "spine",
    "chest": "chest", "torso": "chest", "trunk": "chest", "t12": "chest",
    "upperchest": "upperChest", "t8": "upperChest", "sternum": "upperChest",
    "thorax": "upperChest", "l3": None,
    "neck": "neck", "head": "head", "skull": "head",
}
#: Sided words -> bone template (``"UpperArm"`` + side -> ``leftUpperArm``).
SIDED_SEGMENT_NAMES: dict[str, str | None] = {
    "shoulder": "Shoulder", "clavicle": "Shoulder", "collar": "Shoulder",
    "scapula": "Shoulder",
    "upperarm": "UpperArm", "arm": "UpperArm", "humerus": "UpperArm",
    "lowerarm": "LowerArm", "forearm": "LowerArm", "radius": "LowerArm", "ulna": "LowerArm",
    "elbow": "LowerArm",
    "hand": "Hand", "wrist": "Hand",
    "upperleg": "UpperLeg", "thigh": "UpperLeg", "upleg": "UpperLeg", "femur": "UpperLeg",
    "hip": "UpperLeg",
    "lowerleg": "LowerLeg", "shank": "LowerLeg", "shin": "LowerLeg", "tibia": "LowerLeg",
    "calf": "LowerLeg", "leg": "LowerLeg", "knee": "LowerLeg",
    "foot": "Foot", "ankle": "Foot", "calcn": "Foot",
    "toes": "Toes", "toe": "Toes", "toebase": "Toes", "ball": "Toes",
}
#: Words that some rig schemes use for another bone than the table's (Mixamo's "Arm" is the
#: upper arm, CMU-3dsMax's "Shoulder" too; Unreal's "root" is above the pelvis): the rig
#: detector's generic scheme leaves them to the schemes that know them.
_RIG_AMBIGUOUS = frozenset({"waist", "root", "torso", "trunk", "t12", "t8", "sternum",
                            "thorax", "l5", "l3", "lowerback", "skull", "shoulder", "scapula",
                            "arm", "humerus", "radius", "ulna", "femur", "hip", "shank",
                            "tibia", "leg", "calcn"})


_K_TORSO = _Chain(("hips", "spine", "chest"))
_K_NECK = _Chain(("neck", "head"))
_K_ARM = _Chain(("UpperArm", "LowerArm", "Hand"))
_K_LEG = _Chain(("UpperLeg", "LowerLeg", "Foot", "Toes"))

# Order matters only to break exact ties (same required, same total, same names recognised).
_SCHEME_LIST: tuple[_Scheme, ...] = (
    # imurig's built-in rigs and VRM exports: the canonical names themselves, any case, with
    # the side spelled any supported way (leftUpperArm, UpperArm.L, upperarm_l).
    _Scheme("canonical",
            {"hips": "hips", "spine": "spine", "chest": "chest", "upperchest": "upperChest",
             "neck": "neck", "head": "head"},
            _LIMB),
    # VRoid Studio exports (J_Bip_C_Hips, J_Bip_L_UpperArm).
    _Scheme("vroid",
            {"jbipchips": "hips", "jbipcspine": "spine", "jbipcchest": "chest",
             "jbipcupperchest": "upperChest", "jbipcneck": "neck", "jbipchead": "head"},
            {"jbip" + k.replace("toes", "toebase"): v for k, v in _LIMB.items()}),
    # Mixamo (mixamorig:, mixamorig1:, mixamorig_ prefixes are dropped by the parser) and
    # Ready Player Me, which uses the Mixamo names without prefix: the two cannot be told
    # apart and both report "mixamo".
    _Scheme("mixamo",
            {"hips": "hips", "spine": "spine", "spine1": "chest", "spine2": "upperChest",
             "neck": "neck", "head": "head", "headtopend": None},
            {**_MIXAMO_LIMB, "toeend": None, "eye": None}),
    # CMU in the MotionBuilder-friendly cgspeed release. LHipJoint/RHipJoint sit between
    # Hips and the thighs and are not mapped; of Neck and Neck1 the one nearer the root wins.
    _Scheme("cmu",
            {"hips": "hips", "lowerback": "spine", "spine": "chest", "spine1": "upperChest",
             "neck": "neck", "neck1": "neck", "head": "head"},
            {**_MIXAMO_LIMB, "hipjoint": None, "fingerbase": None, "fingers": None,
             "thumb": None, "handindex1": None}),
    # CMU in the 3dsMax-friendly release: LeftCollar is the clavicle, LeftShoulder the upper
    # arm, LeftWrist the hand (lhand below it is the finger base).
    _Scheme("cmu-3dsmax",
            {"hips": "hips", "lowerback": "spine", "chest": "chest", "chest2": "upperChest",
             "lowerneck": "neck", "neck": "neck", "head": "head"},
            {"collar": "Shoulder", "shoulder": "UpperArm", "elbow": "LowerArm",
             "wrist": "Hand", "hand": None, "hip": "UpperLeg", "knee": "LowerLeg",
             "ankle": "Foot", "toe": "Toes", "hipjoint": None, "fingers": None,
             "thumb": None}),
    # Bandai Namco Research Motiondataset: canonical names with _L/_R under a joint_Root.
    _Scheme("bandai",
            {"jointroot": None, "hips": "hips", "spine": "spine", "chest": "chest",
             "neck": "neck", "head": "head"},
            _LIMB),
    # Daz/Poser BVH (hip, abdomen, chest, lCollar, lShldr...) and Genesis 3/8 (abdomenLower,
    # chestUpper, lShldrBend, lThighBend...). Buttocks and twist bones are not mapped.
    _Scheme("daz",
            {"hip": "hips", "pelvis": None, "abdomen": "spine", "abdomenlower": "spine",
             "abdomenupper": None, "abdomen2": None, "chest": "chest", "chestlower": "chest",
             "chestupper": "upperChest", "neck": "neck", "necklower": "neck",
             "neckupper": "neck", "head": "head"},
            {"collar": "Shoulder", "shldr": "UpperArm", "shldrbend": "UpperArm",
             "shldrtwist": None, "forearm": "LowerArm", "forearmbend": "LowerArm",
             "forearmtwist": None, "hand": "Hand", "buttock": None, "thigh": "UpperLeg",
             "thighbend": "UpperLeg", "thightwist": None, "shin": "LowerLeg", "foot": "Foot",
             "toe": "Toes", "metatarsals": None, "eye": None}),
    # Xsens MVN segments. Of the four spine segments L5 -> spine, T12 -> chest, T8 (where the
    # shoulders attach and the sternum sensor sits) -> upperChest; L3 is not mapped.
    _Scheme("xsens-mvn",
            {"pelvis": "hips", "l5": "spine", "l3": None, "t12": "chest", "t8": "upperChest",
             "neck": "neck", "head": "head"},
            {"shoulder": "Shoulder", "upperarm": "UpperArm", "forearm": "LowerArm",
             "hand": "Hand", "upperleg": "UpperLeg", "lowerleg": "LowerLeg", "foot": "Foot",
             "toe": "Toes"}),
    # Unreal mannequin, UE4 (spine_01..03) and UE5 (spine_01..05, spread so that the
    # clavicles' parent is upperChest); twist and IK bones are not mapped.
    _Scheme("unreal",
            {"root": None, "pelvis": "hips",
             "spine": _Chain(("spine", "chest", "upperChest"), spread=True),
             "neck": "neck", "neck01": "neck", "neck02": "neck", "head": "head"},
            {"clavicle": "Shoulder", "upperarm": "UpperArm", "lowerarm": "LowerArm",
             "hand": "Hand", "thigh": "UpperLeg", "calf": "LowerLeg", "foot": "Foot",
             "ball": "Toes"}),
    # OpenSim (gait2392, Rajagopal, full-body variants). The single torso body is the spine;
    # these models have no head body, so head is found only where a model has one. Of ulna
    # and radius (radius is the child), the ulna wins; talus/calcn: calcn is the foot.
    _Scheme("opensim",
            {"ground": None, "pelvis": "hips", "sacrum": None, "torso": "spine",
             "neck": "neck", "head": "head", "skull": "head"},
            {"femur": "UpperLeg", "tibia": "LowerLeg", "patella": None, "talus": None,
             "calcn": "Foot", "toes": "Toes", "clavicle": "Shoulder", "scapula": None,
             "humerus": "UpperArm", "ulna": "LowerArm", "radius": "LowerArm",
             "hand": "Hand"}),
    # SMPL / SMPL-H / SMPL-X (Pelvis, L_Hip ... or pelvis, left_hip ...; m_avg_ prefix
    # dropped). SMPL's "foot" is the toe joint and its "hand" the knuckles.
    _Scheme("smpl",
            {"pelvis": "hips", "spine1": "spine", "spine2": "chest", "spine3": "upperChest",
             "neck": "neck", "head": "head", "jaw": None},
            {"collar": "Shoulder", "shoulder": "UpperArm", "elbow": "LowerArm",
             "wrist": "Hand", "hand": None, "hip": "UpperLeg", "knee": "LowerLeg",
             "ankle": "Foot", "foot": "Toes", "eye": None}),
    # Quaternius RobotExpressive. Guess from the structure: the legs hang off "Body", so Body
    # is the hips and the bone named "Hips" (child of Body, parent of Abdomen) is the spine.
    # There is no hand bone: three palm bones start at the wrist; the middle one (Palm2) is
    # taken as the hand. The feet are IK-driven children of the root "Bone", not of the
    # shins (accepted as detached, see detect).
    _Scheme("quaternius",
            {"bone": None, "body": "hips", "hips": "spine", "abdomen": "chest",
             "torso": "upperChest", "neck": "neck", "head": "head"},
            {"shoulder": "Shoulder", "upperarm": "UpperArm", "lowerarm": "LowerArm",
             "palm2": "Hand", "hand": "Hand", "palm1": None, "palm3": None,
             "upperleg": "UpperLeg", "lowerleg": "LowerLeg", "foot": "Foot",
             "poletarget": None}),
    # Khronos sample figures (RiggedFigure, CesiumMan). Guess from the structure and the rest
    # positions: torso_joint_1 carries the legs (hips), _2 is the spine, _3 carries neck and
    # arms (chest); neck_joint_1/_2 are neck and head; each arm is a 3-joint chain from the
    # shoulder joint (upper arm, forearm, hand; no clavicle) and each leg hip, knee, ankle,
    # toe. Chains go by hierarchy, not by number: CesiumMan numbers its left arm 4, 3, 2.
    _Scheme("khronos",
            {"torsojoint": _K_TORSO, "skeletontorsojoint": _K_TORSO,
             "neckjoint": _K_NECK, "skeletonneckjoint": _K_NECK},
            {"armjoint": _K_ARM, "skeletonarmjoint": _K_ARM,
             "legjoint": _K_LEG, "skeletonlegjoint": _K_LEG}),
    # 3ds Max Biped (Bip01 Pelvis, Bip01 L UpperArm; the Bip01 prefix is dropped).
    _Scheme("biped",
            {"bip01": None, "pelvis": "hips",
             "spine": _Chain(("spine", "chest", "upperChest"), spread=True),
             "neck": "neck", "neck1": "neck", "head": "head"},
            {"clavicle": "Shoulder", "upperarm": "UpperArm", "forearm": "LowerArm",
             "hand": "Hand", "thigh": "UpperLeg", "calf": "LowerLeg", "foot": "Foot",
             "toe0": "Toes", "toe": "Toes"}),
    # Last resort: the segment-name table below, without the words that rig schemes use
    # for different bones ("shoulder", "arm", "leg", "root", ...).
    _Scheme("generic",
            {k: v for k, v in SEGMENT_NAMES.items() if k not in _RIG_AMBIGUOUS},
            {k: v for k, v in SIDED_SEGMENT_NAMES.items() if k not in _RIG_AMBIGUOUS}),
)

_BY_NAME = {s.name: s for s in _SCHEME_LIST}

#: Names of the naming schemes :func:`detect` tries, in tie-break order.
SCHEMES: tuple[str, ...] = tuple(_BY_NAME)

# --------------------------------------------------------------------------------------------
# name parsing

_NAMESPACE = re.compile(r"^.*[:|]")
_DEDUP = re.compile(r"#\d+$")  # "Hips#12": a reader's suffix making duplicate names unique
_PREFIX = re.compile(r"^(?:mixamorig\d*[_\s]+|valvebiped[._]|bip\d+[_\s]+|[mf]_avg_)",
                     re.IGNORECASE)
_SEPARATORS = re.compile(r"[\s_.\-]+")
_DIGITS = re.compile(r"\d+")
_SIDE_WORDS = {"l": "left", "left": "left", "r": "right", "right": "right"}


def _parse(name) -> tuple[tuple[str | None, str], ...]:
    """Readings (side or None, key) of a joint name, the unsided reading first."""
    base = _NAMESPACE.sub("", _DEDUP.sub("", str(name or "")))
    while True:
        stripped = _PREFIX.sub("", base, count=1)
        if stripped == base or not stripped:
            break
        base = stripped
    tokens = [t for t in _SEPARATORS.split(base) if t]
    if not tokens:
        return ()
    compact = "".join(tokens)
    low = compact.lower()
    out: list[tuple[str | None, str]] = [(None, low)]
    sided = [i for i, t in enumerate(tokens) if t.lower() in _SIDE_WORDS]
    if len(sided) == 1 and len(tokens) > 1:
        i = sided[0]
        out.append((_SIDE_WORDS[tokens[i].lower()],
                    "".join(tokens[:i] + tokens[i + 1:]).lower()))
    for word in _SIDES:
        if low.startswith(word) and len(low) > len(word):
            out.append((word, low[len(word):]))
        if low.endswith(word) and len(low) > len(word):
            out.append((word, low[:-len(word)]))
    # Daz-style one-letter prefix: lShldr, RHipJoint, or an all-lowercase name (rshin)
    if len(compact) > 1 and compact[0] in "lLrR" and (compact[1].isupper() or compact.islower()):
        out.append((_SIDE_WORDS[compact[0].lower()], low[1:]))
    return tuple(dict.fromkeys(r for r in out if r[1]))


_SENSOR_WORD = re.compile(r"(?:^|[\s_.\-])(?:imu|sensor|tracker)\d*$", re.IGNORECASE)
_CANONICAL = {b.lower(): b for b in BONES}


def bone_of(name) -> str | None:
    """The canonical bone a sensor id, column label or map entry names, or None.

    Case and separators are ignored, the side may be any prefix or suffix :func:`_parse`
    knows (``L_``, ``left``, ``_r``, ``.R``, ``Right``), a trailing ``imu``/``sensor`` word
    is dropped (OpenSense's ``femur_r_imu``), and the words are those of
    :data:`SEGMENT_NAMES` and :data:`SIDED_SEGMENT_NAMES`: ``pelvis`` -> ``hips``,
    ``RightArm`` -> ``rightUpperArm``, ``right_forearm`` -> ``rightLowerArm``, ``T8`` ->
    ``upperChest``, ``calcn_l`` -> ``leftFoot``. A word the table marks None (Xsens ``L3``)
    and an id that names no segment (``00B42268``) give None."""
    text = _SENSOR_WORD.sub("", str(name or "").strip())
    readings = _parse(text)
    if readings and readings[0][1] in _CANONICAL:
        return _CANONICAL[readings[0][1]]
    for side, key in readings:
        if side is None:
            if key in SEGMENT_NAMES:
                return SEGMENT_NAMES[key]
        elif key in SIDED_SEGMENT_NAMES:
            t = SIDED_SEGMENT_NAMES[key]
            return None if t is None else side + t
    return None


def _lookup(scheme: _Scheme, readings):
    """First (side, value) a scheme knows among the readings; value may be None or a chain."""
    for side, key in readings:
        table = scheme.center if side is None else scheme.sided
        if key in table:
            return True, side, table[key]
        bare = _DIGITS.sub("", key)
        if bare != key and isinstance(table.get(bare), _Chain):
            return True, side, table[bare]
    return False, None, None


def _bone(side: str | None, template: str) -> str:
    return template if side is None else side + template


# --------------------------------------------------------------------------------------------
# hierarchy helpers


class _Tree:
    """Parent indices (negative or None = root) with depth and ancestor queries."""

    def __init__(self, parents, n: int):
        if len(parents) != n:
            raise ValueError(f"parents has {len(parents)} entries for {n} joint names")
        par = []
        for p in parents:
            p = -1 if p is None else int(p)
            par.append(p if 0 <= p < n else -1)
        self.parents = par
        depth = [-1] * n
        for j in range(n):
            path = []
            k = j
            while k >= 0 and depth[k] < 0 and len(path) <= n:
                path.append(k)
                k = par[k]
            d = depth[k] if k >= 0 and depth[k] >= 0 else -1
            for k in reversed(path):
                d += 1
                depth[k] = d
        self.depth = depth

    def up(self, j: int):
        """Proper ancestors of ``j``, nearest first."""
        k = self.parents[j]
        steps = 0
        while k >= 0 and steps < len(self.parents):
            yield k
            k = self.parents[k]
            steps += 1

    def descends(self, j: int, a: int) -> bool:
        return any(k == a for k in self.up(j))


# --------------------------------------------------------------------------------------------
# the matcher


def _candidates(scheme: _Scheme, readings, order) -> tuple[dict[str, list[int]], int]:
    """Bone -> candidate joints (in ``order``), and the number of names the scheme knows."""
    cands: dict[str, list[int]] = {}
    chains: dict[tuple[str | None, _Chain], list[int]] = {}
    known = 0
    for j in order:
        hit, side, value = _lookup(scheme, readings[j])
        if not hit:
            continue
        known += 1
        if isinstance(value, _Chain):
            chains.setdefault((side, value), []).append(j)
        elif value is not None:
            cands.setdefault(_bone(side, value), []).append(j)
    for (side, chain), joints in chains.items():
        n, m = len(joints), len(chain.bones)
        if chain.spread and n > m > 1:
            picks = [joints[int(i * (n - 1) / (m - 1) + 0.5)] for i in range(m)]
        else:
            picks = joints[:m]
        for template, j in zip(chain.bones, picks, strict=False):
            cands.setdefault(_bone(side, template), []).append(j)
    rank = {j: i for i, j in enumerate(order)}
    for joints in cands.values():
        joints.sort(key=rank.__getitem__)
    return cands, known


def _resolve(cands: dict[str, list[int]], tree: _Tree | None) -> dict[str, int]:
    """Pick one joint per bone, top-down, rejecting picks that contradict the hierarchy."""
    out: dict[str, int] = {}
    owner: dict[int, str] = {}
    for b in BONES:
        pick = None
        detached = None
        for j in cands.get(b, ()):
            if j in owner:
                continue
            if tree is None or not out:
                pick = j
                break
            anc = next((k for k in tree.up(j) if k in owner), None)
            if anc is None:
                # no mapped ancestor (an IK-driven foot under the armature root): a fallback,
                # unless it sits above bones already mapped
                if detached is None and not any(tree.descends(k, j) for k in owner):
                    detached = j
                continue
            a = owner[anc]
            if not (a in _ANCESTORS[b] or (a in _TORSO and b not in _TORSO)):
                continue
            if all(tree.descends(j, out[x]) for x in _REQUIRED_ANCESTORS[b] if x in out):
                pick = j
                break
        if pick is None:
            pick = detached
        if pick is not None:
            out[b] = pick
            owner[pick] = b
    return out


def _fill(out: dict[str, int], tree: _Tree) -> dict[str, int]:
    """Fill missing bones from the structure alone, where only one joint can be meant."""
    owner = {j: b for b, j in out.items()}
    n = len(tree.parents)
    children: list[list[int]] = [[] for _ in range(n)]
    for j, p in enumerate(tree.parents):
        if p >= 0:
            children[p].append(j)

    def take(b: str, j: int) -> None:
        out[b] = j
        owner[j] = b

    changed = True
    while changed:
        changed = False
        if "hips" not in out and "leftUpperLeg" in out and "rightUpperLeg" in out:
            # the lowest common ancestor of both thighs (and the spine, if known)
            common = None
            for b in ("leftUpperLeg", "rightUpperLeg", "spine"):
                if b in out:
                    chain = [out[b], *tree.up(out[b])]
                    common = chain if common is None else [k for k in common if k in chain]
            lca = next((k for k in common or () if k not in owner), None)
            if lca is not None and common and common[0] == lca:
                take("hips", lca)
                changed = True
        for b in BONES:
            if b in out or b == "hips":
                continue
            p = canonical_parent(b, out)
            if p is None:
                continue
            kids = [c for c in _CHILDREN[b] if c in out]
            if kids:
                # exactly one unmapped joint between the parent's joint and a child's
                path = []
                for k in tree.up(out[kids[0]]):
                    if k == out[p]:
                        break
                    path.append(k)
                else:
                    continue
                if len(path) == 1 and path[0] not in owner:
                    take(b, path[0])
                    changed = True
            elif b in REQUIRED and PARENT[b] == p:
                # a required end bone (head, hand, foot): the parent's only child joint
                only = children[out[p]]
                if len(only) == 1 and only[0] not in owner:
                    take(b, only[0])
                    changed = True
    return out


def _ordered(mapping: dict[str, int]) -> dict[str, int]:
    return {b: mapping[b] for b in BONES if b in mapping}


def _match(names: Sequence[str], parents, scheme: str | None) -> tuple[str, dict[str, int]]:
    names = list(names)
    tree = None if parents is None else _Tree(list(parents), len(names))
    readings = [_parse(n) for n in names]
    if tree is None:
        order = list(range(len(names)))
    else:
        order = sorted(range(len(names)), key=lambda j: (tree.depth[j], j))
    if scheme is not None and scheme not in _BY_NAME:
        raise ValueError(f"unknown humanoid naming scheme {scheme!r}; expected one of {SCHEMES}")
    best = None
    for rank, s in enumerate(_SCHEME_LIST):
        if scheme is not None and s.name != scheme:
            continue
        cands, known = _candidates(s, readings, order)
        mapping = _resolve(cands, tree)
        score = (len(REQUIRED) - len(missing_required(mapping)), len(mapping), known, -rank)
        if best is None or score > best[0]:
            best = (score, s.name, mapping)
    _, name, mapping = best
    if not mapping and scheme is None:
        name = "unknown"
    if tree is not None:
        mapping = _fill(mapping, tree)
    return name, _ordered(mapping)


def detect(names: Sequence[str], parents: Sequence[int] | None = None, *,
           scheme: str | None = None) -> dict[str, int]:
    """Map canonical bone -> index into ``names`` from a rig's joint names.

    ``names`` (J,) joint names; ``parents`` (J,) optional parent index per joint (negative or
    None for roots), any order. Every scheme of :data:`SCHEMES` is tried (or only ``scheme``)
    and the one finding the most :data:`REQUIRED` bones is kept (ties: more bones, then more
    names recognised, then :data:`SCHEMES` order). When several joints match one bone, the
    one nearest the root wins (without ``parents``: the first in ``names``).

    With ``parents``, a match is rejected when it contradicts the hierarchy: its nearest
    mapped ancestor must be a canonical ancestor (or, for a limb or neck, any torso bone), and
    it must descend from every mapped required ancestor (a ``leftLowerArm`` not below
    ``leftUpperArm`` is dropped). A joint with no mapped ancestor at all (an IK-driven foot
    under the armature root) is accepted only when nothing better matches. Gaps are then
    filled from the structure alone where only one joint can be meant: the hips as the
    common ancestor of both thighs, a bone that is the single joint between its mapped
    parent and child, a required end bone that is its mapped parent's only child.

    Returns only the bones found, in :data:`BONES` order; check :func:`missing_required`.
    Deterministic; linear in the number of joints per scheme.
    """
    return _match(names, parents, scheme)[1]


def detect_scheme(names: Sequence[str], parents: Sequence[int] | None = None) -> str:
    """Name of the scheme :func:`detect` chooses for these joint names (one of
    :data:`SCHEMES`), or ``"unknown"`` when no scheme recognises any bone."""
    return _match(names, parents, None)[0]


# --------------------------------------------------------------------------------------------
# VRM

_LOWER_BONES = {b.lower(): b for b in BONES}


def _node_index(node, n_nodes: int | None) -> int | None:
    if isinstance(node, bool) or not isinstance(node, int) or node < 0:
        return None
    if n_nodes is not None and node >= n_nodes:
        return None
    return node


def _unwrap(ext, container_type, what: str):
    """Accept the extension dict, its ``humanoid`` dict or the ``humanBones`` value itself."""
    value = ext
    for key in ("humanoid", "humanBones"):
        if isinstance(value, Mapping) and key in value:
            value = value[key]
    if not isinstance(value, container_type):
        raise RigError(f"malformed {what} humanoid extension: humanBones is "
                       f"{type(value).__name__}",
                       expected=f"humanBones as a {container_type.__name__}",
                       fix="check the file's VRM extension, or let imurig detect bones by name")
    return value


def from_vrm0(humanoid_ext, node_names: Sequence[str] | None = None) -> dict[str, int]:
    """Canonical bone -> glTF NODE index from a VRM 0.x humanoid.

    ``humanoid_ext`` is ``extensions["VRM"]``, its ``["humanoid"]`` or its
    ``["humanoid"]["humanBones"]``: a list of ``{"bone": name, "node": index}``. VRM 0.x bone
    names are the canonical spelling. Bones outside :data:`BONES` (fingers, eyes, jaw) and
    entries with no valid node (negative, or beyond ``node_names`` when given) are skipped;
    the first entry of a bone wins. The caller converts node indices to joint indices.
    """
    bones = _unwrap(humanoid_ext, list, "VRM 0.x")
    n = None if node_names is None else len(node_names)
    out: dict[str, int] = {}
    for entry in bones:
        if not isinstance(entry, Mapping):
            continue
        b = _LOWER_BONES.get(str(entry.get("bone", "")).lower())
        node = _node_index(entry.get("node"), n)
        if b is not None and node is not None and b not in out:
            out[b] = node
    return _ordered(out)


def from_vrm1(humanoid_ext, node_names: Sequence[str] | None = None) -> dict[str, int]:
    """Canonical bone -> glTF NODE index from a VRM 1.0 humanoid.

    ``humanoid_ext`` is ``extensions["VRMC_vrm"]`` (or ``["VRMC_vrm_animation"]``), its
    ``["humanoid"]`` or its ``["humanoid"]["humanBones"]``: a dict bone name ->
    ``{"node": index}``. Bones outside :data:`BONES` and invalid nodes are skipped as in
    :func:`from_vrm0`. The caller converts node indices to joint indices.
    """
    bones = _unwrap(humanoid_ext, Mapping, "VRM 1.0")
    n = None if node_names is None else len(node_names)
    out: dict[str, int] = {}
    for name, entry in bones.items():
        b = _LOWER_BONES.get(str(name).lower())
        node = _node_index(entry.get("node") if isinstance(entry, Mapping) else None, n)
        if b is not None and node is not None and b not in out:
            out[b] = node
    return _ordered(out)
