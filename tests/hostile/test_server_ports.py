"""Port values of `imurig live` and `imurig view`: out of range or already in use is an
ImuRigError naming the port and the flag, exit code 2, no traceback."""

import socket
import subprocess
import sys

import numpy as np
import pytest

from imurig.animation import Animation
from imurig.io.csv import write_recording_csv
from imurig.rigs import builtin_rig
from imurig.synth import arm_circles, virtual_recording


def cli(*args):
    return subprocess.run([sys.executable, "-m", "imurig", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    t, truth = arm_circles(rate=60.0, hold=0.2)
    rec = virtual_recording(t[:30], {b: q[:30] for b, q in truth.items()}, frame="enu",
                            heading_deg=0.0, seed=4)
    return "replay:" + str(write_recording_csv(rec, tmp_path_factory.mktemp("rec") / "r.csv"))


@pytest.fixture
def taken():
    """A port another program is listening on."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        yield s.getsockname()[1]
    finally:
        s.close()


def refused(r, port, flag, fix="fix:"):
    """Exit 2, no traceback, the port and the flag named, and what to do instead."""
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert str(port) in r.stderr and flag in r.stderr and fix in r.stderr, r.stderr


RANGE = "65535"  # a value out of range is told the range (when parsed, or by the server)


@pytest.mark.parametrize("flag,value", [("--control-port", 99999), ("--control-port", -1),
                                        ("--view", 99999), ("--ws-port", 70000)])
def test_live_port_out_of_range(replay, flag, value):
    extra = [] if flag == "--view" else ["--view"] if flag == "--ws-port" else []
    r = cli("live", "--source", replay, "--tpose", "first", "--duration", "5", *extra,
            flag, value)
    refused(r, value, flag, RANGE)


@pytest.mark.parametrize("flag", ["--control-port", "--view", "--ws-port"])
def test_live_port_in_use(replay, taken, flag):
    extra = ["--view"] if flag == "--ws-port" else []
    r = cli("live", "--source", replay, "--tpose", "first", "--duration", "5", *extra,
            flag, taken)
    refused(r, taken, flag)


def test_view_port_out_of_range_and_in_use(taken, tmp_path):
    rig = builtin_rig("a")
    bvh = Animation(rig, np.array([0.0, 1.0]), np.stack([rig.rest_local] * 2)).save(
        tmp_path / "a.bvh")
    refused(cli("view", bvh, "--no-browser", "--port", 99999), 99999, "--port", RANGE)
    refused(cli("view", bvh, "--no-browser", "--port", taken), taken, "--port")
