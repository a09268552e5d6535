"""Load-time validation: masking, renormalising, refusing, and the earth-frame checks."""

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.reports import ReportBuilder
from imurig.validate import (
    ImuRigWarning,
    Policy,
    captured,
    check_earth_frame,
    check_north,
    check_times,
    check_unique,
    clean_quaternions,
    quat_from_matrices,
)


def unit(n, seed=0):
    return Rotation.random(n, random_state=seed).as_quat(scalar_first=True)


def clean(q, **kw):
    notes = ReportBuilder()
    lines = np.arange(10, 10 + q.shape[0])
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out = clean_quaternions(q, [f"s{i}" for i in range(q.shape[1])], file="f.csv",
                                lines=lines, notes=notes, **kw)
    return out, notes.build(), [str(x.message) for x in w if x.category is ImuRigWarning]


def test_masks_nan_zero_and_far_norms_renormalises_near_ones():
    q = unit(6)[:, None].copy()
    q[1, 0, 2] = np.nan          # missing component
    q[2, 0] = 0.0                # zero quaternion
    q[3, 0] *= 1.05              # off by 0.05: renormalised
    q[4, 0] *= 1.3               # off by 0.3: masked
    q[5, 0] *= 1 + 5e-4          # within 1e-3: normalised silently
    out, meta, msgs = clean(q)
    valid = np.all(np.isfinite(out), axis=-1)[:, 0]
    assert valid.tolist() == [True, False, False, True, False, True]
    np.testing.assert_allclose(np.linalg.norm(out[valid], axis=-1), 1.0, atol=1e-12)
    ref = unit(6)
    for r in (0, 3, 5):  # the same rotation as before the scaling
        assert Rotation.from_quat(out[r, 0], scalar_first=True).approx_equal(
            Rotation.from_quat(ref[r], scalar_first=True), atol=1e-12)
    assert meta.masked["s0"] == {"missing": 1, "zero": 1, "norm": 1}
    assert meta.renormalised["s0"] == {"quaternion": 1}
    assert len(msgs) == 3 and list(meta.warnings) == msgs
    assert any("f.csv:12" in m and "zero" in m for m in msgs)     # row 2 is line 12
    assert any("f.csv:14" in m and "norm 1.3" in m for m in msgs)
    assert any("f.csv:13" in m and "renormalised" in m for m in msgs)


def test_reject_policy_names_the_line():
    q = unit(3)[:, None].copy()
    q[2, 0] *= 10
    with pytest.raises(FormatError, match="norm 10") as e:
        clean(q, policy=Policy(reject=0.5, mask=0.5))
    assert e.value.line == 12 and e.value.file == "f.csv"


def test_huge_and_infinite_values_are_masked_not_raised():
    q = unit(3)[:, None].copy()
    q[0, 0] = [1e300, 1e300, 0, 0]
    q[1, 0, 1] = np.inf
    out, meta, _ = clean(q)
    assert np.all(np.isnan(out[:2])) and np.all(np.isfinite(out[2]))


def test_matrices_match_scipy_and_bad_ones_are_masked_or_repaired():
    R = Rotation.random(5, random_state=3).as_matrix()
    Rm = R.copy()
    Rm[1] = R[1] + 0.01 * np.random.default_rng(0).standard_normal((3, 3))  # slightly off
    Rm[2] = R[2] @ np.diag([1, 1, -1])                                       # a reflection
    Rm[3] = np.ones((3, 3))                                                  # not a rotation
    Rm[4, 0, 0] = np.nan
    notes = ReportBuilder()
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        q = quat_from_matrices(Rm[:, None], ["m"], file="x.txt", lines=np.arange(1, 6),
                               notes=notes)[:, 0]
    meta = notes.build()
    assert np.all(np.isfinite(q[:2])) and np.all(np.isnan(q[2:]))
    assert Rotation.from_quat(q[0], scalar_first=True).approx_equal(
        Rotation.from_matrix(R[0]), atol=1e-12)
    err = (Rotation.from_quat(q[1], scalar_first=True) * Rotation.from_matrix(R[1]).inv())
    assert err.magnitude() < 0.03  # the polar rotation is close to the unperturbed one
    assert meta.masked["m"] == {"missing": 1, "matrix": 2}
    assert meta.renormalised["m"] == {"matrix": 1}
    assert sum(x.category is ImuRigWarning for x in w) == 2


