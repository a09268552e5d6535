"""BVH joint naming: kept as the rig has them (what Blender and MotionBuilder bind by), or
portable for three.js (``--bvh-names portable``); three.js itself plays them in
``tests/programs/test_bvh_three.py``."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import imurig.samples
from imurig.errors import ImuRigError
from imurig.io.bvh import read_bvh
from imurig.mapping import retarget
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording
from imurig.validate import ImuRigWarning


@pytest.fixture(scope="module")
def anim():
    rig = load_rig("a")
    rig = dataclasses.replace(rig, names=[f"rig:{n}" for n in rig.names])
    t, truth = arm_circles(rate=30.0)
    rec = virtual_recording(t[:60], {b: q[:60] for b, q in truth.items()}, seed=3)
    return retarget(rec, rig)


def _joint_names(path) -> list[str]:
    return [ln.split()[1] for ln in path.read_text().splitlines()
            if ln.strip().split()[:1] in (["ROOT"], ["JOINT"])]


def test_kept_names_are_written_as_they_are_with_a_warning(anim, tmp_path):
    with pytest.warns(ImuRigWarning, match="--bvh-names portable"):
        out = anim.save(tmp_path / "keep.bvh")
    assert _joint_names(out)[0].startswith("rig:")


def test_portable_names_drop_the_reserved_characters_and_keep_the_motion(anim, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", ImuRigWarning)  # nothing to warn about
        port = anim.save(tmp_path / "portable.bvh", names="portable")
    names = _joint_names(port)
    assert not any(set(n) & set("[]:./") for n in names)
    assert set(names) == {n.replace(":", "") for n in anim.skeleton.names}
    back = read_bvh(port)
    src = anim.skeleton.names.index("rig:rightUpperArm")
    j = back.skeleton.names.index("rigrightUpperArm")
    a = Rotation.from_quat(anim.in_frame("bvh").world_relative_to_rest()[:, src],
                           scalar_first=True)
    b = Rotation.from_quat(back.world_relative_to_rest()[:, j], scalar_first=True)
    assert np.rad2deg((a.inv() * b).magnitude()).max() < 1e-4
    assert np.rad2deg(a.magnitude()).max() > 30  # the arm really moves


def test_an_unknown_naming_is_refused(anim, tmp_path):
    with pytest.raises(ImuRigError, match="keep or portable"):
        anim.save(tmp_path / "x.bvh", names="short")
    assert not (tmp_path / "x.bvh").exists()


def test_the_cli_flag_reaches_the_writer(run_cli, tmp_path):
    rec = tmp_path / "rec.csv"
    clip = Path(imurig.samples.__file__).parent / "files" / "jumping_jacks.bvh"
    r = run_cli("synth", clip, "--sensors", "paper", "--duration", "2", "-o", rec)
    assert r.returncode == 0, r.stderr
    bad = run_cli("retarget", str(rec), "--rig", "a", "--bvh-names", "short",
                  "-o", str(tmp_path / "o.bvh"))
    assert bad.returncode == 2 and "invalid choice" in bad.stderr
    ok = run_cli("retarget", str(rec), "--rig", "a", "--bvh-names", "portable",
                 "-o", str(tmp_path / "o.bvh"))
    assert ok.returncode == 0, ok.stderr
    assert _joint_names(tmp_path / "o.bvh")
