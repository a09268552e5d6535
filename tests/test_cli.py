"""The command line, end to end, as a user runs it."""

import json
import re

import numpy as np
import pygltflib
import pytest

from imurig.io.csv import write_recording_csv
from imurig.synth import arm_circles, virtual_recording

from .conftest import imurig_cli as imurig
from .conftest import shared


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


def _float_rows(g, i: int) -> np.ndarray:
    acc = g.accessors[i]
    view = g.bufferViews[acc.bufferView]
    n = {"VEC3": 3, "VEC4": 4}[acc.type]
    assert acc.componentType == 5126 and view.byteStride in (None, 0, 4 * n)
    return np.frombuffer(g.binary_blob(), "<f4", acc.count * n,
                         (view.byteOffset or 0) + (acc.byteOffset or 0)).reshape(-1, n)


def _same_bytes(a, b, i: int, j: int | None = None) -> bool:
    j = i if j is None else j
    va, vb = a.bufferViews[a.accessors[i].bufferView], b.bufferViews[b.accessors[j].bufferView]
    return a.binary_blob()[va.byteOffset:va.byteOffset + va.byteLength] == \
        b.binary_blob()[vb.byteOffset:vb.byteOffset + vb.byteLength]


def test_retarget_onto_robot_expressive_keeps_meshes_and_skin(tmp_path, recording):
    """Everything of the character is kept byte for byte, except its skin weights that do
    not sum to 1 (up to 1.07; glTF forbids it): those are rescaled into a new accessor, each
    vertex's weights in the same proportions, with a warning. --keep-mesh keeps them too."""
    rig = shared("assets", "characters", "quaternius_RobotExpressive.glb")
    out, kept = tmp_path / "robot.glb", tmp_path / "robot-kept.glb"
    r = imurig("retarget", recording, "--rig", rig, "--heading", "40", "-o", out)
    assert r.returncode == 0, r.stderr
    assert "skin-weight accessor" in r.stderr and "--keep-mesh" in r.stderr
    r = imurig("retarget", recording, "--rig", rig, "--heading", "40", "--keep-mesh", "-o", kept)
    assert r.returncode == 0, r.stderr
    assert "rescaled" not in r.stderr
    a, b, k = (pygltflib.GLTF2().load(str(p)) for p in (rig, out, kept))
    ja, jb, jk = (json.loads(g.gltf_to_json()) for g in (a, b, k))
    for g in (b, k):
        assert len(g.animations) == len(a.animations) + 1
    for part in ("skins", "materials", "nodes"):
        assert ja[part] == jb[part] == jk[part]
    assert ja["meshes"] == jk["meshes"]
    used = {p.attributes.POSITION for m in a.meshes for p in m.primitives}
    used |= {s.inverseBindMatrices for s in a.skins}
    for i in used:
        assert jb["accessors"][i] == ja["accessors"][i] == jk["accessors"][i]
        assert _same_bytes(a, b, i) and _same_bytes(a, k, i)
    rescaled = 0
    for ma, mb, mk in zip(a.meshes, b.meshes, k.meshes, strict=True):
        for pa, pb, pk in zip(ma.primitives, mb.primitives, mk.primitives, strict=True):
            da, db = pa.attributes.__dict__, pb.attributes.__dict__
            assert {n: v for n, v in da.items() if n != "WEIGHTS_0"} == \
                {n: v for n, v in db.items() if n != "WEIGHTS_0"}
            assert pa.indices == pb.indices and pa.material == pb.material
            if pa.attributes.WEIGHTS_0 is None:
                continue
            assert _same_bytes(a, k, pa.attributes.WEIGHTS_0, pk.attributes.WEIGHTS_0)
            w0 = _float_rows(a, pa.attributes.WEIGHTS_0)
            w1 = _float_rows(b, pb.attributes.WEIGHTS_0)
            np.testing.assert_allclose(w1.sum(axis=1), 1.0, atol=2e-6)
            np.testing.assert_allclose(w1 * w0.sum(axis=1, keepdims=True), w0, atol=2e-6)
            rescaled += int(np.abs(w0.sum(axis=1) - 1).max() > 1e-3)
    assert rescaled > 0  # the source really is off, so the test can fail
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
    data = np.loadtxt([ln for ln in text.splitlines() if not ln.startswith("#")][1:],
                      delimiter=",")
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
    e = error_of(imurig("retarget", rec, "--rig", "a", "--heading", "pelvis:+x", "-o",
                        tmp_path / "x.bvh"))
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
