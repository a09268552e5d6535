"""Humanoid bone map detection on real rigs (../shared/assets) and synthetic name lists."""

from __future__ import annotations

import re
from pathlib import Path

import pygltflib
import pytest

from imurig import humanoid as H
from imurig.errors import RigError

from .conftest import SHARED, missing_assets

ASSETS = SHARED / "assets"
MOTIONS = ASSETS / "motions"
CHARACTERS = ASSETS / "characters"
VRMA = ASSETS / "vrma"


def _need(path: Path) -> Path:
    if not path.exists():
        missing = next(p for p in (SHARED, ASSETS, path.parent, path) if not p.exists())
        missing_assets(missing)
    return path


def _files(folder: Path, *patterns: str) -> list[str]:
    if not folder.exists():
        return []
    return sorted(p.name for pat in patterns for p in folder.glob(pat))


# ------------------------------------------------------------------------------------------
# readers (independent of imurig's own io)

_JOINT = re.compile(r"^\s*(ROOT|JOINT)\s+(\S+)")


def bvh_names(path: Path) -> list[str]:
    """Joint names of a BVH HIERARCHY section (ROOT/JOINT lines, in file order)."""
    names = []
    for line in path.read_text(errors="replace").splitlines():
        if line.strip().startswith("MOTION"):
            break
        m = _JOINT.match(line)
        if m:
            names.append(m.group(2))
    return names


def bvh_parents(path: Path) -> list[int]:
    """Parent index per joint of a BVH HIERARCHY section, from its braces (-1 for the root)."""
    parents, stack, pending = [], [], None
    for line in path.read_text(errors="replace").splitlines():
        t = line.split()
        if not t:
            continue
        if t[0] == "MOTION":
            break
        if t[0] in ("ROOT", "JOINT"):
            owner = next((s for s in reversed(stack) if s is not None), -1)
            parents.append(owner)
            pending = len(parents) - 1
        elif t[0] == "End":
            pending = None
        elif t[0] == "{":
            stack.append(pending)
        elif t[0] == "}":
            stack.pop()
    return parents


def _gltf(path: Path):
    return pygltflib.GLTF2().load_binary(str(path))


def gltf_joints(path: Path) -> tuple[list[str], list[int], list[int]]:
    """skins[0] joint names, parent index within the joint list (-1: none), node indices."""
    g = _gltf(path)
    joints = list(g.skins[0].joints)
    node_parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    pos = {n: i for i, n in enumerate(joints)}
    parents = []
    for n in joints:
        p = node_parent.get(n)
        while p is not None and p not in pos:
            p = node_parent.get(p)
        parents.append(-1 if p is None else pos[p])
    return [g.nodes[n].name for n in joints], parents, joints


# ------------------------------------------------------------------------------------------
# side markers, read independently of the module's parser


def side_of(name: str) -> set[str]:
    base = re.split(r"[:|]", name)[-1]
    tokens = [t.lower() for t in re.split(r"[^A-Za-z0-9]+", base) if t]
    low = base.lower()
    out = set()
    if "left" in low or "l" in tokens or re.match(r"^l[A-Z]", base):
        out.add("left")
    if "right" in low or "r" in tokens or re.match(r"^r[A-Z]", base):
        out.add("right")
    return out


def assert_sides(mapping: dict[str, int], names: list[str]) -> None:
    for bone, j in mapping.items():
        for side in ("left", "right"):
            if bone.startswith(side):
                assert side_of(names[j]) == {side}, f"{bone} -> {names[j]!r}"


# ------------------------------------------------------------------------------------------
# the canonical skeleton


def test_bones_topological_and_parent_table():
    assert len(BONES_SET := set(H.BONES)) == len(H.BONES) == 22
    assert set(H.PARENT) == BONES_SET
    seen = set()
    for b in H.BONES:
        p = H.PARENT[b]
        assert p is None or p in seen, f"{b} listed before its parent {p}"
        seen.add(b)
    assert H.PARENT["hips"] is None
    assert H.PARENT["leftShoulder"] == "upperChest"
    assert H.PARENT["rightUpperArm"] == "rightShoulder"
    assert H.PARENT["leftUpperLeg"] == "hips"
    assert H.PARENT["rightToes"] == "rightFoot"
    assert set(H.REQUIRED) <= BONES_SET and len(H.REQUIRED) == 15
    assert "upperChest" not in H.REQUIRED and "leftShoulder" not in H.REQUIRED


