"""Heading without a magnetometer: the two-pose procedure against truth built with scipy.

Truth: each segment's world rotation since the T-pose, ``D`` (in the body frame R: x forward,
y left, z up), for a T-pose, a squat (every segment about the lateral axis, in the sense of
anatomy) and then arbitrary motion. The 6-axis sensors read it with a random mounting, the
performer facing a random azimuth, and a random heading zero per sensor, all composed with
scipy independently of imurig's quaternion code.
"""

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig import heading6
from imurig.errors import MappingError
from imurig.mapping import retarget
from imurig.recording import Recording
from imurig.rigs import builtin_rig

from .conftest import AXES_BY_HAND as AXES
from .conftest import imurig_cli as _imurig

BONES = ["hips", "upperChest", "head", "leftUpperArm", "leftLowerArm", "leftHand",
         "rightUpperArm", "rightLowerArm", "rightHand", "leftUpperLeg", "leftLowerLeg",
         "leftFoot", "rightUpperLeg", "rightLowerLeg", "rightFoot"]
# squat: (rotation sense about the performer's left axis, degrees)
SQUAT = {"hips": (+1, 25), "upperChest": (+1, 35), "head": (+1, 30),
         "leftUpperArm": (+1, 35), "leftLowerArm": (+1, 35), "leftHand": (+1, 35),
         "rightUpperArm": (+1, 35), "rightLowerArm": (+1, 35), "rightHand": (+1, 35),
         "leftUpperLeg": (-1, 85), "leftLowerLeg": (+1, 40), "leftFoot": (+1, 20),
         "rightUpperLeg": (-1, 80), "rightLowerLeg": (+1, 45), "rightFoot": (+1, 25)}
RATE = 50.0
N_T, N_SQ, N_MOVE = 50, 50, 120          # T-pose 1 s, squat 1 s, motion
T_WIN, SQ_WIN = (0.0, 0.98), (1.0, 1.98)


def q(r: Rotation) -> np.ndarray:
    return r.as_quat(scalar_first=True)


def truth(seed: int, bad_squat_deg: float = 0.0):
    """D (n, S) as scipy Rotations in R: T-pose, squat, then random rotations."""
    rng = np.random.default_rng(seed)
    n = N_T + N_SQ + N_MOVE
    S = len(BONES)
    rv = np.zeros((n, S, 3))
    for k, b in enumerate(BONES):
        sign, deg = SQUAT[b]
        rv[N_T:N_T + N_SQ, k] = np.deg2rad(deg) * sign * np.array([0.0, 1.0, 0.0])
        if bad_squat_deg:  # knees/arms not quite in the sagittal plane
            rv[N_T:N_T + N_SQ, k] += np.deg2rad(bad_squat_deg) * rng.normal(size=3) / np.sqrt(3)
    D = Rotation.from_rotvec(rv.reshape(-1, 3))
    move = Rotation.random(N_MOVE * S, random_state=rng).as_quat()
    Dq = D.as_quat().reshape(n, S, 4)
    Dq[N_T + N_SQ:] = move.reshape(N_MOVE, S, 4)
    return Rotation.from_quat(Dq.reshape(-1, 4)), n


