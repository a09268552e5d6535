"""The one table of segment names: sensor ids, column labels and map entries in the common
spellings, and the rig detector's generic scheme reading the same table."""

import numpy as np
import pytest

from imurig import humanoid
from imurig.errors import MappingError
from imurig.humanoid import bone_of
from imurig.recording import Recording, resolve_bones

SPELLINGS = {
    # common words, any case and separator, sides as prefixes and suffixes
    "pelvis": "hips", "Hips": "hips", "waist": "hips", "root": "hips",
    "torso": "chest", "chest": "chest", "T8": "upperChest", "sternum": "upperChest",
    "spine": "spine", "head": "head",
    "right_forearm": "rightLowerArm", "Left Hand": "leftHand", "HandLeft": "leftHand",
    "l_wrist": "leftHand", "upperarm_L": "leftUpperArm", "UpperArm.R": "rightUpperArm",
    "r-humerus": "rightUpperArm", "left_radius": "leftLowerArm", "ulna_r": "rightLowerArm",
    "thigh_l": "leftUpperLeg", "RightFemur": "rightUpperLeg", "left upper leg": "leftUpperLeg",
    "shank_r": "rightLowerLeg", "lTibia": "leftLowerLeg", "LeftLowerLeg": "leftLowerLeg",
    "foot_r": "rightFoot", "calcn_l": "leftFoot", "LEFT_ANKLE": "leftFoot",
    # Mixamo
    "mixamorig:LeftUpLeg": "leftUpperLeg", "RightLeg": "rightLowerLeg",
    "RightArm": "rightUpperArm", "LeftForeArm": "leftLowerArm", "LeftShoulder": "leftShoulder",
    # Unity (the canonical names)
    "leftUpperArm": "leftUpperArm", "rightLowerLeg": "rightLowerLeg", "upperChest": "upperChest",
    # Unreal
    "thigh_r": "rightUpperLeg", "calf_l": "leftLowerLeg", "clavicle_r": "rightShoulder",
    "lowerarm_l": "leftLowerArm",
    # SMPL (joints named for the segment below them)
    "L_Hip": "leftUpperLeg", "R_Knee": "rightLowerLeg", "L_Ankle": "leftFoot",
    "R_Elbow": "rightLowerArm", "L_Collar": "leftShoulder", "right_wrist": "rightHand",
    # Xsens MVN segments
    "Pelvis": "hips", "L5": "spine", "T12": "chest", "RightUpperArm": "rightUpperArm",
    "LeftForeArm ": "leftLowerArm", "RightToe": "rightToes",
    # OpenSense IMU labels
    "femur_r_imu": "rightUpperLeg", "tibia_l_imu": "leftLowerLeg", "pelvis_imu": "hips",
}


@pytest.mark.parametrize("name,bone", sorted(SPELLINGS.items()))
def test_spelling_names_its_segment(name, bone):
    assert bone_of(name) == bone


@pytest.mark.parametrize("name", ["00B42268", "MT_012005D6_009-001_00B421EE", "imu3", "left",
                                  "L3", "", "sensor 7"])
def test_an_id_that_names_no_segment_is_none(name):
    assert bone_of(name) is None


def test_every_canonical_bone_names_itself():
    for b in humanoid.BONES:
        assert bone_of(b) == b and bone_of(b.upper()) == b


def test_rig_detector_reads_the_same_table():
    """A rig of plain anatomical words is detected by the generic scheme, which holds the
    table's words (not the rig-ambiguous ones)."""
    generic = dict(zip(humanoid.SCHEMES, humanoid._SCHEME_LIST, strict=True))["generic"]
    for k, v in generic.center.items():
        assert humanoid.SEGMENT_NAMES[k] == v
    for k, v in generic.sided.items():
        assert humanoid.SIDED_SEGMENT_NAMES[k] == v
    assert "arm" not in generic.sided and "leg" not in generic.sided  # Mixamo's, not generic


def test_columns_in_common_spellings_get_their_bones():
    """The new user's columns (`pelvis`, `RightArm`, `right_forearm`) are recognised, and an
    opaque id is left for the map."""
    ids = ["pelvis", "RightArm", "right_forearm", "00B42268"]
    assert resolve_bones(ids) == {"pelvis": "hips", "RightArm": "rightUpperArm",
                                  "right_forearm": "rightLowerArm"}


def test_map_entries_take_the_same_spellings_and_win_over_names():
    ids = ["00B42268", "pelvis"]
    got = resolve_bones(ids, {"00B42268": "Pelvis"})
    assert got == {"00B42268": "hips"}  # the map gives hips; the column named pelvis is left


def test_two_columns_naming_one_segment_are_not_guessed():
    assert resolve_bones(["pelvis", "hips", "head"]) == {"head": "head"}


def test_unknown_map_entry_is_refused_with_the_spellings():
    with pytest.raises(MappingError) as e:
        resolve_bones(["a"], {"a": "elbowpit"})
    assert "unknown bone 'elbowpit'" in e.value.message
    assert "pelvis, RightForeArm, femur_r" in e.value.fix


def test_recording_columns_in_common_spellings_drive_the_rig(tmp_path):
    """Read from a table: the columns' bones come from the table of names."""
    from imurig.recording import read_recording

    path = tmp_path / "take.csv"
    cols = ["pelvis", "RightArm", "right_forearm"]
    head = "time," + ",".join(f"{c}_{k}" for c in cols for k in "wxyz")
    rows = [",".join([t] + ["1", "0", "0", "0"] * 3) for t in ("0.0", "0.01")]
    path.write_text(head + "\n" + "\n".join(rows) + "\n")
    rec = read_recording(path)
    assert isinstance(rec, Recording)
    assert rec.bones == {"pelvis": "hips", "RightArm": "rightUpperArm",
                         "right_forearm": "rightLowerArm"}
    assert np.all(rec.valid)
