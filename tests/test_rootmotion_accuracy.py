"""Root motion against motion capture: CMU walking and playground clips with virtual sensors
strapped on at random, onto four rigs (the Mixamo Soldier and X Bot, two A-pose rigs),
judged by imurig.rooteval against the clip's own root path (bench/rootmotion.py makes the
table of docs/accuracy.md)."""

from __future__ import annotations

import pytest
from bench.rootmotion import RIGS, cell

from .conftest import shared

pytestmark = pytest.mark.needs_assets("assets", "motions")


@pytest.fixture(scope="module")
def walking():
    shared("assets", "motions", "cmu_131_01_walk_3dsmax.bvh")
    return [cell("cmu_131_01_walk_3dsmax.bvh", r, seed=3) for r in RIGS]


@pytest.fixture(scope="module")
def playground():
    shared("assets", "motions", "cmu_01_01_playground.bvh")
    return [cell("cmu_01_01_playground.bvh", r, seed=4) for r in RIGS]


def test_walking_feet_stay_on_the_floor_and_do_not_slide(walking):
    for c in walking:
        assert c.stances >= 20, c
        assert c.skate_median_cm <= 1.0, c
        assert c.on_floor_pct >= 95.0, c
        assert c.below_cm <= 1.0, c
        assert c.distance_cm > 300, c  # the clip walks several metres


def test_the_character_never_sinks_below_its_floor(playground):
    for c in playground:
        assert c.below_cm <= 1.0, c
        assert c.skate_median_cm <= 1.0, c
        assert c.flight_frames > 0, c  # the forward jumps are seen as flight


def test_the_hips_follow_the_jumps_of_the_playground_clip(playground):
    # the X Bot and Ready Player Me travel the clip's 13 m of forward jumps and turns within 5 %
    for c in playground:
        if c.rig in ("mixamo_Xbot_blender.glb", "rpm_brunette-t.glb"):
            assert c.path_error_pct <= 5.0, c
