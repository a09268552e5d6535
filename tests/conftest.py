"""Shared test helpers: where ../shared is (and how many tests it skipped), the command line
in a subprocess, seeds, optional dependencies, and the frames' axes written by hand."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: ../shared, the third-party assets and real data; IMURIG_SHARED points elsewhere (a test of
#: the skip count points it at a folder that does not exist)
SHARED = Path(os.environ.get("IMURIG_SHARED", REPO.parent / "shared"))
#: every skip for a missing asset says this, so that the summary can count them
ASSETS_REASON = "tests read third-party assets from ../shared"


def missing_assets(path: Path):
    """Skip the test: ``path`` (under ../shared) is not there."""
    pytest.skip(f"{path} not present ({ASSETS_REASON})")


def shared(*parts: str) -> Path:
    """Path inside ../shared, or skip the test with the reason when it is not there."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        missing_assets(p)
    return p


def pytest_configure(config):
    config.addinivalue_line("markers", "needs_assets(*parts): the test reads ../shared/PARTS "
                                       "(default ../shared itself) and is skipped without it")


def pytest_runtest_setup(item):
    for mark in item.iter_markers("needs_assets"):
        shared(*mark.args)


def pytest_terminal_summary(terminalreporter):
    """Say how many tests did not run for want of ../shared: a green run without the assets
    tests far less than one with them."""
    skipped = terminalreporter.stats.get("skipped", [])
    n = sum(1 for r in skipped
            if isinstance(r.longrepr, tuple) and ASSETS_REASON in str(r.longrepr[-1]))
    if n:
        terminalreporter.write_line(f"needs_assets: {n} test(s) skipped, {SHARED} not present "
                                    "(the third-party assets and real data)", yellow=True)


def seed(*key) -> int:
    """A deterministic seed from any printable key (``hash()`` of a str changes per run)."""
    return zlib.crc32(repr(key).encode())


# Optional dependencies (the extras of pyproject.toml) are guarded one way: `needs(module)` marks
# a test, `optional(module)` imports the module or skips, `have(module)` tells a test that only
# checks more with it.

def have(module: str) -> bool:
    """Whether the optional dependency ``module`` is installed."""
    return importlib.util.find_spec(module) is not None


def _without(module: str) -> str:
    return f"optional dependency {module} not installed"


def needs(module: str):
    """A skip mark for a test of an optional dependency that is not installed."""
    return pytest.mark.skipif(not have(module), reason=_without(module))


def optional(module: str):
    """The optional dependency ``module``, imported, or skip the test (or module)."""
    return pytest.importorskip(module, reason=_without(module))


def imurig_cli(*args, cwd=None, timeout: float = 600, **kw) -> subprocess.CompletedProcess:
    """``python -m imurig ARGS`` as a user runs it: exit code and text output captured."""
    return subprocess.run([sys.executable, "-m", "imurig", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, **kw)


def stop_live(proc, timeout: float = 20) -> str:
    """Stop an ``imurig live`` child as a user does (Ctrl-C); returns its stderr."""
    proc.send_signal(signal.SIGINT)
    return proc.communicate(timeout=timeout)[1]


@pytest.fixture(scope="session")
def run_cli():
    """:func:`imurig_cli`: ``run_cli("info", path)`` -> CompletedProcess."""
    return imurig_cli


# Rows: the frame's x, y, z axes in the reference frame (x forward/north, y left/west, z up),
# written independently of frames.py from each convention's definition.
AXES_BY_HAND = {
    "xsens-nwu": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
    "enu": [[0, -1, 0], [1, 0, 0], [0, 0, 1]],
    "ned": [[1, 0, 0], [0, -1, 0], [0, 0, -1]],
    "unity": [[0, -1, 0], [0, 0, 1], [1, 0, 0]],
    "unreal": [[1, 0, 0], [0, -1, 0], [0, 0, 1]],
    "blender": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]],
    "gltf": [[0, 1, 0], [0, 0, 1], [1, 0, 0]],
    "bvh": [[0, 1, 0], [0, 0, 1], [1, 0, 0]],
    "opensim": [[1, 0, 0], [0, 0, 1], [0, -1, 0]],
}