def test_canonical_parent():
    assert H.canonical_parent("hips", set(H.BONES)) is None
    assert H.canonical_parent("leftUpperArm", {"hips", "spine", "chest"}) == "chest"
    assert H.canonical_parent("leftUpperArm", {"leftShoulder", "chest"}) == "leftShoulder"
    assert H.canonical_parent("neck", {"hips", "spine"}) == "spine"
    assert H.canonical_parent("leftFoot", {"hips", "leftUpperLeg"}) == "leftUpperLeg"
    assert H.canonical_parent("rightFoot", {"leftLowerLeg"}) is None
    assert H.canonical_parent("head", {"neck": 3}) == "neck"
    with pytest.raises(KeyError):
        H.canonical_parent("tail", set())


def test_missing_required():
    assert H.missing_required({b: i for i, b in enumerate(H.BONES)}) == []
    assert H.missing_required({}) == list(H.REQUIRED)
    assert H.missing_required({"hips": 0, "spine": 1})[0] == "head"


# ------------------------------------------------------------------------------------------
# real motion files

BVH_EXPECT = {
    "cmu_01_01": ("cmu", {"hips": "Hips", "spine": "LowerBack", "leftUpperArm": "LeftArm",
                          "leftLowerArm": "LeftForeArm", "leftUpperLeg": "LeftUpLeg",
                          "neck": "Neck", "upperChest": "Spine1"}),
    "cmu_13_29": ("cmu", {"leftUpperArm": "LeftArm", "rightShoulder": "RightShoulder",
                          "rightToes": "RightToeBase"}),
    "cmu_131_01": ("cmu-3dsmax", {"leftShoulder": "LeftCollar", "leftUpperArm": "LeftShoulder",
                                  "leftLowerArm": "LeftElbow", "leftHand": "LeftWrist",
                                  "leftUpperLeg": "LeftHip", "rightFoot": "RightAnkle",
                                  "spine": "lowerback", "neck": "lowerneck"}),
    "bandai2": ("bandai", {"hips": "Hips", "leftUpperArm": "UpperArm_L",
                           "rightLowerLeg": "LowerLeg_R", "chest": "Chest"}),
    "threejs_pirouette_daz": ("daz", {"hips": "hip", "spine": "abdomen",
                                      "rightUpperArm": "rShldr", "leftShoulder": "lCollar",
                                      "leftLowerLeg": "lShin", "rightFoot": "rFoot"}),
}


def _expect(filename: str, table: dict):
    for prefix, value in table.items():
        if filename.startswith(prefix):
            return value
    raise AssertionError(f"no expectation for {filename}; add one")


@pytest.mark.parametrize("with_parents", [False, True], ids=["names", "hierarchy"])
@pytest.mark.parametrize("filename", _files(MOTIONS, "*.bvh") or ["(no BVH files)"])
def test_bvh_assets(filename, with_parents):
    path = _need(MOTIONS / filename)
    names = bvh_names(path)
    parents = bvh_parents(path) if with_parents else None
    assert parents is None or len(parents) == len(names)
    mapping = H.detect(names, parents)
    assert H.missing_required(mapping) == [], {b: names[j] for b, j in mapping.items()}
    scheme, expected = _expect(filename, BVH_EXPECT)
    assert H.detect_scheme(names, parents) == scheme
    for bone, name in expected.items():
        assert names[mapping[bone]] == name, bone
    assert_sides(mapping, names)
    assert "LHipJoint" not in [names[j] for j in mapping.values()]


# ------------------------------------------------------------------------------------------
# real characters