def six_axis(seed: int, G: str = "enu", noise_deg: float = 0.0, bad_squat_deg: float = 0.0):
    """(truth D as (n, S, 3, 3), 6-axis recording, heading zeros ψ_s (deg), facing h (deg))."""
    rng = np.random.default_rng(seed + 1000)
    D, n = truth(seed, bad_squat_deg)
    S = len(BONES)
    C = np.array(AXES[G], float)
    h = rng.uniform(-180, 180)
    Yh = Rotation.from_euler("z", -h, degrees=True)           # compass: clockwise from above
    Yn = Rotation.concatenate([Yh] * (n * S))
    world_G = Rotation.from_matrix(C @ (Yn * D * Yn.inv()).as_matrix() @ C.T)
    body_G = Rotation.from_matrix(C @ Yh.as_matrix() @ C.T)
    mount = Rotation.random(S, random_state=rng)
    true_GS = world_G * Rotation.concatenate([body_G * mount[k] for k in range(S)] * n)
    psi = rng.uniform(-180, 180, size=S)
    up_G = C @ np.array([0.0, 0.0, 1.0])
    Z = Rotation.from_rotvec(np.deg2rad(psi)[:, None] * up_G[None])
    meas = Rotation.concatenate([Z] * n) * true_GS
    if noise_deg:
        e = rng.normal(scale=np.deg2rad(noise_deg) / np.sqrt(3), size=(n * S, 3))
        meas = meas * Rotation.from_rotvec(e)
    rec = Recording(times=np.arange(n) / RATE, sensors=list(BONES),
                    q_GS=q(meas).reshape(n, S, 4), frame=G, bones={b: b for b in BONES})
    return D.as_matrix().reshape(n, S, 3, 3), rec, psi, h


def motion_error_deg(anim, D, frames) -> np.ndarray:
    """Per frame in ``frames``, the largest angle over the sensored bones between the
    animation's world motion since the rig's T-pose reference and the truth ``C_WR D C_WRᵀ``
    (builtin rigs face the reference forward in glTF)."""
    sk = anim.skeleton
    world = Rotation.from_quat(anim.world()[frames].reshape(-1, 4), scalar_first=True)
    world = world.as_matrix().reshape(len(frames), sk.n_joints, 3, 3)
    rest = Rotation.from_quat(sk.tpose_world(), scalar_first=True).as_matrix()
    C = np.array(AXES[sk.frame], float)
    err = np.zeros(len(frames))
    for k, b in enumerate(BONES):
        j = sk.humanoid[b]
        got = world[:, j] @ rest[j].T
        exp = C @ D[frames, k] @ C.T
        rel = Rotation.from_matrix(np.swapaxes(exp, -1, -2) @ got).magnitude()
        err = np.maximum(err, np.rad2deg(rel))
    return err


MOVE = np.arange(N_T + N_SQ, N_T + N_SQ + N_MOVE)


