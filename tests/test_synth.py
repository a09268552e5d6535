"""Virtual sensors on motion clips, checked against scipy and physical facts."""

import re
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import synth
from imurig.animation import Animation
from imurig.errors import ImuRigError
from imurig.io.xsens_write import write_xsens_txt
from imurig.rigs import builtin_rig

from .conftest import AXES_BY_HAND, shared

EARTH = ["xsens-nwu", "enu", "ned"]
# the earth frame's components of: north, west, up (written from each frame's definition)
NORTH = {"xsens-nwu": (1, 0, 0), "enu": (0, 1, 0), "ned": (1, 0, 0)}
WEST = {"xsens-nwu": (0, 1, 0), "enu": (-1, 0, 0), "ned": (0, -1, 0)}
UP = {"xsens-nwu": (0, 0, 1), "enu": (0, 0, 1), "ned": (0, 0, -1)}


def R(q) -> Rotation:
    return Rotation.from_quat(np.asarray(q).reshape(-1, 4), scalar_first=True)


def random_clip(n=90, rate=30.0, seed=0, rig="a") -> Animation:
    """A smooth random motion of a built-in rig (locals = rest ⊗ a slow random rotation)."""
    sk = builtin_rig(rig)
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    amp = rng.normal(size=(sk.n_joints, 3)) * 0.6
    freq = rng.uniform(0.2, 0.8, size=(sk.n_joints, 1))
    phase = rng.uniform(0.3, 1.0, size=(sk.n_joints, 1))
    rv = amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None])
    move = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat(scalar_first=True)
    rest = np.broadcast_to(sk.rest_local, (n, sk.n_joints, 4)).reshape(-1, 4)
    local = (R(rest) * R(move)).as_quat(scalar_first=True).reshape(n, sk.n_joints, 4)
    return Animation(skeleton=sk, times=t, local=local)


def test_sensor_sets():
    full, notes = synth.sensor_bones("full")
    assert len(full) == 17 and not notes
    assert set(full) == {"hips", "upperChest", "head"} | {
        s + b for s in ("left", "right")
        for b in ("Shoulder", "UpperArm", "LowerArm", "Hand", "UpperLeg", "LowerLeg", "Foot")}
    assert synth.sensor_bones("paper")[0] == list(synth.PAPER_SENSORS)
    assert synth.sensor_bones("pelvis, T8,RightForeArm,leftupperleg")[0] == [
        "hips", "upperChest", "rightLowerArm", "leftUpperLeg"]
    with pytest.raises(ImuRigError, match="unknown sensor position 'elbow'"):
        synth.sensor_bones("hips,elbow")


def test_t8_moves_to_chest_when_the_clip_has_no_upper_chest():
    sk = builtin_rig("a")
    sk = replace(sk, humanoid={b: j for b, j in sk.humanoid.items()
                               if b not in ("upperChest", "leftToes")})
    bones, notes = synth.sensor_bones("hips,T8,leftToes", sk)
    assert bones == ["hips", "chest"]
    assert any("goes on chest" in n for n in notes) and any("leftToes" in n for n in notes)


@pytest.mark.parametrize("frame", EARTH)
@pytest.mark.parametrize("heading", [0.0, 37.0, -120.0])
def test_aligned_sensors_point_forward_left_up_at_the_tpose(frame, heading):
    res = synth.synthesize(random_clip(), "full", mounting="aligned", frame=frame,
                           heading_deg=heading)
    h = np.deg2rad(heading)
    n, w, u = (np.array(v, float) for v in (NORTH[frame], WEST[frame], UP[frame]))
    facing = np.cos(h) * n - np.sin(h) * w  # compass azimuth: clockwise from north
    left = np.cos(h) * w + np.sin(h) * n
    axes = R(res.recording.q_GS[0]).as_matrix()  # columns: sensor x, y, z in G
    np.testing.assert_allclose(axes[:, :, 0], np.tile(facing, (17, 1)), atol=1e-12)
    np.testing.assert_allclose(axes[:, :, 1], np.tile(left, (17, 1)), atol=1e-12)
    np.testing.assert_allclose(axes[:, :, 2], np.tile(u, (17, 1)), atol=1e-12)
    # so the pelvis sensor's +x gives the heading
    fwd = synth.forward_axis(res.recording, "hips")
    np.testing.assert_allclose(fwd, [1, 0, 0], atol=1e-12)


