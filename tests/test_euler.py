"""euler.py against scipy's Rotation (an independent implementation)."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from imurig import euler as E
from imurig import quat as Q

from .conftest import seed

KINDS = [True, False]  # intrinsic, extrinsic


def scipy_seq(order, intrinsic):
    return order.upper() if intrinsic else order.lower()


def rot_err(a, b):
    """Geodesic angle (rad) between quaternion arrays, sign-insensitive and exact near 0."""
    return Q.angle_between(a, b)


def wrap_pi(a):
    return np.angle(np.exp(1j * a))


def random_quats(n, seed):
    return Rotation.random(n, random_state=seed).as_quat(scalar_first=True)


@pytest.mark.parametrize("degrees", [False, True], ids=["rad", "deg"])
@pytest.mark.parametrize("intrinsic", KINDS, ids=["intrinsic", "extrinsic"])
@pytest.mark.parametrize("order", E.ORDERS)
def test_from_euler_matches_scipy(order, intrinsic, degrees):
    rng = np.random.default_rng(seed(order, intrinsic, degrees))
    ang = rng.uniform(-np.pi, np.pi, (1000, 3))
    if degrees:
        ang = np.rad2deg(ang)
    got = E.from_euler(ang, order.lower() if degrees else order, intrinsic=intrinsic,
                       degrees=degrees)
    want = Rotation.from_euler(scipy_seq(order, intrinsic), ang, degrees=degrees)
    assert got.shape == (1000, 4)
    assert np.all(rot_err(got, want.as_quat(scalar_first=True)) < 1e-12)


@pytest.mark.parametrize("degrees", [False, True], ids=["rad", "deg"])
@pytest.mark.parametrize("intrinsic", KINDS, ids=["intrinsic", "extrinsic"])
@pytest.mark.parametrize("order", E.ORDERS)
def test_to_euler_round_trip_and_scipy_angles(order, intrinsic, degrees):
    q = random_quats(1000, seed=7)
    ang = E.to_euler(q, order, intrinsic=intrinsic, degrees=degrees)
    assert ang.shape == (1000, 3) and np.all(np.isfinite(ang))
    back = E.from_euler(ang, order, intrinsic=intrinsic, degrees=degrees)
    assert np.all(rot_err(back, q) < 1e-12)
    # -q is the same rotation and gives the same angles
    assert np.allclose(E.to_euler(-q, order, intrinsic=intrinsic, degrees=degrees), ang,
                       atol=1e-9)
    # ranges
    rad = np.deg2rad(ang) if degrees else ang
    assert np.all(np.abs(rad[:, [0, 2]]) <= np.pi + 1e-12)
    if order in E.TAIT_BRYAN:
        assert np.all(np.abs(rad[:, 1]) <= np.pi / 2 + 1e-12)
    else:
        assert np.all((rad[:, 1] >= 0) & (rad[:, 1] <= np.pi + 1e-12))
    # the same angles as scipy away from gimbal lock
    want = Rotation.from_quat(q, scalar_first=True).as_euler(scipy_seq(order, intrinsic))
    b = want[:, 1]
    if order in E.TAIT_BRYAN:
        away = np.pi / 2 - np.abs(b) > 1e-6
    else:
        away = np.minimum(b, np.pi - b) > 1e-6
    assert away.sum() > 990
    assert np.all(np.abs(wrap_pi(rad[away] - want[away])) < 1e-9)


LOCK_DEVS = [0.0, 1e-14, -1e-14, 1e-12, -1e-12, 1e-10, -1e-10, 3e-9, -3e-9, 1e-8, -1e-8,
             1e-7, -1e-7]


@pytest.mark.parametrize("intrinsic", KINDS, ids=["intrinsic", "extrinsic"])
@pytest.mark.parametrize("order", E.ORDERS)
def test_near_gimbal_lock_round_trips(order, intrinsic):
    rng = np.random.default_rng(3)
    locks = [np.pi / 2, -np.pi / 2] if order in E.TAIT_BRYAN else [0.0, np.pi]
    for lock in locks:
        for dev in LOCK_DEVS:
            ang = rng.uniform(-np.pi, np.pi, (200, 3))
            ang[:, 1] = lock + dev
            q = E.from_euler(ang, order, intrinsic=intrinsic)
            got = E.to_euler(q, order, intrinsic=intrinsic)
            assert np.all(np.isfinite(got))
            back = E.from_euler(got, order, intrinsic=intrinsic)
            assert np.all(rot_err(back, q) < 1e-9), (lock, dev)


@pytest.mark.parametrize("intrinsic", KINDS, ids=["intrinsic", "extrinsic"])
@pytest.mark.parametrize("order", E.ORDERS)
def test_exact_gimbal_lock_sets_third_angle_zero_like_scipy(order, intrinsic):
    rng = np.random.default_rng(4)
    locks = [np.pi / 2, -np.pi / 2] if order in E.TAIT_BRYAN else [0.0, np.pi]
    for lock in locks:
        ang = rng.uniform(-np.pi, np.pi, (50, 3))
        ang[:, 1] = lock
        q = E.from_euler(ang, order, intrinsic=intrinsic)
        got = E.to_euler(q, order, intrinsic=intrinsic)
        assert np.all(got[:, 2] == 0.0)
        assert np.allclose(got, E.to_euler(q, order, intrinsic=intrinsic))  # deterministic
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy warns "Gimbal lock detected"
            want = Rotation.from_quat(q, scalar_first=True).as_euler(
                scipy_seq(order, intrinsic))
        assert np.all(np.abs(wrap_pi(got - want)) < 1e-9)


@settings(max_examples=300, deadline=None)
@given(
    angles=st.lists(st.floats(-4 * np.pi, 4 * np.pi, allow_nan=False), min_size=3,
                    max_size=3),
    order=st.sampled_from(E.ORDERS),
    intrinsic=st.booleans(),
)
def test_property_euler_round_trip(angles, order, intrinsic):
    q = E.from_euler(np.array(angles), order, intrinsic=intrinsic)
    assert abs(Q.norm(q) - 1.0) < 1e-12
    a = E.to_euler(q, order, intrinsic=intrinsic)
    assert rot_err(E.from_euler(a, order, intrinsic=intrinsic), q) < 1e-9
    # a second pass returns the same canonical triple
    assert np.all(np.abs(wrap_pi(E.to_euler(E.from_euler(a, order, intrinsic=intrinsic),
                                            order, intrinsic=intrinsic) - a)) < 1e-6)


@settings(max_examples=200, deadline=None)
@given(q=st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4)
       .filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_property_any_quaternion(q):
    q = np.array(q) / np.linalg.norm(q)
    for order in ("ZXY", "XYZ", "ZYZ"):
        a = E.to_euler(q, order)
        assert rot_err(E.from_euler(a, order), q) < 1e-9


def test_shapes_broadcast_and_bad_order():
    q = random_quats(24, seed=1).reshape(2, 3, 4, 4)
    assert E.to_euler(q, "zxy").shape == (2, 3, 4, 3)
    assert E.from_euler(np.zeros(3), "XYZ").shape == (4,)
    with pytest.raises(ValueError, match="unknown Euler order"):
        E.from_euler(np.zeros(3), "XXY")
    with pytest.raises(ValueError):
        E.from_euler(np.zeros(2), "XYZ")


# -- Xsens roll, pitch, yaw -------------------------------------------------------------------


def corrected_eq1(q):
    """The seed paper's eq. 1 with the denominators corrected, written out in the test."""
    q0, q1, q2, q3 = q.T
    roll = np.arctan2(2 * (q2 * q3 + q0 * q1), 2 * (q0**2 + q3**2) - 1)
    pitch = -np.arcsin(2 * (q1 * q3 - q0 * q2))
    yaw = np.arctan2(2 * (q1 * q2 + q0 * q3), 2 * (q0**2 + q1**2) - 1)
    return np.rad2deg(np.stack((roll, pitch, yaw), axis=-1))


