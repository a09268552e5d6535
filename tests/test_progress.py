"""Progress bars: on a terminal (a pseudo-terminal here) long commands draw a tqdm bar with an
ETA on stderr; piped, or with --quiet, they print none."""

from __future__ import annotations

import errno
import fcntl
import os
import pty
import re
import select
import shutil
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

BAR = re.compile(r"\d+/\d+ \[\d\d:\d\d<")     # tqdm's "n/total [elapsed<remaining": the ETA
BAR_MARKS = ("\r", "%|", "step/s", "frame/s", "sensor/s")


def imurig_cmd(*args) -> list[str]:
    return [sys.executable, "-m", "imurig", *map(str, args)]


def on_a_terminal(cmd: list[str], cwd: Path, deadline_s: float = 600) -> tuple[int, str]:
    """Run ``cmd`` with stdout and stderr on a pseudo-terminal; (exit code, what it showed)."""
    master, slave = pty.openpty()
    # a terminal has a size (a fresh pseudo-terminal's is 0 x 0, where tqdm draws nothing)
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    env = dict(os.environ, TERM="xterm")
    p = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave,
                         env=env)
    os.close(slave)
    chunks = []
    end = time.monotonic() + deadline_s
    try:
        while time.monotonic() < end:
            ready, _, _ = select.select([master], [], [], 1.0)
            if not ready:
                if p.poll() is not None:
                    break
                continue
            try:
                data = os.read(master, 65536)
            except OSError as e:  # EIO: the child closed the terminal
                if e.errno != errno.EIO:
                    raise
                break
            if not data:
                break
            chunks.append(data)
        code = p.wait(timeout=max(1.0, end - time.monotonic()))
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
            p.wait()
    return code, b"".join(chunks).decode("utf-8", "replace")


@pytest.fixture(scope="module")
def samples(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("progress")
    r = subprocess.run(imurig_cmd("samples", "-o", tmp / "samples"), capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return tmp


WALK = ("samples/walking/IMUData", "--map", "samples/walking/myIMUMappings.xml",
        "--heading", "pelvis:+z")
COMMANDS = {
    "retarget": ("retarget", *WALK, "--rig", "a", "-o", "{out}.bvh"),
    "fuse": ("fuse", "samples/broad_rotation.csv", "-o", "{out}.csv"),
    "synth": ("synth", "samples/jumping_jacks.bvh", "--sensors", "full", "-o", "{out}.csv"),
    "evaluate": ("evaluate", "samples/jumping_jacks.bvh", "--truth",
                 "samples/jumping_jacks.bvh"),
    "batch": ("batch", *WALK, "--rig", "a", "b", "--format", "bvh", "-o", "{out}"),
}


def args_for(name: str, out: str) -> list[str]:
    return [a.format(out=out) for a in COMMANDS[name]]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_terminal_sees_a_bar_with_an_eta(samples, name):
    code, shown = on_a_terminal(imurig_cmd(*args_for(name, f"tty-{name}")), samples)
    assert code == 0, shown
    assert BAR.search(shown), shown
    assert "\r" in shown  # redrawn in place


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_piped_output_has_no_bar(samples, name):
    r = subprocess.run(imurig_cmd(*args_for(name, f"pipe-{name}")), cwd=samples,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    for mark in BAR_MARKS:
        assert mark not in r.stderr and mark not in r.stdout, (mark, r.stderr)
    assert not BAR.search(r.stderr)


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_quiet_keeps_a_terminal_free_of_bars(samples, name):
    code, shown = on_a_terminal(imurig_cmd(*args_for(name, f"quiet-{name}"), "--quiet"),
                                samples)
    assert code == 0, shown
    assert not BAR.search(shown) and "%|" not in shown, shown


def test_a_gif_render_counts_its_frames_on_a_terminal(samples):
    if not (os.environ.get("IMURIG_CHROMIUM") or shutil.which("chromium")):
        pytest.skip("Chromium not found (apt-get install chromium, or set IMURIG_CHROMIUM)")
    code, shown = on_a_terminal(imurig_cmd("render", "samples/jumping_jacks.bvh", "--frames",
                                           "0:60", "--fps", "30", "--size", "200x150",
                                           "-o", "jumps.gif"), samples)
    assert code == 0, shown
    m = BAR.findall(shown)
    assert m and re.search(r"\d+/(\d+) \[", shown).group(1) != "1", shown
    assert "frame" in shown
    assert (samples / "jumps.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_library_calls_draw_no_bar_unless_enabled():
    from imurig import progress

    assert not progress.enabled()
    assert progress.bar(range(3)).disable is True  # a library user gets no bar by default
    assert list(progress.bar(range(3))) == [0, 1, 2]  # a disabled bar still iterates


def test_the_command_leaves_a_library_callers_choice_as_it_was(tmp_path):
    # imurig.cli.main run in-process turns bars on for its own work only
    from imurig import progress
    from imurig.cli import main

    assert not progress.enabled()
    assert main(["demo", "-o", str(tmp_path / "demo")]) == 0
    assert not progress.enabled()
    assert main(["info", str(tmp_path / "missing.csv")]) == 2  # an error path too
    assert not progress.enabled()