GLB_EXPECT = {
    "mixamo_": ("mixamo", {"leftLowerArm": "mixamorig:LeftForeArm",
                           "leftUpperArm": "mixamorig:LeftArm", "chest": "mixamorig:Spine1",
                           "upperChest": "mixamorig:Spine2",
                           "rightToes": "mixamorig:RightToeBase"}),
    "rpm_": ("mixamo", {"leftUpperArm": "LeftArm", "rightLowerLeg": "RightLeg",
                        "leftShoulder": "LeftShoulder"}),
    "quaternius_": ("quaternius", {"hips": "Body", "spine": "Hips", "leftHand": "Palm2.L",
                                   "leftFoot": "Foot.L", "rightUpperArm": "UpperArm.R"}),
    "khronos_CesiumMan": ("khronos", {"hips": "Skeleton_torso_joint_1", "chest": "torso_joint_3",
                                      "leftUpperArm": "Skeleton_arm_joint_L__4_",
                                      "leftHand": "Skeleton_arm_joint_L__2_",
                                      "rightUpperArm": "Skeleton_arm_joint_R",
                                      "rightHand": "Skeleton_arm_joint_R__3_",
                                      "head": "Skeleton_neck_joint_2",
                                      "leftToes": "leg_joint_L_5"}),
    "khronos_RiggedFigure": ("khronos", {"hips": "torso_joint_1",
                                         "leftUpperArm": "arm_joint_L_1",
                                         "rightLowerArm": "arm_joint_R_2",
                                         "leftFoot": "leg_joint_L_3", "neck": "neck_joint_1"}),
    "vrm0_": ("canonical", {"upperChest": "UpperChest", "leftUpperArm": "UpperArm.L",
                            "rightToes": "Toes.R"}),
}


@pytest.mark.parametrize("with_parents", [False, True], ids=["names", "hierarchy"])
@pytest.mark.parametrize("filename",
                         _files(CHARACTERS, "*.glb", "*.vrm") or ["(no character files)"])
def test_character_assets(filename, with_parents):
    path = _need(CHARACTERS / filename)
    names, parents, _ = gltf_joints(path)
    mapping = H.detect(names, parents if with_parents else None)
    assert H.missing_required(mapping) == [], {b: names[j] for b, j in mapping.items()}
    scheme, expected = _expect(filename, GLB_EXPECT)
    assert H.detect_scheme(names, parents if with_parents else None) == scheme
    for bone, name in expected.items():
        assert names[mapping[bone]] == name, bone
    assert_sides(mapping, names)
    assert len(set(mapping.values())) == len(mapping)


def test_vrm0_extension_matches_names():
    path = _need(CHARACTERS / "vrm0_sphere.vrm")
    g = _gltf(path)
    node_names = [n.name for n in g.nodes]
    ext = g.extensions["VRM"]
    by_ext = H.from_vrm0(ext["humanoid"]["humanBones"], node_names)
    assert H.missing_required(by_ext) == []
    assert list(by_ext) == [b for b in H.BONES if b in by_ext]
    assert H.from_vrm0(ext, node_names) == by_ext == H.from_vrm0(ext["humanoid"], node_names)
    names, parents, joints = gltf_joints(path)
    by_name = {b: joints[j] for b, j in H.detect(names, parents).items()}
    assert by_name == by_ext
    assert node_names[by_ext["leftUpperArm"]] == "UpperArm.L"


@pytest.mark.parametrize("filename", _files(VRMA, "*.vrma") or ["(no vrma files)"])
def test_vrm1_humanoid_of_vrma(filename):
    path = _need(VRMA / filename)
    g = _gltf(path)
    ext = g.extensions["VRMC_vrm_animation"]
    mapping = H.from_vrm1(ext, [n.name for n in g.nodes])
    assert "hips" in mapping and "head" in mapping
    assert mapping == H.from_vrm1(ext["humanoid"]["humanBones"])
    assert all(0 <= n < len(g.nodes) for n in mapping.values())


def test_vrm_dicts_synthetic():
    v0 = [{"bone": "hips", "node": 4}, {"bone": "leftThumbProximal", "node": 9},
          {"bone": "upperChest", "node": 6}, {"bone": "head", "node": -1},
          {"bone": "neck", "node": 99}, {"bone": "hips", "node": 5}]
    assert H.from_vrm0({"humanBones": v0}, ["n"] * 10) == {"hips": 4, "upperChest": 6}
    assert H.from_vrm0(v0) == {"hips": 4, "upperChest": 6, "neck": 99}
    v1 = {"humanoid": {"humanBones": {"rightHand": {"node": 3}, "hips": {"node": 0},
                                      "jaw": {"node": 7}, "leftEye": {"node": 8}}}}
    m = H.from_vrm1(v1)
    assert m == {"hips": 0, "rightHand": 3} and list(m) == ["hips", "rightHand"]
    with pytest.raises(RigError):
        H.from_vrm0({"humanBones": {"hips": {"node": 0}}})
    with pytest.raises(RigError):
        H.from_vrm1({"humanBones": [{"bone": "hips", "node": 0}]})