def test_random_mountings_are_uniform_and_seeded():
    a = synth.mountings(4000, "random", seed=3)
    np.testing.assert_array_equal(a, synth.mountings(4000, "random", seed=3))
    assert not np.allclose(a[:5], synth.mountings(5, "random", seed=4))
    # Haar measure: the rotated x axes cover the sphere evenly (mean ~0, each axis² ~1/3)
    x = R(a).apply([1.0, 0, 0])
    assert np.abs(x.mean(axis=0)).max() < 0.05
    np.testing.assert_allclose((x ** 2).mean(axis=0), 1 / 3, atol=0.03)
    with pytest.raises(ImuRigError):
        synth.mountings(2, "sideways")


@pytest.mark.parametrize("frame", EARTH)
def test_sensor_motion_is_the_clips_world_motion(frame):
    """Δ_G of the hips and right upper arm sensors against the BVH's own rotations,
    composed with scipy along the chain (rest frames of a BVH are the world's)."""
    clip = synth.load_clip(shared("assets", "motions", "cmu_13_29_jumpingjacks.bvh"))
    sl = synth.clip_slice(clip, 1.0, 1.5)  # 120 Hz, the file's own frames
    heading = 52.0
    res = synth.synthesize(sl, "paper", seed=9, frame=frame, heading_deg=heading)
    rec = res.recording
    K = int(round(res.offset * sl.fps))
    assert np.allclose(rec.times[K:], res.offset + sl.times, atol=1e-9)
    sk = sl.skeleton
    C_bvh = np.array(AXES_BY_HAND["bvh"], float)  # rows: bvh axes in R
    C_G = np.array(AXES_BY_HAND[frame], float)
    fwd_R = C_bvh.T @ sk.facing()
    assert abs(fwd_R[2]) < 1e-9  # the subject faces horizontally
    Yf = Rotation.from_euler("z", np.arctan2(fwd_R[1], fwd_R[0])).as_matrix()
    Yh = Rotation.from_euler("z", -heading, degrees=True).as_matrix()
    T = R(sk.tpose_world()).as_matrix()
    for bone in ("hips", "rightUpperArm"):
        chain = []
        j = sk.humanoid[bone]
        while j >= 0:
            chain.append(j)
            j = sk.parents[j]
        world = np.tile(np.eye(3), (sl.n_frames, 1, 1))
        for j in reversed(chain):  # root first
            world = world @ R(sl.local[:, j]).as_matrix()
        D_bvh = world @ T[sk.humanoid[bone]].T
        D_R = Yf.T @ C_bvh.T @ D_bvh @ C_bvh @ Yf
        expect = C_G @ Yh @ D_R @ Yh.T @ C_G.T
        k = rec.sensors.index(bone)
        q = R(rec.q_GS[:, k]).as_matrix()
        got = q[K:] @ q[0].T
        err = Rotation.from_matrix(np.swapaxes(expect, -1, -2) @ got).magnitude()
        assert np.rad2deg(err.max()) < 1e-9


def test_noise_has_the_stated_rms_angle():
    clip = random_clip(n=4000, rate=100.0, seed=1)
    clean = synth.synthesize(clip, "full", seed=2, tpose_seconds=0.5).recording
    noisy = synth.synthesize(clip, "full", seed=2, noise_deg=2.0, tpose_seconds=0.5).recording
    ang = np.rad2deg((R(clean.q_GS).inv() * R(noisy.q_GS)).magnitude())
    assert np.sqrt(np.mean(ang ** 2)) == pytest.approx(2.0, rel=0.02)
    assert ang.mean() == pytest.approx(2.0 * np.sqrt(8 / (3 * np.pi)), rel=0.02)
    # independent per sample: consecutive noise rotations are uncorrelated
    e = (R(clean.q_GS).inv() * R(noisy.q_GS)).as_rotvec().reshape(clean.q_GS.shape[:2] + (3,))
    c = np.corrcoef(e[1:, 0, 0], e[:-1, 0, 0])[0, 1]
    assert abs(c) < 0.05


