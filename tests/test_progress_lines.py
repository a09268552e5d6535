"""``IMURIG_PROGRESS=lines``: the stages of a command as lines on stderr, for a program that runs
imurig and shows its progress (the Blender add-on reads them into Blender's status bar)."""

from __future__ import annotations

import os
import re
from pathlib import Path

import imurig.samples


def _retarget(run_cli, tmp_path, env):
    clip = Path(imurig.samples.__file__).parent / "files" / "jumping_jacks.bvh"
    rec = tmp_path / "rec.csv"
    made = run_cli("synth", clip, "--sensors", "paper", "--duration", "2", "-o", rec)
    assert made.returncode == 0, made.stderr
    return run_cli("retarget", rec, "--rig", "a", "-o", tmp_path / "out.bvh", env=env)


def test_each_stage_is_one_line_in_order(run_cli, tmp_path):
    r = _retarget(run_cli, tmp_path, {**os.environ, "IMURIG_PROGRESS": "lines"})
    assert r.returncode == 0, r.stderr
    lines = re.findall(r"^imurig-progress (\d+)/(\d+) (.+)$", r.stderr, flags=re.M)
    assert [int(k) for k, _, _ in lines] == list(range(1, len(lines) + 1))
    assert len(lines) >= 3 and {n for _, n, _ in lines} == {str(len(lines))}
    assert lines[0][2].startswith("reading") and lines[-1][2].startswith("writing")


def test_without_the_variable_nothing_is_printed(run_cli, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "IMURIG_PROGRESS"}
    r = _retarget(run_cli, tmp_path, env)
    assert r.returncode == 0, r.stderr
    assert "imurig-progress" not in r.stderr
