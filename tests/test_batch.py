"""`imurig batch`: many retargets (or clips into virtual sensors) on Dask or in-process.

The outputs are checked byte for byte against `imurig retarget` run on its own, on a local
Dask cluster, on a real `dask scheduler` with two `dask worker` processes on loopback, and in
this process without Dask; a broken input fails its own summary row only; --resume skips what
is done; Ctrl-C leaves every output complete or absent; --synth writes a dataset whose index
lists every clip and whose files read back as the synthesised recording.
"""

from __future__ import annotations

import csv
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from imurig import batch
from imurig.io.atomic import TMP_PREFIX
from imurig.samples import FILES

from .conftest import have, imurig_cli, needs

WALK = FILES / "walking" / "IMUData"
MAP = FILES / "walking" / "myIMUMappings.xml"
CESIUM = FILES / "CesiumMan.glb"
CLIP = FILES / "jumping_jacks.bvh"
OPTS = ("--map", MAP, "--heading", "pelvis:+z")
BROKEN = "time,hips.qw\n0,1\nnot a number\n"
DEADLINE = 300.0  # seconds any wait below may take on a loaded two-core machine


def no_dask_env(tmp_path: Path) -> dict:
    """An environment in which `import distributed` fails, as without the dask extra."""
    shim = tmp_path / "no-dask" / "distributed"
    shim.mkdir(parents=True, exist_ok=True)
    (shim / "__init__.py").write_text("raise ImportError('distributed is not installed')\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(shim.parent), *filter(None, [os.environ.get("PYTHONPATH")])])}


def cut_walk(dest: Path, seconds: float) -> Path:
    """The walking trial's first ``seconds`` as a native imurig CSV recording."""
    from imurig import read_recording
    from imurig.io.csv import write_recording_csv

    rec = read_recording(WALK, sensor_map=MAP)
    keep = rec.times - rec.times[0] <= seconds
    cut = type(rec)(times=rec.times[keep], sensors=rec.sensors, q_GS=rec.q_GS[keep],
                    frame=rec.frame, bones=dict(rec.bones), source=str(dest))
    write_recording_csv(cut, dest)
    return dest


@pytest.fixture(scope="module")
def trials(tmp_path_factory) -> Path:
    """A folder of trials: an Xsens export folder, a CSV recording, a broken file, and files
    that are no recording (a README, the sensor map), which the batch skips."""
    root = tmp_path_factory.mktemp("batch") / "trials"
    shutil.copytree(WALK, root / "walk_xsens")
    cut_walk(root / "walk_cut.csv", 6.0)
    (root / "broken.csv").write_text(BROKEN)
    (root / "README.md").write_text("notes\n")
    shutil.copy(MAP, root / "myIMUMappings.xml")
    return root


def rows(outdir: Path) -> list[dict]:
    with open(outdir / "summary.csv", encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def outputs(outdir: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(outdir.iterdir())
            if p.name not in ("summary.csv",)}


def check_summary(outdir: Path, rigs: list[str], ext: str) -> list[dict]:
    got = rows(outdir)
    assert list(got[0]) == list(batch.COLUMNS)
    assert len(got) == 3 * len(rigs)  # three inputs: the README and the map are skipped
    for r in got:
        name = Path(r["input"]).name
        if name == "broken.csv":
            assert r["status"] == "failed" and r["frames"] == ""
            assert "quaternion" in r["error"] and "\n" not in r["error"]
            assert not Path(r["output"]).exists()
        else:
            assert r["status"] == "ok" and int(r["frames"]) > 100 and r["error"] == ""
            assert Path(r["output"]).suffix == ext and Path(r["output"]).exists()
    return got


def reference(trials: Path, tmp: Path, rigs: list[str], ext: str) -> dict[str, bytes]:
    """What `imurig retarget` writes for every good input and rig, under the batch's names."""
    tmp.mkdir(parents=True, exist_ok=True)
    for inp in ("walk_xsens", "walk_cut.csv"):
        for rig in rigs:
            stem = Path(inp).stem + (f".{Path(rig).stem}" if len(rigs) > 1 else "")
            r = imurig_cli("retarget", trials / inp, *OPTS, "--rig", rig, "-q",
                           "-o", tmp / (stem + ext))
            assert r.returncode == 0, r.stderr
    return outputs(tmp)


# -- a real Dask cluster on loopback --------------------------------------------------------

def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(cmd: list[str], log: Path, **kw) -> subprocess.Popen:
    """A process in its own group (killed with its children at the end), output to ``log``."""
    return subprocess.Popen(cmd, stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                            start_new_session=True, **kw)


def stop(procs) -> None:
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    for p in procs:
        p.wait(timeout=60)


def wait_for_workers(address: str, n: int, procs, logs) -> None:
    distributed = pytest.importorskip("distributed")
    deadline = time.monotonic() + DEADLINE
    while time.monotonic() < deadline:
        dead = [(p, log) for p, log in zip(procs, logs, strict=True) if p.poll() is not None]
        if dead:
            pytest.fail(f"a dask process ended early: {dead[0][1].read_text()[-2000:]}")
        try:
            with distributed.Client(address, timeout=10) as c:
                c.wait_for_workers(n, timeout=max(1.0, deadline - time.monotonic()))
                return
        except (OSError, TimeoutError):
            time.sleep(0.5)
    pytest.fail(f"{n} dask workers did not join {address} within {DEADLINE:g} s: "
                + " | ".join(log.read_text()[-500:] for log in logs))


def dask_cluster(tmp: Path, n_workers: int = 2, wrap=lambda cmd: cmd):
    """`dask scheduler` and ``n_workers`` `dask worker` processes on loopback (free ports);
    ``wrap`` turns a worker's command into another (a mount namespace). Returns (address,
    processes)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    tmp.mkdir(parents=True, exist_ok=True)
    dask = [sys.executable, "-m", "dask"]
    logs = [tmp / "scheduler.log"] + [tmp / f"worker{i}.log" for i in range(n_workers)]
    procs = [start([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                    "--no-dashboard"], logs[0])]
    try:
        for i in range(n_workers):
            procs.append(start(wrap([*dask, "worker", address, "--host", "127.0.0.1",
                                     "--nthreads", "1", "--nworkers", "1", "--no-dashboard",
                                     "--local-directory", str(tmp / f"w{i}")]),
                               logs[i + 1], cwd=tmp))
        wait_for_workers(address, n_workers, procs, logs)
    except BaseException:
        stop(procs)
        raise
    return address, procs


@needs("distributed")
def test_a_dask_cluster_writes_what_the_local_run_and_imurig_retarget_write(trials, tmp_path):
    rigs = [str(CESIUM), "a"]
    ref = reference(trials, tmp_path / "ref", rigs, ".glb")
    assert len(ref) == 4
    local = imurig_cli("batch", trials, *OPTS, "--rig", *rigs, "-o", tmp_path / "local")
    assert local.returncode == 1, local.stderr  # one input failed
    assert "local Dask cluster" in local.stdout and "4 ok, 2 failed" in local.stdout
    local_rows = check_summary(tmp_path / "local", rigs, ".glb")
    assert outputs(tmp_path / "local") == ref

    # the cluster writes GLB and BVH (text, where the last bit of a number can show); its
    # workers run with Dask's one BLAS thread, `imurig retarget` here with numpy's default
    address, procs = dask_cluster(tmp_path / "cluster")
    try:
        r = imurig_cli("batch", trials, *OPTS, "--rig", *rigs, "--scheduler", address,
                       "-o", tmp_path / "remote")
        rb = imurig_cli("batch", trials, *OPTS, "--rig", *rigs, "--scheduler", address,
                        "--format", "bvh", "-o", tmp_path / "remote_bvh")
    finally:
        stop(procs)
    assert r.returncode == 1 and rb.returncode == 1, r.stderr + rb.stderr
    assert f"on the Dask cluster at {address} (2 worker(s))" in r.stdout
    remote_rows = check_summary(tmp_path / "remote", rigs, ".glb")
    assert outputs(tmp_path / "remote") == ref
    check_summary(tmp_path / "remote_bvh", rigs, ".bvh")
    assert outputs(tmp_path / "remote_bvh") == reference(trials, tmp_path / "ref_bvh", rigs,
                                                         ".bvh")

    def same(rs):  # all but the times and the output folder
        return [(r["input"], r["rig"], r["status"], r["frames"],
                 Path(r["output"]).name, r["error"]) for r in rs]
    assert same(remote_rows) == same(local_rows)


def test_a_retarget_does_not_depend_on_the_blas_threads(trials, tmp_path):
    """Dask's workers run numpy's BLAS on one thread: the same input gives the same bytes
    there as in a process with the default threads."""
    outs = []
    for i, threads in enumerate([None, "1"]):
        env = dict(os.environ)
        for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.pop(v, None)
            if threads:
                env[v] = threads
        r = imurig_cli("retarget", trials / "walk_xsens", *OPTS, "--rig", CESIUM, "-q",
                       "-o", tmp_path / f"t{i}.bvh", env=env)
        assert r.returncode == 0, r.stderr
        outs.append((tmp_path / f"t{i}.bvh").read_bytes())
    assert outs[0] == outs[1]


@pytest.mark.parametrize("ext", [".bvh", ".csv"])
def test_without_dask_it_runs_in_process_and_writes_what_retarget_writes(trials, tmp_path,
                                                                          ext):
    ref = reference(trials, tmp_path / "ref", [str(CESIUM)], ext)
    r = imurig_cli("batch", trials, *OPTS, "--rig", CESIUM, "--format", ext[1:],
                   "-o", tmp_path / "out", env=no_dask_env(tmp_path))
    assert r.returncode == 1, r.stderr
    assert "Dask is not installed: running 3 task(s) in this process" in r.stdout
    check_summary(tmp_path / "out", [str(CESIUM)], ext)
    assert outputs(tmp_path / "out") == ref
    assert "skipped 2 file(s) that are no recording: README.md, myIMUMappings.xml" in r.stderr


def test_all_ok_exits_0_and_the_summary_is_printed(trials, tmp_path):
    r = imurig_cli("batch", trials / "walk_cut.csv", trials / "walk_xsens", *OPTS,
                   "--rig", "b", "--format", "csv", "-o", tmp_path / "out",
                   env=no_dask_env(tmp_path))
    assert r.returncode == 0, r.stderr
    assert [row["status"] for row in rows(tmp_path / "out")] == ["ok", "ok"]
    lines = r.stdout.splitlines()
    assert lines[-1].startswith("2 ok, 0 failed")
    assert lines[-4].split() == ["input", "rig", "status", "frames", "seconds", "error"]
    from imurig import read_recording

    n = read_recording(trials / "walk_cut.csv").n_frames
    assert lines[-3].split()[:4] == [str(trials / "walk_cut.csv"), "b", "ok", str(n)]


def test_resume_skips_the_tasks_that_are_done(trials, tmp_path):
    work = tmp_path / "trials"
    shutil.copytree(trials, work)
    out = tmp_path / "out"
    env = no_dask_env(tmp_path)
    args = ("batch", work, *OPTS, "--rig", "a", "--format", "bvh", "-o", out)
    first = imurig_cli(*args, env=env)
    assert first.returncode == 1, first.stderr
    made = {p.name: p.stat().st_mtime_ns for p in out.glob("*.bvh")}
    assert sorted(made) == ["walk_cut.bvh", "walk_xsens.bvh"]
    before = rows(out)
    # the CSV trial changes after its output was written: only it is done again
    later = (out / "walk_cut.bvh").stat().st_mtime + 5
    os.utime(work / "walk_cut.csv", (later, later))
    again = imurig_cli(*args, "--resume", env=env)
    assert again.returncode == 1, again.stderr  # the broken file is tried again, and fails
    assert "resume: 1 of 3 task(s) done already" in again.stdout
    assert (out / "walk_xsens.bvh").stat().st_mtime_ns == made["walk_xsens.bvh"]
    assert (out / "walk_cut.bvh").stat().st_mtime_ns != made["walk_cut.bvh"]
    after = rows(out)
    assert [(r["input"], r["status"], r["frames"]) for r in after] == \
        [(r["input"], r["status"], r["frames"]) for r in before]  # the skipped row kept
    skipped = next(r for r in after if r["input"].endswith("walk_xsens"))
    assert skipped["seconds"] == next(r for r in before
                                      if r["input"].endswith("walk_xsens"))["seconds"]


def interrupt(args, out: Path, env, group: bool) -> tuple[subprocess.CompletedProcess, float]:
    """Run ``imurig ARGS`` and send SIGINT (to its process group, as a terminal's Ctrl-C does,
    when ``group``) once its first output is in ``out``."""
    p = subprocess.Popen([sys.executable, "-m", "imurig", *map(str, args)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        deadline = time.monotonic() + DEADLINE
        while not [p for p in out.glob("*.bvh") if not p.name.startswith(".")]:
            if p.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"no output appeared before the batch ended: {p.communicate()}")
            time.sleep(0.02)
        if group:
            os.killpg(p.pid, signal.SIGINT)
        else:
            p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=DEADLINE)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    return subprocess.CompletedProcess(args, p.returncode, stdout, stderr), time.monotonic()


@pytest.mark.parametrize("where", ["in-process", "local Dask cluster"])
def test_ctrl_c_leaves_no_partial_output(tmp_path, where):
    if where != "in-process" and not have("distributed"):
        pytest.skip("optional dependency distributed not installed")
    trials = tmp_path / "many"
    trials.mkdir()
    for i in range(12):  # the same trial twelve times: every output is the same bytes
        cut_walk(trials / f"t{i:02d}.csv", 6.0)
    ref = imurig_cli("retarget", trials / "t00.csv", *OPTS, "--rig", "a", "-q",
                     "-o", tmp_path / "ref.bvh")
    assert ref.returncode == 0, ref.stderr
    want = (tmp_path / "ref.bvh").read_bytes()
    out = tmp_path / "out"
    env = no_dask_env(tmp_path) if where == "in-process" else dict(os.environ)
    args = ("batch", trials, *OPTS, "--rig", "a", "--format", "bvh", "--workers", "2",
            "-o", out)
    r, _ = interrupt(args, out, env, group=where != "in-process")
    assert r.returncode == 130, (r.stdout, r.stderr)
    assert "interrupted:" in r.stderr and "Traceback" not in r.stderr, r.stderr
    left = sorted(p.name for p in out.iterdir())
    assert not [n for n in left if n.startswith(TMP_PREFIX)], left
    written = [n for n in left if n.endswith(".bvh")]
    assert 1 <= len(written) < 12, left  # stopped part-way
    for n in written:  # each output complete: what retarget writes
        assert (out / n).read_bytes() == want, n
    listed = {Path(row["output"]).name for row in rows(out)}
    assert listed == set(written)
    # and --resume does the rest
    rest = imurig_cli(*args, "--resume", env=env)
    assert rest.returncode == 0, rest.stderr
    assert f"resume: {len(written)} of 12 task(s) done already" in rest.stdout
    assert len(rows(out)) == 12
    assert all((out / f"t{i:02d}.bvh").read_bytes() == want for i in range(12))


# -- --synth: a dataset of virtual sensors --------------------------------------------------

SYNTH_OPTS = ("--duration", "2", "--noise-deg", "1", "--drift-deg-per-min", "2",
              "--seed", "11", "--sensors", "paper")


def test_synth_writes_a_dataset_whose_index_lists_every_clip_and_reads_back(tmp_path):
    pytest.importorskip("h5py")
    from imurig import synth
    from imurig.commands.batch_tasks import clip_seed
    from imurig.io.synth_h5 import iter_dataset, read_truth

    clips = tmp_path / "clips"
    clips.mkdir()
    for name in ("jacks_a.bvh", "jacks_b.bvh"):
        shutil.copy(CLIP, clips / name)
    (clips / "notes.txt").write_text("not a clip\n")
    r = imurig_cli("batch", "--synth", clips, *SYNTH_OPTS, "-o", tmp_path / "ds",
                   env=no_dask_env(tmp_path))
    assert r.returncode == 0, r.stderr
    index = list(iter_dataset(tmp_path / "ds"))
    assert [row["file"] for row, _ in index] == ["jacks_a.h5", "jacks_b.h5"]
    assert [row["clip"] for row, _ in index] == ["jacks_a.bvh", "jacks_b.bvh"]
    seeds = [row["seed"] for row, _ in index]
    assert seeds == [clip_seed(11, "jacks_a.bvh"), clip_seed(11, "jacks_b.bvh")]
    assert seeds[0] != seeds[1]  # one clip, two files: two different draws
    anim = synth.clip_slice(synth.load_clip(CLIP), 0.0, 2.0, None)
    for (row, rec), seed in zip(index, seeds, strict=True):
        want = synth.synthesize(anim, "paper", seed=seed, noise_deg=1.0, drift_deg_per_min=2.0)
        assert list(rec.sensors) == list(want.recording.sensors) == row["sensors"]
        assert rec.frame == want.recording.frame
        np.testing.assert_array_equal(rec.times, want.recording.times)
        np.testing.assert_array_equal(rec.q_GS, want.recording.q_GS)
        assert row["frames"] == rec.n_frames
        truth = read_truth(tmp_path / "ds" / row["file"])
        np.testing.assert_array_equal(truth["truth_R"], want.truth_R)
        np.testing.assert_array_equal(truth["mountings"], want.mountings)
        np.testing.assert_array_equal(truth["truth_local"], want.truth.local)
    # the same command writes the same bytes (no time stamps in the files)
    again = imurig_cli("batch", "--synth", clips / "jacks_a.bvh", *SYNTH_OPTS,
                       "-o", tmp_path / "ds2", env=no_dask_env(tmp_path))
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "ds2" / "jacks_a.h5").read_bytes() == \
        (tmp_path / "ds" / "jacks_a.h5").read_bytes()


def test_synth_seed_reproduces_with_imurig_synth(tmp_path):
    """The index's seed given to `imurig synth` makes the same recording (to the CSV's
    decimals), and the dataset file is a recording `imurig retarget` reads."""
    pytest.importorskip("h5py")
    from imurig import read_recording
    from imurig.io.synth_h5 import read_index

    r = imurig_cli("batch", "--synth", CLIP, *SYNTH_OPTS, "-o", tmp_path / "ds",
                   env=no_dask_env(tmp_path))
    assert r.returncode == 0, r.stderr
    (row,) = read_index(tmp_path / "ds")
    one = imurig_cli("synth", CLIP, "--duration", "2", "--noise-deg", "1",
                     "--drift-deg-per-min", "2", "--sensors", "paper", "--seed", row["seed"],
                     "-o", tmp_path / "one.csv")
    assert one.returncode == 0, one.stderr
    csv_rec = read_recording(tmp_path / "one.csv")
    h5_rec = read_recording(tmp_path / "ds" / row["file"])
    assert h5_rec.sensors == csv_rec.sensors
    np.testing.assert_allclose(h5_rec.q_GS, csv_rec.q_GS, atol=1e-6)
    ret = imurig_cli("retarget", tmp_path / "ds" / row["file"], "--rig", "a", "--heading", "0",
                     "--tpose", "0:1", "-o", tmp_path / "x.bvh")
    assert ret.returncode == 0, ret.stderr


# -- refusals -------------------------------------------------------------------------------

@pytest.mark.parametrize("extra, says", [
    (("--rig", "a", "--format", "xyz"), "--format xyz is no output format"),
    (("--synth", "--rig", "a"), "--rig has no meaning with --synth"),
    (("--synth", "--interpolate"), "--interpolate is an option of imurig retarget"),
    (("--rig", "a", "--noise-deg", "2"), "--noise-deg is an option of imurig synth"),
    (("--rig", "a", "--workers", "0"), "--workers 0 is not a number of workers"),
    (("--rig", "a", "--resample", "0"), "--resample"),
])
def test_bad_options_are_refused_before_any_work(trials, tmp_path, extra, says):
    r = imurig_cli("batch", trials, *(() if "--synth" in extra else OPTS), *extra,
                   "-o", tmp_path / "out")
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


def test_two_inputs_of_one_name_are_refused(trials, tmp_path):
    other = tmp_path / "b" / "walk_cut.csv"
    other.parent.mkdir()
    shutil.copy(trials / "walk_cut.csv", other)
    r = imurig_cli("batch", trials / "walk_cut.csv", other, "--rig", "a", "-o", tmp_path / "o")
    assert r.returncode == 2 and "would write the same output walk_cut.glb" in r.stderr


def test_an_unreachable_scheduler_is_told_at_once(trials, tmp_path):
    pytest.importorskip("distributed")
    r = imurig_cli("batch", trials, *OPTS, "--rig", "a", "--scheduler",
                   f"tcp://127.0.0.1:{free_port()}", "-o", tmp_path / "o")
    assert r.returncode == 2 and "cannot reach the Dask scheduler" in r.stderr, r.stderr
    assert "dask scheduler" in r.stderr  # the fix


@needs("distributed")
def test_workers_that_do_not_see_the_files_are_named_before_any_task(trials, tmp_path):
    """One worker runs in its own mount namespace with an empty file system over the batch's
    folder: it does not see the inputs or the output folder, and the batch says so."""
    if not shutil.which("unshare") or subprocess.run(
            ["unshare", "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("needs unshare -m (a mount namespace) to hide a folder from a worker")
    hidden = tmp_path / "shared"
    shutil.copytree(trials, hidden / "trials")

    def wrap(cmd):
        script = f'mount -t tmpfs tmpfs "{hidden}" && exec "$@"'
        return ["unshare", "-m", "sh", "-c", script, "sh", *cmd]

    address, procs = dask_cluster(tmp_path / "cluster", n_workers=1, wrap=wrap)
    try:
        r = imurig_cli("batch", hidden / "trials", *OPTS, "--rig", "a", "--scheduler", address,
                       "-o", hidden / "out")
    finally:
        stop(procs)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "1 of 1 Dask worker(s) do not see the batch's files" in r.stderr
    assert f"cannot see {hidden / 'trials'}" in r.stderr
    assert "shared file system" in r.stderr  # the fix
    assert [p.name for p in (hidden / "out").iterdir()] == []  # nothing ran


def test_the_path_probe_reports_what_a_worker_cannot_see(tmp_path):
    (tmp_path / "in.csv").write_text("x")
    token_file = tmp_path / "probe"
    token_file.write_text("abc")
    assert batch.probe([str(tmp_path / "in.csv")], str(token_file), "abc") == []
    got = batch.probe([str(tmp_path / "gone.csv")], str(token_file), "other")
    assert got[0] == f"cannot see {tmp_path / 'gone.csv'}"
    assert "does not see the output folder" in got[1]


def test_folders_expand_to_their_recordings(trials):
    from imurig.commands.batch import _is_recording_folder

    got = batch.expand([str(trials)], is_unit=_is_recording_folder,
                       wanted=lambda p: p.suffix == ".csv")
    assert [p.name for p, _ in got] == ["broken.csv", "walk_cut.csv", "walk_xsens"]
    # a recording folder named itself is one input; a glob gives its matches; each once
    got = batch.expand([str(trials / "walk_xsens"), str(trials / "*.csv"),
                        str(trials / "walk_cut.csv")], is_unit=_is_recording_folder,
                       wanted=lambda p: True)
    assert [p.name for p, _ in got] == ["walk_xsens", "broken.csv", "walk_cut.csv"]
    # a folder of recording folders gives each of them (trials/s01/, trials/s02/)
    nested = trials.parent / "nested"
    for s in ("s01", "s02"):
        if not (nested / s).exists():
            shutil.copytree(WALK, nested / s)
    got = batch.expand([str(nested)], is_unit=_is_recording_folder, wanted=lambda p: True)
    assert [p.name for p, _ in got] == ["s01", "s02"]
    with pytest.raises(batch.ImuRigError, match="names no file or folder"):
        batch.expand([str(trials / "nothing*.csv")], is_unit=_is_recording_folder,
                     wanted=lambda p: True)


def test_leftover_temporary_files_of_the_outputs_are_swept(tmp_path):
    """After a stop, the hidden temporary files of the batch's own outputs are removed and
    nothing else is touched."""
    t = batch.Task(input=str(tmp_path / "a.csv"), output=str(tmp_path / "a.glb"))
    mine = tmp_path / f"{TMP_PREFIX}x1y2z3w4-a.glb"
    others = [tmp_path / f"{TMP_PREFIX}x1y2z3w4-b.glb", tmp_path / f"{TMP_PREFIX}x1y2-b-a.glb",
              tmp_path / "a.glb"]
    for p in (mine, *others):
        p.write_bytes(b"half")
    batch._sweep([t])
    assert sorted(os.listdir(tmp_path)) == sorted(p.name for p in others)