def misprinted_eq1(q):
    """Eq. 1 as printed: denominators 2q0² + q3² − 1 and 2q0² + q1² − 1."""
    q0, q1, q2, q3 = q.T
    roll = np.arctan2(2 * (q2 * q3 + q0 * q1), 2 * q0**2 + q3**2 - 1)
    pitch = -np.arcsin(2 * (q1 * q3 - q0 * q2))
    yaw = np.arctan2(2 * (q1 * q2 + q0 * q3), 2 * q0**2 + q1**2 - 1)
    return np.rad2deg(np.stack((roll, pitch, yaw), axis=-1))


def test_xsens_rpy_matches_scipy_zyx_and_corrected_formula():
    q = random_quats(1000, seed=11)
    rpy = E.xsens_rpy_from_quat(q)
    assert rpy.shape == (1000, 3)
    # R_GS = Rz(yaw) Ry(pitch) Rx(roll): scipy intrinsic "ZYX" with [yaw, pitch, roll]
    rebuilt = Rotation.from_euler("ZYX", rpy[:, ::-1], degrees=True).as_quat(scalar_first=True)
    assert np.all(rot_err(rebuilt, q) < 1e-9)
    want = Rotation.from_quat(q, scalar_first=True).as_euler("ZYX", degrees=True)[:, ::-1]
    assert np.allclose(rpy, want, atol=1e-8)
    assert np.allclose(rpy, corrected_eq1(q), atol=1e-9)
    assert np.allclose(E.xsens_rpy_from_quat(q, degrees=False), np.deg2rad(rpy))
    assert np.all(np.abs(rpy[:, 1]) <= 90.0)


def test_misprinted_eq1_disagrees():
    q = random_quats(1000, seed=12)
    bad = misprinted_eq1(q)
    good = E.xsens_rpy_from_quat(q)
    diff = np.abs(wrap_pi(np.deg2rad(bad - good)))
    assert np.rad2deg(diff[:, 0]).max() > 10.0  # roll
    assert np.rad2deg(diff[:, 2]).max() > 10.0  # yaw
    assert np.mean(np.rad2deg(diff[:, [0, 2]]) > 1.0) > 0.5


