"""Hostile conditions for outputs: a killed writer, a full disk, -o onto an input or a folder.

Every output is written to a hidden temporary file in its folder and renamed over the target
only when complete (:mod:`imurig.io.atomic`); the CLI refuses an output that is an input
(same device and inode) before reading anything.
"""

from __future__ import annotations

import errno
import os
import resource
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from imurig.errors import ImuRigError
from imurig.io import atomic
from imurig.io.bvh import read_bvh, write_bvh
from imurig.io.csv import write_recording_csv
from imurig.rigs import load_rig
from imurig.synth import arm_circles, virtual_recording

DEADLINE = 120.0  # seconds: generous on a loaded 2-core machine


def _run(*args, **kw):
    return subprocess.run([sys.executable, "-m", "imurig", *map(str, args)],
                          capture_output=True, text=True, timeout=600, **kw)


def _still(n: int, rig=None):
    """``n`` frames at 30 Hz of ``rig`` (the built-in "a" by default) standing in its rest pose."""
    from imurig.animation import Animation

    rig = rig or load_rig("a")
    return Animation(skeleton=rig, times=np.arange(n) / 30.0,
                     local=np.tile(rig.rest_local, (n, 1, 1)))


def _temps(folder: Path) -> list[Path]:
    return sorted(folder.glob(atomic.TMP_PREFIX + "*"))


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except FileNotFoundError:  # renamed between the listing and the stat
        return 0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    t, truth = arm_circles(rate=30.0)
    truth = {bone: q[:120] for bone, q in truth.items()}
    rec = virtual_recording(t[:120], truth, frame="xsens-nwu", heading_deg=30.0, seed=3)
    return write_recording_csv(rec, tmp_path_factory.mktemp("rec") / "arm.csv")


# --------------------------------------------------------------------------------------------
# a writer killed with SIGKILL in the middle of a long write
# --------------------------------------------------------------------------------------------
_LONG_WRITER = textwrap.dedent("""
    import sys
    import numpy as np
    from imurig.animation import Animation
    from imurig.io.bvh import write_bvh
    from imurig.rigs import load_rig

    rig = load_rig("a")
    N = 40_000  # savetxt takes seconds for this: a wide window to be killed in
    rng = np.random.default_rng(0)
    q = rng.normal(size=(N, rig.n_joints, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    anim = Animation(skeleton=rig, times=np.arange(N) / 60.0, local=q)
    print("writing", flush=True)
    write_bvh(anim, sys.argv[1])
""")


def _changed(out: Path, before: os.stat_result) -> bool:
    try:
        st = os.stat(out)
    except FileNotFoundError:
        return True
    return (st.st_size, st.st_mtime_ns, st.st_ino) != (before.st_size, before.st_mtime_ns,
                                                       before.st_ino)


