"""Target frames against their programs' documented rules, case by case.

Every expected value below is worked out by hand from the program's documentation (quoted in
each test); imurig's frames and Euler conversions must reproduce it. scipy supplies the
component arithmetic (a rotation about a coordinate axis), never imurig's own code.

* Unity (Manual "Rotation and orientation", ScriptReference ``Quaternion.Euler``): left-handed,
  +x right, +y up, +z forward; ``Quaternion.Euler(x, y, z)`` "rotates z degrees around the z
  axis, x degrees around the x axis, and y degrees around the y axis; applied in that order",
  about the fixed axes (extrinsic); positive angles turn clockwise seen from the axis' tip
  (``Quaternion.Euler(0, 90, 0)`` turns forward onto right).
* Unreal Engine: left-handed, +x forward, +y right, +z up; ``FRotator`` yaw about z, positive
  turning x toward y (a right turn seen from above), pitch positive nose up, roll positive
  clockwise seen along +x.
* Blender: right-handed, +z up; the Front view looks along +y, so a character facing the
  viewer faces -y and has its left at +x; ``rotation_euler`` in the default ``XYZ`` mode is
  x first, then y, then z about the fixed axes; its glTF importer turns glTF's +y up into +z
  up, (x, y, z) -> (x, -z, y), and its BVH importer (forward -Z, up Y) does the same.
* glTF 2.0: right-handed, +y up, "the front of a glTF asset faces +Z" (its left is +x),
  rotations stored as unit quaternions x, y, z, w.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import euler
from imurig import frames as fr
from imurig import quat as Q
from imurig.quat import to_xyzw as xyzw


def _axis_rot(axis: str, deg: float) -> np.ndarray:
    """Component rotation (w-first) by ``deg`` about coordinate axis ``axis`` (scipy)."""
    return Rotation.from_euler(axis, deg, degrees=True).as_quat(scalar_first=True)


def _same(a, b, tol=1e-12) -> bool:
    return abs(abs(float(np.dot(a, b))) - 1.0) < tol


def _turn_right_R(deg: float) -> np.ndarray:
    """A subject turning right (clockwise seen from above) by ``deg`` in the reference frame
    (x forward, y left, z up; right-handed, so a negative angle about up)."""
    return _axis_rot("z", -deg)


# --------------------------------------------------------------------------------------------
# Unity
# --------------------------------------------------------------------------------------------
def unity_euler(x, y, z) -> np.ndarray:
    """``Quaternion.Euler(x, y, z)`` through imurig: z, then x, then y about the fixed axes."""
    return euler.from_euler([z, x, y], "ZXY", intrinsic=False, degrees=True)


def test_unity_axes_are_left_handed_right_up_forward():
    U = fr.get("unity")
    assert U.handed == "left"
    np.testing.assert_array_equal(fr.convert_vectors([0, -1, 0], "xsens-nwu", "unity"),
                                  [1, 0, 0])  # the subject's right is Unity's +x
    np.testing.assert_array_equal(U.up, [0, 1, 0])
    np.testing.assert_array_equal(U.forward, [0, 0, 1])


@pytest.mark.parametrize("angles,v,want", [
    ((0, 90, 0), (0, 0, 1), (1, 0, 0)),    # yaw 90: forward -> right
    ((0, 90, 0), (1, 0, 0), (0, 0, -1)),   # and right -> back
    ((90, 0, 0), (0, 0, 1), (0, -1, 0)),   # pitch 90: forward -> down (a camera looks down)
    ((0, 0, 90), (1, 0, 0), (0, 1, 0)),    # roll 90: right -> up
    ((0, 0, 90), (0, 1, 0), (-1, 0, 0)),   # and up -> left
])
def test_unity_quaternion_euler_turns_vectors_as_documented(angles, v, want):
    np.testing.assert_allclose(Q.rotate(unity_euler(*angles), v), want, atol=1e-12)


def test_unity_euler_is_z_then_x_then_y():
    """Quaternion.Euler(x, y, z) == AngleAxis(y, up) * AngleAxis(x, right) * AngleAxis(z,
    forward): the rightmost factor (z) acts first on a vector."""
    x, y, z = 30.0, -50.0, 70.0
    ref = Rotation.from_quat(_axis_rot("y", y), scalar_first=True) \
        * Rotation.from_quat(_axis_rot("x", x), scalar_first=True) \
        * Rotation.from_quat(_axis_rot("z", z), scalar_first=True)
    assert _same(unity_euler(x, y, z), ref.as_quat(scalar_first=True))
    # ... and the angles come back out in Unity's order
    np.testing.assert_allclose(euler.to_euler(unity_euler(x, y, z), "ZXY", intrinsic=False,
                                              degrees=True), [z, x, y], atol=1e-9)


def test_a_right_turn_is_a_positive_unity_yaw():
    """Clockwise seen from above is Unity's positive angle about +y (it points up)."""
    q_unity = fr.convert_quat(_turn_right_R(90.0), "xsens-nwu", "unity")
    z, x, y = euler.to_euler(q_unity, "ZXY", intrinsic=False, degrees=True)
    assert (z, x) == pytest.approx((0.0, 0.0), abs=1e-9) and y == pytest.approx(90.0)
    # bending forward (the head goes toward forward) is a positive Unity pitch about +x
    bow = _axis_rot("y", 30.0)  # reference frame: +y is left, so +30° tips z toward x
    np.testing.assert_allclose(Q.rotate(bow, [0, 0, 1]) @ [1, 0, 0], np.sin(np.pi / 6))
    z, x, y = euler.to_euler(fr.convert_quat(bow, "xsens-nwu", "unity"), "ZXY",
                             intrinsic=False, degrees=True)
    assert x == pytest.approx(30.0) and (z, y) == pytest.approx((0.0, 0.0), abs=1e-9)


