"""BVH against hostile input: broken headers, absurd numbers, irregular time bases, fuzzing.

Reading: every broken file is a FormatError naming the file and the line, with a fix; never a
traceback, a RecursionError or an allocation sized by a declared count. Writing: a fixed-rate
format gets the nominal (median) frame time with a warning naming the largest gap, and
``--resample`` / :meth:`Animation.resample` put the motion on a uniform grid (slerp, checked
against scipy's ``Slerp``).
"""

from __future__ import annotations

import re
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from imurig.animation import Animation
from imurig.errors import FormatError, ImuRigError
from imurig.io.bvh import read_bvh, read_bvh_skeleton, write_bvh
from imurig.io.csv import read_animation_csv, write_animation_csv
from imurig.rigs import load_rig
from imurig.validate import ImuRigWarning, captured

from ..conftest import shared
from ..test_fuzz_readers import MUTATIONS, mutate
from .harness import Tally, isolated

QUICK = 150
LONG = 10_000

GOOD = """HIERARCHY
ROOT hips
{
  OFFSET 0 1 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT spine
  {
    OFFSET 0 0.2 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 0.2 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 1 0 0 0 0 0 0 0
0 1 0 10 20 30 5 5 5
"""


def _write(tmp_path: Path, text, name="x.bvh") -> Path:
    p = tmp_path / name
    p.write_bytes(text.encode() if isinstance(text, str) else text)
    return p


def _refused(path: Path, *words, line: int | None = None) -> FormatError:
    with pytest.raises(FormatError) as e:
        read_bvh(path)
    err = e.value
    assert err.file == str(path) and err.fix, str(err)
    if line is not None:
        assert err.line == line, str(err)
    for w in words:
        assert w in str(err), str(err)
    return err


def test_the_good_file_reads(tmp_path):
    anim = read_bvh(_write(tmp_path, GOOD))
    assert anim.n_frames == 2 and list(anim.skeleton.names) == ["hips", "spine"]
    np.testing.assert_allclose(np.diff(anim.times), 0.0333333)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999"])
def test_offset_not_finite(tmp_path, value):
    p = _write(tmp_path, GOOD.replace("OFFSET 0 0.2 0", f"OFFSET 0 {value} 0", 1))
    _refused(p, "non-finite", "OFFSET", line=8)
    with pytest.raises(FormatError):
        read_bvh_skeleton(p)


@pytest.mark.parametrize("value", ["inf", "1e-300", "0", "-0.033", "nan", "1e300", "-inf"])
def test_frame_time_unusable(tmp_path, value):
    p = _write(tmp_path, GOOD.replace("Frame Time: 0.0333333", f"Frame Time: {value}"))
    _refused(p, "Frame Time", line=18)


@pytest.mark.parametrize("value", ["nan", "inf", "-1e999"])
def test_motion_value_not_finite(tmp_path, value):
    p = _write(tmp_path, GOOD.replace("0 1 0 10 20 30", f"0 1 0 10 {value} 30"))
    _refused(p, "non-finite", line=20)


def test_huge_declared_frame_count_is_not_allocated(tmp_path):
    p = _write(tmp_path, GOOD.replace("Frames: 2", "Frames: 999999999999999999999"))
    _refused(p, "only 2 motion lines", line=17)  # and no MemoryError on the way


def test_negative_frame_count(tmp_path):
    _refused(_write(tmp_path, GOOD.replace("Frames: 2", "Frames: -5")), "negative", line=17)


def test_deep_hierarchy_has_no_recursion_error(tmp_path):
    depth = 5000  # far beyond Python's default recursion limit
    head = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 3 Zrotation Xrotation "
            "Yrotation"]
    for k in range(1, depth):
        head += [f"JOINT j{k}", "{", "OFFSET 0 0.01 0", "CHANNELS 3 Zrotation Xrotation "
                 "Yrotation"]
    head += ["End Site", "{", "OFFSET 0 0.01 0", "}"] + ["}"] * depth
    text = "\n".join(head) + "\nMOTION\nFrames: 1\nFrame Time: 0.1\n" + " ".join(
        ["0"] * 3 * depth) + "\n"
    anim = read_bvh(_write(tmp_path, text))
    assert anim.skeleton.n_joints == depth
    assert np.isclose(anim.positions()[0, -1, 1], 0.01 * (depth - 1))


def test_missing_closing_brace(tmp_path):
    p = _write(tmp_path, GOOD.replace("    }\n  }\n}\n", "    }\n  }\n"))
    _refused(p, "unbalanced braces", "'}'")


def test_extra_closing_brace(tmp_path):
    _refused(_write(tmp_path, GOOD.replace("}\nMOTION", "}\n}\nMOTION")), "closes nothing",
             line=16)


def test_channel_count_does_not_match_names(tmp_path):
    p = _write(tmp_path, GOOD.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                                      "CHANNELS 4 Zrotation Xrotation Yrotation"))
    _refused(p, "CHANNELS count", line=9)


def test_motion_line_with_too_few_values(tmp_path):
    p = _write(tmp_path, GOOD.replace("0 1 0 10 20 30 5 5 5", "0 1 0 10 20 30 5 5"))
    _refused(p, "8 values", "9 channels", line=20)