def test_kill_9_during_a_long_write_leaves_the_previous_file_byte_identical(tmp_path):
    out = tmp_path / "take.bvh"
    write_bvh(_still(5), out)
    old = out.read_bytes()
    before = os.stat(out)
    proc = subprocess.Popen([sys.executable, "-c", _LONG_WRITER, str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + DEADLINE
        # the write is under way once a temporary file has data in it (or, for a writer that
        # is not atomic, once the output itself has been touched)
        while not (any(_size(p) > 0 for p in _temps(tmp_path))
                   or _changed(out, before)):
            assert proc.poll() is None, proc.stderr.read().decode()
            if time.monotonic() > deadline:  # a generous wait for an event, not a speed bound
                pytest.fail(f"the writer did not start writing within {DEADLINE} s")
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=DEADLINE)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL  # killed mid-write, not finished
    assert out.read_bytes() == old
    assert read_bvh(out).n_frames == 5
    # what a kill leaves is one hidden temporary file, never a half file under the real name
    assert all(p.name.startswith(atomic.TMP_PREFIX) for p in tmp_path.iterdir() if p != out)


# --------------------------------------------------------------------------------------------
# a full disk / a file-size limit
# --------------------------------------------------------------------------------------------
def _limit_file_size(limit: int):
    def setup():  # in the child: writes beyond `limit` bytes fail with EFBIG, no signal
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return setup


@pytest.mark.parametrize("ext", [".bvh", ".csv", ".glb"])
def test_file_size_limit_gives_an_error_and_keeps_the_previous_file(tmp_path, recording, ext):
    out = tmp_path / f"take{ext}"
    out.write_bytes(b"previous take\n")
    r = _run("retarget", recording, "--rig", "a", "--heading", "30", "-o", out,
             preexec_fn=_limit_file_size(20_000))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "could not write" in r.stderr
    assert str(out) in r.stderr and "fix:" in r.stderr
    assert out.read_bytes() == b"previous take\n"
    assert _temps(tmp_path) == []


def test_no_space_left_in_mid_write(tmp_path, monkeypatch):
    """ENOSPC after part of the data is written: ImuRigError, old file kept, no temp left."""
    import imurig.io.bvh as bvh

    out = tmp_path / "take.bvh"
    out.write_text("old\n")
    real = np.savetxt

    def full_disk(f, data, **kw):
        real(f, data[: len(data) // 2], **kw)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(bvh.np, "savetxt", full_disk)
    anim = _still(40)
    with pytest.raises(ImuRigError) as e:
        write_bvh(anim, out)
    assert e.value.file == str(out) and "space" in e.value.fix
    assert out.read_text() == "old\n"
    assert _temps(tmp_path) == []


def test_atomic_write_keeps_permissions_and_writes_through_a_symlink(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old")
    os.chmod(target, 0o640)
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    atomic.write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    assert (target.stat().st_mode & 0o777) == 0o640


def test_atomic_write_creates_a_missing_folder(tmp_path):
    out = tmp_path / "a" / "b" / "x.txt"
    atomic.write_bytes(out, b"1")
    assert out.read_bytes() == b"1" and _temps(out.parent) == []


def test_a_failing_writer_callback_leaves_nothing(tmp_path):
    out = tmp_path / "x.txt"
    out.write_text("keep")
    with pytest.raises(ZeroDivisionError), atomic.atomic_open(out) as f:
        f.write("partial")
        1 / 0  # noqa: B018 - a bug inside the writer
    assert out.read_text() == "keep" and _temps(tmp_path) == []


# --------------------------------------------------------------------------------------------
# -o checks, through the command line
# --------------------------------------------------------------------------------------------
def _refused(r, *words):
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    for w in words:
        assert w in r.stderr, r.stderr


def test_output_hard_linked_to_the_recording_is_refused(tmp_path, recording):
    before = recording.read_bytes()
    link = tmp_path / "alias.csv"
    os.link(recording, link)
    _refused(_run("retarget", recording, "--rig", "a", "-o", link), "refusing to overwrite")
    assert recording.read_bytes() == before


def test_output_symlinked_to_the_rig_is_refused(tmp_path, recording):
    rig = tmp_path / "rig.bvh"
    out = tmp_path / "rig_alias.bvh"
    r = _run("retarget", recording, "--rig", "a", "-o", rig)
    assert r.returncode == 0, r.stderr
    before = rig.read_bytes()
    out.symlink_to(rig)
    _refused(_run("retarget", recording, "--rig", rig, "-o", out), "refusing to overwrite")
    assert rig.read_bytes() == before


def test_output_equal_to_calibration_or_map_is_refused(tmp_path, recording):
    cal = tmp_path / "cal.csv"
    cal.write_bytes(recording.read_bytes())
    _refused(_run("retarget", recording, "--rig", "a", "--calibration", cal, "-o",
                  tmp_path / "." / "cal.csv"), "refusing to overwrite")
    assert cal.read_bytes() == recording.read_bytes()
    smap = tmp_path / "m.csv"  # an odd name for a map, but the check is by inode
    smap.write_text('[sensors]\n')
    _refused(_run("retarget", recording, "--rig", "a", "--map", smap, "-o", smap),
             "refusing to overwrite")
    assert smap.read_text() == "[sensors]\n"


def test_output_onto_a_folder_is_refused(tmp_path, recording):
    folder = tmp_path / "out.bvh"
    folder.mkdir()
    _refused(_run("retarget", recording, "--rig", "a", "-o", folder), "existing folder")
    assert list(folder.iterdir()) == []


def test_output_below_a_file_is_refused(tmp_path, recording):
    before = recording.read_bytes()
    _refused(_run("retarget", recording, "--rig", "a", "-o", recording / "x.bvh"),
             "which is a file")
    assert recording.read_bytes() == before


def test_output_into_a_missing_folder_creates_it(tmp_path, recording):
    out = tmp_path / "new" / "deeper" / "take.bvh"
    r = _run("retarget", recording, "--rig", "a", "-o", out)
    assert r.returncode == 0, r.stderr
    assert read_bvh(out).n_frames == 120


def test_unknown_output_format_is_refused(tmp_path, recording):
    _refused(_run("retarget", recording, "--rig", "a", "-o", tmp_path / "take.mp3"),
             "unknown output format", ".bvh")
    assert not (tmp_path / "take.mp3").exists()


def test_fuse_output_hard_linked_to_its_input_is_refused(tmp_path):
    from imurig.io.raw_csv import write_raw_csv
    from imurig.raw import RawRecording

    n = 50
    raw = RawRecording(times=np.arange(n) / 100.0, sensors=["s0"],
                       acc=np.tile([0.0, 0.0, 9.81], (n, 1, 1)), gyr=np.zeros((n, 1, 3)),
                       mag=None)
    p = write_raw_csv(raw, tmp_path / "raw.csv")
    before = p.read_bytes()
    link = tmp_path / "hard.csv"
    os.link(p, link)
    _refused(_run("fuse", p, "-o", link), "refusing to overwrite")
    assert p.read_bytes() == before


def test_synth_truth_out_equal_to_output_and_evaluate_json_onto_truth(tmp_path):
    clip = write_bvh(_still(10), tmp_path / "clip.bvh")
    before = clip.read_bytes()
    out = tmp_path / "rec.csv"
    _refused(_run("synth", clip, "-o", out, "--truth-out", clip), "refusing to overwrite")
    # the input, spelt through another folder: overwriting it is named before its extension
    _refused(_run("evaluate", clip, "--truth", clip, "--json", tmp_path / "x" / ".." /
                  "clip.bvh"), "refusing to overwrite")
    hard = tmp_path / "clip.json"
    os.link(clip, hard)
    _refused(_run("evaluate", clip, "--truth", clip, "--json", hard), "refusing to overwrite")
    assert clip.read_bytes() == before


def test_live_record_onto_the_replayed_take_is_refused(tmp_path, recording):
    before = recording.read_bytes()
    link = tmp_path / "same-take.csv"
    os.link(recording, link)
    _refused(_run("live", "--source", f"replay:{recording}?speed=50", "--record", link,
                  "--duration", "1"), "refusing to overwrite", "--record")
    assert recording.read_bytes() == before


def test_demo_output_onto_a_file_is_refused(tmp_path):
    f = tmp_path / "taken"
    f.write_text("mine")
    _refused(_run("demo", "-o", f), "existing file", "folder")
    assert f.read_text() == "mine"


def test_retarget_of_a_motion_clip_suggests_synth(tmp_path):
    clip = write_bvh(_still(4), tmp_path / "clip.bvh")
    _refused(_run("retarget", clip, "--rig", "a", "-o", tmp_path / "x.glb"), "motion clip",
             f"imurig synth {clip}")
    assert not (tmp_path / "x.glb").exists()


def test_save_refuses_a_hard_link_to_the_rig_file(tmp_path):
    from imurig.io.bvh import read_bvh_skeleton

    rig_file = tmp_path / "rig.bvh"
    write_bvh(_still(3), rig_file)
    before = rig_file.read_bytes()
    rig = read_bvh_skeleton(rig_file)
    link = tmp_path / "other-name.bvh"
    os.link(rig_file, link)
    anim = _still(3, rig)
    with pytest.raises(ImuRigError, match="refusing to overwrite"):
        anim.save(link)
    assert rig_file.read_bytes() == before


def test_a_read_only_output_is_left_alone(tmp_path):
    out = tmp_path / "locked.csv"
    out.write_text("keep")
    os.chmod(out, 0o444)
    if os.access(out, os.W_OK):
        pytest.skip("running as a user who may write read-only files (root)")
    with pytest.raises(ImuRigError, match="read-only"):
        atomic.write_text(out, "new")
    assert out.read_text() == "keep" and _temps(tmp_path) == []


def test_csv_times_keep_unix_time_stamps_apart(tmp_path):
    from imurig.animation import Animation
    from imurig.io.csv import read_animation_csv, read_recording_csv, write_animation_csv
    from imurig.recording import Recording

    t = 1.7e9 + np.arange(20) / 100.0  # a sender's clock in seconds since 1970, at 100 Hz
    rig = load_rig("a")
    anim = Animation(skeleton=rig, times=t, local=np.tile(rig.rest_local, (20, 1, 1)))
    back = read_animation_csv(write_animation_csv(anim, tmp_path / "a.csv"), rig)
    assert np.allclose(back.times, t, rtol=0, atol=1e-8)
    rec = Recording(t, ["s"], np.tile([1.0, 0, 0, 0], (20, 1, 1)), frame="enu")
    back = read_recording_csv(write_recording_csv(rec, tmp_path / "r.csv"))
    assert np.allclose(back.times, t, rtol=0, atol=1e-8)
