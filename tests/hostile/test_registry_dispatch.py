"""Choosing the reader from untrusted input: files that start like one format and go on like
another, any extension, folders, globs and lists of them, through read_recording and read_raw.
The registry's sniffing and the dispatch may only end in a result or an ImuRigError: no crash,
no blow-up, no hang. A quick budget runs by default, ``pytest -m fuzz`` 10,000 cases."""

from __future__ import annotations

import os

import numpy as np
import pytest

from imurig.formats import REGISTRY
from imurig.raw import raw_kind, read_raw
from imurig.recording import read_recording

from .harness import Tally, isolated

QUICK = 150
LONG = 10_000

# the starts every sniffer looks for, and a few that look almost like them
STARTS = [
    b"", b"// General information:\n", b"PacketCounter\tSampleTimeFine\tQuat_q0\tQuat_q1\t"
    b"Quat_q2\tQuat_q3\n", b"PacketCounter\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n",
    b"PacketCounter Acc_X Gyr_X Roll Pitch Yaw\n", b"Format=7\n", b"Test Name:,x\n",
    b"Sample Rate:,128\n", b"# imurig live samples\n# frame: enu\ntime,sensor,w,x,y,z\n",
    b"Time (s),IMU Gyroscope X,IMU Gyroscope Y\n", b"# acc_unit: g\ntime,a.acc_x,a.gyr_x\n",
    b"time,hips.w,hips.x,hips.y,hips.z\n", b"DataRate=100\nendheader\ntime\tpelvis_imu\n",
    b"\xff\xfe" + "time,w,x,y,z\n".encode("utf-16-le"), b"\xef\xbb\xbf// x\n",
    b"\x89HDF\r\n\x1a\n\0\0\0\0", b"\0" * 64, b"TOY1\n", "Gyr_X Acc_X é\n".encode(),
]
EXTENSIONS = sorted({e for r in REGISTRY.readers() for e in r.extensions or ()}
                    | {"", ".dat", ".TXT", ".Csv", ".xml", ".bvh", ".q1"})
ROWS = [b"1,0,0,0,0\n", b"0\t1\t0\t0\t0\n", b"nan,,inf,-1e308,1e308\n", b"a,b,c\n", b"\n",
        b"//\n", b"0;1;0;0;0\n", b"\x00\x01\x02\n", b"1 2 3 4 5 6 7 8 9 10 11 12\n",
        b",".join([b"1"] * 300) + b"\n"]


# whole small files that read: the cases must reach the readers' success too
VALID = [
    b"# frame: enu\ntime,hips.w,hips.x,hips.y,hips.z\n0,1,0,0,0\n0.1,1,0,0,0\n0.2,1,0,0,0\n",
    b"# imurig live samples\n# frame: enu\ntime,sensor,w,x,y,z\n0,a,1,0,0,0\n0.1,a,1,0,0,0\n",
    b"# acc_unit: m/s2\n# gyr_unit: rad/s\ntime,a.acc_x,a.acc_y,a.acc_z,a.gyr_x,a.gyr_y,a.gyr_z\n"
    + b"".join(b"%g,0,0,9.81,0,0,0\n" % (k / 100) for k in range(50)),
]


def _content(rng) -> bytes:
    if rng.random() < 0.25:
        return VALID[int(rng.integers(0, len(VALID)))]
    out = b"".join(rng.choice(STARTS, size=rng.integers(1, 3)))
    out += b"".join(ROWS[k] for k in rng.integers(0, len(ROWS), size=rng.integers(0, 40)))
    if rng.random() < 0.2:  # a start past the 8 KiB the sniffers see
        out = b"1,2,3\n" * 1500 + out
    if rng.random() < 0.3:
        out = out[:int(rng.integers(0, len(out) + 1))]
    return out


def _case(rng, d: str):
    """An input path (file, folder, glob or list) under ``d`` and the call's keywords."""
    files = []
    for k in range(int(rng.integers(1, 4))):
        name = f"f{k}_00B4{k:04X}{rng.choice(EXTENSIONS)}"
        with open(os.path.join(d, name), "wb") as f:
            f.write(_content(rng))
        files.append(os.path.join(d, name))
    shape = rng.choice(["file", "file", "folder", "glob", "list", "missing"])
    src = {"file": files[0], "folder": d, "glob": os.path.join(d, "f*"), "list": files,
           "missing": os.path.join(d, "nothing*.txt")}[shape]
    kw = {"rate": [None, 100.0, 0.0, float("nan")][int(rng.integers(0, 4))]}
    if rng.random() < 0.3:
        kw["fuse"] = bool(rng.integers(0, 2))
    return src, kw


def _dispatch(src, kw, raw: bool):
    if raw:
        raw_kind(src if not isinstance(src, list) else src[0])
        return read_raw(src, rate=kw["rate"])
    return read_recording(src, **kw)


def _run(n: int, seed: int, tmp_path) -> Tally:
    REGISTRY.ready()  # loaded once in the parent: every forked case dispatches at once
    rng = np.random.default_rng(seed)
    tally = Tally("registry dispatch")
    for i in range(n):
        d = tmp_path / f"c{i}"
        d.mkdir()
        src, kw = _case(rng, str(d))
        raw = bool(rng.random() < 0.3)
        tally.add(isolated(_dispatch, src, kw, raw, memory=2 << 30, timeout=60.0),
                  f"{'read_raw' if raw else 'read_recording'}({src!r}, {kw})")
    return tally


def test_hostile_inputs_only_read_or_raise_imurigerror(tmp_path):
    tally = _run(QUICK, 21, tmp_path)
    print(tally.line())
    tally.assert_clean()
    # the cases reach both ends: some inputs are read, most are refused with an explanation
    assert tally.counts["ok"] > 0 and tally.counts["error"] > tally.cases // 2


@pytest.mark.fuzz
def test_hostile_inputs_only_read_or_raise_imurigerror_long(tmp_path):
    tally = _run(LONG, 2116, tmp_path)
    print(tally.line())
    tally.assert_clean()
