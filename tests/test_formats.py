"""The format registry (imurig.formats): one module plus one registration line adds a reader or
a writer, and read_recording, read_raw, Animation.save, the output check and the help texts
all follow it; which reader takes an Xsens export follows from what its header holds."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imurig.errors import FormatError
from imurig.formats import REGISTRY
from imurig.recording import read_recording
from imurig.rigs import builtin_rig
from imurig.validate import captured
from tests.conftest import shared

XSENS = ("data", "opensim_reader_fixtures", "Xsens")

TOY_MODULE = '''
"""A toy orientation format: a magic line, then one quaternion (w x y z) per line."""
import numpy as np

from imurig.formats import REGISTRY
from imurig.recording import Recording
from imurig.reports import ReadReport


def read_toy(path, *, rate=None):
    lines = open(path, encoding="utf-8").read().split("\\n")[1:]
    q = np.array([[float(v) for v in ln.split()] for ln in lines if ln.strip()])
    times = np.arange(q.shape[0]) / rate
    return Recording(times=times, sensors=["toy"], q_GS=q[:, None, :], frame="enu",
                     source=str(path), report=ReadReport(format="toy"))


REGISTRY.add_reader("toy", read_toy, holds="orientations", extensions=(".toy",),
                    sniff=lambda head, path: head.startswith("TOY1"), options=("rate",),
                    describe="toy .toy files")
'''


@pytest.fixture
def registry(monkeypatch):
    """The registry, filled; what a test registers is gone after it."""
    REGISTRY.ready()
    monkeypatch.setattr(REGISTRY, "_readers", list(REGISTRY._readers))
    monkeypatch.setattr(REGISTRY, "_writers", list(REGISTRY._writers))
    return REGISTRY


def _import_module(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_new_reader_is_one_module_with_one_registration_line(registry, tmp_path):
    module = tmp_path / "toyfmt.py"
    module.write_text(TOY_MODULE, encoding="utf-8")
    _import_module(module, "toyfmt")
    q = Rotation.random(5, random_state=4).as_quat(scalar_first=True)
    f = tmp_path / "take.toy"
    f.write_text("TOY1\n" + "\n".join(" ".join(f"{v:.12f}" for v in r) for r in q) + "\n")
    rec = read_recording(f, rate=50.0)  # rate reaches the reader: it declared the option
    assert rec.report.format == "toy" and list(rec.sensors) == ["toy"]
    assert rec.rate == pytest.approx(50.0)
    got = Rotation.from_quat(rec.q_GS[:, 0], scalar_first=True)
    assert np.all((got.inv() * Rotation.from_quat(q, scalar_first=True)).magnitude() < 1e-9)
    # the sniff decides: the same extension without the magic line is no toy file
    bad = tmp_path / "other.toy"
    bad.write_text("not a toy\n1 0 0 0\n")
    with pytest.raises(FormatError, match="unknown recording format '.toy'") as e:
        read_recording(bad, rate=50.0)
    # and every "expected" text lists it with the formats that were there before
    assert "toy .toy files" in e.value.expected and "OpenSense .sto" in e.value.expected
    (tmp_path / "x.nope").write_text("1\n")
    with pytest.raises(FormatError, match="unknown recording format '.nope'") as e:
        read_recording(tmp_path / "x.nope")
    assert "toy .toy files" in e.value.expected


def test_a_new_writer_is_found_by_its_extension(registry, tmp_path):
    calls = []

    def write_toy(anim, path, **options):
        calls.append((anim.n_frames, path.name, options))
        path.write_text("toy")

    registry.add_writer("toyanim", write_toy, extensions=(".toyanim",), describe="toy anim")
    from imurig.animation import Animation

    sk = builtin_rig("a")
    anim = Animation(skeleton=sk, times=np.arange(3) / 30.0,
                     local=np.tile(sk.rest_local, (3, 1, 1)))
    anim.save(tmp_path / "x.TOYANIM", scale=2)
    assert calls == [(3, "x.TOYANIM", {"scale": 2})]
    assert ".toyanim" in registry.writer_extensions()
    with pytest.raises(FormatError, match="unknown output format '.nope'") as e:
        anim.save(tmp_path / "x.nope")
    assert all(ext in e.value.fix for ext in (".bvh", ".glb", ".csv", ".toyanim"))
    assert "toy anim (.toyanim)" in e.value.expected
    assert not (tmp_path / "x.nope").exists()


def test_registering_a_taken_name_or_extension_from_elsewhere_is_refused(registry):
    read_table = registry.reader("table", "orientations").read
    with pytest.raises(ValueError, match="registered already"):
        registry.add_reader("table", lambda p: None, holds="orientations", describe="x")
    with pytest.raises(ValueError, match="registered already"):
        registry.add_writer("mine", lambda a, p: None, extensions=(".BVH",), describe="x")
    with pytest.raises(ValueError, match="unknown reader options"):
        registry.add_reader("y", read_table, holds="orientations", describe="y",
                            options=("speed",))
    # the same module imported again (a reload) replaces its own entry
    n = len(registry.readers())
    registry.add_reader("table", read_table, holds="orientations", describe="again",
                        fallback=True)
    assert len(registry.readers()) == n and registry.reader("table", "orientations").describe \
        == "again"


def test_the_model_fills_the_registry_on_first_use_without_importing_io(tmp_path):
    """A fresh interpreter: importing the model imports no io module, yet reading and saving
    dispatch to the io readers and writers."""
    f = tmp_path / "rec.csv"
    f.write_text("# frame: enu\ntime,hips.w,hips.x,hips.y,hips.z\n0,1,0,0,0\n0.5,1,0,0,0\n")
    code = textwrap.dedent(f"""
        import sys
        from imurig.animation import Animation
        from imurig.recording import read_recording
        before = sorted(m for m in sys.modules if m.startswith(("imurig.io", "imurig.live")))
        rec = read_recording({str(f)!r})
        print(before, list(rec.sensors), rec.n_frames, "imurig.io.table" in sys.modules)
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[]", "['hips']", "2", "True"]


