"""`imurig samples -o DIR`: the shipped sample files, each attributed and licensed, written
exactly, readable by imurig, and cut from the originals as samples/README.md says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from imurig.recording import read_recording
from imurig.rigs import load_rig
from imurig.samples import FILES, LICENSES, README, shipped
from tests.conftest import shared


def imurig(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "imurig", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("samples") / "samples"
    r = imurig("samples", "-o", out)
    assert r.returncode == 0, r.stderr
    return out


def test_every_shipped_file_is_written_byte_for_byte(written):
    files = shipped()
    assert {p.relative_to(written).as_posix() for p in written.rglob("*") if p.is_file()} \
        == set(files)
    for rel, src in files.items():
        assert (written / rel).read_bytes() == src.read_bytes(), rel


def test_each_file_has_its_attribution_and_licence_text():
    text = README.read_text(encoding="utf-8")
    rows = [s for s in text.splitlines() if s.startswith("| `")]
    data = [p for p in FILES.rglob("*") if p.is_file()]
    for p in data:
        rel = p.relative_to(FILES).as_posix()
        row = next((r for r in rows if f"`{rel}`" in r or
                    (p.parent.name == "IMUData" and "walking/IMUData/" in r)), None)
        assert row is not None, f"{rel} has no line in samples/README.md"
        named = re.findall(r"LICENSES/([\w.-]+)", row)
        assert named and all((LICENSES / n).is_file() for n in named), row
    assert "NonCommercial" not in text.replace("Nothing here is NonCommercial", "")
    for f in LICENSES.iterdir():  # no licence text that forbids commercial use
        body = f.read_text(encoding="utf-8")
        assert "NonCommercial" not in body and "Mixamo" not in body, f.name
    assert not any(re.search(r"mixamo|readyplayer|rpm_", p.name, re.I) for p in data)


def test_the_recordings_are_as_long_as_promised_and_readable():
    walk = read_recording(FILES / "walking" / "IMUData",
                          sensor_map=FILES / "walking" / "myIMUMappings.xml")
    assert len(walk.sensors) == 8 and walk.rate == pytest.approx(100.0)
    assert 10.0 <= walk.duration <= 15.0
    assert set(walk.bones.values()) >= {"hips", "leftUpperLeg", "rightLowerLeg", "leftFoot"}
    q = walk.q_GS
    assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-3)  # rotation matrices kept
    jumps = load_rig(FILES / "jumping_jacks.bvh")
    assert jumps.humanoid and "hips" in jumps.humanoid
    text = (FILES / "jumping_jacks.bvh").read_text()
    n = int(re.search(r"Frames:\s*(\d+)", text).group(1))
    dt = float(re.search(r"Frame Time:\s*([\d.]+)", text).group(1))
    assert dt == pytest.approx(1 / 60, rel=1e-3) and 8.0 <= n * dt <= 15.0
    from imurig.raw import read_raw

    raw = read_raw(FILES / "broad_rotation.csv")
    assert raw.acc.shape[1] == 1 and 10.0 <= raw.times[-1] - raw.times[0] <= 15.0
    # at rest at the start, the accelerometer measures gravity (m/s², as its header says)
    assert np.linalg.norm(raw.acc[:50, 0], axis=-1).mean() == pytest.approx(9.81, abs=0.3)
    # a sample for fuse shows both what fusion needs: a rest (the gyroscope bias) and motion
    rate = np.rad2deg(np.linalg.norm(raw.gyr[:, 0], axis=-1))
    assert rate[raw.times < 4.0].max() < 2.0 and rate.max() > 500.0
    for name in ("CesiumMan.glb", "RobotExpressive.glb", "sphere.vrm"):
        rig = load_rig(FILES / name)
        assert {"hips", "leftUpperArm", "rightLowerLeg"} <= set(rig.humanoid), name


def test_the_cuts_are_the_originals_unchanged():
    walk = shared("data", "opensense_walking_xsens8")
    for f in sorted((FILES / "walking" / "IMUData").glob("*.txt")):
        cut = f.read_bytes()
        assert (walk / "IMUData" / f.name).read_bytes().startswith(cut), f.name
    assert (FILES / "walking" / "myIMUMappings.xml").read_bytes() == \
        (walk / "myIMUMappings.xml").read_bytes()
    chars = shared("assets", "characters")
    for mine, theirs in (("CesiumMan.glb", "khronos_CesiumMan.glb"),
                         ("RobotExpressive.glb", "quaternius_RobotExpressive.glb"),
                         ("sphere.vrm", "vrm0_sphere.vrm")):
        assert (FILES / mine).read_bytes() == (chars / theirs).read_bytes(), mine
    original = shared("assets", "motions", "cmu_13_29_jumpingjacks.bvh").read_text()
    frames = original.split("Frame Time:", 1)[1].splitlines()[1:]
    cut = (FILES / "jumping_jacks.bvh").read_text().split("Frame Time:", 1)[1].splitlines()[1:]
    assert cut == frames[:2 * len(cut):2]  # every second frame, unchanged
    from imurig.io.broad import read_broad
    from imurig.raw import read_raw

    trial = read_broad(shared("data", "broad", "07_undisturbed_fast_rotation_B.hdf5"))
    mine = read_raw(FILES / "broad_rotation.csv")
    i0 = int(round(20.0 * trial.report.rate_hz))  # the cut starts 20 s in
    part = slice(i0, i0 + mine.times.size)
    assert np.allclose(mine.times, trial.times[part] - trial.times[i0], atol=1e-6)
    for signal in ("acc", "gyr", "mag"):
        assert np.allclose(getattr(mine, signal), getattr(trial, signal)[part], rtol=1e-6,
                           atol=1e-6), signal


def test_a_second_run_is_a_no_op_and_other_content_is_kept(written):
    r = imurig("samples", "-o", written)
    assert r.returncode == 0, r.stderr
    mine = written / "CesiumMan.glb"
    mine.write_bytes(b"my own character")
    r = imurig("samples", "-o", written)
    assert r.returncode == 2 and "--force" in r.stderr and "Traceback" not in r.stderr
    assert mine.read_bytes() == b"my own character"
    r = imurig("samples", "-o", written, "--force")
    assert r.returncode == 0 and mine.read_bytes() == (FILES / "CesiumMan.glb").read_bytes()


def test_an_output_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "samples"
    f.write_text("keep")
    r = imurig("samples", "-o", f)
    assert r.returncode == 2 and "not a folder" in r.stderr and f.read_text() == "keep"


def test_help_shows_an_example():
    r = imurig("samples", "--help")
    assert r.returncode == 0 and "imurig samples -o samples" in r.stdout


def test_links_in_the_output_folder_are_never_written_through(tmp_path):
    out, elsewhere = tmp_path / "samples", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    victim = elsewhere / "victim.txt"
    victim.write_text("keep")
    (out / "README.md").symlink_to(victim)
    (out / "walking").symlink_to(elsewhere, target_is_directory=True)
    for extra in ((), ("--force",)):
        r = imurig("samples", "-o", out, *extra)
        assert r.returncode == 2 and "symbolic link" in r.stderr, r.stderr
    assert victim.read_text() == "keep" and sorted(elsewhere.iterdir()) == [victim]
