"""One reading of time windows and one T-pose reference rule (imurig.window), and the places
that use it: retarget, the heading procedure, the viewer's sensor boxes and the CLI."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import heading6, window
from imurig.errors import MappingError
from imurig.io.csv import write_recording_csv
from imurig.mapping import retarget
from imurig.recording import Recording
from imurig.rigs import builtin_rig
from imurig.viewer.scene import sensor_boxes

from .conftest import seed

RATE = 100.0
TIMES = 0.01 + np.arange(2100) / RATE  # 0.01 .. 21.00 s, like a recording without a frame 0


def test_specs_read_the_same_from_text_numbers_and_pairs():
    assert window.parse(None) is None
    assert window.parse("1.5") == window.parse(1.5) == 1.5
    assert window.parse("0:2") == window.parse((0, 2)) == (0.0, 2.0)
    with pytest.raises(MappingError, match="cannot read the T-pose time 'soon'"):
        window.parse("soon")


def test_a_time_is_its_nearest_sample_and_a_window_every_sample_inside():
    assert window.indices(TIMES, None).tolist() == [0]
    assert window.indices(TIMES, 5.004).tolist() == [int(np.argmin(abs(TIMES - 5.004)))]
    assert TIMES[window.indices(TIMES, 0.0)][0] == TIMES[0]  # within one step of the start
    sel = window.indices(TIMES, "1:2")
    assert np.all((TIMES[sel] >= 1) & (TIMES[sel] <= 2))
    assert sel.size == np.count_nonzero((TIMES >= 1) & (TIMES <= 2))


@pytest.mark.parametrize("spec", [50.0, "50", -5.0, "-5", 21.2, float("nan")])
def test_a_time_outside_the_recording_is_refused_with_its_range(spec):
    with pytest.raises(MappingError, match="outside the recording") as e:
        window.indices(TIMES, spec)
    assert "between 0.010 and 21.000 s" in e.value.expected


@pytest.mark.parametrize("spec", ["50:60", "-5:-1"])
def test_a_window_outside_the_recording_is_refused_with_its_range(spec):
    with pytest.raises(MappingError, match="no samples in the T-pose window") as e:
        window.indices(TIMES, spec)
    assert "between 0.010 and 21.000 s" in e.value.expected


def _recording(n=400, S=3, gap=None):
    rng = np.random.default_rng(seed("window", n, S))
    q = Rotation.from_rotvec(0.05 * rng.normal(size=(n * S, 3))).as_quat(scalar_first=True)
    q = q.reshape(n, S, 4)
    if gap is not None:
        q[gap] = np.nan
    return Recording(times=np.arange(n) / RATE, sensors=["hips", "rightUpperArm", "chest"],
                     q_GS=q, frame="enu", bones={s: s for s in ("hips", "rightUpperArm",
                                                                "chest")})


def test_the_reference_is_a_held_sample_or_the_mean_of_the_valid_ones():
    rec = _recording(gap=(slice(100, 150), 1))
    q, held = window.fill_missing(rec.q_GS)
    q0, win = window.tpose_reference(q, ~held, rec.times, 1.6, rec.sensors)
    assert win.tolist() == [160]
    np.testing.assert_array_equal(q0, rec.q_GS[160])
    # a time in a gap: the held pose is no T-pose
    with pytest.raises(MappingError, match="no valid sample in the T-pose window for "
                                           "rightUpperArm"):
        window.tpose_reference(q, ~held, rec.times, 1.2, rec.sensors)
    # a window: scipy's mean of exactly the valid samples in it
    q0, win = window.tpose_reference(q, ~held, rec.times, (0.9, 1.6), rec.sensors)
    ok = [i for i in win if not 100 <= i < 150]
    ref = Rotation.from_quat(rec.q_GS[ok, 1], scalar_first=True).mean()
    assert np.rad2deg((Rotation.from_quat(q0[1], scalar_first=True) * ref.inv()).magnitude()) \
        < 1e-9
    with pytest.raises(MappingError, match="no valid sample in the T-pose window for "
                                           "rightUpperArm"):
        window.tpose_reference(rec.q_GS, rec.valid, rec.times, (1.05, 1.4), rec.sensors)


@pytest.mark.parametrize("tpose", [None, 1.6, "0.9:1.8"])
def test_the_viewer_boxes_ride_on_the_retargeted_bones(tpose):
    """The boxes of `imurig view` ride rigidly on the retargeted bones only if the viewer takes
    the T-pose (and so the heading from the pelvis sensor) as the mapper does, gaps included:
    ``q_WS(t)* ⊗ q_WJ(t)`` is then one constant rotation over the whole recording."""
    rec = _recording(gap=(slice(100, 150), 0))  # the pelvis sensor is missing at 1.0-1.5 s
    rig = builtin_rig("a").in_frame("gltf")
    anim = retarget(rec, rig, tpose=tpose, heading="pelvis:+x")
    world = anim.skeleton.fk(anim.local)
    for box in sensor_boxes(rec, rig, "pelvis:+x", tpose):
        k = rec.sensors.index(box["id"])
        ok = rec.valid[:, k]
        q_WS = np.array([v for v in box["q"] if v is not None])  # x, y, z, w
        q_WJ = world[ok, rig.humanoid[box["bone"]]]
        q_SJ = (Rotation.from_quat(q_WS).inv()
                * Rotation.from_quat(q_WJ, scalar_first=True))
        spread = (q_SJ * q_SJ[0].inv()).magnitude()
        assert np.rad2deg(spread.max()) < 2e-3, (box["bone"], tpose)  # 6-decimal JSON


@pytest.mark.parametrize("tpose, message", [
    (1.2, "no valid sample in the T-pose window for hips"),   # the pelvis sensor's gap
    ("50", "the T-pose time 50 s is outside the recording")])
def test_the_viewer_refuses_what_retarget_refuses(tpose, message):
    rec = _recording(gap=(slice(100, 150), 0))
    rig = builtin_rig("a").in_frame("gltf")
    with pytest.raises(MappingError, match=message):
        retarget(rec, rig, tpose=tpose)
    with pytest.raises(MappingError, match=message):
        sensor_boxes(rec, rig, "pelvis:+x", tpose)


def test_heading_procedure_windows_are_refused_the_same_way():
    rec = _recording()
    with pytest.raises(MappingError, match="the T-pose time 30 s is outside the recording"):
        heading6.estimate_offsets(rec, 30.0, (1, 2))
    with pytest.raises(MappingError, match="no samples in the second-pose window"):
        heading6.estimate_offsets(rec, (0, 1), "7:8")


@pytest.mark.parametrize("tpose", ["50", "-5", "30:40"])
def test_cli_refuses_a_tpose_outside_the_recording(tmp_path, run_cli, tpose):
    rec = _recording(n=2100)
    path = write_recording_csv(rec, tmp_path / "rec.csv")
    out = tmp_path / "out.bvh"
    r = run_cli("retarget", path, "--rig", "a", "--heading", "0", "--tpose", tpose, "-o", out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "between 0.000 and 20.990 s" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()
    ok = run_cli("retarget", path, "--rig", "a", "--heading", "0", "--tpose", "20", "-o", out)
    assert ok.returncode == 0, ok.stderr
