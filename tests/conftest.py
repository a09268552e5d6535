"""Shared test helpers: where ../shared is, and seeded random rotations."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


def shared(*parts: str) -> Path:
    """Path inside ../shared, or skip the test with the reason when it is not there."""
    p = SHARED.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} not present (tests read third-party assets from ../shared)")
    return p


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