def test_non_utf8_bytes_name_their_line(tmp_path):
    p = _write(tmp_path, GOOD.encode().replace(b"JOINT spine", b"JOINT sp\xffine"))
    _refused(p, "not UTF-8", line=6)


def test_bom_and_crlf_are_read(tmp_path):
    p = _write(tmp_path, b"\xef\xbb\xbf" + GOOD.replace("\n", "\r\n").encode())
    anim = read_bvh(p)
    assert anim.n_frames == 2 and list(anim.skeleton.names) == ["hips", "spine"]


# --------------------------------------------------------------------------------------------
# writing a fixed-rate format from an irregular time base
# --------------------------------------------------------------------------------------------
def _anim(times, seed=0) -> Animation:
    rig = load_rig("a")
    rng = np.random.default_rng(seed)
    rv = rng.normal(scale=0.4, size=(len(times), rig.n_joints, 3))
    q = Rotation.from_rotvec(rv.reshape(-1, 3)).as_quat(scalar_first=True)
    return Animation(skeleton=rig, times=np.asarray(times, float),
                     local=q.reshape(len(times), rig.n_joints, 4))


def _frame_time(path: Path) -> float:
    return float(re.search(r"Frame Time:\s*(\S+)", path.read_text()).group(1))


def test_a_gap_warns_and_writes_the_median_step(tmp_path):
    # 60 Hz with 2 s of missing rows
    t = np.concatenate((np.arange(300), np.arange(420, 720))) / 60.0
    out = tmp_path / "gap.bvh"
    with captured() as notes:
        write_bvh(_anim(t), out)
    assert len(notes) == 1, notes
    assert "irregular time base" in notes[0] and "2.017 s" in notes[0]
    assert "--resample 60" in notes[0]
    assert abs(_frame_time(out) - 1 / 60) < 1e-9
    assert np.mean(np.diff(t)) > 1.15 / 60  # the mean step, which the file used to get


def test_a_regular_time_base_gives_no_warning(tmp_path):
    out = tmp_path / "ok.bvh"
    with warnings.catch_warnings():
        warnings.simplefilter("error", ImuRigWarning)
        write_bvh(_anim(np.arange(100) / 60.0 + 1e-9 * np.sin(np.arange(100))), out)
    assert abs(_frame_time(out) - 1 / 60) < 1e-9


def test_one_huge_time_stamp_never_gives_a_huge_frame_time(tmp_path):
    t = np.arange(50) / 60.0
    t[-1] = 1e300
    with pytest.raises(ImuRigError) as e:
        write_bvh(_anim(t), tmp_path / "x.bvh")
    assert "span" in str(e.value) and e.value.fix
    assert not (tmp_path / "x.bvh").exists()


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_time_stamps_are_refused(tmp_path, bad):
    t = np.arange(10) / 30.0
    t[4] = bad
    with pytest.raises(ImuRigError, match="frame 4"):
        write_bvh(_anim(t), tmp_path / "x.bvh")


def test_resample_is_slerp_on_a_uniform_grid():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.01, 0.03, size=80))
    anim = _anim(t, seed=4)
    out = anim.resample(50.0)
    assert np.allclose(np.diff(out.times), 0.02) and out.times[0] == t[0]
    assert out.times[-1] <= t[-1] < out.times[-1] + 0.02
    for j in range(anim.skeleton.n_joints):
        ref = Slerp(t, Rotation.from_quat(anim.local[:, j], scalar_first=True))(out.times)
        got = Rotation.from_quat(out.local[:, j], scalar_first=True)
        assert (ref.inv() * got).magnitude().max() < 1e-9
    for k in range(3):
        assert np.allclose(out.root_translation[:, k],
                           np.interp(out.times, t, anim.root_translation[:, k]))


def test_resample_refuses_an_absurd_rate():
    anim = _anim(np.arange(10) / 30.0)
    for rate in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(ImuRigError):
            anim.resample(rate)
    t = np.arange(10) / 30.0
    t[-1] = 1e12
    with pytest.raises(ImuRigError, match="frames"):
        _anim(t).resample(1000.0)


def test_retarget_resample_through_the_cli(tmp_path):
    import subprocess
    import sys

    from imurig.io.csv import write_recording_csv
    from imurig.synth import arm_circles, virtual_recording

    t, truth = arm_circles(rate=60.0)
    keep = np.r_[0:200, 320:500]  # 2 s of rows missing
    rec = virtual_recording(t[keep], {b: q[keep] for b, q in truth.items()},
                            frame="xsens-nwu", heading_deg=10.0, seed=1)
    src = write_recording_csv(rec, tmp_path / "gap.csv")

    def run(*extra):
        return subprocess.run([sys.executable, "-m", "imurig", "retarget", str(src), "--rig",
                               "a", "--heading", "10", *extra], capture_output=True, text=True,
                              timeout=600)

    r = run("-o", str(tmp_path / "plain.bvh"))
    assert r.returncode == 0, r.stderr
    assert "irregular time base" in r.stderr and "--resample 60" in r.stderr
    r = run("--resample", "60", "-o", str(tmp_path / "even.bvh"))
    assert r.returncode == 0 and "irregular" not in r.stderr, r.stderr
    even = read_bvh(tmp_path / "even.bvh")
    assert abs(_frame_time(tmp_path / "even.bvh") - 1 / 60) < 1e-9
    assert even.n_frames == round((t[keep][-1] - t[0]) * 60) + 1
    r = run("--resample", "0", "-o", str(tmp_path / "bad.bvh"))
    assert r.returncode == 2 and "--resample" in r.stderr and "Traceback" not in r.stderr