@pytest.mark.parametrize("seed,G", [(0, "enu"), (1, "xsens-nwu"), (2, "ned"), (3, "enu")])
def test_two_pose_procedure_recovers_every_joint_rotation(seed, G):
    D, rec, psi, h = six_axis(seed, G)
    off = heading6.estimate_offsets(rec, T_WIN, SQ_WIN, pose="squat")
    rig = builtin_rig("a")
    anim = heading6.retarget(rec, rig, off, tpose=T_WIN)
    assert motion_error_deg(anim, D, MOVE).max() < 0.5
    # the offsets are the heading zeros up to one common yaw (the performer's facing)
    rel = (off.yaw[0] - np.deg2rad(psi) + np.pi) % (2 * np.pi) - np.pi
    spread = np.rad2deg(np.abs(np.angle(np.exp(1j * (rel - rel[0])))))
    assert spread.max() < 1e-6
    assert off.observed.all() and np.all(np.rad2deg(off.sigma) < 1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_tpose_alone_gets_the_joint_rotations_wrong(seed):
    D, rec, psi, h = six_axis(seed)
    rig = builtin_rig("a")
    # the T-pose delta alone, even with the performer's true facing as heading
    from scipy.spatial.transform import Rotation as R

    C = np.array(AXES["enu"], float)
    Yh = R.from_euler("z", -h, degrees=True)
    # the pelvis sensor's forward axis from its true orientation (the best one can do)
    fwd_G = C @ Yh.apply([1.0, 0, 0])
    Zh = R.from_rotvec(np.deg2rad(psi[0]) * C @ np.array([0, 0, 1.0]))
    axis_S = R.from_quat(rec.q_GS[0, 0], scalar_first=True).inv().apply(Zh.apply(fwd_G))
    anim = retarget(rec, rig, tpose=T_WIN,
                    heading="hips:{:.17g},{:.17g},{:.17g}".format(*axis_S))
    err = motion_error_deg(anim, D, MOVE)
    assert np.median(err) > 30.0


def test_knee_bend_shows_up_as_abduction_without_the_offsets():
    """The physical failure: a 60° knee bend about the lateral axis, read through a sensor whose
    heading zero is 90° off, is a rotation about the forward axis."""
    D, rec, psi, h = six_axis(7)
    k = BONES.index("leftLowerLeg")
    # T-pose delta of the shank during the squat, uncorrected and corrected
    off = heading6.estimate_offsets(rec, T_WIN, SQ_WIN)
    fixed = heading6.apply_offsets(rec, off)
    for r, expect_lateral in ((rec, False), (fixed, True)):
        q0 = Rotation.from_quat(r.q_GS[10, k], scalar_first=True)
        q1 = Rotation.from_quat(r.q_GS[N_T + 10, k], scalar_first=True)
        axis = (q1 * q0.inv()).as_rotvec()
        axis /= np.linalg.norm(axis)
        # corrected frame: performer faces north (ENU +y), left = west (-x)
        lateral = abs(axis @ np.array([-1.0, 0, 0]))
        assert (lateral > 1 - 1e-9) == expect_lateral


@pytest.mark.parametrize("seed", [4, 5])
def test_uncertainty_covers_the_error_of_noisy_windows(seed):
    D, rec, psi, h = six_axis(seed, noise_deg=1.0)
    off = heading6.estimate_offsets(rec, T_WIN, SQ_WIN)
    rel = np.angle(np.exp(1j * (off.yaw[0] - np.deg2rad(psi))))
    err = np.angle(np.exp(1j * (rel - np.angle(np.mean(np.exp(1j * rel))))))
    sig = off.sigma[0]
    assert np.all(np.isfinite(sig)) and np.all(sig > 0) and np.rad2deg(sig).max() < 6.0
    assert np.all(np.abs(err) < 3 * sig)
    # smaller rotations are less certain: the thighs (80°+) beat the pelvis (25°)
    assert sig[BONES.index("leftUpperLeg")] < sig[BONES.index("hips")]


def test_an_impure_squat_costs_a_few_degrees_not_a_swapped_axis():
    D, rec, psi, h = six_axis(6, bad_squat_deg=3.0)
    off = heading6.estimate_offsets(rec, T_WIN, SQ_WIN)
    rel = np.angle(np.exp(1j * (off.yaw[0] - np.deg2rad(psi))))
    err = np.angle(np.exp(1j * (rel - np.angle(np.mean(np.exp(1j * rel))))))
    # an off-axis part α of a rotation θ turns the axis by at most atan(α/θ): < 8° here
    assert np.rad2deg(np.abs(err)).max() < 8.0
    anim = heading6.retarget(rec, builtin_rig("b"), off, tpose=T_WIN)
    assert np.median(motion_error_deg(anim, D, MOVE)) < 15.0


def test_feet_that_do_not_turn_take_the_shanks_offset():
    D, rec, psi, h = six_axis(8)
    n = rec.n_frames
    # heels stay down: the feet do not move in the squat
    q = rec.q_GS.copy()
    for b in ("leftFoot", "rightFoot"):
        k = BONES.index(b)
        q[N_T:N_T + N_SQ, k] = q[0, k]
    rec = rec.with_q_GS(q)
    off = heading6.estimate_offsets(rec, T_WIN, SQ_WIN)
    kf, ks = BONES.index("leftFoot"), BONES.index("leftLowerLeg")
    assert not off.observed[0, kf] and off.observed[0, ks]
    assert off.yaw[0, kf] == off.yaw[0, ks]
    assert off.details[0]["leftFoot"]["inherited_from"] == "leftLowerLeg"
    assert np.isnan(off.sigma[0, kf])
    assert "not observed: from leftLowerLeg" in off.table()
    assert n == rec.n_frames


def test_yaw_reset_recovers_a_drift_during_the_session():
    D, rec, psi, h = six_axis(9)
    n, S = rec.n_frames, len(BONES)
    # a second T-pose at the end, after every sensor's heading drifted by its own amount
    extra = 40
    rng = np.random.default_rng(3)
    drift = rng.uniform(-40, 40, size=S)                      # degrees by the end
    t = np.arange(n + extra) / RATE
    ramp = np.clip((t - t[N_T + N_SQ]) / (t[n] - t[N_T + N_SQ]), 0, 1)
    up = np.array([0.0, 0.0, 1.0])                           # ENU
    Z = Rotation.from_rotvec((np.deg2rad(drift)[None, :, None] * ramp[:, None, None]
                              * up).reshape(-1, 3))
    base = np.concatenate((rec.q_GS, np.repeat(rec.q_GS[:1], extra, axis=0)), axis=0)
    moved = Z * Rotation.from_quat(base.reshape(-1, 4), scalar_first=True)
    rec2 = Recording(t, rec.sensors, moved.as_quat(scalar_first=True).reshape(n + extra, S, 4),
                     frame="enu", bones=rec.bones)
    D2 = np.concatenate((D, np.repeat(np.eye(3)[None, None], extra, 0).repeat(S, 1)), 0)
    off = heading6.estimate_offsets(rec2, T_WIN, SQ_WIN)
    end = (t[n], t[-1])
    rig = builtin_rig("a")
    last = np.arange(n, n + extra)
    without = motion_error_deg(heading6.retarget(rec2, rig, off, tpose=T_WIN), D2, last)
    off2 = heading6.reset_yaw(rec2, off, end)
    assert off2.kinds == ["two-pose", "reset"]
    rows, latest = off2.table().splitlines(), off2.table(last=True).splitlines()
    assert len(rows) == 1 + 2 * len(BONES) and latest == rows[:1] + rows[-len(BONES):]
    assert all(" reset " in ln for ln in latest[1:])
    change = np.rad2deg(np.angle(np.exp(1j * (off2.yaw[1] - off2.yaw[0]))))
    np.testing.assert_allclose(change, drift, atol=1e-6)
    assert [off2.details[1][s]["change_deg"] for s in BONES] == pytest.approx(drift, abs=1e-3)
    with_reset = motion_error_deg(heading6.retarget(rec2, rig, off2, tpose=T_WIN), D2, last)
    assert without.max() > 10 and with_reset.max() < 1e-6
    # during the drift the linear blend is closer to the truth than holding the old offsets
    lin = heading6.retarget(rec2, rig, off2, tpose=T_WIN, blend="linear")
    step = heading6.retarget(rec2, rig, off2, tpose=T_WIN, blend="step")
    late = np.arange(n - 40, n)
    assert np.median(motion_error_deg(lin, D2, late)) < \
        0.5 * np.median(motion_error_deg(step, D2, late))


def test_yaw_helpers_match_scipy():
    rng = np.random.default_rng(0)
    up = np.array([0.0, 0.0, 1.0])
    psi = rng.uniform(-np.pi, np.pi, 20)
    tilt = Rotation.from_rotvec(np.deg2rad(5) * rng.normal(size=(20, 3)) * [1, 1, 0])
    A = Rotation.from_rotvec(psi[:, None] * up) * tilt
    got = heading6.twist_angle(A.as_quat(scalar_first=True), up)
    # the twist: the z rotation left after removing the swing that takes up onto A(up)
    ref = []
    for a in A:
        sw = Rotation.align_vectors([a.apply(up)], [up])[0]
        ref.append((sw.inv() * a).as_rotvec()[2])
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - np.array(ref)))), 0, atol=1e-9)
    one = Rotation.from_rotvec(0.7 * up)
    qs = (one * Rotation.from_rotvec(np.deg2rad(1) * rng.normal(size=(50, 3)))).as_quat(
        scalar_first=True)
    qs[::2] *= -1  # sign-invariant
    assert heading6.best_yaw(qs, up) == pytest.approx(0.7, abs=np.deg2rad(0.5))


