"""The test infrastructure itself: the count of tests skipped for want of ../shared, seeds,
and the command-line runner."""

import subprocess
import sys

from .conftest import REPO, seed

TINY = '''
import pytest
from tests.conftest import shared

def test_reads_an_asset():
    assert shared("assets", "x.txt").read_text() == "x"

@pytest.mark.needs_assets("data")
def test_marked():
    assert True

def test_needs_nothing():
    assert True

def test_skips_for_another_reason():
    pytest.skip("blender not installed")
'''


def _pytest(tmp_path, shared_dir):
    (tmp_path / "test_tiny.py").write_text(TINY)
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    env = {"IMURIG_SHARED": str(shared_dir), "PATH": "/usr/bin:/bin",
           "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "tests.conftest", "-rs",
                           "-p", "no:cacheprovider", "-c", str(tmp_path / "pytest.ini"),
                           str(tmp_path / "test_tiny.py")], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_summary_counts_the_tests_skipped_for_missing_shared(tmp_path):
    r = _pytest(tmp_path, tmp_path / "no-such-folder")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 passed, 3 skipped" in r.stdout
    # the marker and shared() both count; the skip for another reason does not
    assert f"needs_assets: 2 test(s) skipped, {tmp_path / 'no-such-folder'} not present" \
        in r.stdout


def test_no_count_when_the_assets_are_there(tmp_path):
    assets = tmp_path / "shared"
    (assets / "assets").mkdir(parents=True)
    (assets / "data").mkdir()
    (assets / "assets" / "x.txt").write_text("x")
    r = _pytest(tmp_path, assets)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "3 passed, 1 skipped" in r.stdout and "needs_assets" not in r.stdout


def test_seeds_are_the_same_in_every_process():
    code = "from tests.conftest import seed; print(seed('ZXY', True, 1.5))"
    runs = {subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                           text=True, env={"PYTHONHASHSEED": h, "PATH": "/usr/bin:/bin"},
                           timeout=120).stdout.strip() for h in ("1", "2", "random")}
    assert runs == {str(seed("ZXY", True, 1.5))}
    assert seed("ZXY", True, 1.5) != seed("ZXY", False, 1.5)


def test_run_cli_runs_the_command_line(run_cli, tmp_path):
    r = run_cli("retarget", tmp_path / "missing.csv", "--rig", "a", "-o", tmp_path / "x.bvh")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "missing.csv" in r.stderr