# ------------------------------------------------------------------------------------------
# synthetic rigs: (name, parent name) in topological order


def _rig(pairs):
    names = [n for n, _ in pairs]
    index = {n: i for i, n in enumerate(names)}
    return names, [-1 if p is None else index[p] for _, p in pairs]


def _limbs(pelvis, chest, arm, leg):
    """Four limbs with sided names from ``arm``/``leg`` templates ({s} the side spelling)."""
    pairs = []
    for s in ("L", "R"):
        prev = chest
        for part in arm:
            pairs.append((part.format(s=s), prev))
            prev = part.format(s=s)
        prev = pelvis
        for part in leg:
            pairs.append((part.format(s=s), prev))
            prev = part.format(s=s)
    return pairs


MVN = _rig([("Pelvis", None), ("L5", "Pelvis"), ("L3", "L5"), ("T12", "L3"), ("T8", "T12"),
            ("Neck", "T8"), ("Head", "Neck")]
           + [(f"{s}{p}", par) for s in ("Right", "Left") for p, par in
              (("Shoulder", "T8"), ("UpperArm", f"{s}Shoulder"), ("ForeArm", f"{s}UpperArm"),
               ("Hand", f"{s}ForeArm"), ("UpperLeg", "Pelvis"), ("LowerLeg", f"{s}UpperLeg"),
               ("Foot", f"{s}LowerLeg"), ("Toe", f"{s}Foot"))])


def _unreal(spines):
    sp = [f"spine_{i:02d}" for i in range(1, spines + 1)]
    pairs = [("root", None), ("pelvis", "root")]
    pairs += [(s, p) for s, p in zip(sp, ["pelvis"] + sp[:-1], strict=True)]
    pairs += [("neck_01", sp[-1]), ("head", "neck_01")]
    for s in ("l", "r"):
        pairs += [(f"clavicle_{s}", sp[-1]), (f"upperarm_{s}", f"clavicle_{s}"),
                  (f"upperarm_twist_01_{s}", f"upperarm_{s}"),
                  (f"lowerarm_{s}", f"upperarm_{s}"), (f"hand_{s}", f"lowerarm_{s}"),
                  (f"thigh_{s}", "pelvis"), (f"calf_{s}", f"thigh_{s}"),
                  (f"foot_{s}", f"calf_{s}"), (f"ball_{s}", f"foot_{s}")]
    pairs += [("ik_foot_root", "root"), ("ik_foot_l", "ik_foot_root")]
    return _rig(pairs)


OPENSIM = _rig([("pelvis", None), ("torso", "pelvis")]
               + [(f"{b}_{s}", p if p in ("pelvis", "torso") else f"{p}_{s}")
                  for s in ("r", "l") for b, p in
                  (("femur", "pelvis"), ("tibia", "femur"), ("patella", "femur"),
                   ("talus", "tibia"), ("calcn", "talus"), ("toes", "calcn"),
                   ("humerus", "torso"), ("ulna", "humerus"), ("radius", "ulna"),
                   ("hand", "radius"))])

SMPL_NAMES = ["Pelvis", "L_Hip", "R_Hip", "Spine1", "L_Knee", "R_Knee", "Spine2", "L_Ankle",
              "R_Ankle", "Spine3", "L_Foot", "R_Foot", "Neck", "L_Collar", "R_Collar", "Head",
              "L_Shoulder", "R_Shoulder", "L_Elbow", "R_Elbow", "L_Wrist", "R_Wrist", "L_Hand",
              "R_Hand"]
SMPL_PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20,
                21]
