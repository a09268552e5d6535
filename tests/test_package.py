"""The package as a user gets it: `python -m build` makes the sdist and the wheel, and the
wheel installed into a fresh venv outside the checkout runs demo, samples, retarget, view (the
page and its three.js answered with 200) and render (a PNG; without Chromium, the message
that says how to get it).

The fresh venv has no access to the checkout. Its dependencies are the ones this interpreter
already has (a path file), so no network is needed; with IMURIG_PACKAGE_INDEX=1 (CI) pip
installs them from the package index instead, as `pip install imurig` would.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import signal
import subprocess
import sys
import sysconfig
import tarfile
import urllib.request
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAX_WHEEL_BYTES = 6 * 1024 * 1024
SKIP_COPY = {".git", ".venv", ".venv-ci", "node_modules", "build", "dist", "__pycache__",
             ".pytest_cache", ".ruff_cache", ".hypothesis", "imurig-demo", "out"}
BIN = "Scripts" if os.name == "nt" else "bin"


def run(cmd, **kw) -> subprocess.CompletedProcess:
    kw.setdefault("timeout", 900)
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """sdist and wheel built by `python -m build` from a copy of the source tree."""
    if importlib.util.find_spec("build") is None:
        pytest.skip("the `build` package is not installed (pip install -e '.[test]')")
    if not (REPO / "pyproject.toml").is_file():
        pytest.skip("not a source checkout")
    tmp = tmp_path_factory.mktemp("package")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=lambda d, names: [
        n for n in names if n in SKIP_COPY or n.endswith(".egg-info")])
    # --no-isolation: the build back-end comes from this environment, not from the network
    r = run([sys.executable, "-m", "build", "--no-isolation", "--outdir", tmp / "dist", src])
    if r.returncode != 0 and "Missing dependencies" in r.stdout + r.stderr:
        pytest.skip("the build back-end (setuptools>=77) is not installed here: " +
                    (r.stdout + r.stderr).strip().splitlines()[-1])
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return tmp / "dist"


def wheel_of(dist: Path) -> Path:
    (w,) = dist.glob("imurig-*.whl")
    return w


def test_the_wheel_is_small_and_carries_the_viewer_samples_and_licences(dist):
    wheel = wheel_of(dist)
    assert wheel.stat().st_size <= MAX_WHEEL_BYTES
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta = Parser().parsestr(z.read(next(n for n in names
                                             if n.endswith(".dist-info/METADATA"))).decode())
    for f in ("imurig/viewer/three/three.js", "imurig/viewer/three/LICENSE",
              "imurig/viewer/index.html", "imurig/viewer/viewer.js",
              "imurig/samples/README.md", "imurig/samples/files/CesiumMan.glb",
              "imurig/samples/LICENSES/CC-BY-4.0.txt"):
        assert f in names, f
    assert not any(n.startswith(("tests/", "node_modules/")) for n in names)
    licences = {n.rsplit("/", 1)[-1] for n in names if ".dist-info/licenses/" in n}
    assert {"LICENSE", "Apache-2.0.txt", "CC-BY-4.0.txt", "CC0-1.0.txt"} <= licences
    assert meta["License-Expression"] == "MIT"
    assert meta["Requires-Python"] == ">=3.11"
    classifiers = meta.get_all("Classifier")
    assert "Programming Language :: Python :: 3.11" in classifiers
    assert any(r.startswith("tqdm") for r in meta.get_all("Requires-Dist"))


def test_the_sdist_carries_what_rebuilds_the_bundle_and_the_samples(dist):
    (sdist,) = dist.glob("imurig-*.tar.gz")
    with tarfile.open(sdist) as t:
        names = {n.split("/", 1)[1] for n in t.getnames() if "/" in n}
    for f in ("package.json", "package-lock.json", "web/build.mjs", "tools/make_samples.py",
              "LICENSE", "README.md", "src/imurig/viewer/three/three.js"):
        assert f in names, f


@pytest.fixture(scope="module")
def installed(dist, tmp_path_factory) -> tuple[Path, dict]:
    """A fresh venv outside the checkout with the wheel installed; (work folder, env)."""
    tmp = tmp_path_factory.mktemp("venv")
    venv = tmp / "venv"
    r = run([sys.executable, "-m", "venv", venv])
    assert r.returncode == 0, r.stderr
    py = venv / BIN / "python"
    if os.environ.get("IMURIG_PACKAGE_INDEX") == "1":
        r = run([py, "-m", "pip", "install", "-q", wheel_of(dist)])
    else:
        # the dependencies this interpreter has, imurig itself excluded (it is not on that
        # path: an editable install is found through a hook this path file does not load)
        site = Path(run([py, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"])
                    .stdout.strip())
        (site / "imurig-test-deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
        r = run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", wheel_of(dist)])
    assert r.returncode == 0, r.stdout + r.stderr
    work = tmp / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = str(venv / BIN) + os.pathsep + env.get("PATH", "")
    where = run([py, "-c", "import imurig; print(imurig.__file__)"], cwd=work, env=env)
    assert where.returncode == 0, where.stderr
    assert Path(where.stdout.strip()).is_relative_to(venv), where.stdout  # not the checkout
    return work, env


def imurig(installed, *args, **kw):
    work, env = installed
    return run(["imurig", *args], cwd=work, env=kw.pop("env", env), **kw)


@pytest.fixture(scope="module")
def demo(installed) -> Path:
    """`imurig demo` run from the wheel: its recording and characters."""
    work, _ = installed
    r = imurig(installed, "demo", "-o", "demo")
    assert r.returncode == 0, r.stderr
    return work / "demo"


def test_demo_samples_and_retarget_run_from_the_wheel(installed, demo):
    work, _ = installed
    assert (demo / "modeling-a.bvh").read_text().startswith("HIERARCHY")
    r = imurig(installed, "samples", "-o", "samples")
    assert r.returncode == 0, r.stderr
    assert (work / "samples" / "LICENSES" / "CC0-1.0.txt").is_file()
    r = imurig(installed, "retarget", "samples/walking/IMUData", "--map",
               "samples/walking/myIMUMappings.xml", "--heading", "pelvis:+z", "--rig",
               "samples/RobotExpressive.glb", "-o", "robot.glb")
    assert r.returncode == 0, r.stderr
    assert (work / "robot.glb").read_bytes()[:4] == b"glTF"


def test_view_serves_the_page_and_three_from_the_wheel(installed, demo):
    work, env = installed
    r = imurig(installed, "retarget", demo / "arm_circles.csv", "--rig", "a", "--heading", "63",
               "-o", "arm.bvh")
    assert r.returncode == 0, r.stderr
    p = subprocess.Popen(["imurig", "view", "arm.bvh", "--no-browser"], cwd=work, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = p.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", first)
        assert m, first + (p.stderr.read() if p.poll() is not None else "")
        with urllib.request.urlopen(m.group(1), timeout=30) as page:
            assert page.status == 200 and b"importmap" in page.read()
        with urllib.request.urlopen(m.group(1) + "three/three.js", timeout=30) as js:
            assert js.status == 200 and js.headers["Content-Type"].startswith("text/javascript")
            assert b"REVISION" in js.read()
        p.send_signal(signal.SIGINT)  # Ctrl+C: the viewer's way to stop
        assert p.wait(timeout=120) == 0, p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def chromium() -> str | None:
    return os.environ.get("IMURIG_CHROMIUM") or shutil.which("chromium") or \
        shutil.which("chromium-browser") or shutil.which("google-chrome")


def test_render_writes_a_png_from_the_wheel(installed, demo):
    work, _ = installed
    if chromium() is None:
        pytest.skip("Chromium not found (apt-get install chromium, or set IMURIG_CHROMIUM)")
    r = imurig(installed, "render", "demo/modeling-a.glb", "--frames", "5", "--size",
               "320x240", "-o", "shot.png")
    assert r.returncode == 0, r.stderr
    assert (work / "shot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_without_chromium_says_how_to_get_it(installed, demo):
    work, env = installed
    bare = {k: v for k, v in env.items() if k != "IMURIG_CHROMIUM"}
    bare["PATH"] = env["PATH"].split(os.pathsep)[0] + os.pathsep + "/usr/bin/false-dir"
    r = imurig(installed, "render", "demo/modeling-a.glb", "-o", "none.png", env=bare)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "Chromium" in r.stderr and "apt-get install chromium" in r.stderr
    assert not (work / "none.png").exists()
