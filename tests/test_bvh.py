"""io/bvh.py: real files from ../shared, an independent FK, write/read round trips, errors."""

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import quat as Q
from imurig.animation import Animation
from imurig.errors import FormatError, RigError
from imurig.euler import TAIT_BRYAN
from imurig.io.bvh import read_bvh, read_bvh_skeleton, write_bvh
from imurig.reports import ClipReport, RigSource
from imurig.skeleton import Skeleton

from .conftest import SHARED, missing_assets

MOTIONS = SHARED / "assets" / "motions"
BVH_FILES = sorted(MOTIONS.glob("*.bvh")) if MOTIONS.is_dir() else []
CMU_MB = MOTIONS / "cmu_13_29_jumpingjacks.bvh"  # cgspeed MotionBuilder-friendly release


def need(path: Path) -> Path:
    if not path.exists():
        missing_assets(path)
    return path


@pytest.fixture(params=BVH_FILES or [None], ids=lambda p: p.name if p else "no-assets")
def bvh_file(request):
    if request.param is None:
        missing_assets(f"no BVH files in {MOTIONS}:")
    return request.param


def text_counts(path: Path):
    """Joint names, Frames value and data line count, straight from the text."""
    text = path.read_text()
    head, motion = re.split(r"^\s*MOTION\s*$", text, maxsplit=1, flags=re.M)
    names = re.findall(r"^\s*(?:ROOT|JOINT)\s+(.+?)\s*$", head, flags=re.M)
    frames = int(re.search(r"Frames:\s*(\d+)", motion).group(1))
    after = motion.split("Frame Time:", 1)[1].splitlines()[1:]
    n_data = sum(1 for line in after if line.strip())
    n_channels = sum(int(n) for n in re.findall(r"CHANNELS\s+(\d+)", head))
    return names, frames, n_data, n_channels


def test_real_files_counts(bvh_file):
    names, frames, n_data, n_channels = text_counts(bvh_file)
    anim = read_bvh(bvh_file)
    sk = anim.skeleton
    assert list(sk.names) == names
    assert anim.n_frames == frames == n_data
    assert anim.local.shape == (frames, len(names), 4)
    assert np.allclose(Q.norm(anim.local), 1.0)
    assert sk.frame == "bvh" and sk.name == bvh_file.stem
    assert sk.source == RigSource(kind="bvh", path=str(bvh_file))
    assert np.allclose(sk.rest_local, Q.identity(len(names)))
    dt = float(re.search(r"Frame Time:\s*([0-9.eE+-]+)", bvh_file.read_text()).group(1))
    assert np.allclose(np.diff(anim.times), dt)
    assert len(sk.humanoid) >= 15  # every asset is a humanoid
    # the skeleton-only reader agrees and does not need the motion
    only = read_bvh_skeleton(bvh_file)
    assert only.names == sk.names and np.array_equal(only.parents, sk.parents)
    assert np.array_equal(only.offsets, sk.offsets)
    assert n_channels == 6 + 3 * (len(names) - 1) or "bandai" in bvh_file.name


def test_bandai_non_root_translation_is_reported():
    anim = read_bvh(need(MOTIONS / "bandai2_walk_normal_001.bvh"))
    # every joint has 6 channels; only Hips moves away from its OFFSET (it carries the walk)
    assert set(anim.report.non_root_translation) == {"Hips"}
    assert anim.report.non_root_translation["Hips"] > 100.0
    assert np.allclose(anim.root_translation, 0.0)  # joint_Root stays at the origin


