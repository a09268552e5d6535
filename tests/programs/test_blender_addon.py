"""The Blender add-on (``imurig blender-addon``) in Blender 3.4, headless: it installs from the
zip, puts a synthesised recording on a character's own armature (the Mixamo Soldier, T-pose,
and CesiumMan, A-pose) as a new action at the scene's frame rate, and the posed bones' world
rotations equal the recording's truth within 0.05°. The truth is each segment's rotation
since the T-pose (:func:`.subjects.full_body_truth`, built with scipy), turned into Blender's
axes by the character's facing, which is read off its rest pose (its left side); nothing of
imurig's mapping builds the reference."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import imurig.samples
from imurig.commands.blender_addon import addon_zip
from imurig.io.csv import write_recording_csv
from imurig.rigs import load_rig

from .subjects import CHARS, HEADING_DEG, RATE, full_body_truth, recording

HERE = Path(__file__).resolve().parent
TOL_DEG = 0.05
RIGS = {"soldier": CHARS / "mixamo_Soldier.glb",
        "cesium-man": Path(imurig.samples.__file__).parent / "files" / "CesiumMan.glb"}


def _blender() -> str:
    exe = shutil.which("blender", path="/usr/bin:/bin")
    if exe is None:
        pytest.skip("blender not installed (CI: .ci/install.d/10-blender.sh)")
    return exe


def _imurig() -> str:
    exe = Path(sys.executable).parent / "imurig"
    if not exe.exists():
        pytest.skip(f"no imurig command beside {sys.executable} (pip install -e .)")
    return str(exe)


@pytest.fixture(scope="module")
def blender_run(tmp_path_factory):
    exe = _blender()
    work = tmp_path_factory.mktemp("blender-addon")
    (work / "imurig_blender.zip").write_bytes(addon_zip())
    rec = write_recording_csv(recording(), work / "arms_legs.csv")
    rigs = {n: p for n, p in RIGS.items() if p.exists()}
    if "soldier" not in rigs:
        pytest.skip("the Mixamo Soldier needs ../shared/assets")
    humanoid = {}
    jobs = []
    for name, glb in rigs.items():
        sk = load_rig(glb)  # for the bones' names only
        humanoid[name] = {b: sk.names[j] for b, j in sk.humanoid.items()}
        jobs.append({"rig": str(glb), "recording": str(rec), "heading": f"{HEADING_DEG:g}",
                     "fps": int(RATE), "bones": sorted(set(humanoid[name].values()))})
    (work / "garbage.csv").write_text("this is not a recording\n")
    errors = [{"recording": str(work / "missing.csv"), "rig": str(rigs["soldier"])},
              {"recording": str(rec), "rig": None},
              {"recording": str(work / "garbage.csv"), "rig": str(rigs["soldier"])}]
    spec = {"zip": str(work / "imurig_blender.zip"), "jobs": jobs, "errors": errors}
    (work / "spec.json").write_text(json.dumps(spec))
    env = {**os.environ, "PATH": "/usr/bin:/bin", "IMURIG_EXECUTABLE": _imurig(),
           "BLENDER_USER_SCRIPTS": str(work / "scripts"), "HOME": str(work)}
    r = subprocess.run([exe, "-b", "--factory-startup", "--python-exit-code", "1", "-P",
                        str(HERE / "blender_addon_check.py"), "--", str(work / "spec.json"),
                        str(work / "out.json")], env=env, cwd=work, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, f"blender failed:\n{r.stdout[-4000:]}\n{r.stderr[-4000:]}"
    out = json.loads((work / "out.json").read_text())
    return dict(zip(rigs, out["jobs"], strict=True)), out, humanoid


def _shoulder_facing(res, names) -> float:
    """The character's facing in Blender's world, radians about +z from +x: its left side from
    the rest heads of its upper arms (forward = left x up)."""
    left = np.subtract(res["rest_heads"][names["leftUpperArm"]],
                       res["rest_heads"][names["rightUpperArm"]])
    return float(np.arctan2(left[1], left[0]) - np.pi / 2)


def _errors(res, names, truth, psi: float) -> dict[str, float]:
    """Max angle (deg) per bone between Blender's world rotation since the T-pose and the truth
    turned into Blender's world by a character facing ``psi``."""
    F = Rotation.from_euler("z", psi)
    out = {}
    for bone, D in truth.items():
        if bone not in names:
            continue
        M = np.asarray(res["world"][names[bone]])[:, :3, :3]
        M = M / np.linalg.norm(M, axis=1, keepdims=True)  # armature scale out of the columns
        R = Rotation.from_matrix(M)
        got = R * R[0].inv()  # world rotation since the T-pose (frame 1 = t0)
        want = F * Rotation.from_quat(D, scalar_first=True) * F.inv()
        out[bone] = float(np.rad2deg((want.inv() * got).magnitude()).max())
    return out