def test_quat_from_xsens_rpy():
    rng = np.random.default_rng(5)
    rpy = np.column_stack((rng.uniform(-180, 180, 500), rng.uniform(-89, 89, 500),
                           rng.uniform(-180, 180, 500)))
    q = E.quat_from_xsens_rpy(rpy)
    want = Rotation.from_euler("ZYX", rpy[:, ::-1], degrees=True).as_quat(scalar_first=True)
    assert np.all(rot_err(q, want) < 1e-12)
    assert np.allclose(E.xsens_rpy_from_quat(q), rpy, atol=1e-9)
    assert np.all(rot_err(E.quat_from_xsens_rpy(np.deg2rad(rpy), degrees=False), q) < 1e-12)


# -- continuity ------------------------------------------------------------------------------


def max_step(a):
    return np.abs(np.diff(a, axis=0)).max()


@pytest.mark.parametrize("order", E.TAIT_BRYAN)
def test_continuous_euler_spinning_rotation(order):
    # two full turns about the first axis with a wobble about the others, staying away
    # from gimbal lock (where Euler rates are large whatever the branch): raw angles wrap
    n = 2000
    t = np.linspace(0.0, 1.0, n)
    first, mid, last = (np.eye(3)["XYZ".index(c)] for c in order)
    spin = Q.from_axis_angle(first, 4 * np.pi * t)
    wobble = Q.mul(Q.from_axis_angle(mid, 0.5 * np.sin(6 * np.pi * t)),
                   Q.from_axis_angle(last, 0.3 + 0.4 * np.cos(4 * np.pi * t)))
    q = Q.mul(spin, wobble)
    raw = E.to_euler(q, order, degrees=True)
    assert max_step(raw) > 90.0  # the raw curves do jump
    cont = E.continuous_euler(raw, order, degrees=True)
    true_step = np.rad2deg(Q.angle_between(q[1:], q[:-1])).max()
    assert max_step(cont) < 3 * true_step < 3.0
    assert np.all(rot_err(E.from_euler(cont, order, degrees=True), q) < 1e-9)
    assert np.array_equal(cont[0], raw[0])


@pytest.mark.parametrize("order", E.TAIT_BRYAN)
def test_continuous_euler_through_gimbal_lock(order):
    # the middle angle sweeps a full turn through ±90°, where to_euler reflects it and
    # jumps the outer angles by 180°; no frame lands exactly on the lock
    n = 700
    theta = np.linspace(0.0, 2 * np.pi, n)
    true = np.column_stack((np.full(n, 0.4), theta, np.full(n, -0.7)))
    q = E.from_euler(true, order)
    raw = E.to_euler(q, order)
    assert max_step(raw) > 2.0
    cont = E.continuous_euler(raw, order)
    assert max_step(cont) < 1.5 * (2 * np.pi / (n - 1))
    assert np.allclose(cont, true, atol=1e-9)  # the continuous branch is the true one
    assert np.all(rot_err(E.from_euler(cont, order), q) < 1e-9)


def test_continuous_euler_vectorised_over_trailing_dims():
    rng = np.random.default_rng(6)
    q = Q.normalize(np.cumsum(rng.normal(scale=0.1, size=(400, 3, 2, 4)), axis=0)
                    + np.array([1.0, 0, 0, 0]))
    raw = E.to_euler(q, "YXZ")
    cont = E.continuous_euler(raw, "YXZ")
    for i in range(3):
        for j in range(2):
            assert np.allclose(cont[:, i, j], E.continuous_euler(raw[:, i, j], "YXZ"))
    assert np.all(rot_err(E.from_euler(cont, "YXZ"), q) < 1e-9)
    with pytest.raises(ValueError, match="Tait-Bryan"):
        E.continuous_euler(raw, "ZXZ")


def test_continuous_euler_matches_frame_by_frame_greedy():
    """The vectorised branch choice equals the obvious loop over frames."""
    rng = np.random.default_rng(8)
    raw = rng.uniform(-np.pi, np.pi, (300, 4, 3))  # hard case: unrelated frames
    h = np.pi
    out = raw.copy()
    for t in range(1, len(raw)):
        x = raw[t]
        cands = [x, np.stack((x[:, 0] + h, h - x[:, 1], x[:, 2] + h), axis=-1)]
        steps = [c - out[t - 1] for c in cands]
        steps = [s - 2 * h * np.round(s / (2 * h)) for s in steps]
        use_flip = np.sum(steps[1] ** 2, -1) < np.sum(steps[0] ** 2, -1)
        out[t] = out[t - 1] + np.where(use_flip[:, None], steps[1], steps[0])
    assert np.allclose(E.continuous_euler(raw, "ZXY"), out, atol=1e-9)

