"""Live sources: packets in, timestamped samples per sensor out.

A *sample* is ``(t, sensor_id, payload, arrival)``: the sample time in seconds (the sender's,
or the arrival time when the packet has none), the payload, and the ``time.monotonic()`` at
which it arrived (for latency). The payload is either an orientation ``q_GS`` (4,) w-first in
the session's earth frame, or a :class:`RawSample` (accelerometer, gyroscope, optional
magnetometer in the sensor's axes) that the session fuses into ``q_GS``
(:class:`imurig.fusion.OnlineFusion`) before mapping.
Every parser returns a list of samples for one packet and raises :class:`PacketError` for a
malformed one; the session counts and drops those, it never stops on them.

Packet forms (UDP datagrams, one packet per datagram):

* JSON: ``{"t": 12.345, "sensors": {"hips": [w, x, y, z], "00B4": [w, x, y, z]}}``; ``t`` in
  seconds is optional (the arrival time is used then). A sensor may send raw signals instead
  of a quaternion: ``"hips": {"acc": [ax, ay, az], "gyr": [gx, gy, gz], "mag": [mx, my, mz]}``
  (``mag`` optional); both forms may be mixed in one packet.
* OSC: ``/imurig/sensor s f f f f [f]`` = id, w, x, y, z, optional timestamp;
  ``/imurig/raw s f f f f f f [f f f] [f]`` = id, ax, ay, az, gx, gy, gz, optional mx, my, mz,
  optional timestamp; as single messages or bundles of them; ``/imurig/tpose`` asks for a
  T-pose capture.
* Requests: ``/imurig/tpose``, ``/imurig/squat``, ``/imurig/reset`` (OSC), ``{"tpose": true}``,
  ``{"squat": true}``, ``{"reset": true}`` (JSON), a serial line ``tpose``, ``squat`` or
  ``reset``: capture the T-pose, capture the squat of the two-pose heading procedure, reset
  the heading offsets at a repeated T-pose. Each is a sample of a pseudo sensor
  (:data:`TPOSE`, :data:`SQUAT`, :data:`RESET`) with no payload, in stream order.

Serial lines: ``id,w,x,y,z[,t]`` one sample per line (text), or raw
``id,ax,ay,az,gx,gy,gz[,mx,my,mz][,t]`` (told apart by the number of cells).

Raw signals are in the units the session is told (``--acc-unit``, ``--gyr-unit``,
``--mag-unit``; SI by default), sampled at ``--rate``.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections import deque
from pathlib import Path
from typing import NamedTuple
from urllib.parse import urlparse

from ..errors import ImuRigError

TPOSE = "__tpose__"  # pseudo sensor id of a T-pose request
SQUAT = "__squat__"  # ... of a squat capture (two-pose heading procedure)
RESET = "__reset__"  # ... of a heading (yaw) reset at a repeated T-pose
REQUESTS = {"tpose": TPOSE, "squat": SQUAT, "reset": RESET}  # packet word -> pseudo id
CONTROL_IDS = frozenset((SQUAT, RESET))  # handled by the session, not the mapper
REQUEST_IDS = frozenset(REQUESTS.values())  # no sample: its time is the arrival time


class PacketError(ValueError):
    """A packet that cannot be read (counted and dropped)."""


class RawSample(NamedTuple):
    """Raw signals of one sensor sample, in the sensor's own axes and the units the session
    states: ``acc`` specific force (3,), ``gyr`` angular rate (3,), ``mag`` magnetic field
    (3,) or None (no magnetometer in this sample)."""

    acc: tuple[float, float, float]
    gyr: tuple[float, float, float]
    mag: tuple[float, float, float] | None = None


def _time(value) -> float:
    t = float(value)
    if not math.isfinite(t):
        raise PacketError("the sample time is not a finite number")
    return t


def _vec3(values, what: str, *, text: bool = False) -> tuple[float, float, float]:
    """Three finite numbers; ``text`` accepts strings (serial cells), else only numbers
    (a JSON or OSC string or boolean where a number belongs is a malformed packet)."""
    if not isinstance(values, (list, tuple)) or len(values) != 3:
        raise PacketError(f"{what} needs 3 numbers")
    if not text and not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                            for v in values):
        raise PacketError(f"{what} needs 3 numbers")
    try:
        v = tuple(float(c) for c in values)
    except (TypeError, ValueError):
        raise PacketError(f"{what} needs 3 numbers") from None
    if not all(math.isfinite(c) for c in v):
        raise PacketError(f"{what}: not finite")
    return v


def _raw(values, sid: str, *, text: bool = False) -> RawSample:
    """A :class:`RawSample` from ``ax, ay, az, gx, gy, gz[, mx, my, mz]``."""
    if len(values) not in (6, 9):
        raise PacketError(f"{sid}: raw signals need acc (3) and gyr (3), optionally mag (3)")
    acc = _vec3(values[0:3], f"{sid} acc", text=text)
    gyr = _vec3(values[3:6], f"{sid} gyr", text=text)
    mag = _vec3(values[6:9], f"{sid} mag", text=text) if len(values) == 9 else None
    return RawSample(acc, gyr, mag)


RAW_CELLS = (7, 8, 10, 11)  # id + 6 or 9 signal values, optionally + t


def _raw_sample(cells, now: float, *, text: bool = False) -> tuple:
    """The sample of ``id, ax, ay, az, gx, gy, gz[, mx, my, mz][, t]`` (OSC arguments or
    serial cells; ``len(cells)`` in :data:`RAW_CELLS`)."""
    n = 10 if len(cells) >= 10 else 7
    t = _time(cells[n]) if len(cells) == n + 1 else now
    return (t, cells[0], _raw(cells[1:n], cells[0], text=text), now)


def _raw_json(obj: dict, sid: str) -> RawSample:
    extra = set(obj) - {"acc", "gyr", "mag"}
    if extra or "acc" not in obj or "gyr" not in obj:
        raise PacketError(f'{sid}: raw signals are {{"acc": [3], "gyr": [3], "mag": [3]}} '
                          "(mag optional)")
    mag = obj.get("mag")
    return RawSample(_vec3(obj["acc"], f"{sid} acc"), _vec3(obj["gyr"], f"{sid} gyr"),
                     None if mag is None else _vec3(mag, f"{sid} mag"))


def _quat(values, what: str):
    if len(values) != 4:
        raise PacketError(f"{what}: a quaternion needs 4 numbers")
    q = tuple(float(v) for v in values)
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or n < 0.5 or n > 1.5:
        raise PacketError(f"{what}: not a unit quaternion")
    return tuple(c / n for c in q)


def parse_json(data: bytes, now: float) -> list[tuple]:
    """Samples of one JSON datagram (module docstring): quaternions or raw signals."""
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PacketError(f"not JSON: {e}") from None
    if not isinstance(obj, dict):
        raise PacketError("JSON packet must be an object")
    asked = [(now, sid, None, now) for word, sid in REQUESTS.items() if obj.get(word)]
    if asked:
        return asked
    t = obj.get("t", now)
    sensors = obj.get("sensors")
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not isinstance(sensors, dict) \
            or not sensors:
        raise PacketError('JSON packet needs "sensors": {id: [w, x, y, z]} and a numeric "t"')
    if not all(isinstance(v, (list, dict)) for v in sensors.values()):
        raise PacketError('each sensor needs a list [w, x, y, z] or raw signals '
                          '{"acc": [...], "gyr": [...], "mag": [...]}')
    t = _time(t)
    try:
        return [(t, str(k), _raw_json(v, k) if isinstance(v, dict) else _quat(v, k), now)
                for k, v in sensors.items()]
    except (TypeError, ValueError) as e:
        raise PacketError(str(e)) from None


def parse_osc(data: bytes, now: float) -> list[tuple]:
    """Samples of one OSC datagram: a message or a bundle of ``/imurig/sensor`` and
    ``/imurig/raw`` messages (module docstring)."""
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
            if m.address.startswith("/imurig/") and m.address[8:] in REQUESTS:
                out.append((now, REQUESTS[m.address[8:]], None, now))
                continue
            p = m.params
            if m.address == "/imurig/raw":
                if len(p) not in RAW_CELLS or not isinstance(p[0], str):
                    raise PacketError("/imurig/raw needs s f f f f f f [f f f] [f]")
                out.append(_raw_sample(p, now))
                continue
            if m.address != "/imurig/sensor":
                raise PacketError(f"unknown OSC address {m.address!r}")
            if len(p) not in (5, 6) or not isinstance(p[0], str):
                raise PacketError("/imurig/sensor needs s f f f f [f]")
            t = _time(p[5]) if len(p) == 6 else now
            out.append((t, p[0], _quat(p[1:5], p[0]), now))
    except PacketError:
        raise
    except Exception as e:  # python-osc raises several types for broken datagrams
        raise PacketError(f"not OSC: {e}") from None
    return out


def parse_line(line: str, now: float) -> list[tuple]:
    """Samples of one serial text line ``id,w,x,y,z[,t]`` or raw
    ``id,ax,ay,az,gx,gy,gz[,mx,my,mz][,t]``."""
    cells = [c.strip() for c in line.strip().split(",")]
    if len(cells) == 1 and cells[0] in REQUESTS:
        return [(now, REQUESTS[cells[0]], None, now)]
    try:
        if len(cells) in RAW_CELLS:
            return [_raw_sample(cells, now, text=True)]
        if len(cells) not in (5, 6):
            raise PacketError("serial line needs id,w,x,y,z[,t] or "
                              "id,ax,ay,az,gx,gy,gz[,mx,my,mz][,t]")
        t = _time(cells[5]) if len(cells) == 6 else now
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
    possible); one packet per recorded frame with every valid sensor. A raw file is fused
    first, as ``imurig retarget`` does (``mag``, ``units``, ``rate`` as there)."""

    def __init__(self, path, speed: float = 1.0, sensor_map=None, *, mag: bool | None = None,
                 units: dict | None = None, rate: float | None = None, **kw):
        super().__init__(**kw)
        from ..recording import read_recording

        self.recording = read_recording(path, sensor_map=sensor_map, mag=mag, units=units,
                                        rate=rate)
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


def open_source(spec: str, *, host_allowed: bool = False, sensor_map=None,
                mag: bool | None = None, units: dict | None = None,
                rate: float | None = None) -> Source:
    """A source from ``udp://HOST:PORT``, ``osc://HOST:PORT``, ``serial:///dev/ttyUSB0[?baud=N]``
    or ``replay:FILE[?speed=N]``. Only loopback hosts unless ``host_allowed``. ``mag``,
    ``units`` and ``rate`` apply to a replayed raw file (network raw packets are fused by the
    session)."""
    if spec.startswith("replay:"):
        path, _, q = spec[len("replay:"):].partition("?")
        speed = float(q.split("=", 1)[1]) if q.startswith("speed=") else 1.0
        if not Path(path).exists():
            raise ImuRigError("replay file not found", file=path, fix="check the path")
        return ReplaySource(path, speed=speed, sensor_map=sensor_map, mag=mag, units=units,
                            rate=rate)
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
