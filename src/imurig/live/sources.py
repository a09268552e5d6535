"""Live sources: packets in, timestamped samples per sensor out.

A *sample* is ``(t, sensor_id, payload, arrival)``: the sample time in seconds (the sender's,
or the arrival time when the packet has none), the payload, and the ``time.monotonic()`` at
which it arrived (for latency). The payload is either an orientation ``q_GS`` (4,) w-first in
the session's earth frame, or a :class:`RawSample` (accelerometer, gyroscope, optional
magnetometer in the sensor's axes) that the session fuses into ``q_GS``
(:class:`imurig.fusion.OnlineFusion`) before mapping.
Every parser returns a list of samples for one packet and raises :class:`PacketError` for a
malformed one; the session counts and drops those, it never stops on them. A packet is
malformed when it is too large or too deeply nested, a time is not finite or beyond
:data:`MAX_TIME`, or a sensor id breaks :data:`ID_RULE` (the recorder writes ids into a CSV
take).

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
import re
import socket
import threading
import time
from collections import deque
from pathlib import Path
from typing import NamedTuple
from urllib.parse import urlparse

import numpy as np

from ..errors import ImuRigError

TPOSE = "__tpose__"  # pseudo sensor id of a T-pose request
SQUAT = "__squat__"  # ... of a squat capture (two-pose heading procedure)
RESET = "__reset__"  # ... of a heading (yaw) reset at a repeated T-pose
REQUESTS = {"tpose": TPOSE, "squat": SQUAT, "reset": RESET}  # packet word -> pseudo id
CONTROL_IDS = frozenset((SQUAT, RESET))  # handled by the session, not the mapper
REQUEST_IDS = frozenset(REQUESTS.values())  # no sample: its time is the arrival time


MAX_TIME = 1e10  # seconds (~300 years): no sensor clock; VMC's float32 /VMC/Ext/T holds it
MAX_ID = 64  # characters of a sensor id
MAX_PACKET = 65536  # bytes of a datagram or serial line the parsers look at
MAX_LINE = 4096  # bytes of one serial line (a longer one is cut, and so malformed)
MAX_DEPTH = 8  # nesting of a JSON packet (the deepest valid form has 4) or of OSC bundles
MAX_QUEUE = 8192  # samples waiting for the session (oldest dropped beyond)
MAX_AGE = 0.5  # seconds a sample may wait for the session before it is dropped as stale


class PacketError(ImuRigError, ValueError):
    """A packet that cannot be read (counted and dropped)."""


_BAD_ID_CHARS = frozenset(',"')
ID_RULE = (f"1 to {MAX_ID} printable characters, no comma or double quote, no space at either "
           "end, not a request's name (__tpose__, __squat__, __reset__)")


def valid_id(sid) -> bool:
    """Whether ``sid`` may be a sensor id (:data:`ID_RULE`): ids are written into CSV takes
    and status lines, where a comma, a quote or a line break would end a cell or a row."""
    return (isinstance(sid, str) and 0 < len(sid) <= MAX_ID and sid.isprintable()
            and sid.strip() == sid and _BAD_ID_CHARS.isdisjoint(sid)
            and sid not in REQUEST_IDS)  # a sample may not pose as a request


def _id(sid) -> str:
    if not valid_id(sid):
        raise PacketError(f"sensor id {str(sid)[:MAX_ID]!r} is not {ID_RULE}")
    return sid


def _num(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError, OverflowError):
        raise PacketError(f"{str(value)[:20]!r} is not a number") from None


class RawSample(NamedTuple):
    """Raw signals of one sensor sample, in the sensor's own axes and the units the session
    states: ``acc`` specific force (3,), ``gyr`` angular rate (3,), ``mag`` magnetic field
    (3,) or None (no magnetometer in this sample)."""

    acc: tuple[float, float, float]
    gyr: tuple[float, float, float]
    mag: tuple[float, float, float] | None = None


def _time(value) -> float:
    t = _num(value)
    if not (math.isfinite(t) and abs(t) <= MAX_TIME):
        raise PacketError(f"the sample time is not a finite number of seconds below {MAX_TIME:g}")
    return t


def _vec3(values, what: str, *, text: bool = False) -> tuple[float, float, float]:
    """Three finite numbers; ``text`` accepts strings (serial cells), else only numbers
    (a JSON or OSC string or boolean where a number belongs is a malformed packet)."""
    if not isinstance(values, (list, tuple)) or len(values) != 3:
        raise PacketError(f"{what} needs 3 numbers")
    if not text and not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                            for v in values):
        raise PacketError(f"{what} needs 3 numbers")
    v = tuple(_num(c) for c in values)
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
    sid = _id(cells[0])
    return (t, sid, _raw(cells[1:n], sid, text=text), now)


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
    q = tuple(_num(v) for v in values)
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or n < 0.5 or n > 1.5:
        raise PacketError(f"{what}: not a unit quaternion")
    return tuple(c / n for c in q)


_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')
_OPEN, _CLOSE = np.frombuffer(b"[{", np.uint8), np.frombuffer(b"]}", np.uint8)


def _check_depth(data: bytes) -> None:
    """Refuse JSON nested deeper than :data:`MAX_DEPTH` before the parser recurses into it."""
    if data.count(b"[") + data.count(b"{") <= MAX_DEPTH:
        return
    b = np.frombuffer(_JSON_STRING.sub(b"", data), np.uint8)  # brackets in strings are text
    step = np.isin(b, _OPEN).astype(np.int64) - np.isin(b, _CLOSE)
    if step.size and np.cumsum(step).max() > MAX_DEPTH:
        raise PacketError(f"JSON nested deeper than {MAX_DEPTH} levels")


def _size(data) -> None:
    if len(data) > MAX_PACKET:
        raise PacketError(f"packet of {len(data)} bytes; at most {MAX_PACKET}")


def parse_json(data: bytes, now: float) -> list[tuple]:
    """Samples of one JSON datagram (module docstring): quaternions or raw signals."""
    _size(data)
    _check_depth(data)
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:  # ValueError: JSON, digits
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
    return [(t, _id(k), _raw_json(v, k) if isinstance(v, dict) else _quat(v, k), now)
            for k, v in sensors.items()]


def osc_messages(dgram: bytes, depth: int = 0, tag: int | None = None):
    """``(time tag, message)`` of each message of an OSC datagram, the time tag the 64-bit
    NTP value of the innermost bundle (None for a bare message). Bundles are split here:
    python-osc's bundle parser loops for ever on a negative element size, and recurses
    without bound."""
    from pythonosc.osc_message import OscMessage

    if not dgram.startswith(b"#bundle\0"):
        yield tag, OscMessage(dgram)
        return
    if depth >= MAX_DEPTH:
        raise PacketError(f"OSC bundles nested deeper than {MAX_DEPTH} levels")
    i = 16  # "#bundle\0" and the time tag
    if len(dgram) < i:
        raise PacketError("OSC bundle without its time tag")
    inner = int.from_bytes(dgram[8:16], "big")
    while i < len(dgram):
        size = int.from_bytes(dgram[i:i + 4], "big", signed=True)
        i += 4
        if size <= 0 or size % 4 or i + size > len(dgram):
            raise PacketError(f"OSC bundle element of {size} bytes at byte {i - 4}")
        yield from osc_messages(dgram[i:i + size], depth + 1, inner)
        i += size


def parse_osc(data: bytes, now: float) -> list[tuple]:
    """Samples of one OSC datagram: a message or a bundle of ``/imurig/sensor`` and
    ``/imurig/raw`` messages (module docstring)."""
    _size(data)
    out = []
    try:
        for _, m in osc_messages(data):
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
            out.append((t, _id(p[0]), _quat(p[1:5], p[0]), now))
    except PacketError:
        raise
    except Exception as e:  # python-osc raises several types for broken datagrams
        raise PacketError(f"not OSC: {e}") from None
    return out


def parse_line(line: str, now: float) -> list[tuple]:
    """Samples of one serial text line ``id,w,x,y,z[,t]`` or raw
    ``id,ax,ay,az,gx,gy,gz[,mx,my,mz][,t]``."""
    _size(line)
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
        return [(t, _id(cells[0]), _quat(cells[1:5], cells[0]), now)]
    except ValueError as e:
        raise PacketError(str(e)) from None


class Source:
    """A background reader filling a bounded queue of samples.

    The queue drops its oldest samples when it holds ``maxlen``, and :meth:`drain` drops
    those that waited longer than ``max_age`` seconds (None: never, for a replayed file), so
    after a flood the backlog is at most ``max_age`` old and the latency recovers within about
    that; both count in :attr:`overflow`. The stale ones are not lost to a recording:
    :meth:`take_stale` gives them to the session's recorder, which keeps every sample that
    arrived while the live output skips ahead. A packet the parser refuses counts in
    :attr:`malformed`; any other exception while reading one counts in :attr:`errors` (with
    the latest in :attr:`last_error`), and the receive thread goes on."""

    trusted_times = False  # a sender's clock: the session checks it (live/clock.py)

    def __init__(self, maxlen: int = MAX_QUEUE, max_age: float | None = MAX_AGE):
        self.queue: deque = deque(maxlen=maxlen)
        self.max_age = max_age
        self.stale: deque = deque(maxlen=maxlen)  # dropped from the live output, not recorded yet
        self.malformed = 0
        self.packets = 0
        self.pushed = 0  # samples queued, dropped ones included
        self.overflow = 0
        self.errors = 0
        self.last_error: str | None = None
        self._lock = threading.Lock()  # the counts stay exact against a concurrent drain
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
        with self._lock:
            self.overflow += max(0, len(self.queue) + len(samples) - self.queue.maxlen)
            self.pushed += len(samples)
            self.queue.extend(samples)  # a full deque drops from the left: the oldest

    def _packet(self, parse, data) -> None:
        """Parse one packet and queue its samples; a failure is counted, never raised."""
        self.packets += 1
        try:
            samples = parse(data, time.monotonic())
        except PacketError:
            self.malformed += 1
            return
        except Exception as e:  # noqa: BLE001 - one packet must not end the receive thread
            self.errors += 1
            self.last_error = f"{type(e).__name__}: {e}"[:200]
            return
        self._push(samples)

    def drain(self, limit: int | None = None) -> list[tuple]:
        """The queued samples, oldest first: at most about ``limit`` (the last time group is
        completed, so a packet is not split), none older than :attr:`max_age` (requests are
        kept whatever their age)."""
        out: list = []
        q = self.queue
        with self._lock:
            old = -math.inf if self.max_age is None else time.monotonic() - self.max_age
            if q and q[0][3] < old:
                while q and q[0][3] < old:
                    s = q.popleft()
                    if s[1] in REQUEST_IDS:
                        out.append(s)
                    else:
                        self.overflow += 1
                        self.stale.append(s)
            n = len(q) if limit is None else min(limit, len(q))
            out.extend(q.popleft() for _ in range(n))
            while q and out and q[0][0] == out[-1][0]:
                out.append(q.popleft())
        return out

    def take_stale(self) -> list[tuple]:
        """The samples :meth:`drain` dropped as stale since the last call, oldest first (for
        the recorder: a stall of the session skips live frames, never recorded samples)."""
        with self._lock:
            out = list(self.stale)
            self.stale.clear()
        return out

    def status_text(self) -> str:
        """What the source adds to the session's status line ('' for nothing): a tracker
        server's devices with battery, signal, temperature and ping."""
        return ""

    def _run(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


class FirstTime:
    """A sender's time stamps counted from the first one received, shared by all its
    sensors: epoch or NTP seconds (1.7e9, 3.9e9) have more digits than a take's columns keep.
    A sample whose time is its arrival (no time stamp) passes unchanged."""

    def __init__(self):
        self.origin: float | None = None

    def __call__(self, samples: list[tuple]) -> list[tuple]:
        out = []
        for t, sid, payload, now in samples:
            if t != now:
                if self.origin is None:
                    self.origin = t
                t -= self.origin
            out.append((t, sid, payload, now))
        return out


class UdpSource(Source):
    """JSON (``udp://``) or OSC (``osc://``) datagrams on a UDP port."""

    def __init__(self, host: str, port: int, parser, **kw):
        super().__init__(**kw)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # room for bursts (the kernel doubles it), small enough that a flood's backlog in
        # the kernel is read within a few hundred milliseconds after it ends
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            raise ImuRigError(f"cannot listen on {host}:{port}: {e.strerror}",
                              fix="choose another port, or stop the program using it") from None
        except OverflowError:
            raise ImuRigError(f"port {port} is not a port number", expected="0 to 65535",
                              fix="write e.g. udp://127.0.0.1:9000") from None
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
            self._packet(self.parser, data)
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
        except (serial.SerialException, ValueError) as e:
            raise ImuRigError(f"cannot open serial port {port}: {e}",
                              fix="check the device path, permissions and baud rate") from None

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                raw = self.port.readline(MAX_LINE)  # a line without end stays bounded
            except Exception as e:  # noqa: BLE001 - an unplugged device: counted, retried
                self.errors += 1
                self.last_error = f"{type(e).__name__}: {e}"[:200]
                self._stop.wait(0.1)
                continue
            if raw:
                self._packet(parse_line, raw.decode("utf-8", "replace"))


class ReplaySource(Source):
    """Any recording imurig reads, played back at ``speed`` × real time (0 = as fast as
    possible); one packet per recorded frame with every valid sensor. A raw file is fused
    first, as ``imurig retarget`` does (``mag``, ``units``, ``rate`` as there). Nothing is
    dropped: a full queue makes the replay wait for the session, and the recorded times are
    used as they are."""

    trusted_times = True

    def __init__(self, path, speed: float = 1.0, sensor_map=None, *, mag: bool | None = None,
                 units: dict | None = None, rate: float | None = None, **kw):
        super().__init__(max_age=None, **kw)
        from ..recording import read_recording

        self.recording = read_recording(path, sensor_map=sensor_map, mag=mag, units=units,
                                        rate=rate)
        self.speed = speed

    def _run(self) -> None:
        try:
            self._play()
        except Exception as e:  # noqa: BLE001 - the session ends as at the file's end, and says
            self.errors += 1
            self.last_error = f"{type(e).__name__}: {e}"[:200]
        self.finished = True

    def _play(self) -> None:
        rec = self.recording
        valid = rec.valid
        start = time.monotonic()
        room = self.queue.maxlen - len(rec.sensors)
        for i in range(rec.n_frames):  # real-time pacing is per frame by nature
            if self._stop.is_set():
                return
            t = float(rec.times[i] - rec.times[0])
            if self.speed > 0:
                wait = start + t / self.speed - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            while len(self.queue) > room and not self._stop.wait(0.001):
                pass  # the session is behind: wait instead of dropping frames of a file
            self.packets += 1
            now = time.monotonic()
            self._push([(float(rec.times[i]), s, tuple(rec.q_GS[i, k]), now)
                        for k, s in enumerate(rec.sensors) if valid[i, k]])


def _query(spec: str, query: str, key: str, kind, default, check, expected: str):
    """The value of ``key=...`` in a source's query, converted by ``kind`` and checked."""
    if not query:
        return default
    k, _, v = query.partition("=")
    try:
        value = kind(v) if k == key else None
    except ValueError:
        value = None
    if value is None or not check(value):
        raise ImuRigError(f"cannot read {query!r} in the source {spec!r}",
                          expected=f"{key}={expected}",
                          fix=f"write e.g. ?{key}={default}")
    return value


# scheme -> opener(host, port or None, query, spec) of a device family's own protocol; each
# device module adds its line when imported (imurig/live/__init__.py imports them all)
DEVICE_SCHEMES: dict = {}
MULTI_PORT = frozenset({"ngimu"})  # ngimu://HOST:8001,8002
CONNECTS_OUT = frozenset({"ximu3"})  # HOST is the device imurig connects to: nothing listens
EVERY_INTERFACE = frozenset({"ximu3udp"})  # its library binds every interface: --host always


def open_source(spec: str, *, host_allowed: bool = False, sensor_map=None,
                mag: bool | None = None, units: dict | None = None,
                rate: float | None = None) -> Source:
    """A source from ``udp://HOST:PORT``, ``osc://HOST:PORT``, ``serial:///dev/ttyUSB0[?baud=N]``
    or ``replay:FILE[?speed=N]``. Only loopback hosts unless ``host_allowed``. ``mag``,
    ``units`` and ``rate`` apply to a replayed raw file (network raw packets are fused by the
    session)."""
    if spec.startswith("replay:"):
        path, _, q = spec[len("replay:"):].partition("?")
        speed = _query(spec, q, "speed", float, 1.0, lambda v: math.isfinite(v) and v >= 0,
                       "N, a finite number >= 0 (0: as fast as possible)")
        if not Path(path).exists():
            raise ImuRigError("replay file not found", file=path, fix="check the path")
        return ReplaySource(path, speed=speed, sensor_map=sensor_map, mag=mag, units=units,
                            rate=rate)
    try:
        u = urlparse(spec)
    except ValueError:  # e.g. an unclosed [ of an IPv6 address
        u = urlparse("")
    if u.scheme in ("udp", "osc") or u.scheme in DEVICE_SCHEMES:
        try:
            port = u.port
        except ValueError:
            port = -1
        if (port is None and u.netloc.endswith(":") or port == -1) \
                and u.scheme not in MULTI_PORT:  # those read their own port list
            raise ImuRigError(f"cannot read the port of the source {spec!r}",
                              expected="a port number from 0 to 65535",
                              fix=f"write e.g. {u.scheme}://127.0.0.1:9000")
        host = u.hostname or "127.0.0.1"
        loopback = host.startswith("127.") or host in ("localhost", "::1")
        if not host_allowed and u.scheme not in CONNECTS_OUT and (
                not loopback or u.scheme in EVERY_INTERFACE):
            raise ImuRigError(f"refusing to listen on {host}: only loopback by default"
                              if not loopback else f"{u.scheme}:// listens on every interface",
                              fix="pass --host to listen on another interface on purpose")
        if u.scheme in DEVICE_SCHEMES:  # a device family's own protocol (docs/devices.md)
            return DEVICE_SCHEMES[u.scheme](host, port, u.query, spec)
        return UdpSource(host, 9000 if port is None else port,
                         parse_json if u.scheme == "udp" else parse_osc)
    if u.scheme == "serial":
        baud = _query(spec, u.query, "baud", int, 115200, lambda v: 0 < v <= 50_000_000,
                      "N, a positive whole number of bits per second")
        return SerialSource(u.path, baud)
    raise ImuRigError(f"unknown live source {spec!r}",
                      expected="udp://127.0.0.1:9000, osc://127.0.0.1:9000, "
                               "serial:///dev/ttyUSB0, replay:FILE, "
                               + ", ".join(f"{k}://..." for k in DEVICE_SCHEMES),
                      fix="write the source as one of the forms listed")
