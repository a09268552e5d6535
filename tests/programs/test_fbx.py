"""FBX output through Blender: a clear error without it; with it, the FBX Blender wrote is
imported again by Blender's stock FBX importer and its bones move as imurig's FK says."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from scipy.linalg import polar
from scipy.spatial.transform import Rotation

from imurig.animation import Animation
from imurig.errors import ImuRigError
from imurig.io.fbx import write_fbx

from .subjects import available, export
from .test_programs import (
    BLENDER_ENV,
    HERE,
    TOL_DEG,
    _basis,
    _blender,
    _blender_rest_offset,
    _deg,
    _rot,
)

FBX_SUBJECTS = ["builtin-b", "soldier"]
SECONDS = 3.0  # Blender bakes every frame; a short clip keeps the check fast


def test_without_blender_the_error_says_how_to_get_it(tmp_path, monkeypatch):
    from imurig.rigs import builtin_rig

    rig = builtin_rig("a")
    anim = Animation(rig, np.arange(3) / 30.0, np.tile(rig.rest_local, (3, 1, 1)))
    monkeypatch.setenv("PATH", str(tmp_path))  # no blender anywhere
    with pytest.raises(ImuRigError) as e:
        write_fbx(anim, tmp_path / "x.fbx")
    text = str(e.value)
    assert "blender" in text.lower() and "apt-get install blender" in text
    assert ".glb" in text and not (tmp_path / "x.fbx").exists()


@pytest.fixture(scope="module")
def fbx_round_trip(tmp_path_factory):
    exe = _blender()
    names = [n for n in FBX_SUBJECTS if n in available()]
    out = tmp_path_factory.mktemp("fbx")
    subjects, jobs = {}, []
    for n in names:
        e = export(n, out)
        k = int(np.searchsorted(e.anim.times, e.anim.times[0] + SECONDS))
        a = e.anim
        e.anim = Animation(a.skeleton, a.times[:k], a.local[:k], a.root_translation[:k])
        e.world = e.world[:k]
        e.sample = np.unique(np.linspace(0, k - 1, 7).round().astype(int))
        fbx = write_fbx(e.anim, out / f"{n}.fbx")
        assert fbx.stat().st_size > 0
        subjects[n] = e
        jobs.append({"file": str(fbx), "kind": "fbx", "times": e.times.tolist()})
    (out / "jobs.json").write_text(json.dumps(jobs))
    r = subprocess.run([exe, "-b", "--factory-startup", "--python-exit-code", "1", "-P",
                        str(HERE / "blender_dump.py"), "--", str(out / "jobs.json"),
                        str(out / "out.json")], env=BLENDER_ENV, cwd=out,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return subjects, dict(zip(names, json.loads((out / "out.json").read_text()), strict=True))


@pytest.mark.parametrize("name", FBX_SUBJECTS)
def test_fbx_reimported_by_blender_moves_every_humanoid_bone_as_imurig(name, fbx_round_trip,
                                                                       record_property):
    subjects, results = fbx_round_trip
    if name not in subjects:
        pytest.skip(f"subject {name} needs ../shared/assets")
    e, res = subjects[name], results[name]
    assert res["ok"], res.get("error")
    sk = e.anim.skeleton
    C = _basis("blender", sk.frame)
    A = np.asarray(res["armature_world"])
    G = _blender_rest_offset(e)  # Blender's rest, which its FBX exporter wrote
    worst = 0.0
    for bone, j in sk.humanoid.items():
        nm = sk.names[j]
        rest = Rotation.from_matrix(polar((A @ np.asarray(res["rest"][nm]))[:3, :3])[0])
        pose = Rotation.from_matrix([polar((A @ np.asarray(m))[:3, :3])[0]
                                     for m in res["pose"][nm]])
        rel = _rot(e.world[e.sample, j]) * _rot(e.rest_world[j]).inv() * G.inv()
        want = Rotation.from_matrix(C @ rel.as_matrix() @ C.T)
        err = float(_deg(want, pose * rest.inv()).max())
        assert err <= TOL_DEG, f"{name}.fbx: {bone} off by {err:.3f}°"
        worst = max(worst, err)
    record_property("max_deg", worst)