def _fit_facing(res, names, truth) -> float:
    """The one facing (a yaw) that fits every bone best, searched near the shoulders' facing:
    the truth says how the subject moved relative to their own forward, the character's
    forward is the rig's to define (its hips; Blender turns the Soldier's rest on import)."""
    from scipy.optimize import minimize_scalar

    guess = _shoulder_facing(res, names)
    r = minimize_scalar(lambda p: max(_errors(res, names, truth, p).values()),
                        bounds=(guess - np.deg2rad(3), guess + np.deg2rad(3)), method="bounded",
                        options={"xatol": 1e-7})
    return float(r.x)


@pytest.mark.parametrize("name", list(RIGS))
def test_the_addon_poses_the_armature_as_the_truth(name, blender_run, record_property):
    runs, _, humanoid = blender_run
    if name not in runs:
        pytest.skip(f"{RIGS[name]} missing")
    res, names = runs[name], humanoid[name]
    assert res["result"] == ["FINISHED"]
    t, truth = full_body_truth()
    n = res["last"] - res["first"] + 1
    assert n == len(t)  # one key per sample: the recording's rate is the scene's (30 fps)
    assert res["rotation_modes"] == ["QUATERNION"]
    psi = _fit_facing(res, names, truth)
    assert abs(np.rad2deg(psi - _shoulder_facing(res, names))) < 2  # the facing is the body's
    err = _errors(res, names, truth, psi)
    where = max(err, key=err.get)
    worst = err[where]
    record_property("max_deg", worst)
    assert worst <= TOL_DEG, f"{name}: {where} off by {worst:.4f}° in Blender"
    moved = Rotation.from_matrix(np.asarray(res["world"][names["rightUpperArm"]])[:, :3, :3])
    assert np.rad2deg((moved * moved[0].inv()).magnitude()).max() > 60  # it really moves


def test_the_new_action_is_named_after_the_recording_and_fits_the_scene(blender_run):
    runs, _, _ = blender_run
    for res in runs.values():
        assert res["action"].startswith("arms_legs")
        assert res["first"] == 1 and res["frame_end"] >= res["last"]


def test_errors_reach_blenders_report_with_imurigs_message(blender_run):
    _, out, _ = blender_run
    missing, no_armature, garbage = out["errors"]
    assert "recording not found" in missing["error"]
    assert "armature" in no_armature["error"]
    # imurig's own message, passed through: what it expected and the fix
    assert "error:" in garbage["error"] and "fix" in garbage["error"], garbage
    assert out["menu"]


def test_the_zip_holds_one_addon_module_with_its_bl_info():
    import ast
    import io
    import zipfile

    z = zipfile.ZipFile(io.BytesIO(addon_zip()))
    assert z.namelist() == ["imurig_blender/__init__.py"]
    tree = ast.parse(z.read("imurig_blender/__init__.py"))
    info = next(ast.literal_eval(n.value) for n in tree.body
                if isinstance(n, ast.Assign) and getattr(n.targets[0], "id", "") == "bl_info")
    assert info["blender"] >= (3, 4, 0) and info["category"] == "Import-Export"