# --------------------------------------------------------------------------------------------
# the native CSV animation: truncation is detected
# --------------------------------------------------------------------------------------------
def test_csv_animation_truncated_at_a_line_boundary_is_refused(tmp_path):
    anim = _anim(np.arange(30) / 30.0)
    p = write_animation_csv(anim, tmp_path / "a.csv")
    back = read_animation_csv(p, anim.skeleton)
    assert back.n_frames == 30
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:-7]))
    with pytest.raises(FormatError, match="truncated") as e:
        read_animation_csv(p, anim.skeleton)
    assert e.value.line == 3


# --------------------------------------------------------------------------------------------
# fuzzing: mutations of real BVH files and of imurig's own output, each in a forked child
# --------------------------------------------------------------------------------------------
def _head_bvh(path: Path, frames: int) -> bytes:
    """The hierarchy and the first ``frames`` motion lines (small seeds fuzz fast)."""
    text = path.read_bytes()
    head, motion = text.split(b"MOTION", 1)
    lines = motion.split(b"\n")
    k = next(i for i, ln in enumerate(lines) if ln.strip().lower().startswith(b"frame time"))
    body = [ln for ln in lines[k + 1:] if ln.strip()][:frames]
    return (head + b"MOTION\nFrames: " + str(len(body)).encode() + b"\n" + lines[k] + b"\n"
            + b"\n".join(body) + b"\n")


def bvh_seeds() -> list[tuple[str, bytes]]:
    motions = shared("assets", "motions")
    out = [(p.name, _head_bvh(p, 6)) for p in sorted(motions.glob("*.bvh"))]
    with tempfile.TemporaryDirectory() as d:
        own = write_bvh(_anim(np.arange(6) / 30.0), Path(d) / "own.bvh")
        out.append(("own.bvh", own.read_bytes()))
    return out


def _read_checked(path):
    anim = read_bvh(path)
    assert np.all(np.isfinite(anim.local)) and np.all(np.isfinite(anim.times))
    assert np.allclose(np.linalg.norm(anim.local, axis=-1), 1.0)
    assert np.all(np.isfinite(anim.skeleton.offsets))
    return None


def _csv_seed():
    rig = load_rig("a")
    with tempfile.TemporaryDirectory() as d:
        return write_animation_csv(_anim(np.arange(8) / 30.0), Path(d) / "a.csv").read_bytes(), rig


def _read_csv_checked(path, skeleton):
    anim = read_animation_csv(path, skeleton)
    assert np.all(np.isfinite(anim.local)) and np.all(np.diff(anim.times) > 0)
    return None


def fuzz(kind: str, n: int) -> Tally:
    tally = Tally(kind)
    if kind == "bvh":
        pool = bvh_seeds()
        fn, extra = _read_checked, ()
    else:
        data, rig = _csv_seed()
        pool, fn, extra = [("anim.csv", data)], _read_csv_checked, (rig,)
    folder = tempfile.TemporaryDirectory()

    @settings(max_examples=n, deadline=None, database=None, derandomize=n <= QUICK,
              suppress_health_check=list(HealthCheck))
    @given(st.sampled_from(range(len(pool))), st.lists(MUTATIONS, min_size=1, max_size=3))
    def case(i, mutations):
        name, data = pool[i]
        for m in mutations:
            data = mutate(data, m)
        path = Path(folder.name) / name
        path.write_bytes(data)
        out = isolated(fn, path, *extra, memory=2 << 30, timeout=60.0)
        if out.kind == "error":
            assert str(path) in out.detail, out.detail  # the error names the file
        tally.add(out, f"{name} {mutations}")

    try:
        case()
    finally:
        folder.cleanup()
    return tally


@pytest.mark.parametrize("kind", ["bvh", "csv-animation"])
def test_fuzz_quick(kind):
    tally = fuzz(kind, QUICK)
    tally.assert_clean()
    assert tally.cases >= QUICK


@pytest.mark.fuzz
@pytest.mark.parametrize("kind", ["bvh", "csv-animation"])
def test_fuzz_long(kind, capsys):
    tally = fuzz(kind, LONG)
    with capsys.disabled():
        print("\nfuzz " + tally.line())
    tally.assert_clean()
    assert tally.cases >= LONG


def test_fuzz_seeds_read_cleanly(tmp_path):
    for name, data in bvh_seeds():
        assert read_bvh(_write(tmp_path, data, name)).n_frames == 6, name
    data, rig = _csv_seed()
    assert read_animation_csv(_write(tmp_path, data, "a.csv"), rig).n_frames == 8