SMPLX_NAMES = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee",
               "spine2", "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot",
               "neck", "left_collar", "right_collar", "head", "left_shoulder",
               "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
               "jaw"]

MIXAMO_PAIRS = ([("Hips", None), ("Spine", "Hips"), ("Spine1", "Spine"), ("Spine2", "Spine1"),
                 ("Neck", "Spine2"), ("Head", "Neck")]
                + [(f"{s}{p}", par) for s in ("Left", "Right") for p, par in
                   (("Shoulder", "Spine2"), ("Arm", f"{s}Shoulder"), ("ForeArm", f"{s}Arm"),
                    ("Hand", f"{s}ForeArm"), ("HandIndex1", f"{s}Hand"), ("UpLeg", "Hips"),
                    ("Leg", f"{s}UpLeg"), ("Foot", f"{s}Leg"), ("ToeBase", f"{s}Foot"))])


@pytest.mark.parametrize("with_parents", [False, True], ids=["names", "hierarchy"])
def test_xsens_mvn(with_parents):
    names, parents = MVN
    m = H.detect(names, parents if with_parents else None)
    assert H.missing_required(m) == []
    assert H.detect_scheme(names) == "xsens-mvn"
    got = {b: names[j] for b, j in m.items()}
    assert got["hips"] == "Pelvis" and got["spine"] == "L5" and got["chest"] == "T12"
    assert got["upperChest"] == "T8" and got["leftLowerArm"] == "LeftForeArm"
    assert got["rightToes"] == "RightToe" and "L3" not in got.values()
    assert_sides(m, names)


@pytest.mark.parametrize("spines, chest, upper", [(3, "spine_02", "spine_03"),
                                                   (5, "spine_03", "spine_05")])
def test_unreal_mannequin(spines, chest, upper):
    names, parents = _unreal(spines)
    for p in (None, parents):
        m = H.detect(names, p)
        assert H.missing_required(m) == []
        assert H.detect_scheme(names, p) == "unreal"
        got = {b: names[j] for b, j in m.items()}
        assert got["hips"] == "pelvis" and got["spine"] == "spine_01"
        assert got["chest"] == chest and got["upperChest"] == upper
        assert got["leftShoulder"] == "clavicle_l" and got["leftLowerArm"] == "lowerarm_l"
        assert got["rightUpperLeg"] == "thigh_r" and got["rightToes"] == "ball_r"
        assert got["leftFoot"] == "foot_l"
        assert_sides(m, names)


def test_opensim_has_no_head():
    names, parents = OPENSIM
    for p in (None, parents):
        m = H.detect(names, p)
        assert H.detect_scheme(names, p) == "opensim"
        # the Rajagopal/gait models carry the head in the torso body
        assert H.missing_required(m) == ["head"]
        got = {b: names[j] for b, j in m.items()}
        assert got["hips"] == "pelvis" and got["spine"] == "torso"
        assert got["leftLowerArm"] == "ulna_l" and got["rightFoot"] == "calcn_r"
        assert got["leftUpperLeg"] == "femur_l" and got["rightHand"] == "hand_r"
        assert_sides(m, names)
    with_head = H.detect(names + ["head"], parents + [1])
    assert H.missing_required(with_head) == []


@pytest.mark.parametrize("names, parents", [(SMPL_NAMES, None), (SMPL_NAMES, SMPL_PARENTS),
                                            (SMPLX_NAMES, None),
                                            (["m_avg_" + n for n in SMPL_NAMES], SMPL_PARENTS)])
def test_smpl(names, parents):
    m = H.detect(names, parents)
    assert H.missing_required(m) == []
    assert H.detect_scheme(names, parents) == "smpl"
    got = {b: names[j].removeprefix("m_avg_").lower() for b, j in m.items()}
    assert got["hips"] == "pelvis" and got["spine"] == "spine1"
    assert got["leftUpperLeg"] in ("l_hip", "left_hip")
    assert got["leftFoot"] in ("l_ankle", "left_ankle")
    assert got["rightToes"] in ("r_foot", "right_foot")
    assert got["leftUpperArm"] in ("l_shoulder", "left_shoulder")
    assert got["rightHand"] in ("r_wrist", "right_wrist")
    assert got["leftShoulder"] in ("l_collar", "left_collar")
    assert_sides(m, names)