def test_errors_name_the_problem():
    D, rec, psi, h = six_axis(0)
    with pytest.raises(MappingError, match="no samples in the second-pose window"):
        heading6.estimate_offsets(rec, T_WIN, (50, 60))
    with pytest.raises(MappingError, match="unknown second pose"):
        heading6.estimate_offsets(rec, T_WIN, SQ_WIN, pose="cartwheel")
    still = Recording(rec.times, rec.sensors, np.repeat(rec.q_GS[:1], rec.n_frames, 0),
                      frame="enu", bones=rec.bones)
    with pytest.raises(MappingError, match="no sensor turned enough"):
        heading6.estimate_offsets(still, T_WIN, SQ_WIN)
    off = heading6.estimate_offsets(rec, T_WIN, SQ_WIN)
    with pytest.raises(MappingError, match="heading comes from the offsets"):
        heading6.retarget(rec, builtin_rig("a"), off, heading=0.0)


def smooth_session(seed: int, rate: float = 100.0):
    """Truth D (N, S) scipy Rotations in R for a session: T-pose 2 s, ease into the squat 1 s,
    hold 1 s, back 1 s, T-pose 1.5 s, then 5.5 s of smooth motion of every segment."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 12.0, 1.0 / rate)

    def ease(u):
        u = np.clip(u, 0, 1)
        return u * u * (3 - 2 * u)

    squat = ease(t - 2.0) - ease(t - 4.0)                  # 0 -> 1 -> 0
    move = ease((t - 6.5) / 1.0)
    S = len(BONES)
    rv = np.zeros((t.size, S, 3))
    for k, b in enumerate(BONES):
        sign, deg = SQUAT[b]
        rv[:, k] = squat[:, None] * np.deg2rad(deg) * sign * np.array([0, 1.0, 0])
        f = rng.uniform(0.2, 0.8, size=(2, 3))
        a = rng.uniform(0.2, 0.6, size=(2, 3))
        ph = rng.uniform(0, 2 * np.pi, size=(2, 3))
        u = np.clip(t - 6.5, 0, None)[:, None]
        rv[:, k] += move[:, None] * sum(a[i] * (np.sin(2 * np.pi * f[i] * u + ph[i])
                                                - np.sin(ph[i])) for i in range(2))
    return t, Rotation.from_rotvec(rv.reshape(-1, 3))


def test_raw_6_axis_session_end_to_end():
    """Raw gyroscope and accelerometer of 15 sensors (random mountings, no magnetometer) ->
    fuse 6-axis (every sensor gets its own heading zero from the filter) -> two-pose offsets
    -> retarget: the joint rotations match the truth; the T-pose alone does not."""
    from imurig.fusion import fuse

    from .test_fusion import raw_from

    t, D = smooth_session(11)
    n, S = t.size, len(BONES)
    rng = np.random.default_rng(12)
    C = np.array(AXES["enu"], float)
    h = 35.0
    Yh = Rotation.from_euler("z", -h, degrees=True)
    Yn = Rotation.concatenate([Yh] * (n * S))
    world = Rotation.from_matrix(C @ (Yn * D * Yn.inv()).as_matrix() @ C.T)
    body = Rotation.from_matrix(C @ Yh.as_matrix() @ C.T)
    mount = Rotation.random(S, random_state=rng)
    R = world * Rotation.concatenate([body * mount[k] for k in range(S)] * n)
    raw = raw_from(t, R, S, mag=False)
    raw = replace(raw, sensors=list(BONES), bones={b: b for b in BONES})
    rec = fuse(raw)
    assert set(rec.report.fusion["mode"].values()) == {"6D"}
    off = heading6.estimate_offsets(rec, (0.2, 1.9), (3.1, 3.9))
    assert off.observed.all()
    rig = builtin_rig("a")
    anim = heading6.retarget(rec, rig, off, tpose=(0.2, 1.9))
    Dm = D.as_matrix().reshape(n, S, 3, 3)
    motion = np.nonzero(t > 7.0)[0]
    err = motion_error_deg(anim, Dm, motion)
    assert err.max() < 1.0
    alone = retarget(rec, rig, tpose=(0.2, 1.9), heading=0.0)
    assert np.median(motion_error_deg(alone, Dm, motion)) > 20.0


def _raw_session_file(tmp_path):
    """A raw 6-axis session of 15 trackers on disk (native raw CSV) with its TOML map."""
    from imurig.io.raw_csv import write_raw_csv

    from .test_fusion import raw_from

    t, D = smooth_session(13, rate=60.0)
    n, S = t.size, len(BONES)
    mount = Rotation.random(S, random_state=5)
    C = np.array(AXES["enu"], float)
    world = Rotation.from_matrix(C @ D.as_matrix() @ C.T)
    R = world * Rotation.concatenate([mount[k] for k in range(S)] * n)
    raw = raw_from(t, R, S, mag=False)
    raw = replace(raw, sensors=[f"tracker{k}" for k in range(S)])
    p = write_raw_csv(raw, tmp_path / "raw.csv")
    m = tmp_path / "map.toml"
    m.write_text("[sensors]\n" + "".join(f'"tracker{k}" = "{b}"\n' for k, b in enumerate(BONES)))
    return t, D.as_matrix().reshape(n, S, 3, 3), p, m


def test_fuse_command_runs_the_procedure(tmp_path):
    from imurig.recording import read_recording

    t, D, p, m = _raw_session_file(tmp_path)
    out = tmp_path / "rec.csv"
    r = _imurig("fuse", p, "--map", m, "--tpose", "0.2:1.9", "--second-pose", "3.1:3.9",
                "--reset", "5.2:6.3", "-o", out)
    assert r.returncode == 0, r.stderr
    assert "heading offsets" in r.stdout and "reset" in r.stdout and "--heading 0" in r.stdout
    rec = read_recording(out, sensor_map=str(m))
    anim = retarget(rec, builtin_rig("a"), tpose=(0.2, 1.9), heading=0.0)
    motion = np.nonzero(t > 7.0)[0]
    assert motion_error_deg(anim, D, motion).max() < 1.0


def test_retarget_command_runs_the_procedure_on_raw_input(tmp_path):
    """`imurig retarget RAW --second-pose` fuses, estimates the offsets and retargets in one
    step: joint rotations within 1° of the truth; the same without --second-pose is far off;
    --heading with --second-pose is refused (the procedure fixes the facing)."""
    from imurig.io.csv import read_animation_csv
    from imurig.rigs import load_rig

    t, D, p, m = _raw_session_file(tmp_path)
    motion = np.nonzero(t > 7.0)[0]
    errs = {}
    for name, extra in (("two-pose", ["--second-pose", "3.1:3.9"]), ("alone", [])):
        out = tmp_path / f"{name}.csv"
        r = _imurig("retarget", p, "--map", m, "--tpose", "0.2:1.9", *extra, "--rig", "a",
                    "-o", out)
        assert r.returncode == 0, r.stderr
        assert ("heading offsets" in r.stdout) == bool(extra)
        anim = read_animation_csv(out, load_rig("a"))
        errs[name] = motion_error_deg(anim, D, motion)
    assert errs["two-pose"].max() < 1.0
    assert np.median(errs["alone"]) > 20.0
    r = _imurig("retarget", p, "--map", m, "--tpose", "0.2:1.9", "--second-pose", "3.1:3.9",
                "--heading", "pelvis:+x", "--rig", "a", "-o", tmp_path / "x.csv")
    assert r.returncode == 2 and "takes no --calibration or --heading" in r.stderr
