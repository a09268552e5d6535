"""Root motion against motion capture: CMU walking and playground clips with virtual sensors
strapped on at random, onto four rigs (the Mixamo Soldier and X Bot, two A-pose rigs),
judged by imurig.rooteval against the clip's own root path (bench/rootmotion.py makes the
table of docs/accuracy.md)."""

from __future__ import annotations

import numpy as np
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
        assert c.skate_max_cm <= 3.0, c  # the worst stance too: foot locking by the legs
        assert c.on_floor_pct >= 95.0, c
        assert c.below_cm <= 1.0, c
        assert c.distance_cm > 300, c  # the clip walks several metres


def test_the_character_never_sinks_below_its_floor(playground):
    for c in playground:
        assert c.below_cm <= 1.0, c
        assert c.skate_median_cm <= 1.0, c
        assert c.skate_max_cm <= 3.0, c
        assert c.flight_frames > 0, c  # the forward jumps are seen as flight


def test_foot_locking_turns_the_legs_by_a_few_degrees(walking, playground):
    # against the root alone: the thighs and shanks only, median over the frames it changed
    for c in walking + playground:
        assert 0 < c.lock_median_deg <= 2.5, c
        assert c.lock_max_deg <= 5.0 + 1e-6, c  # footlock.MAX_TURN_DEG


# the hips' path within 5 % of the distance at its worst moment; where it is not met
# (docs/accuracy.md says why), strict: a cell that starts meeting it must be moved here
PATH_NOT_MET: set[tuple[str, str]] = set()


def _path_cases():
    for clip in ("walk", "playground"):
        for rig in RIGS:
            marks = [pytest.mark.xfail(strict=True, reason="hips path above 5 % "
                                       "(docs/accuracy.md, Root motion)")] \
                if (clip, rig) in PATH_NOT_MET else []
            yield pytest.param(clip, rig, marks=marks, id=f"{clip}-{rig.removesuffix('.glb')}")


@pytest.mark.parametrize(("clip", "rig"), list(_path_cases()))
def test_the_hips_follow_the_clip_within_5_percent(clip, rig, walking, playground):
    c = next(c for c in (walking if clip == "walk" else playground) if c.rig == rig)
    assert c.path_error_pct <= 5.0, c


def test_the_real_walking_trial_walks_its_path_on_the_floor_with_arms_hanging():
    shared("data", "opensense_walking_xsens8")
    from bench.rootmotion import walking_trial

    from imurig.rootmotion import contact_points, foot_geometry

    anim, rep = walking_trial()
    sk = anim.skeleton
    geo = foot_geometry(sk)
    up = geo.up
    assert 1.0 < rep.stride_length < 1.6  # metres: a human stride on the X Bot's legs
    pos = anim.positions()
    hips = pos[:, sk.humanoid["hips"]]
    flat = hips - np.outer(hips @ up, up)
    flat = flat - flat.mean(axis=0)
    axis = np.linalg.svd(flat, full_matrices=False)[2][0]  # the walkway's direction
    along = flat @ axis
    assert 2.5 < np.ptp(along) < 5.0
    # there and back again: the walk turns, and each turn is where the last one was
    k = max(1, int(round(anim.fps)))
    smooth = np.convolve(along, np.ones(k) / k, mode="valid")
    ends = [smooth[0]]
    for x in smooth:  # the extremes of each leg of the walk longer than 1 m
        if len(ends) == 1 or (x - ends[-1]) * (ends[-1] - ends[-2]) > 0:
            if len(ends) > 1:
                ends[-1] = x  # still going the same way
            elif abs(x - ends[0]) > 1.0:
                ends.append(x)
        elif abs(x - ends[-1]) > 1.0:
            ends.append(x)
    turns = ends[1:-1]
    assert len(turns) >= 3
    for a, b in zip(turns[:-2], turns[2:], strict=True):
        assert abs(a - b) < 0.5  # the same end of the walkway, metres: no drift
    # on the floor all along, never below it
    P = contact_points(sk, geo, anim.local) \
        + (pos[:, geo.root] - sk.positions(anim.local)[:, geo.root])[:, None]
    low = (P @ up).min(axis=1) - geo.floor
    assert np.mean(np.abs(low) <= 0.015) >= 0.95 and low.min() > -0.01
    # the eight sensors are on the lower body: the arms hang, hands well below the shoulders
    h = sk.humanoid
    for side in ("left", "right"):
        drop = (pos[:, h[side + "UpperArm"]] - pos[:, h[side + "Hand"]]) @ up
        assert np.median(drop) > 0.4