@pytest.mark.parametrize("prefix", ["", "mixamorig:", "mixamorig1:", "mixamorig_",
                                    "Armature|mixamorig:", "char01:"])
def test_mixamo_prefixes(prefix):
    names, parents = _rig(MIXAMO_PAIRS)
    names = [prefix + n for n in names]
    for p in (None, parents):
        m = H.detect(names, p)
        assert H.missing_required(m) == []
        assert H.detect_scheme(names, p) == "mixamo"
        assert names[m["leftLowerArm"]] == prefix + "LeftForeArm"
        assert names[m["chest"]] == prefix + "Spine1"
        assert names[m["upperChest"]] == prefix + "Spine2"
        assert names[m["rightUpperLeg"]] == prefix + "RightUpLeg"
        assert_sides(m, names)


@pytest.mark.parametrize("spell", [
    lambda b: b,
    lambda b: b.lower(),
    lambda b: b.upper(),
    lambda b: re.sub(r"^(left|right)(\w+)$", lambda m: f"{m[2]}_{m[1][0].upper()}", b),
    lambda b: re.sub(r"^(left|right)(\w+)$", lambda m: f"{m[2]}.{m[1][0]}", b),
    lambda b: re.sub(r"^(left|right)(\w+)$", lambda m: f"{m[1][0].upper()}_{m[2]}", b),
], ids=["canonical", "lower", "upper", "suffix_L", "dot_l", "L_prefix"])
def test_canonical_spellings(spell):
    names = [spell(b) for b in H.BONES]
    parents = [-1 if H.PARENT[b] is None else H.BONES.index(H.PARENT[b]) for b in H.BONES]
    for p in (None, parents):
        m = H.detect(names, p)
        assert m == {b: i for i, b in enumerate(H.BONES)}
        assert H.detect_scheme(names, p) == "canonical"