@pytest.mark.parametrize("frame", EARTH)
def test_heading_drift_turns_about_up_at_the_rate(frame):
    clip = random_clip(n=600, rate=10.0)
    clean = synth.synthesize(clip, "paper", seed=4, frame=frame).recording
    drift = synth.synthesize(clip, "paper", seed=4, frame=frame,
                             heading_drift_deg_per_min=6.0).recording
    rv = (R(drift.q_GS) * R(clean.q_GS).inv()).as_rotvec().reshape(-1, 4, 3)  # earth side
    up = np.array(UP[frame], float)
    ang = np.rad2deg(rv @ up)  # signed angle about up
    t = clean.times - clean.times[0]
    np.testing.assert_allclose(np.abs(ang), np.tile(6.0 * t[:, None] / 60.0, (1, 4)),
                               atol=1e-9)
    np.testing.assert_allclose(rv - np.deg2rad(ang)[..., None] * up, 0, atol=1e-12)
    signs = np.sign(ang[-1])
    assert set(signs) <= {-1.0, 1.0}


def test_drift_about_a_random_axis_per_sensor():
    clip = random_clip(n=300, rate=10.0)
    clean = synth.synthesize(clip, "full", seed=4).recording
    drift = synth.synthesize(clip, "full", seed=4, drift_deg_per_min=12.0).recording
    rv = (R(drift.q_GS) * R(clean.q_GS).inv()).as_rotvec().reshape(-1, 17, 3)
    t = clean.times - clean.times[0]
    np.testing.assert_allclose(np.rad2deg(np.linalg.norm(rv, axis=-1)),
                               np.tile(12.0 * t[:, None] / 60.0, (1, 17)), atol=1e-9)
    axes = rv[-1] / np.linalg.norm(rv[-1], axis=-1, keepdims=True)
    np.testing.assert_allclose(rv[10] / np.linalg.norm(rv[10], axis=-1, keepdims=True), axes,
                               atol=1e-9)  # one axis per sensor, all along
    assert np.abs(axes @ axes.T - np.eye(17)).max() > 0.1  # and not the same for all


@pytest.mark.parametrize("burst", [1.0, 8.0])
def test_dropouts_rate_and_bursts(burst):
    clip = random_clip(n=20000, rate=100.0)
    rec = synth.synthesize(clip, "paper", dropout_rate=0.05, dropout_burst=burst,
                           tpose_seconds=0).recording
    missing = ~rec.valid
    assert missing[0].sum() == 0
    assert np.isnan(rec.q_GS[missing]).all() and np.isfinite(rec.q_GS[~missing]).all()
    frac = missing.mean()
    assert 0.035 < frac < 0.055
    # mean run length of missing samples
    m = np.vstack([np.zeros((1, 4), bool), missing, np.zeros((1, 4), bool)]).T.astype(int)
    starts = (np.diff(m, axis=1) == 1).sum()
    mean_run = missing.sum() / starts
    assert mean_run == pytest.approx(burst, rel=0.25) if burst > 1 else mean_run < 1.1