def independent_fk_frame0(path: Path):
    """World positions at frame 0 from the text with scipy: names -> (3,)."""
    lines = path.read_text().splitlines()
    names, parents, offsets, channels, stack = [], [], [], [], []
    in_end = False
    motion_at = next(k for k, line in enumerate(lines) if line.strip() == "MOTION")
    for line in lines[:motion_at]:
        tok = line.split()
        if not tok:
            continue
        if tok[0] in ("ROOT", "JOINT"):
            names.append(tok[1])
            parents.append(stack[-1] if stack else -1)
        elif tok[0] == "End":
            in_end = True
        elif tok[0] == "{":
            if not in_end:
                stack.append(len(names) - 1)
        elif tok[0] == "}":
            if in_end:
                in_end = False
            else:
                stack.pop()
        elif tok[0] == "OFFSET" and not in_end:
            offsets.append(np.array(tok[1:4], float))
        elif tok[0] == "CHANNELS":
            channels.append(tok[2:])
    values = np.array(lines[motion_at + 3].split(), float)
    world_R, world_p, col = {}, {}, 0
    for j in range(len(names)):
        vals = dict(zip(channels[j], values[col:col + len(channels[j])], strict=True))
        col += len(channels[j])
        rots = [c[0] for c in channels[j] if c.endswith("rotation")]
        R = Rotation.from_euler("".join(rots).upper(), [vals[c + "rotation"] for c in rots],
                                degrees=True)
        if parents[j] < 0:
            world_p[j] = np.array([vals["Xposition"], vals["Yposition"], vals["Zposition"]])
            world_R[j] = R
        else:
            p = parents[j]
            world_p[j] = world_p[p] + world_R[p].apply(offsets[j])
            world_R[j] = world_R[p] * R
    return {n: world_p[j] for j, n in enumerate(names)}


@pytest.mark.parametrize("path", [CMU_MB, MOTIONS / "threejs_pirouette_daz.bvh"],
                         ids=lambda p: p.stem)
def test_fk_frame0_against_scipy(path):
    need(path)
    want = independent_fk_frame0(path)
    anim = read_bvh(path)
    pos = anim.positions()[0]
    sk = anim.skeleton
    for bone in ("leftHand", "rightHand", "head", "leftFoot"):
        j = sk.humanoid[bone]
        assert np.allclose(pos[j], want[sk.names[j]], atol=1e-9), bone
    assert np.allclose(pos, np.array([want[n] for n in sk.names]), atol=1e-9)


# -- round trips -------------------------------------------------------------------------------

NAMES = ["mixamorig:Hips", "mixamorig:Spine", "Left Leg", "mixamorig:Head", "left\tknee",
         "tip one", "arm", "hand"]
PARENTS = [-1, 0, 0, 1, 2, 4, 1, 6]  # topological but not depth-first


def gltf_rig(seed=0) -> Skeleton:
    rng = np.random.default_rng(seed)
    J = len(NAMES)
    return Skeleton(
        names=NAMES, parents=PARENTS,
        rest_local=Rotation.random(J, random_state=seed).as_quat(scalar_first=True),
        offsets=rng.normal(size=(J, 3)), frame="gltf",
        root_parent=Rotation.random(random_state=seed + 1).as_quat(scalar_first=True),
        root_parent_position=np.array([0.5, -1.0, 2.0]),
        end_sites={5: np.array([0.0, 0.25, 0.0])},
        name="testrig")


def smooth_animation(sk: Skeleton, n=60, seed=1) -> Animation:
    rng = np.random.default_rng(seed)
    J = sk.n_joints
    t = np.arange(n) / 30.0
    rv = rng.normal(size=(J, 3)) * np.sin(2 * np.pi * 0.7 * t)[:, None, None] * 2.0
    local = Q.mul(sk.rest_local[None], Q.from_rotvec(rv))
    trans = sk.offsets[0] + rng.normal(size=(n, 3)).cumsum(axis=0) * 0.01
    return Animation(sk, t, local, trans)


def by_name(back: Animation, names):
    clean = ["_".join(n.split()) for n in names]
    return [back.skeleton.names.index(n) for n in clean]


def assert_same_motion(orig: Animation, back: Animation, scale=1.0):
    ref = orig.in_frame("bvh")
    idx = by_name(back, ref.skeleton.names)
    d = np.rad2deg(Q.angle_between(ref.world_relative_to_rest(),
                                   back.world_relative_to_rest()[:, idx]))
    assert d.max() < 1e-4
    assert np.abs(ref.positions() * scale - back.positions()[:, idx]).max() < 1e-5 * scale