def test_other_schemes():
    vroid = ["J_Bip_C_Hips", "J_Bip_C_Spine", "J_Bip_C_Chest", "J_Bip_C_UpperChest",
             "J_Bip_C_Neck", "J_Bip_C_Head"] + [
        f"J_Bip_{s}_{b}" for s in "LR" for b in
        ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot", "ToeBase")]
    m = H.detect(vroid)
    assert H.missing_required(m) == [] and H.detect_scheme(vroid) == "vroid"
    assert vroid[m["leftToes"]] == "J_Bip_L_ToeBase"
    biped = ["Bip01", "Bip01 Pelvis", "Bip01 Spine", "Bip01 Spine1", "Bip01 Neck",
             "Bip01 Head"] + [f"Bip01 {s} {b}" for s in "LR" for b in
                              ("Clavicle", "UpperArm", "Forearm", "Hand", "Thigh", "Calf",
                               "Foot", "Toe0")]
    m = H.detect(biped)
    assert H.missing_required(m) == [] and H.detect_scheme(biped) == "biped"
    assert biped[m["rightLowerArm"]] == "Bip01 R Forearm" and biped[m["chest"]] == "Bip01 Spine1"
    genesis = ["hip", "pelvis", "abdomenLower", "abdomenUpper", "chestLower", "chestUpper",
               "neckLower", "neckUpper", "head"] + [
        f"{s}{b}" for s in "lr" for b in ("Collar", "ShldrBend", "ShldrTwist", "ForearmBend",
                                          "ForearmTwist", "Hand", "ThighBend", "ThighTwist",
                                          "Shin", "Foot", "Toe")]
    m = H.detect(genesis)
    assert H.missing_required(m) == [] and H.detect_scheme(genesis) == "daz"
    assert genesis[m["leftUpperArm"]] == "lShldrBend" and genesis[m["neck"]] == "neckLower"


def test_forced_scheme():
    names, parents = _rig(MIXAMO_PAIRS)
    m = H.detect(names, parents, scheme="cmu")
    assert names[m["chest"]] == "Spine" and "spine" not in m
    with pytest.raises(ValueError):
        H.detect(names, scheme="no-such-scheme")


# ------------------------------------------------------------------------------------------
# failure modes and hierarchy rules


def test_junk_names():
    names = ["Bone", "Bone.001", "Cube", "Armature", "Light", "joint7", "handle", "Camera"]
    m = H.detect(names)
    assert H.missing_required(m)
    assert len(H.missing_required(m)) >= len(H.REQUIRED) - 1
    assert H.detect_scheme(["Cube", "Camera", "Light"]) == "unknown"
    assert H.detect([]) == {}
    assert H.detect_scheme([]) == "unknown"


def test_swapped_sides_rejected_by_hierarchy():
    """A LeftForeArm hanging under RightArm (a broken rig) must not become leftLowerArm."""
    pairs = [(n, p) for n, p in MIXAMO_PAIRS]
    pairs = [(n, "RightArm" if n == "LeftForeArm" else p) for n, p in pairs]
    names, parents = _rig(pairs)
    m = H.detect(names, parents)
    assert "leftLowerArm" not in m
    assert "leftHand" not in m  # below the misplaced forearm, so not below leftUpperArm
    assert names[m["rightLowerArm"]] == "RightForeArm"
    assert names[m["leftUpperArm"]] == "LeftArm"
    # without the hierarchy the names alone are trusted
    assert names[H.detect(names)["leftLowerArm"]] == "LeftForeArm"


def test_duplicate_names_keep_nearest_root():
    pairs = MIXAMO_PAIRS + [("weapon:LeftHand", "RightHand")]
    names, parents = _rig(pairs)
    m = H.detect(names, parents)
    assert names[m["leftHand"]] == "LeftHand"
    # a prop joint matching a name, placed nearer the root, is refused by the hierarchy
    names2, parents2 = _rig([("prop:Head", None)] + MIXAMO_PAIRS)
    m2 = H.detect(names2, parents2)
    assert names2[m2["head"]] == "Head" and names2[m2["hips"]] == "Hips"
    # CMU: of Neck and Neck1 the upper one is not the neck
    cmu = ["Hips", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head"]
    assert cmu[H.detect(cmu)["neck"]] == "Neck"


def test_detached_ik_foot_accepted():
    """Quaternius-style: the feet are children of the armature root, not of the shins."""
    pairs = [("Root", None), ("Foot.L", "Root"), ("Foot.R", "Root"), ("Hips", "Root"),
             ("Spine", "Hips"), ("Neck", "Spine"), ("Head", "Neck")]
    for s in "LR":
        pairs += [(f"UpperArm.{s}", "Spine"), (f"LowerArm.{s}", f"UpperArm.{s}"),
                  (f"Hand.{s}", f"LowerArm.{s}"), (f"UpperLeg.{s}", "Hips"),
                  (f"LowerLeg.{s}", f"UpperLeg.{s}")]
    names, parents = _rig(pairs)
    m = H.detect(names, parents)
    assert H.missing_required(m) == []
    assert names[m["leftFoot"]] == "Foot.L" and names[m["rightFoot"]] == "Foot.R"


def test_structural_fill():
    renamed = {"LeftForeArm": "Bone.007", "Hips": "Root_jnt", "Head": "Bone.012"}
    names, parents = _rig([(renamed.get(n, n), renamed.get(p, p)) for n, p in MIXAMO_PAIRS])
    by_names = H.detect(names)
    assert {"leftLowerArm", "hips", "head"} & set(by_names) == set()
    m = H.detect(names, parents)
    assert H.missing_required(m) == []
    assert names[m["leftLowerArm"]] == "Bone.007"
    assert names[m["hips"]] == "Root_jnt"
    assert names[m["head"]] == "Bone.012"


def test_parents_length_checked():
    with pytest.raises(ValueError):
        H.detect(["Hips", "Spine"], [-1])


def test_deterministic_and_ordered():
    # its speed on a 450-joint rig is measured in bench/speed_checks.py, not asserted here
    names, parents = _rig(MIXAMO_PAIRS)
    a = H.detect(names, parents)
    assert a == H.detect(list(names), list(parents))
    assert list(a) == [b for b in H.BONES if b in a]
    big = names + [f"extra_{i}" for i in range(400)]
    big_parents = parents + [0] * 400
    assert H.detect(big, big_parents) == a  # 400 unrelated joints change nothing
