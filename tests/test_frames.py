"""Named frames: axes written out by hand from each program's documentation."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import frames as fr
from imurig.errors import ImuRigError

from .conftest import AXES_BY_HAND as BY_HAND

HANDED = {"unity": "left", "unreal": "left"}


@pytest.mark.parametrize("name", sorted(BY_HAND))
def test_axes_and_handedness(name):
    F = fr.get(name)
    np.testing.assert_array_equal(F.C_FR, BY_HAND[name])
    assert F.handed == HANDED.get(name, "right")
    np.testing.assert_array_equal(F.up, np.array(BY_HAND[name]) @ [0, 0, 1])


def test_paper_eq4_and_eq5_are_the_xsens_to_unity_case():
    M_UG = np.array([[0, -1, 0], [0, 0, 1], [1, 0, 0]])  # seed paper eq. 4
    np.testing.assert_array_equal(fr.matrix("unity", "xsens-nwu"), M_UG)
    q = Rotation.random(200, random_state=1).as_quat(scalar_first=True)
    got = fr.convert_quat(q, "xsens-nwu", "unity")
    paper = np.concatenate((-q[:, :1], q[:, 1:] @ M_UG.T), axis=1)  # eq. 5: v -> Mv, w -> -w
    np.testing.assert_allclose(np.abs(np.sum(got * paper, axis=1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("a", sorted(BY_HAND))
@pytest.mark.parametrize("b", sorted(BY_HAND))
def test_quaternion_rule_equals_matrix_change_of_basis(a, b):
    r = Rotation.random(50, random_state=2)
    C = np.array(BY_HAND[b]) @ np.array(BY_HAND[a]).T
    R_b = C @ r.as_matrix() @ C.T
    got = fr.convert_quat(r.as_quat(scalar_first=True), a, b)
    ref = Rotation.from_matrix(R_b).as_quat(scalar_first=True)
    np.testing.assert_allclose(np.abs(np.sum(got * ref, axis=1)), 1.0, atol=1e-12)
    v = np.random.default_rng(0).normal(size=(5, 3))
    np.testing.assert_allclose(fr.convert_vectors(v, a, b), v @ C.T, atol=1e-15)
    np.testing.assert_allclose(fr.convert_matrices(r.as_matrix(), a, b), R_b, atol=1e-12)


def test_conversions_compose():
    q = Rotation.random(20, random_state=3).as_quat(scalar_first=True)
    via = fr.convert_quat(fr.convert_quat(q, "ned", "unity"), "unity", "blender")
    direct = fr.convert_quat(q, "ned", "blender")
    np.testing.assert_allclose(np.abs(np.sum(via * direct, axis=1)), 1, atol=1e-12)


def test_unknown_frame_names_the_choices():
    with pytest.raises(ImuRigError, match="unknown coordinate frame") as e:
        fr.get("sideways")
    assert "unity" in str(e.value)
