"""The README's 30-second tour, run line by line as written on the files `imurig samples`
writes, in an empty folder: every line exits 0 and leaves the files it names; the viewer line
answers its page and three.js while it runs; the Python example runs too."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
OUTPUT_FLAGS = ("-o", "--record", "--truth-out", "--cycles", "--plot")


def tour_blocks() -> tuple[list[str], str]:
    """The tour's shell lines (backslash continuations joined) and its Python example."""
    text = README.read_text(encoding="utf-8")
    section = text.split("## 30-second tour", 1)[1].split("\n## ", 1)[0]
    bash = re.search(r"```bash\n(.*?)```", section, re.S).group(1)
    python = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    lines = [s for s in bash.replace("\\\n", " ").splitlines() if s.strip()]
    return lines, python


def outputs(line: str) -> list[str]:
    words = shlex.split(line, comments=True)
    return [words[i + 1] for i, w in enumerate(words[:-1]) if w in OUTPUT_FLAGS]


def environment() -> dict:
    env = dict(os.environ)
    # the installed `imurig` first; a browser the viewer "opens" that does nothing
    env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
    env["BROWSER"] = "true"
    return env


def test_the_tour_has_the_lines_the_readme_promises():
    lines, python = tour_blocks()
    assert lines[0].startswith("imurig samples -o samples")
    commands = {shlex.split(s)[1] for s in lines}
    assert {"samples", "info", "retarget", "view", "render", "synth", "evaluate", "fuse",
            "live"} <= commands
    assert all(s.startswith("imurig ") for s in lines)
    # every input file it names is one the samples ship, or one an earlier line wrote
    made = {"samples"}
    for s in lines:
        words = shlex.split(s, comments=True)
        for prev, w in zip(words[1:], words[2:], strict=False):
            if prev in OUTPUT_FLAGS:
                continue
            if "/" in w or re.search(r"\.(glb|vrm|bvh|csv|xml)$", w):
                root = w.split("/", 1)[0].split(":", 1)[-1]
                assert root in made, (w, s)
        made.update(outputs(s))
    assert "load_rig(\"samples/" in python


def chromium() -> str | None:
    return os.environ.get("IMURIG_CHROMIUM") or shutil.which("chromium") or \
        shutil.which("chromium-browser") or shutil.which("google-chrome")


def run_view(line: str, cwd: Path, env: dict) -> None:
    """A viewer line as written; while it serves, its page and three.js answer 200."""
    p = subprocess.Popen(["bash", "-c", line], cwd=cwd, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        first = p.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+/)", first)
        assert m, first + (p.stderr.read() if p.poll() is not None else "")
        for path in ("", "three/three.js", "config.json"):
            with urllib.request.urlopen(m.group(1) + path, timeout=30) as r:
                assert r.status == 200, path
        assert p.wait(timeout=600) == 0, p.stderr.read()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_every_tour_line_runs_as_written(tmp_path):
    if chromium() is None:
        pytest.skip("the tour renders a picture: Chromium not found (apt-get install chromium)")
    lines, python = tour_blocks()
    env = environment()
    for line in lines:
        if line.startswith("imurig view "):
            run_view(line, tmp_path, env)
        else:
            r = subprocess.run(["bash", "-c", line], cwd=tmp_path, env=env,
                               capture_output=True, text=True, timeout=900)
            assert r.returncode == 0, f"{line}\n{r.stdout}\n{r.stderr}"
            assert "Traceback" not in r.stderr, line
        for out in outputs(line):
            assert (tmp_path / out).exists(), (line, out)
            if (tmp_path / out).is_file():
                assert (tmp_path / out).stat().st_size > 0, (line, out)
    assert (tmp_path / "samples" / "README.md").is_file()
    assert (tmp_path / "hero.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    take = (tmp_path / "take1.csv").read_text().splitlines()
    assert len([s for s in take if s and not s.startswith("#")]) > 100  # samples recorded
    r = subprocess.run([sys.executable, "-c", python], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "walk.bvh").read_text().startswith("HIERARCHY")


def test_the_prerequisites_are_listed_and_match_the_package():
    text = README.read_text(encoding="utf-8")
    pre = text.split("## Prerequisites", 1)[1].split("\n## ", 1)[0]
    for need in ("Chromium", "Blender", "ffmpeg", "Node only for development"):
        assert need in pre, need
    version = re.search(r"Python ≥ (\d+\.\d+)", pre).group(1)
    pyproject = (REPO / "pyproject.toml").read_text(encoding="utf-8")
    assert f'requires-python = ">={version}"' in pyproject