@pytest.mark.parametrize("order", TAIT_BRYAN)
def test_round_trip_gltf_rig_every_order(tmp_path, order):
    anim = smooth_animation(gltf_rig())
    path = write_bvh(anim, tmp_path / f"rt_{order}.bvh", order=order)
    back = read_bvh(path)
    assert back.skeleton.frame == "bvh"
    assert back.n_frames == anim.n_frames
    assert np.isclose(back.fps, anim.fps)
    assert_same_motion(anim, back)
    text = path.read_text()
    assert f"CHANNELS 3 {order[0]}rotation {order[1]}rotation {order[2]}rotation" in text


@pytest.mark.parametrize("scale", [1.0, 100.0])
@pytest.mark.parametrize("order", TAIT_BRYAN)
def test_round_trip_random_rotations_and_scale(tmp_path, order, scale):
    sk = gltf_rig(seed=3)
    rng = np.random.default_rng(4)
    n = 40
    local = Rotation.random(n * sk.n_joints, random_state=5).as_quat(scalar_first=True)
    anim = Animation(sk, np.arange(n) / 24.0, local.reshape(n, sk.n_joints, 4),
                     rng.normal(size=(n, 3)))
    back = read_bvh(write_bvh(anim, tmp_path / "rand.bvh", order=order, scale=scale))
    assert_same_motion(anim, back, scale)


@pytest.mark.parametrize("frame", ["blender", "unity", "xsens-nwu", "opensim"])
def test_round_trip_from_other_frames(tmp_path, frame):
    sk = gltf_rig(seed=6)
    sk = Skeleton(sk.names, sk.parents, sk.rest_local, sk.offsets, frame=frame,
                  root_parent=sk.root_parent, root_parent_position=sk.root_parent_position)
    anim = smooth_animation(sk, seed=7)
    back = read_bvh(write_bvh(anim, tmp_path / f"{frame}.bvh"))
    assert_same_motion(anim, back)


def test_multiple_roots_cannot_be_written(tmp_path):
    sk = Skeleton(["a", "b"], [-1, -1], Q.identity(2), np.ones((2, 3)), frame="gltf")
    with pytest.raises(RigError, match="exactly one root"):
        write_bvh(Animation(sk, np.arange(2) / 30, Q.identity((2, 2))), tmp_path / "x.bvh")


def test_names_with_colons_survive_and_whitespace_is_replaced(tmp_path):
    back = read_bvh(write_bvh(smooth_animation(gltf_rig()), tmp_path / "names.bvh"))
    assert "mixamorig:Hips" in back.skeleton.names
    assert {"Left_Leg", "left_knee", "tip_one"} <= set(back.skeleton.names)
    assert back.skeleton.names[0] == "mixamorig:Hips"


def test_end_sites_written(tmp_path):
    sk = gltf_rig()
    back = read_bvh(write_bvh(smooth_animation(sk), tmp_path / "ends.bvh")).skeleton
    leaves = {back.names.index(n) for n in ("mixamorig:Head", "tip_one", "hand")}
    assert set(back.end_sites) == leaves
    # given: the rig's tip offset turned into world axes at rest
    tip = back.end_sites[back.names.index("tip_one")]
    want = Q.rotate(sk.in_frame("bvh").rest_world()[5], sk.in_frame("bvh").end_sites[5])
    assert np.allclose(tip, want, atol=1e-6)
    # absent: a tenth of the incoming bone, same direction
    h = back.names.index("hand")
    assert np.allclose(back.end_sites[h], 0.1 * back.offsets[h], atol=1e-6)


def test_real_file_round_trip(tmp_path):
    anim = read_bvh(need(CMU_MB))
    short = Animation(anim.skeleton, anim.times[:200], anim.local[:200],
                      anim.root_translation[:200])
    back = read_bvh(write_bvh(short, tmp_path / "cmu.bvh", order="ZYX"))
    assert back.skeleton.names == anim.skeleton.names
    assert_same_motion(short, back)
    assert np.allclose(back.skeleton.offsets, anim.skeleton.offsets, atol=1e-6)