# --------------------------------------------------------------------------------------------
# Unreal Engine
# --------------------------------------------------------------------------------------------
def test_unreal_axes_are_left_handed_forward_right_up():
    E = fr.get("unreal")
    assert E.handed == "left"
    np.testing.assert_array_equal(E.forward, [1, 0, 0])
    np.testing.assert_array_equal(E.up, [0, 0, 1])
    np.testing.assert_array_equal(fr.convert_vectors([0, -1, 0], "xsens-nwu", "unreal"),
                                  [0, 1, 0])  # the subject's right is Unreal's +y


def test_unreal_positive_yaw_turns_x_toward_y():
    """A right turn (clockwise from above) is FRotator yaw +90: +x (forward) onto +y."""
    q = fr.convert_quat(_turn_right_R(90.0), "xsens-nwu", "unreal")
    assert _same(q, _axis_rot("z", 90.0))  # component rotation +90° about z
    np.testing.assert_allclose(Q.rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-12)


def test_unreal_pitch_up_and_roll_clockwise():
    """Nose up (forward tips toward up) and a roll clockwise seen along +x (right side goes
    down), written in Unreal components."""
    nose_up = _axis_rot("y", -40.0)  # reference frame: -40° about left lifts forward
    q = fr.convert_quat(nose_up, "xsens-nwu", "unreal")
    f = Q.rotate(q, [1, 0, 0])
    assert f[2] == pytest.approx(np.sin(np.deg2rad(40.0))) and abs(f[1]) < 1e-12
    roll = _axis_rot("x", 25.0)  # reference frame: +25° about forward lifts the left side...
    q = fr.convert_quat(roll, "xsens-nwu", "unreal")
    r = Q.rotate(q, [0, 1, 0])  # ... so Unreal's right (+y) goes down: clockwise along +x
    assert r[2] == pytest.approx(-np.sin(np.deg2rad(25.0))) and abs(r[0]) < 1e-12


# --------------------------------------------------------------------------------------------
# Blender
# --------------------------------------------------------------------------------------------
def test_blender_axes_front_view_and_character_facing():
    B = fr.get("blender")
    assert B.handed == "right"
    np.testing.assert_array_equal(B.up, [0, 0, 1])
    np.testing.assert_array_equal(B.forward, [0, -1, 0])  # faces the Front view's camera
    np.testing.assert_array_equal(B.left, [1, 0, 0])


def test_blender_importers_turn_y_up_into_z_up():
    """glTF/BVH (x, y, z) -> Blender (x, -z, y): the matrix Blender's importers apply."""
    np.testing.assert_array_equal(fr.matrix("blender", "gltf"),
                                  [[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    np.testing.assert_array_equal(fr.matrix("blender", "bvh"), fr.matrix("blender", "gltf"))


def test_blender_euler_xyz_and_counter_clockwise_z():
    """rotation_euler (10, 20, 30) in XYZ mode = Rz(30) Ry(20) Rx(10); +90° about z turns
    +x onto +y (counter-clockwise seen from above, right-handed)."""
    q = euler.from_euler([10, 20, 30], "XYZ", intrinsic=False, degrees=True)
    ref = Rotation.from_quat(_axis_rot("z", 30), scalar_first=True) \
        * Rotation.from_quat(_axis_rot("y", 20), scalar_first=True) \
        * Rotation.from_quat(_axis_rot("x", 10), scalar_first=True)
    assert _same(q, ref.as_quat(scalar_first=True))
    np.testing.assert_allclose(Q.rotate(_axis_rot("z", 90), [1, 0, 0]), [0, 1, 0], atol=1e-12)
    # a left turn of the subject is +z in Blender, as in every right-handed z-up frame
    assert _same(fr.convert_quat(_turn_right_R(-90.0), "xsens-nwu", "blender"),
                 _axis_rot("z", 90.0))


# --------------------------------------------------------------------------------------------
# glTF
# --------------------------------------------------------------------------------------------
def test_gltf_axes_front_faces_plus_z():
    G = fr.get("gltf")
    assert G.handed == "right"
    np.testing.assert_array_equal(G.up, [0, 1, 0])
    np.testing.assert_array_equal(G.forward, [0, 0, 1])
    np.testing.assert_array_equal(G.left, [1, 0, 0])
    # a right turn of the subject is -90° about +y in glTF (right-handed, y up)
    assert _same(fr.convert_quat(_turn_right_R(90.0), "xsens-nwu", "gltf"), _axis_rot("y", -90))


def test_gltf_stores_x_y_z_w():
    q = _axis_rot("y", 90.0)  # w-first
    np.testing.assert_allclose(xyzw(q), Rotation.from_euler("y", 90, degrees=True).as_quat())


def test_unity_and_gltf_differ_by_the_x_mirror():
    """UnityGLTF's conversion: negate x of positions; a rotation keeps its angle about y
    and flips it about x and z. imurig's frames give the same."""
    np.testing.assert_array_equal(fr.matrix("unity", "gltf"), np.diag([-1, 1, 1]))
    q = fr.convert_quat(_axis_rot("y", 40.0), "gltf", "unity")
    assert _same(q, _axis_rot("y", -40.0))  # same physical turn, clockwise-positive in Unity
