"""Live sources: packets in, timestamped samples per sensor out.

A *sample* is ``(t, sensor_id, q_GS, arrival)``: the sample time in seconds (the sender's, or
the arrival time when the packet has none), ``q_GS`` (4,) w-first in the session's earth frame,
and the ``time.monotonic()`` at which it arrived (for latency).
Every parser returns a list of samples for one packet and raises :class:`PacketError` for a
malformed one; the session counts and drops those, it never stops on them.

Packet forms (UDP datagrams, one packet per datagram):

* JSON: ``{"t": 12.345, "sensors": {"hips": [w, x, y, z], "00B4": [w, x, y, z]}}``; ``t`` in
  seconds is optional (the arrival time is used then).
* OSC: ``/imurig/sensor s f f f f [f]`` = id, w, x, y, z, optional timestamp, as single
  messages or bundles of them; ``/imurig/tpose`` asks for a T-pose capture.

Serial lines: ``id,w,x,y,z[,t]`` one sample per line (text).
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections import deque
from pathlib import Path
from urllib.parse import urlparse

from ..errors import ImuRigError

TPOSE = "__tpose__"  # pseudo sensor id of a T-pose request


class PacketError(ValueError):
    """A packet that cannot be read (counted and dropped)."""


def _quat(values, what: str):
    if len(values) != 4:
        raise PacketError(f"{what}: a quaternion needs 4 numbers")
    q = tuple(float(v) for v in values)
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or n < 0.5 or n > 1.5:
        raise PacketError(f"{what}: not a unit quaternion")
    return tuple(c / n for c in q)


def parse_json(data: bytes, now: float) -> list[tuple]:
    """Samples of one JSON datagram (module docstring)."""
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PacketError(f"not JSON: {e}") from None
    if not isinstance(obj, dict):
        raise PacketError("JSON packet must be an object")
    if obj.get("tpose"):
        return [(now, TPOSE, None, now)]
    t = obj.get("t", now)
    sensors = obj.get("sensors")
    if not isinstance(t, (int, float)) or not isinstance(sensors, dict) or not sensors:
        raise PacketError('JSON packet needs "sensors": {id: [w, x, y, z]} and a numeric "t"')
    if not all(isinstance(v, list) for v in sensors.values()):
        raise PacketError("each sensor needs a list [w, x, y, z]")
    try:
        return [(float(t), str(k), _quat(v, k), now) for k, v in sensors.items()]
    except (TypeError, ValueError) as e:
        raise PacketError(str(e)) from None


def parse_osc(data: bytes, now: float) -> list[tuple]:
    """Samples of one OSC datagram: a message or a bundle of ``/imurig/sensor`` messages."""
    from pythonosc.osc_bundle import OscBundle
    from pythonosc.osc_message import OscMessage

    def messages(dgram):
        if OscBundle.dgram_is_bundle(dgram):
            for item in OscBundle(dgram):
                yield from messages(item.dgram) if isinstance(item, OscBundle) else [item]
        else:
            yield OscMessage(dgram)

    out = []
    try:
        for m in messages(data):
            if m.address == "/imurig/tpose":
                out.append((now, TPOSE, None, now))
                continue
            if m.address != "/imurig/sensor":
                raise PacketError(f"unknown OSC address {m.address!r}")
            p = m.params
            if len(p) not in (5, 6) or not isinstance(p[0], str):
                raise PacketError("/imurig/sensor needs s f f f f [f]")
            t = float(p[5]) if len(p) == 6 else now
            out.append((t, p[0], _quat(p[1:5], p[0]), now))
    except PacketError:
        raise
    except Exception as e:  # python-osc raises several types for broken datagrams
        raise PacketError(f"not OSC: {e}") from None
    return out


def parse_line(line: str, now: float) -> list[tuple]:
    """Samples of one serial text line ``id,w,x,y,z[,t]``."""
    cells = [c.strip() for c in line.strip().split(",")]
    if cells == ["tpose"]:
        return [(now, TPOSE, None, now)]
    if len(cells) not in (5, 6):
        raise PacketError("serial line needs id,w,x,y,z[,t]")
    try:
        t = float(cells[5]) if len(cells) == 6 else now
        return [(t, cells[0], _quat(cells[1:5], cells[0]), now)]
    except ValueError as e:
        raise PacketError(str(e)) from None


class Source:
    """A background reader filling a bounded queue of samples (oldest dropped when full)."""

    def __init__(self, maxlen: int = 50_000):
        self.queue: deque = deque(maxlen=maxlen)
        self.malformed = 0
        self.packets = 0
        self.overflow = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.finished = False

    def start(self) -> Source:
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)

    def _push(self, samples) -> None:
        if len(self.queue) + len(samples) > self.queue.maxlen:
            self.overflow += len(samples)
        self.queue.extend(samples)

    def drain(self) -> list[tuple]:
        out = []
        q = self.queue
        while q:
            out.append(q.popleft())
        return out

    def _run(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


class UdpSource(Source):
    """JSON (``udp://``) or OSC (``osc://``) datagrams on a UDP port."""

    def __init__(self, host: str, port: int, parser, **kw):
        super().__init__(**kw)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            raise ImuRigError(f"cannot listen on {host}:{port}: {e.strerror}",
                              fix="choose another port, or stop the program using it") from None
        self.sock.settimeout(0.1)
        self.address = self.sock.getsockname()
        self.parser = parser

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            self.packets += 1
            try:
                self._push(self.parser(data, time.monotonic()))
            except PacketError:
                self.malformed += 1
        self.sock.close()


class SerialSource(Source):
    """Text lines from a serial port (pyserial)."""

    def __init__(self, port: str, baud: int = 115200, **kw):
        super().__init__(**kw)
        try:
            import serial
        except ImportError:
            raise ImuRigError("serial sources need pyserial",
                              fix="pip install 'imurig[serial]'") from None
        try:
            self.port = serial.Serial(port, baud, timeout=0.1)
        except serial.SerialException as e:
            raise ImuRigError(f"cannot open serial port {port}: {e}",
                              fix="check the device path and permissions") from None

    def _run(self) -> None:
        while not self._stop.is_set():
            raw = self.port.readline()
            if not raw:
                continue
            self.packets += 1
            try:
                self._push(parse_line(raw.decode("utf-8", "replace"), time.monotonic()))
            except PacketError:
                self.malformed += 1


class ReplaySource(Source):
    """Any recording imurig reads, played back at ``speed`` × real time (0 = as fast as
    possible); one packet per recorded frame with every valid sensor."""

    def __init__(self, path, speed: float = 1.0, sensor_map=None, **kw):
        super().__init__(**kw)
        from ..recording import read_recording

        self.recording = read_recording(path, sensor_map=sensor_map)
        self.speed = speed

    def _run(self) -> None:
        rec = self.recording
        valid = rec.valid
        start = time.monotonic()
        for i in range(rec.n_frames):  # real-time pacing is per frame by nature
            if self._stop.is_set():
                return
            t = float(rec.times[i] - rec.times[0])
            if self.speed > 0:
                wait = start + t / self.speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            self.packets += 1
            now = time.monotonic()
            self._push([(float(rec.times[i]), s, tuple(rec.q_GS[i, k]), now)
                        for k, s in enumerate(rec.sensors) if valid[i, k]])
        self.finished = True


def open_source(spec: str, *, host_allowed: bool = False, sensor_map=None) -> Source:
    """A source from ``udp://HOST:PORT``, ``osc://HOST:PORT``, ``serial:///dev/ttyUSB0[?baud=N]``
    or ``replay:FILE[?speed=N]``. Only loopback hosts unless ``host_allowed``."""
    if spec.startswith("replay:"):
        path, _, q = spec[len("replay:"):].partition("?")
        speed = float(q.split("=", 1)[1]) if q.startswith("speed=") else 1.0
        if not Path(path).exists():
            raise ImuRigError("replay file not found", file=path, fix="check the path")
        return ReplaySource(path, speed=speed, sensor_map=sensor_map)
    u = urlparse(spec)
    if u.scheme in ("udp", "osc"):
        host = u.hostname or "127.0.0.1"
        if not host_allowed and not (host.startswith("127.") or host in ("localhost", "::1")):
            raise ImuRigError(f"refusing to listen on {host}: only loopback by default",
                              fix="pass --host to listen on another interface on purpose")
        return UdpSource(host, u.port or 9000, parse_json if u.scheme == "udp" else parse_osc)
    if u.scheme == "serial":
        baud = int(u.query.split("=", 1)[1]) if u.query.startswith("baud=") else 115200
        return SerialSource(u.path, baud)
    raise ImuRigError(f"unknown live source {spec!r}",
                      expected="udp://127.0.0.1:9000, osc://127.0.0.1:9000, "
                               "serial:///dev/ttyUSB0 or replay:FILE",
                      fix="write the source as one of the forms listed")