def test_written_curves_are_continuous(tmp_path):
    # a root spinning twice about the vertical: raw Euler angles would wrap at ±180°
    sk = gltf_rig()
    n = 400
    spin = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.linspace(0, 4 * np.pi, n))
    local = np.tile(sk.rest_local, (n, 1, 1))
    local[:, 0] = Q.mul(Q.conj(sk.root_parent), Q.mul(spin, Q.mul(sk.root_parent,
                                                                   sk.rest_local[0])))
    anim = Animation(sk, np.arange(n) / 30.0, local)
    path = write_bvh(anim, tmp_path / "spin.bvh")
    lines = path.read_text().splitlines()
    data = np.loadtxt(lines[lines.index("MOTION") + 3:])
    assert np.abs(np.diff(data[:, 3:], axis=0)).max() < 2.0  # degrees per frame
    assert_same_motion(anim, read_bvh(path))


@pytest.mark.parametrize("chunk", [1, 7, 64])
def test_written_in_chunks_the_file_is_the_same(tmp_path, monkeypatch, chunk):
    # the writer converts a bounded number of frames at a time (long takes stay in memory);
    # the Euler curves must continue across the chunks exactly as in one pass: a root spinning
    # twice crosses ±180° inside and at the chunk borders
    import imurig.io.bvh as bvh

    sk = gltf_rig()
    n = 400
    spin = Q.from_axis_angle(np.array([0.0, 1.0, 0.0]), np.linspace(0, 4 * np.pi, n))
    anim = smooth_animation(sk, n=n)
    local = anim.local.copy()
    local[:, 0] = Q.mul(spin, local[:, 0])
    anim = replace(anim, local=local)
    whole = write_bvh(anim, tmp_path / "whole.bvh").read_text()
    monkeypatch.setattr(bvh, "WRITE_CHUNK", chunk)
    assert write_bvh(anim, tmp_path / "parts.bvh").read_text() == whole
    lines = whole.splitlines()
    data = np.loadtxt(lines[lines.index("MOTION") + 3:])
    assert data.shape[0] == n


def test_animation_save_dispatches_to_bvh(tmp_path):
    anim = smooth_animation(gltf_rig())
    out = anim.save(tmp_path / "saved.bvh", order="YXZ")
    assert read_bvh(out).n_frames == anim.n_frames


# -- errors ------------------------------------------------------------------------------------

