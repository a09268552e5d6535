"""The command line, end to end, as a user runs it."""

import json
import re
import subprocess
import sys

import numpy as np
import pygltflib
import pytest

from imurig.io.csv import write_recording_csv
from imurig.synth import arm_circles, virtual_recording

from .conftest import shared


def imurig(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "imurig", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    t, truth = arm_circles(rate=30.0)
    rec = virtual_recording(t, truth, frame="enu", heading_deg=40.0, seed=11)
    return write_recording_csv(rec, tmp_path_factory.mktemp("rec") / "arm.csv")


def test_demo_error_below_1e6_degrees_and_files_read_back(tmp_path):
    r = imurig("demo", "-o", tmp_path / "demo")
    assert r.returncode == 0, r.stderr
    err = float(re.search(r"MAX ANGULAR ERROR: (\S+) degrees", r.stdout).group(1))
    assert err < 1e-6
    trips = [float(x) for x in re.findall(r"within (\S+)°\)", r.stdout)]
    assert len(trips) == 4 and max(trips) < 1e-4
    for v in "ab":
        assert (tmp_path / "demo" / f"modeling-{v}.bvh").stat().st_size > 0
        assert (tmp_path / "demo" / f"modeling-{v}.glb").stat().st_size > 0


def test_help_has_examples():
    for cmd in ("retarget", "demo", "info"):
        r = imurig(cmd, "--help")
        assert r.returncode == 0 and "example" in r.stdout


def test_retarget_onto_robot_expressive_keeps_meshes_and_skin(tmp_path, recording):
    rig = shared("assets", "characters", "quaternius_RobotExpressive.glb")
    out = tmp_path / "robot.glb"
    r = imurig("retarget", recording, "--rig", rig, "--heading", "40", "-o", out)
    assert r.returncode == 0, r.stderr
    a, b = pygltflib.GLTF2().load(str(rig)), pygltflib.GLTF2().load(str(out))
    assert len(b.animations) == len(a.animations) + 1
    ja, jb = json.loads(a.gltf_to_json()), json.loads(b.gltf_to_json())
    for part in ("meshes", "skins", "materials", "nodes"):
        assert ja[part] == jb[part]
    blob_a, blob_b = a.binary_blob(), b.binary_blob()
    used = {p.attributes.POSITION for m in a.meshes for p in m.primitives}
    used |= {s.inverseBindMatrices for s in a.skins}
    for i in used:
        acc = a.accessors[i]
        assert jb["accessors"][i] == ja["accessors"][i]
        va, vb = a.bufferViews[acc.bufferView], b.bufferViews[acc.bufferView]
        assert blob_a[va.byteOffset:va.byteOffset + va.byteLength] == \
            blob_b[vb.byteOffset:vb.byteOffset + vb.byteLength]
    # BVH of the same run uses the rig's joint names
    out_bvh = tmp_path / "robot.bvh"
    r = imurig("retarget", recording, "--rig", rig, "--heading", "40", "-o", out_bvh)
    assert r.returncode == 0, r.stderr
    names = re.findall(r"(?:ROOT|JOINT)\s+(\S+)", out_bvh.read_text())
    joints = {n for s in a.skins for n in (a.nodes[j].name for j in s.joints)}
    assert len(names) > 20 and set(names) <= joints


def test_csv_output_in_unity_frame(tmp_path, recording):
    out = tmp_path / "anim.csv"
    r = imurig("retarget", recording, "--rig", "b", "--heading", "40", "--target-frame",
               "unity", "-o", out)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert text.startswith("# frame: unity")
    data = np.loadtxt(out, delimiter=",", comments="#", skiprows=4)
    q = data[:, 4:].reshape(len(data), -1, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1, atol=1e-6)


def test_bvh_channel_order_option(tmp_path, recording):
    out = tmp_path / "a.bvh"
    r = imurig("retarget", recording, "--rig", "a", "--heading", "40", "--bvh-order", "yxz",
               "-o", out)
    assert r.returncode == 0, r.stderr
    assert "CHANNELS 3 Yrotation Xrotation Zrotation" in out.read_text()


def error_of(r):
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    return r.stderr


def test_errors_unknown_bone_in_map(tmp_path, recording):
    m = tmp_path / "m.toml"
    m.write_text('[sensors]\n"hips" = "pelvisBone"\n')
    e = error_of(imurig("retarget", recording, "--rig", "a", "--map", m, "-o", tmp_path / "x.bvh"))
    assert "m.toml:2" in e and "unknown bone 'pelvisBone'" in e and "fix:" in e


def test_errors_missing_pelvis_when_heading_needs_it(tmp_path):
    t, truth = arm_circles(rate=20.0)
    truth.pop("hips")
    rec = write_recording_csv(virtual_recording(t, truth), tmp_path / "nohips.csv")
    e = error_of(imurig("retarget", rec, "--rig", "a", "-o", tmp_path / "x.bvh"))
    assert "heading needs a sensor on 'hips'" in e and "--heading DEG" in e


def test_errors_malformed_header(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("time,hips.w,hips.x,hips.y\n0,1,0,0\n")
    e = error_of(imurig("retarget", p, "--rig", "a", "-o", tmp_path / "x.bvh"))
    assert "bad.csv:1" in e and "hips.z" in e


def test_errors_rig_without_humanoid(tmp_path, recording):
    rig = tmp_path / "crane.bvh"
    rig.write_text("HIERARCHY\nROOT base\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation "
                   "Yrotation\n JOINT boom\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Zrotation Xrotation "
                   "Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 1\n"
                   "Frame Time: 0.033333\n0 0 0 0 0 0\n")
    e = error_of(imurig("retarget", recording, "--rig", rig, "-o", tmp_path / "x.bvh"))
    assert "crane.bvh" in e and "no recognisable humanoid" in e


def test_errors_output_would_overwrite_input(recording):
    e = error_of(imurig("retarget", recording, "--rig", "a", "-o", recording))
    assert "refusing to overwrite" in e


def test_info_on_recording_and_rig(recording):
    r = imurig("info", recording)
    assert r.returncode == 0 and "frame: enu" in r.stdout and "rightHand" in r.stdout
    r = imurig("info", "b", "--json")
    assert r.returncode == 0 and '"facing": "+z"' in r.stdout


def test_repair_mesh_rescales_robot_weights(tmp_path, recording):
    rig = shared("assets", "characters", "quaternius_RobotExpressive.glb")
    out = tmp_path / "fixed.glb"
    r = imurig("retarget", recording, "--rig", rig, "--heading", "40", "--repair-mesh", "-o", out)
    assert r.returncode == 0, r.stderr
    g = pygltflib.GLTF2().load(str(out))
    blob = g.binary_blob()
    for m in g.meshes:
        for p in m.primitives:
            if p.attributes.WEIGHTS_0 is None:
                continue
            acc = g.accessors[p.attributes.WEIGHTS_0]
            view = g.bufferViews[acc.bufferView]
            assert acc.componentType == 5126  # float weights in this file
            w = np.frombuffer(blob, np.float32, acc.count * 4,
                              view.byteOffset + (acc.byteOffset or 0)).reshape(-1, 4)
            np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=2e-6)
