"""Flight: in a jump with orientation-only input the root carries the last stance's
horizontal velocity, does not drift sideways and never sinks below the floor (a synthesised
jump on the built-in rig: crouched stance gliding forward, push-off, tuck, landing)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.rigs import builtin_rig
from imurig.rootmotion import RootMotion, RootParams, contact_points, foot_geometry

RATE = 100.0


def _pitch(phi):
    """(w, x, y, z) rotations about the rig's lateral axis (x; y up, z forward: +phi swings a
    hanging bone backwards), from scipy."""
    q = Rotation.from_rotvec(np.outer(phi, [1.0, 0.0, 0.0])).as_quat()
    return q[:, [3, 0, 1, 2]]


def jump(sk):
    """Local rotations (N, J, 4), times (N,) and the phases' frame indices: stance with both
    feet planted while the legs tilt forward (the hips glide ahead of the feet), push-off
    (knees straighten), tuck (knees bend fast: the feet leave the floor), landing."""
    t = np.arange(0.0, 2.2, 1.0 / RATE)
    knots_t = [0.0, 1.0, 1.12, 1.2, 1.42, 1.55, 1.7, 2.2]
    knots_a = [0.45, 0.45, 0.0, 0.8, 0.8, 0.05, 0.35, 0.35]   # half the knee bend (rad)
    alpha = np.interp(t, knots_t, knots_a)
    theta = np.interp(t, [0.0, 1.12, 2.2], [-0.25, 0.2, 0.2])  # the legs' forward tilt
    local = np.tile(sk.tpose_local(), (t.size, 1, 1))
    h = sk.humanoid
    for side in ("left", "right"):
        th, sh, ft = (h[side + b] for b in ("UpperLeg", "LowerLeg", "Foot"))
        local[:, th] = _pitch(theta + alpha)
        local[:, sh] = _pitch(-2 * alpha)
        local[:, ft] = _pitch(-(theta - alpha))  # the foot flat in the world
    return local, t, {"push": int(RATE * 1.0), "tuck": int(RATE * 1.12)}


@pytest.mark.parametrize("flight", ["hold", "arc"])
def test_a_jump_keeps_the_last_stance_velocity_never_drifts_sideways_nor_sinks(flight):
    sk = builtin_rig("a")
    geo = foot_geometry(sk)
    local, t, at = jump(sk)
    step = RootMotion(sk, params=RootParams(flight=flight)).step(local, t)
    assert step.flight.any()
    fly = np.nonzero(step.flight)[0]
    first, last = fly[0], fly[-1]
    assert at["push"] < first < at["tuck"] + 20  # leaves the ground at the tuck
    assert last < len(t) - 20  # and lands
    d = step.displacement
    up, fwd = geo.up, sk.facing()
    side = np.cross(up, fwd)
    v = np.diff(d, axis=0) * RATE
    v_h = v - np.outer(v @ up, up)
    # the stance glided forward; the flight carries that horizontal velocity unchanged: the
    # velocity of the stance's end (RootParams.flight_velocity_s)
    held = v_h[first]
    np.testing.assert_allclose(v_h[first:last], np.broadcast_to(held, v_h[first:last].shape),
                               atol=1e-9)
    before = (d[first] - d[first - 10]) * RATE / 10
    before -= (before @ up) * up
    assert before @ fwd > 0.3 * geo.leg_length
    np.testing.assert_allclose(held, before, rtol=0.15, atol=0.02 * geo.leg_length)
    # no sideways drift at all
    np.testing.assert_allclose(d @ side, 0.0, atol=1e-12)
    # the feet never go below the floor, on the ground or in the air
    P = contact_points(sk, geo, local) + d[:, None]
    assert (P @ up).min() >= geo.floor - 1e-9
    # in the air the hips never fall below where the legs would put them on the floor
    on_floor = geo.floor - (contact_points(sk, geo, local) @ up).min(axis=1)
    assert np.all(d[fly] @ up >= on_floor[fly] - 1e-9)
    # the height in the air: held where it left the ground (the default), the legs' reach
    # only lifting it; or the take-off's arc, which rises above it
    took_off = d[first - 1] @ up
    if flight == "hold":
        np.testing.assert_allclose(d[fly] @ up, np.maximum(took_off, on_floor[fly]),
                                   atol=1e-12)
    else:
        assert (d[fly] @ up).max() > max(took_off, on_floor[fly].max()) + 1e-4 * geo.leg_length


def test_flight_holds_the_take_off_height_by_default():
    sk = builtin_rig("a")
    local, t, _ = jump(sk)
    plain = RootMotion(sk).step(local, t).displacement
    np.testing.assert_array_equal(
        plain, RootMotion(sk, params=RootParams(flight="hold")).step(local, t).displacement)


def _mul(a, b):
    """Hamilton products of (w, x, y, z) rows, from scipy (a then b in the parent's frame)."""
    r = Rotation.from_quat(a[:, [1, 2, 3, 0]]) * Rotation.from_quat(b[:, [1, 2, 3, 0]])
    return r.as_quat()[:, [3, 0, 1, 2]]


def _roll(phi):
    """(w, x, y, z) rotations about the rig's forward axis (z), from scipy: +phi swings a
    hanging bone towards +x, the character's left."""
    q = Rotation.from_rotvec(np.outer(phi, [0.0, 0.0, 1.0])).as_quat()
    return q[:, [3, 0, 1, 2]]


def test_a_jump_landing_with_the_legs_spread_comes_down_onto_them_without_a_pop():
    # a jumping jack: push-off from a crouch, the straight legs spread fast in the air and land
    # apart, so the feet never come back down to the height they took off from
    sk = builtin_rig("a")
    geo = foot_geometry(sk)
    up, L = geo.up, geo.leg_length
    t = np.arange(0.0, 2.5, 1.0 / RATE)
    alpha = np.interp(t, [0.0, 1.0, 1.12, 2.5], [0.45, 0.45, 0.0, 0.0])  # half the knee bend
    spread = np.deg2rad(np.interp(t, [0.0, 1.12, 1.16, 2.0, 2.5], [0, 0, 25, 25, 0]))
    local = np.tile(sk.tpose_local(), (t.size, 1, 1))
    h = sk.humanoid
    for side, sign in (("left", 1.0), ("right", -1.0)):
        th, sh, ft = (h[side + b] for b in ("UpperLeg", "LowerLeg", "Foot"))
        q_roll = _roll(sign * spread)
        local[:, th] = _mul(q_roll, _pitch(alpha))
        local[:, sh] = _pitch(-2 * alpha)
        local[:, ft] = _mul(_pitch(alpha), _roll(-sign * spread))  # the sole level again
    step = RootMotion(sk).step(local, t)
    fly = np.nonzero(step.flight)[0]
    assert fly.size > 0 and 1.0 < t[fly[0]] < 1.25
    # the feet never come back to the take-off height: it lands at the latest when the last
    # stance's velocity stops being held (RootParams.max_flight_s)
    assert t[fly[-1]] - t[fly[0]] <= RootParams().max_flight_s + 1.5 / RATE
    # and comes down onto the spread feet over RootParams.blend_s, not in one frame
    gap = L * (1 - np.cos(np.deg2rad(25)))  # hips over straight legs spread by 25°
    height = step.displacement @ up
    steps = np.abs(np.diff(height))
    assert gap > 0.05 * L
    assert steps.max() < gap / 4
    after = fly[-1] + int(round(RATE * RootParams().blend_s)) + 2
    P = contact_points(sk, geo, local) + step.displacement[:, None]
    np.testing.assert_allclose((P[after:] @ up).min(axis=1), geo.floor, atol=1e-9)
    assert (P @ up).min() >= geo.floor - 1e-9
