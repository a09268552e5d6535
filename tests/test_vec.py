"""The geometry layer (vec, quat's yaw helpers) against scipy's Rotation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import quat as Q
from imurig import vec as V

UPS = [np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]),
       np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])]


@pytest.mark.parametrize("k", range(len(UPS)))
def test_horizontal_is_perpendicular_and_keeps_the_rest(k):
    up = UPS[k]
    v = np.random.default_rng(k).normal(size=(50, 3))
    h = V.horizontal(v, up)
    np.testing.assert_allclose(h @ up, 0, atol=1e-12)
    np.testing.assert_allclose(h + (v @ up)[:, None] * up, v, atol=1e-12)
    np.testing.assert_allclose(V.horizontal(v[0], up), h[0], atol=1e-15)  # one vector too


@pytest.mark.parametrize("k", range(len(UPS)))
def test_signed_angle_is_the_rotation_about_up_that_scipy_applies(k):
    up = UPS[k]
    rng = np.random.default_rng(10 + k)
    a = V.horizontal(rng.normal(size=(200, 3)), up)
    ang = rng.uniform(-np.pi + 1e-6, np.pi - 1e-6, 200)
    b = Rotation.from_rotvec(ang[:, None] * up).apply(a) * rng.uniform(0.1, 5, (200, 1))
    np.testing.assert_allclose(V.signed_angle(a, b, up), ang, atol=1e-10)
    # the quaternion built from it turns a onto b's direction, as scipy's rotation does
    q = Q.from_axis_angle(up, V.signed_angle(a, b, up))
    got = Q.rotate(q, a)
    np.testing.assert_allclose(got / np.linalg.norm(got, axis=-1, keepdims=True),
                               b / np.linalg.norm(b, axis=-1, keepdims=True), atol=1e-10)


@pytest.mark.parametrize("k", range(len(UPS)))
def test_yaw_between_ignores_the_vertical_parts(k):
    up = UPS[k]
    rng = np.random.default_rng(20 + k)
    a = rng.normal(size=(100, 3))
    ang = rng.uniform(-3.0, 3.0, 100)
    # b: a turned about up, then lifted or lowered along up by any amount
    b = Rotation.from_rotvec(ang[:, None] * up).apply(a) + rng.normal(size=(100, 1)) * up
    np.testing.assert_allclose(V.yaw_between(a, b, up), ang, atol=1e-9)
    assert V.yaw_between(up, a[0], up) == 0.0  # a vertical vector has no heading


def test_twist_angle_is_scipys_swing_twist_residual():
    rng = np.random.default_rng(3)
    up = UPS[2]
    R = Rotation.from_rotvec(rng.normal(size=(40, 3)))
    got = Q.twist_angle(R.as_quat(scalar_first=True), up)
    ref = []
    for r in R:  # twist = what is left after the swing that takes up onto r(up)
        swing = Rotation.align_vectors([r.apply(up)], [up])[0]
        ref.append((swing.inv() * r).as_rotvec() @ up)
    np.testing.assert_allclose(Q.wrap_angle(got - np.array(ref)), 0, atol=1e-9)
    assert np.all((got >= -np.pi) & (got < np.pi))


def test_yaw_about_broadcasts_like_scipy():
    up = UPS[1]
    psi = np.random.default_rng(4).uniform(-4, 4, (6, 3))
    got = Q.yaw_about(up, psi)
    assert got.shape == (6, 3, 4)
    ref = Rotation.from_rotvec(psi.reshape(-1, 1) * up).as_quat(scalar_first=True)
    np.testing.assert_allclose(np.abs(np.sum(got.reshape(-1, 4) * ref, -1)), 1, atol=1e-12)


def test_yaw_onto_recovers_a_known_yaw_and_tilt():
    rng = np.random.default_rng(5)
    up = UPS[0]
    ref = Rotation.from_rotvec(rng.normal(size=3))
    psi, tilt_deg = 0.9, 4.0
    tilt = Rotation.from_rotvec(np.deg2rad(tilt_deg) * np.array([1.0, 0.0, 0.0]))
    samples = Rotation.from_rotvec(psi * up) * tilt * ref
    q = np.repeat(samples.as_quat(scalar_first=True)[None], 5, axis=0)
    q[::2] *= -1  # the double cover must not matter
    got_psi, got_tilt, per = Q.yaw_onto(q, ref.as_quat(scalar_first=True), up)
    # the least-squares yaw of Z(ψ)⊗tilt is ψ only up to the twist the tilt itself carries
    A = (samples * ref.inv()).as_quat(scalar_first=True)
    assert got_psi == pytest.approx(float(Q.twist_angle(A, up)), abs=1e-9)
    assert got_psi == pytest.approx(psi, abs=np.deg2rad(0.2))
    assert np.rad2deg(got_tilt) == pytest.approx(tilt_deg, abs=0.2)
    np.testing.assert_allclose(Q.wrap_angle(per - got_psi), 0, atol=1e-9)


def test_wrap_angle_range():
    a = np.array([-3 * np.pi, -np.pi, 0.0, np.pi, 7.0])
    w = Q.wrap_angle(a)
    assert np.all((w >= -np.pi) & (w < np.pi))
    np.testing.assert_allclose(np.exp(1j * w), np.exp(1j * a), atol=1e-12)


def test_cross_is_numpys_bit_for_bit_broadcast_included():
    from imurig.vec import cross

    rng = np.random.default_rng(7)
    for sa, sb in (((3,), (3,)), ((5, 3), (3,)), ((3,), (4, 3)), ((2, 1, 3), (1, 6, 3))):
        a, b = rng.normal(size=sa), rng.normal(size=sb)
        np.testing.assert_array_equal(cross(a, b), np.cross(a, b))