def test_the_help_and_the_output_check_list_the_registered_formats(run_cli, tmp_path):
    r = run_cli("retarget", "--help")
    assert r.returncode == 0, r.stderr
    text = " ".join(r.stdout.split())
    for ext in REGISTRY.writer_extensions():
        assert ext in text
    for reader in REGISTRY.readers():
        assert " ".join(reader.describe.split()) in text, reader.name
    r = run_cli("fuse", "--help")
    text = " ".join(r.stdout.split())
    assert all(" ".join(x.describe.split()) in text for x in REGISTRY.readers("raw"))
    assert "OpenSense .sto" not in text  # orientation readers are not fuse's inputs
    r = run_cli("retarget", shared(*XSENS, "MT_012005D6_031-000_00B421AF.txt"), "--rig", "a",
                "-o", tmp_path / "take.nope")
    assert r.returncode == 2 and "unknown output format '.nope'" in r.stderr
    assert all(ext in r.stderr for ext in REGISTRY.writer_extensions())


def _without_orientation(src, dst):
    """An Xsens export cut down to its counters, accelerometer and gyroscope columns."""
    lines = src.read_text(encoding="utf-8").split("\n")
    k = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("//"))
    keep = [j for j, c in enumerate(lines[k].split(",")) if not c.startswith("Mat[")]
    body = [",".join(np.array(ln.split(","))[keep]) if ln.strip() else ln for ln in lines[k:]]
    dst.write_text("\n".join(lines[:k] + body), encoding="utf-8")
    return dst


def test_an_xsens_export_is_read_or_fused_by_what_its_header_holds(tmp_path):
    both = shared(*XSENS, "MT2022_ACC_GYRO_ROT_MAT_COMMA_00B42D4B.txt")
    own = read_recording(both, rate=100.0)
    assert own.report.fused_from is None and own.report.orientation == {"00B42D4B": "matrix"}
    assert own.report.rate_given is True  # a flag from the reader, not a text match
    fused = read_recording(both, rate=100.0, fuse=True)
    assert fused.report.fused_from == "xsens" and fused.n_frames == own.n_frames
    # gravity fixes the inclination of both: the device's and the fusion's agree on it
    up = np.array([0.0, 0.0, 1.0])
    a = Rotation.from_quat(own.q_GS[:, 0], scalar_first=True).inv().apply(up)
    b = Rotation.from_quat(fused.q_GS[:, 0], scalar_first=True).inv().apply(up)
    assert np.median(np.rad2deg(np.arccos(np.clip(np.sum(a * b, -1), -1, 1)))) < 3.0
    raw_only = _without_orientation(both, tmp_path / "raw_00B42D4B.txt")
    with captured() as notes:
        fused = read_recording(raw_only, rate=100.0)
    assert fused.report.fused_from == "xsens" and fused.rate == pytest.approx(100.0)
    assert not [n for n in notes if "ignored" in n]  # the raw reader took the rate
    with pytest.raises(FormatError, match="no orientations") as e:
        read_recording(raw_only, rate=100.0, fuse=False)
    assert "Acc_X/Gyr_X" in str(e.value)
    # neither orientation nor gyroscope: the Xsens reader itself says what is missing
    with pytest.raises(FormatError, match="no orientation columns"):
        read_recording(shared(*XSENS, "MT2022_ACC_00B42D4B.txt"), rate=100.0)