GOOD = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 1 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 1 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.1
1 2 3 10 20 30 5 6 7
1 2 3 10 20 30 5 6 7
1 2 3 10 20 30 5 6 7
"""
FIRST_DATA_LINE = 19


def write(tmp_path, text, name="t.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_small_file_reads(tmp_path):
    anim = read_bvh(write(tmp_path, GOOD))
    assert anim.n_frames == 3 and np.allclose(anim.times, [0, 0.1, 0.2])
    assert np.allclose(anim.root_translation, [1, 2, 3])
    want = Rotation.from_euler("ZXY", [10, 20, 30], degrees=True).as_quat(scalar_first=True)
    assert np.all(Q.angle_between(anim.local[:, 0], want) < 1e-12)
    assert np.allclose(anim.skeleton.end_sites[1], [0, 1, 0])
    assert anim.report == ClipReport()


def test_short_motion_line_names_the_line(tmp_path):
    lines = GOOD.splitlines()
    lines[FIRST_DATA_LINE] = "1 2 3 10 20 30 5 6"  # the second frame, line 20 (1-based)
    with pytest.raises(FormatError) as e:
        read_bvh(write(tmp_path, "\n".join(lines)))
    err = e.value
    assert err.line == FIRST_DATA_LINE + 1
    assert "line 20" in err.message and "8 values" in err.message and "9" in err.message
    assert err.file.endswith("t.bvh") and err.expected and err.fix
    assert ":20:" in str(err)


def test_short_first_line_in_a_consistent_block(tmp_path):
    lines = GOOD.splitlines()
    for k in range(3):
        lines[FIRST_DATA_LINE - 1 + k] = "1 2 3 10 20 30 5 6"
    with pytest.raises(FormatError) as e:
        read_bvh(write(tmp_path, "\n".join(lines)))
    assert e.value.line == FIRST_DATA_LINE


def test_non_numeric_value(tmp_path):
    text = GOOD.replace("1 2 3 10 20 30 5 6 7\n1 2 3", "1 2 3 10 20 30 5 6 7\n1 2 x", 1)
    with pytest.raises(FormatError) as e:
        read_bvh(write(tmp_path, text))
    assert e.value.line == FIRST_DATA_LINE + 1 and "'x'" in e.value.message


def test_missing_motion(tmp_path):
    with pytest.raises(FormatError, match="missing MOTION") as e:
        read_bvh(write(tmp_path, GOOD.split("MOTION")[0]))
    assert e.value.fix
    # the skeleton reader needs MOTION too (it marks the end of the hierarchy)
    with pytest.raises(FormatError, match="missing MOTION"):
        read_bvh_skeleton(write(tmp_path, GOOD.split("MOTION")[0]))


def test_missing_hierarchy(tmp_path):
    with pytest.raises(FormatError, match="HIERARCHY") as e:
        read_bvh(write(tmp_path, GOOD.replace("HIERARCHY\n", "")))
    assert e.value.line == 1


def test_unknown_channel(tmp_path):
    with pytest.raises(FormatError, match="unknown channel 'Wrotation'") as e:
        read_bvh(write(tmp_path, GOOD.replace("3 Zrotation Xrotation", "3 Wrotation Xrotation")))
    assert e.value.line == 9 and "Xposition" in e.value.expected


def test_unbalanced_braces(tmp_path):
    with pytest.raises(FormatError, match="unbalanced") as e:
        read_bvh(write(tmp_path, GOOD.replace("    }\n  }\n}\n", "    }\n  }\n", 1)))
    assert e.value.line == 15  # the MOTION line
    with pytest.raises(FormatError, match="unbalanced"):
        read_bvh(write(tmp_path, GOOD.replace("  }\n}\n", "  }\n}\n}\n", 1)))


def test_fewer_lines_than_frames(tmp_path):
    with pytest.raises(FormatError, match="only 3 motion lines") as e:
        read_bvh(write(tmp_path, GOOD.replace("Frames: 3", "Frames: 5")))
    assert e.value.line == 17  # the Frames line


def test_more_lines_than_frames_trusts_the_data(tmp_path):
    anim = read_bvh(write(tmp_path, GOOD.replace("Frames: 3", "Frames: 2")))
    assert anim.n_frames == 3
    assert anim.report.frame_count == {"declared": 2, "found": 3}


def test_crlf_and_trailing_blank_lines(tmp_path):
    p = tmp_path / "crlf.bvh"
    p.write_bytes((GOOD + "\n\n").replace("\n", "\r\n").encode())
    assert read_bvh(p).n_frames == 3


def test_unusual_channel_sets_and_inline_braces(tmp_path):
    text = """HIERARCHY
ROOT Hips {
  OFFSET 0 0 0
  CHANNELS 3 Xposition Yposition Zposition
  JOINT Spine {
    OFFSET 0 1 0
    CHANNELS 2 Yrotation Xrotation
    JOINT Neck
    {
      OFFSET 0 1 0
      CHANNELS 0
      End Site
      {
        OFFSET 0 1 0
      }
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.05
1 2 3 40 50
"""
    anim = read_bvh(write(tmp_path, text))
    assert list(anim.skeleton.names) == ["Hips", "Spine", "Neck"]
    assert np.allclose(anim.local[0, 0], Q.identity())
    want = Rotation.from_euler("YX", [40, 50], degrees=True).as_quat(scalar_first=True)
    assert Q.angle_between(anim.local[0, 1], want) < 1e-12
    assert np.allclose(anim.local[0, 2], Q.identity())
    assert np.allclose(anim.root_translation, [[1, 2, 3]])
