"""docs/devices.md: every command it shows runs, on loopback, against the emulated devices or
fixture files of tests/trackers and the device tests (its TOML maps written as files)."""

from __future__ import annotations

import http.client
import re
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from imurig.synth import arm_circles, virtual_recording

from .test_phone_push import PHONES, push_body
from .test_phones import _still_raw, write_phyphox, write_sensorlogger
from .test_slimevr import free_port
from .test_ximu3 import write_log
from .trackers.slimevr_emulator import Tracker

DOC = Path(__file__).resolve().parents[1] / "docs" / "devices.md"


def blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", DOC.read_text(), re.S)


def commands() -> list[str]:
    return [ln for b in blocks("sh") for ln in b.splitlines() if ln.startswith("imurig ")]


def test_every_family_has_an_example():
    text = DOC.read_text()
    for family in ("## SlimeVR", "## x-io NGIMU", "## x-io x-IMU3", "### Sensor Logger",
                   "### phyphox"):
        start = text.index(family)
        nxt = text.find("\n## ", start + 3)
        assert "```sh\nimurig " in text[start:nxt if nxt > 0 else None], family
        for part in ("**Frame.**", "| symptom |") if family.startswith("## ") else ():
            assert part in text[start:nxt if nxt > 0 else None], (family, part)
    assert len(commands()) == 7


@pytest.fixture()
def workdir(tmp_path):
    """The maps of the page as files, and the files its retarget examples read."""
    for b in blocks("toml"):
        name = b.splitlines()[0].lstrip("# ").strip()
        (tmp_path / name).write_text(b)
    t, truth = arm_circles(rate=100.0, hold=0.5)
    truth = {k: q[:300] for k, q in truth.items()}
    rec = virtual_recording(t[:300], truth, frame="xsens-nwu", heading_deg=10.0, seed=3)
    write_log(tmp_path / "Logged Data", rec)
    write_sensorlogger(tmp_path / "phones" / "a", rec.times, rec.q_GS[:, 0], name="Pixel 7")
    write_sensorlogger(tmp_path / "phones" / "b", rec.times, rec.q_GS[:, 1], name="iPhone 13",
                       platform="ios")
    write_phyphox(tmp_path / "phyphox", *_still_raw(300))
    return tmp_path


def _loopback(cmd: str, workdir: Path) -> tuple[list[str], list[int]]:
    """The command on loopback: 127.0.0.1 for 0.0.0.0, no --host, free ports (and the map's
    port ids with them), a duration."""
    args = shlex.split(cmd)
    args = [a for a in args if a != "--host"]
    ports = []
    for i, a in enumerate(args):
        m = re.match(r"^(\w+)://0\.0\.0\.0:([\d,]+)(.*)$", a)
        if m:
            old = m.group(2).split(",")
            ports = [free_port() for _ in old]
            args[i] = f"{m.group(1)}://127.0.0.1:{','.join(map(str, ports))}{m.group(3)}"
            f = workdir / args[args.index("--map") + 1]
            text = f.read_text()
            for o, p in zip(old, ports, strict=True):
                text = text.replace(f'"{o}"', f'"{p}"')
            f.write_text(text)
    return args[1:] + ["--duration", "4"], ports


def _feed(scheme: str, ports: list[int]) -> None:
    """A few seconds of the device talking to the session."""
    q = (0.9, 0.1, 0.3, -0.3)
    if scheme == "slimevr":
        t = Tracker(b"\xaa\xbb\xcc\x5e\x1f\x0d", ("127.0.0.1", ports[0]))
        try:
            t.handshake()
            for _ in range(50):
                t.send_rotations({0: q, 1: q})
                time.sleep(0.02)
            assert t.heartbeats >= 1
        finally:
            t.close()
    elif scheme == "ngimu":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(50):
            b = OscBundleBuilder(1e9 + k * 0.02)
            m = OscMessageBuilder("/quaternion")
            for v in q:
                m.add_arg(float(v), "f")
            b.add_content(m.build())
            for p in ports:
                s.sendto(b.build().dgram, ("127.0.0.1", p))
            time.sleep(0.02)
        s.close()
    else:
        for k in range(20):
            c = http.client.HTTPConnection("127.0.0.1", ports[0], timeout=10)
            c.request("POST", "/", push_body(PHONES[k % 2], [(1.7e18 + k * 1e7, q)]))
            assert c.getresponse().status == 200
            c.close()


@pytest.mark.parametrize("cmd", commands())
def test_the_examples_run_on_loopback(cmd, workdir):
    if "ximu3://" in cmd:  # a device imurig connects to: the emulated one on loopback
        pytest.importorskip("ximu3", reason="optional dependency ximu3 not installed")
        from .test_ximu3_live import Device

        dev = Device(np.tile([0.9, 0.1, 0.3, -0.3], (50, 1)), np.arange(50) / 50.0)
        args = [re.sub(r"ximu3://[\d.]+:\d+", f"ximu3://127.0.0.1:{dev.port}", a)
                for a in shlex.split(cmd)][1:] + ["--duration", "4"]
        proc = subprocess.Popen([sys.executable, "-m", "imurig", *args], cwd=workdir,
                                stderr=subprocess.PIPE, text=True)
        assert dev.connected.wait(20)
        dev.go.set()
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err
        assert int(re.findall(r"sensors (\d+)/", err)[-1]) == 1, err[-500:]
        return
    if cmd.startswith("imurig live"):
        args, ports = _loopback(cmd, workdir)
        proc = subprocess.Popen([sys.executable, "-m", "imurig", *args], cwd=workdir,
                                stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stderr.readline()
            assert "listening on 127.0.0.1" in line, line
            _feed(args[args.index("--source") + 1].split("://")[0], ports)
            _, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        seen = re.findall(r"sensors (\d+)/(\d+)", err)
        assert seen and int(seen[-1][0]) >= 1, err[-500:]
    else:
        args = shlex.split(cmd)
        r = subprocess.run([sys.executable, "-m", "imurig", *args[1:]], cwd=workdir,
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        out = workdir / args[args.index("-o") + 1]
        assert out.is_file() and out.stat().st_size > 0
