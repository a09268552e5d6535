"""quat.py against scipy's Rotation (an independent implementation)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from imurig import quat as Q


def rand(n, seed):
    return Rotation.random(n, random_state=seed)


def same_rotation(a, b, tol=1e-12):
    """a, b (..., 4) represent the same rotations (up to sign)."""
    d = np.abs(np.sum(a * b, axis=-1))
    return np.all(d > 1 - tol)


def test_mul_matches_scipy_composition():
    a, b = rand(500, 1), rand(500, 2)
    got = Q.mul(a.as_quat(scalar_first=True), b.as_quat(scalar_first=True))
    assert same_rotation(got, (a * b).as_quat(scalar_first=True))


def test_conj_is_inverse_and_rotate_matches_apply():
    a = rand(500, 3)
    q = a.as_quat(scalar_first=True)
    assert same_rotation(Q.conj(q), a.inv().as_quat(scalar_first=True))
    v = np.random.default_rng(0).normal(size=(500, 3))
    np.testing.assert_allclose(Q.rotate(q, v), a.apply(v), atol=1e-12)
    # broadcasting one rotation over many vectors
    np.testing.assert_allclose(Q.rotate(q[0], v), a[0].apply(v), atol=1e-12)


def test_matrix_round_trip_including_half_turns():
    a = rand(500, 4)
    half = Rotation.from_rotvec(np.pi * np.random.default_rng(1).normal(size=(50, 3))
                                / np.linalg.norm(np.random.default_rng(1).normal(size=(50, 3)),
                                                 axis=1, keepdims=True))
    for r in (a, half):
        q = r.as_quat(scalar_first=True)
        np.testing.assert_allclose(Q.to_matrix(q), r.as_matrix(), atol=1e-12)
        assert same_rotation(Q.from_matrix(r.as_matrix()), q)


def test_polar_strips_scale():
    r = rand(20, 5)
    M = r.as_matrix() * np.array([2.0, 2.0, 2.0])
    assert same_rotation(Q.from_matrix_polar(M), r.as_quat(scalar_first=True))


def test_angle_and_angle_between():
    a, b = rand(300, 6), rand(300, 7)
    qa, qb = a.as_quat(scalar_first=True), b.as_quat(scalar_first=True)
    np.testing.assert_allclose(Q.angle(qa), a.magnitude(), atol=1e-12)
    np.testing.assert_allclose(Q.angle_between(qa, qb), (a.inv() * b).magnitude(), atol=1e-10)
    assert np.all(Q.angle_between(qa, -qa) < 1e-7)  # double cover


def test_slerp_matches_scipy():
    a, b = rand(1, 8), rand(1, 9)
    t = np.linspace(0, 1, 11)
    ref = Slerp([0, 1], Rotation.concatenate([a, b]))(t).as_quat(scalar_first=True)
    got = Q.slerp(a.as_quat(scalar_first=True)[0], b.as_quat(scalar_first=True)[0], t)
    assert same_rotation(got, ref, tol=1e-10)


def test_slerp_takes_short_arc_when_signs_differ():
    a = rand(1, 10).as_quat(scalar_first=True)[0]
    b = Rotation.from_rotvec([0.2, 0, 0]) * Rotation.from_quat(a, scalar_first=True)
    mid = Q.slerp(a, -b.as_quat(scalar_first=True), 0.5)
    assert Q.angle_between(mid, a) == pytest.approx(0.1, abs=1e-9)


def test_rotvec_round_trip():
    r = rand(200, 11)
    rv = r.as_rotvec()
    assert same_rotation(Q.from_rotvec(rv), r.as_quat(scalar_first=True))
    np.testing.assert_allclose(Q.to_rotvec(r.as_quat(scalar_first=True)), rv, atol=1e-10)


def test_continuous_removes_sign_flips_only():
    r = Rotation.from_rotvec(np.linspace(0, 6 * np.pi, 400)[:, None] * [0, 0, 1])
    q = r.as_quat(scalar_first=True)
    flipped = q * np.where(np.random.default_rng(2).random(400) < 0.5, -1, 1)[:, None]
    c = Q.continuous(flipped)
    assert np.all(np.sum(c[1:] * c[:-1], axis=-1) > 0)
    assert same_rotation(c, q)
    # along another axis, shape (J, N, 4)
    c2 = Q.continuous(np.stack([flipped, flipped]), axis=1)
    assert np.all(np.sum(c2[:, 1:] * c2[:, :-1], axis=-1) > 0)


def test_mean_matches_scipy_and_ignores_sign():
    base = rand(1, 12)
    noise = Rotation.from_rotvec(0.05 * np.random.default_rng(3).normal(size=(50, 3)))
    r = noise * base
    q = r.as_quat(scalar_first=True) * np.where(np.arange(50) % 2, -1, 1)[:, None]
    assert same_rotation(Q.mean(q), r.mean().as_quat(scalar_first=True), tol=1e-10)


def test_between_vectors():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(100, 3)), rng.normal(size=(100, 3))
    q = Q.between_vectors(a, b)
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    an = a / np.linalg.norm(a, axis=1, keepdims=True)
    np.testing.assert_allclose(Q.rotate(q, an), bn, atol=1e-12)
    q = Q.between_vectors(np.array([1.0, 0, 0]), np.array([-1.0, 0, 0]))
    np.testing.assert_allclose(Q.rotate(q, [1.0, 0, 0]), [-1, 0, 0], atol=1e-12)


def test_normalize_rejects_zero():
    with pytest.raises(ValueError):
        Q.normalize(np.zeros(4))


def test_body_rates_match_scipy():
    """A constant body rate ω: q_{i+1} = q_i ⊗ exp(ω dt), composed with scipy, comes back as
    ω in the moving frame, for one step and for per-step intervals."""
    rng = np.random.default_rng(5)
    w = rng.normal(size=3)
    dt = np.full(20, 0.01) * rng.uniform(0.5, 1.5, 20)
    r = [Rotation.random(random_state=rng)]
    for d in dt:
        r.append(r[-1] * Rotation.from_rotvec(w * d))
    q = np.stack([x.as_quat(scalar_first=True) for x in r])
    np.testing.assert_allclose(Q.body_rates(q, dt), np.tile(w, (20, 1)), atol=1e-9)
    q1 = np.stack([(r[0] * Rotation.from_rotvec(w * 0.02 * k)).as_quat(scalar_first=True)
                   for k in range(5)])
    np.testing.assert_allclose(Q.body_rates(q1[:, None], 0.02)[:, 0], np.tile(w, (4, 1)),
                               atol=1e-9)