def test_tpose_lead_is_still_then_eases_into_the_first_frame():
    clip = random_clip(n=60, rate=30.0)
    assert not synth.is_tpose(clip)[0]
    res = synth.synthesize(clip, "full", seed=1, tpose_seconds=1.0, blend_seconds=1.0)
    rec, truth = res.recording, res.truth
    assert res.offset == pytest.approx(2.0)
    K = 60
    assert synth.is_tpose(truth)[0]
    np.testing.assert_allclose(np.diff(rec.times), 1 / 30.0, atol=1e-12)
    # still: every sample of the first second reads the same
    q = R(rec.q_GS[:31].reshape(-1, 4)).as_matrix().reshape(31, 17, 3, 3)
    assert np.abs(q - q[:1]).max() < 1e-12
    # blend: monotonic, eased (zero speed at both ends), ends exactly in the clip's first frame
    ang = (R(truth.local[30:K + 1].reshape(-1, 4)) *
           R(np.broadcast_to(truth.local[30], (K - 29, truth.local.shape[1], 4))
             .reshape(-1, 4)).inv()).magnitude().reshape(K - 29, -1).max(axis=1)
    assert np.all(np.diff(ang) > -1e-12)
    steps = np.diff(ang)
    assert steps[0] < 0.1 * steps.max() and steps[-1] < 0.1 * steps.max()
    np.testing.assert_allclose(truth.local[K:], clip.local, atol=1e-15)
    # a clip that starts in the T-pose needs no lead when none is asked for
    still = Animation(clip.skeleton, clip.times, np.broadcast_to(
        clip.skeleton.tpose_local(), clip.local.shape).copy())
    assert synth.synthesize(still, "paper", tpose_seconds=0).offset == 0.0
    # ...but one that does not gets one anyway, with a note
    forced = synth.synthesize(clip, "paper", tpose_seconds=0)
    assert forced.offset > 0 and any("not a T-pose" in n for n in forced.notes)


def test_clip_slice_and_resample():
    clip = random_clip(n=121, rate=60.0)
    sl = synth.clip_slice(clip, 0.5, 1.0, 30.0)
    assert sl.n_frames == 31 and sl.times[0] == 0.0
    np.testing.assert_allclose(sl.local, clip.local[30:91:2], atol=1e-12)
    mid = clip.at([1 / 120.0])
    expect = (R(clip.local[0]) * Rotation.from_rotvec(
        0.5 * (R(clip.local[0]).inv() * R(clip.local[1])).as_rotvec())).as_quat(
        scalar_first=True)
    d = (R(mid.local[0]).inv() * R(expect)).magnitude()
    assert d.max() < 1e-12


def test_xsens_export_layout_and_reader(tmp_path):
    clip = random_clip(n=90, rate=60.0)
    rec = synth.synthesize(clip, "paper", seed=5, frame="enu", dropout_rate=0.05,
                           dropout_burst=3).recording
    paths = write_xsens_txt(rec, tmp_path, stem="trial")
    assert [p.name for p in paths] == [f"trial-000_00B4D00{k}.txt" for k in range(4)]
    lines = paths[1].read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("//")]
    assert "// Coordinate system: ENU" in head and "// Update Rate: 60.0Hz" in head
    cols = lines[len(head)].split("\t")
    assert cols == ["PacketCounter", "SampleTimeFine", "Quat_q0", "Quat_q1", "Quat_q2",
                    "Quat_q3"]
    rows = [ln.split("\t") for ln in lines[len(head) + 1:]]
    assert len(rows) == rec.n_frames and all(re.fullmatch(r"\d{5}", r[0]) for r in rows)
    vals = np.array([[np.nan if c == "NaN" else float(c) for c in r[2:]] for r in rows])
    np.testing.assert_allclose(vals, rec.q_GS[:, 1], atol=1e-9)
    assert np.isnan(vals).any()
    toml = (tmp_path / "sensors.toml").read_text()
    assert 'frame = "enu"' in toml and '"00B4D001" = "rightUpperArm"' in toml
    from imurig.io.xsens import read_xsens
    back = read_xsens(tmp_path)
    assert back.frame == "enu" and back.rate == pytest.approx(60.0)
    order = [back.sensors.index(f"00B4D00{k}") for k in range(4)]
    np.testing.assert_allclose(back.q_GS[:, order], rec.q_GS, atol=1e-8)