def test_times_must_be_finite_and_increase():
    check_times(np.array([0.0, 0.1, 0.2]), file="t", lines=np.array([5, 6, 7]))
    with pytest.raises(FormatError, match="does not increase") as e:
        check_times(np.array([0.0, 0.1, 0.1]), file="t", lines=np.array([5, 6, 7]))
    assert e.value.line == 7
    with pytest.raises(FormatError, match="not a number") as e:
        check_times(np.array([0.0, np.nan]), file="t", lines=np.array([5, 9]))
    assert e.value.line == 9


def test_duplicate_ids_are_refused():
    check_unique(["a", "b"], file="f")
    with pytest.raises(FormatError, match="'a' appears twice") as e:
        check_unique(["a", "b", "a"], file="f", line=3)
    assert e.value.file == "f" and e.value.line == 3


# Earth's field where the field points north and 65° down; gravity's specific force points up.
FIELD = {"enu": np.array([0.0, 20.0, -43.0]), "xsens-nwu": np.array([20.0, 0.0, -43.0])}
UP = np.array([0.0, 0.0, 9.81])


def sensor_samples(q_GS, frame):
    Rinv = Rotation.from_quat(q_GS, scalar_first=True).inv()
    return Rinv.apply(UP), Rinv.apply(FIELD[frame])


@pytest.mark.parametrize("true,claimed,warns", [("enu", "enu", False),
                                                ("xsens-nwu", "xsens-nwu", False),
                                                ("enu", "xsens-nwu", True),
                                                ("xsens-nwu", "enu", True)])
def test_magnetometer_checks_the_frame(true, claimed, warns):
    q = unit(50, seed=4)
    acc, mag = sensor_samples(q, true)
    found = ReportBuilder()
    with captured() as notes:
        check_earth_frame(q, claimed, "s", file="f", notes=found, acc_S=acc, mag_S=mag)
        check_north(found)
    assert bool(notes) == warns
    # enu's north is +y, nwu's +x: a frame mix-up is a quarter turn
    assert abs(found.build().magnetic_north_deg["s"]) == pytest.approx(90.0 if warns else 0.0,
                                                                 abs=1e-6)


def test_accelerometer_checks_up():
    q = unit(20, seed=5)
    acc, _ = sensor_samples(q, "enu")
    with captured() as notes:
        check_earth_frame(q, "enu", "s", file="f", notes=ReportBuilder(), acc_S=acc)
    assert not notes
    with captured() as notes:
        check_earth_frame(q, "ned", "s", file="f", notes=ReportBuilder(),
                          acc_S=acc)  # z down: wrong
    assert len(notes) == 1 and "accelerometer" in notes[0]


def test_sensors_that_disagree_mean_a_disturbed_field_not_a_wrong_frame():
    found = ReportBuilder()
    for k, yaw in enumerate((0.0, 120.0)):  # the second sensor's field is turned 120°
        q = unit(10, seed=k)
        field = Rotation.from_euler("z", yaw, degrees=True).apply(FIELD["enu"])
        mag = Rotation.from_quat(q, scalar_first=True).inv().apply(field)
        check_earth_frame(q, "enu", f"s{k}", file="f", notes=found, mag_S=mag)
    with captured() as notes:
        check_north(found)
    assert not notes and "disturbed" in found.build().magnetic_check


def test_captured_collects_only_imurig_warnings():
    with warnings.catch_warnings(record=True) as outer:
        warnings.simplefilter("always")
        with captured() as notes:
            warnings.warn("repaired", ImuRigWarning, stacklevel=1)
            warnings.warn("other", RuntimeWarning, stacklevel=1)
    assert notes == ["repaired"]
    assert [str(w.message) for w in outer] == ["other"]
