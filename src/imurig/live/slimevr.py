"""SlimeVR trackers: imurig acts as the SlimeVR server for firmware trackers over UDP.

The protocol, as the public sources state it (SlimeVR-Tracker-ESP ``src/network/
connection.cpp`` and ``packets.h``; SlimeVR-Server ``tracking/trackers/udp/
UDPProtocolParser.kt``, ``UDPPacket.kt``, ``TrackersUDPServer.kt``):

* Every datagram from a tracker starts with a 4-byte big-endian packet type and an 8-byte
  big-endian packet number that counts up per device (0 for the handshake). All numbers are
  big-endian; floats are IEEE-754 binary32.
* Handshake (type 3): board, IMU, MCU (int32 each), three unused int32, the protocol version
  (int32), the firmware version (a length byte and that many ASCII bytes), the 6-byte MAC,
  then newer fields we do not need. A tracker repeats it every second until the server
  answers with the 64-byte reply ``03 "Hey OVR =D 5" 00...``; it then streams to the address
  the reply came from.
* The server sends a heartbeat (type 1, number 0) every 0.5 s: a tracker that hears nothing
  for 3 s drops the connection and searches again. Ping (type 10): the server sends an int32
  id, the tracker sends the same datagram back (the round trip is reported).
* Sensor info (type 15): sensor id, state (0 off, 1 ok, 2 error), IMU type, then optional
  fields; the server acknowledges with ``type, sensor id, state`` (no packet number).
* Feature flags (type 22): the firmware's bit set; the server answers with its own (bit 0: it
  reads bundles). Bundles (type 100): after the header, ``uint16 length, inner packet`` items,
  each inner packet a type and its payload without a packet number; compact bundles (type 101)
  have a length byte and a one-byte type.
* Rotation data (type 17): sensor id, data type (1 normal, 2 correction: ignored), quaternion
  ``x, y, z, w`` (float32), accuracy byte. Type 23 carries the quaternion as Q15 int16
  ``x, y, z, w`` plus an acceleration; types 1 and 16 are the deprecated rotations of sensors
  0 and 1 (``x, y, z, w``).
* Battery (type 12): voltage (V) and level (a fraction, 0 to 1); signal strength (type 19):
  sensor id 255 and a signed dBm byte; temperature (type 20): sensor id, °C; error (type 14):
  sensor id, code; user action (type 21): 2 full reset, 3 yaw reset.

The quaternion's frame: ``q_GS``, Hamilton, rotating the tracker's (mounting-corrected) sensor
axes into an earth frame with **z up**. The server turns it into its y-up frame with
``AXES_OFFSET = fromRotationVector(-FastMath.HALF_PI, 0f, 0f)`` (SlimeVR-Server
``server/core/src/main/java/dev/slimevr/tracking/trackers/udp/TrackersUDPServer.kt`` line 653,
applied as ``rot17 = AXES_OFFSET * rot17`` on line 427, at commit 554976390): a -90° turn about
x takes z to y and y to -z, so the firmware's x is the server's right and y its forward
(OpenGL's -z). That is imurig's ``enu`` (x right, y forward, z up, :mod:`imurig.frames`); the
components are reordered from x, y, z, w to imurig's w, x, y, z and nothing else changes. Most
trackers have no magnetometer, so each one's heading zero is its own: the two-pose heading
procedure (``--squat``) is the default for this source.

Sensors are named ``MAC/sensor`` (``aa:bb:cc:5e:1f:0d/0``: the MAC in lowercase hex with
colons, the sensor id in decimal); a tracker whose handshake has no MAC is named by its
``IP:port``. The samples of one device's datagram, and those of other devices arriving within
``window`` seconds, form one frame with one time (a sensor already in the frame starts the
next one), so a set of trackers gives one output frame per update of theirs, not one per
datagram. Times are the receiver's clock (seconds since the source started).
"""

from __future__ import annotations

import math
import secrets
import socket
import struct
import time
from dataclasses import dataclass, field

from ..errors import ImuRigError
from .sources import DEVICE_SCHEMES, RESET, TPOSE, PacketError, Source, valid_id

DEFAULT_PORT = 6969
HANDSHAKE_REPLY = (b"\x03Hey OVR =D 5").ljust(64, b"\0")
SERVER_FEATURES = b"\x01"  # bit 0: the server reads bundles (type 100)
HEARTBEAT_EVERY = 0.5  # seconds, as the SlimeVR server (trackers give up after 3 s of silence)
PING_EVERY = 1.0
TIMEOUT = 1.0  # seconds without a datagram before a device counts as gone (as the server)
FORGET = 30.0  # seconds after which a silent device gets no more heartbeats
MAX_DEVICES = 64  # devices kept (a flood of fake handshakes cannot grow the table further)
MAX_SENSORS = 16  # sensors per device
MAX_BUNDLE = 64  # inner packets of one bundle

HEARTBEAT, ROTATION, HANDSHAKE, ACCEL, PING, SERIAL = 0, 1, 3, 4, 10, 11
BATTERY, TAP, ERROR, SENSOR_INFO, ROTATION_2, ROTATION_DATA = 12, 13, 14, 15, 16, 17
MAG_ACCURACY, SIGNAL, TEMPERATURE, USER_ACTION, FEATURES = 18, 19, 20, 21, 22
ROTATION_ACCEL, BUNDLE, BUNDLE_COMPACT = 23, 100, 101
SEND_HEARTBEAT = 1
USER_ACTIONS = {2: TPOSE, 3: RESET}  # full reset -> capture the T-pose; yaw reset -> reset


@dataclass(frozen=True)
class Packet:
    """One parsed packet: its ``kind`` (type number), ``number`` (None inside a bundle) and
    ``fields`` (what the type carries: ``sensor``, ``q`` w-first, ``mac``, ...)."""

    kind: int
    number: int | None
    fields: dict = field(default_factory=dict)


def _unpack(fmt: str, data: bytes, at: int, what: str) -> tuple:
    size = struct.calcsize(fmt)
    if at + size > len(data):
        raise PacketError(f"{what}: {len(data)} bytes, needs {at + size}")
    return struct.unpack_from(fmt, data, at)


def _quat_xyzw(x: float, y: float, z: float, w: float, what: str) -> tuple:
    """w-first unit quaternion from the wire's x, y, z, w (refused when not near unit)."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 0.5 or n > 1.5:
        raise PacketError(f"{what}: not a unit quaternion")
    return (w / n, x / n, y / n, z / n)


def _mac(raw: bytes) -> str | None:
    return None if raw == b"\0" * 6 else ":".join(f"{b:02x}" for b in raw)


def _body(kind: int, data: bytes, at: int) -> dict:
    """The fields of a packet of type ``kind`` whose payload starts at ``data[at]``."""
    if kind in (ROTATION_DATA,):
        sensor, dtype, x, y, z, w = _unpack(">BBffff", data, at, "rotation data")
        return {"sensor": sensor, "data_type": dtype,
                "q": _quat_xyzw(x, y, z, w, "rotation data")}
    if kind in (ROTATION, ROTATION_2):
        x, y, z, w = _unpack(">ffff", data, at, "rotation")
        return {"sensor": 0 if kind == ROTATION else 1, "data_type": 1,
                "q": _quat_xyzw(x, y, z, w, "rotation")}
    if kind == ROTATION_ACCEL:
        sensor, x, y, z, w = _unpack(">Bhhhh", data, at, "rotation and acceleration")
        s = 1.0 / (1 << 15)  # Q15
        return {"sensor": sensor, "data_type": 1,
                "q": _quat_xyzw(x * s, y * s, z * s, w * s, "rotation and acceleration")}
    if kind == HANDSHAKE:
        return _handshake(data, at)
    if kind == PING:
        return {"id": _unpack(">i", data, at, "ping")[0]}
    if kind == BATTERY:
        v = _unpack(">f", data, at, "battery")[0]
        level = _unpack(">f", data, at + 4, "battery")[0] if len(data) >= at + 8 else v
        if len(data) < at + 8:  # an old firmware sends the level alone
            v = float("nan")
        return {"volts": v, "level": level}
    if kind == SENSOR_INFO:
        sensor, state = _unpack(">BB", data, at, "sensor info")
        imu = data[at + 2] if len(data) > at + 2 else 0
        return {"sensor": sensor, "state": state, "imu": imu}
    if kind == SIGNAL:
        return {"dbm": _unpack(">Bb", data, at, "signal strength")[1]}
    if kind == TEMPERATURE:
        sensor, t = _unpack(">Bf", data, at, "temperature")
        return {"sensor": sensor, "celsius": t}
    if kind == ERROR:
        sensor, code = _unpack(">BB", data, at, "error")
        return {"sensor": sensor, "code": code}
    if kind == USER_ACTION:
        return {"action": _unpack(">B", data, at, "user action")[0]}
    return {}  # heartbeat, feature flags, acceleration, tap, serial...: nothing to read


def _handshake(data: bytes, at: int) -> dict:
    """Board, IMU, MCU, three unused ints, protocol, firmware string, MAC (fields may be
    missing at the end: the server reads what is there)."""
    out: dict = {"mac": None, "firmware": "", "protocol": 0, "board": 0}
    ints = []
    for k in range(7):
        if len(data) < at + 4 * (k + 1):
            break
        ints.append(struct.unpack_from(">i", data, at + 4 * k)[0])
    if ints:
        out["board"] = ints[0]
    if len(ints) == 7:
        out["protocol"] = ints[6]
    i = at + 4 * len(ints)
    if len(ints) == 7 and i < len(data):
        n = data[i]
        out["firmware"] = data[i + 1:i + 1 + n].decode("ascii", "replace")[:32]
        i += 1 + n
        if i + 6 <= len(data):
            out["mac"] = _mac(data[i:i + 6])
    return out


def parse_slimevr(data: bytes) -> list[Packet]:
    """The packets of one datagram from a tracker (a bundle gives several); raises
    :class:`PacketError` for a malformed one."""
    if len(data) < 12:
        raise PacketError(f"SlimeVR packet of {len(data)} bytes; the header alone is 12")
    if len(data) > 65536:
        raise PacketError("SlimeVR packet too large")
    kind, number = struct.unpack_from(">IQ", data, 0)
    if kind not in (BUNDLE, BUNDLE_COMPACT):
        return [Packet(kind, number, _body(kind, data, 12))]
    out = []
    i = 12
    while i < len(data):
        if len(out) >= MAX_BUNDLE:
            raise PacketError(f"bundle of more than {MAX_BUNDLE} packets")
        if kind == BUNDLE:
            size = _unpack(">H", data, i, "bundle item")[0]
            i += 2
            head = 4
        else:
            size = data[i]
            i += 1
            head = 1
        if size == 0:
            continue
        if size < head or i + size > len(data):
            raise PacketError(f"bundle item of {size} bytes at byte {i}")
        inner = data[i:i + size]
        ikind = struct.unpack_from(">I", inner)[0] if head == 4 else inner[0]
        if ikind in (BUNDLE, BUNDLE_COMPACT, HANDSHAKE):
            raise PacketError("a bundle inside a bundle, or a bundled handshake")
        out.append(Packet(ikind, None, _body(ikind, inner, head)))
        i += size
    if not out:  # the firmware bundles only when it has a packet to send
        raise PacketError("a bundle without a packet")
    return out


@dataclass
class Device:
    """What the server knows of one tracker (one MAC)."""

    name: str
    address: tuple
    firmware: str = ""
    last_number: int = 0
    last_seen: float = -math.inf
    handshakes: int = 0
    sensors: dict = field(default_factory=dict)  # sensor id -> {"state", "imu", "celsius"}
    volts: float = math.nan
    level: float = math.nan
    dbm: int | None = None
    rtt: float | None = None  # seconds of the last ping's round trip
    ping_id: int | None = None
    ping_sent: float = -math.inf
    errors: int = 0


class SlimeVRProtocol:
    """The server's state for every tracker, without a socket: :meth:`receive` takes one
    datagram from ``address`` and returns ``(samples, replies)``, the samples
    ``(sensor id, q_GS)`` of its rotation packets and the ``(bytes, address)`` to send;
    :meth:`keepalive` gives the heartbeats and pings due. Counts: ``handshakes``,
    ``unknown`` (datagrams from an address without a handshake: ignored, the tracker
    handshakes again within 3 s), ``late`` (a packet number not above the device's latest:
    dropped, as the server does), ``ignored`` (types that carry nothing imurig uses)."""

    def __init__(self):
        self.devices: dict[str, Device] = {}
        self.by_address: dict[tuple, Device] = {}
        self.handshakes = self.unknown = self.late = self.ignored = self.refused = 0
        self.requests: list[str] = []

    def receive(self, data: bytes, address: tuple, now: float) -> tuple[list, list]:
        if data[:1] == b"\x03" and data[1:4] != b"\0\0\0":
            raise PacketError("a server's handshake reply, not a tracker's packet")
        packets = parse_slimevr(data)  # PacketError: counted by the caller
        first = packets[0]
        if first.kind == HANDSHAKE:
            return [], self._handshake(first.fields, address, now)
        dev = self.by_address.get(address)
        if dev is None:
            self.unknown += 1
            return [], []
        if first.number is not None and first.number != 0 and first.number <= dev.last_number:
            self.late += 1
            return [], []
        if first.number:
            dev.last_number = first.number
        dev.last_seen = now
        samples: list = []
        replies: list = []
        for p in packets:
            self._one(dev, p, now, samples, replies)
        return samples, replies

    def _handshake(self, f: dict, address: tuple, now: float) -> list:
        name = f["mac"] or f"{address[0]}:{address[1]}"
        dev = self.devices.get(name)
        if dev is None:
            if len(self.devices) >= MAX_DEVICES:
                self.refused += 1
                return []
            dev = self.devices[name] = Device(name, address)
        old = self.by_address.get(dev.address)
        if old is dev:
            del self.by_address[dev.address]
        dev.address = address
        self.by_address[address] = dev
        dev.firmware = f["firmware"]
        dev.last_number = 0  # a rebooted tracker counts from 0 again
        dev.last_seen = now
        dev.handshakes += 1
        self.handshakes += 1
        return [(HANDSHAKE_REPLY, address)]

    def _one(self, dev: Device, p: Packet, now: float, samples: list, replies: list) -> None:
        f = p.fields
        k = p.kind
        if k in (ROTATION_DATA, ROTATION, ROTATION_2, ROTATION_ACCEL):
            if f["data_type"] != 1:  # magnetometer correction data: not an orientation
                self.ignored += 1
                return
            if f["sensor"] not in dev.sensors:
                if len(dev.sensors) >= MAX_SENSORS:
                    raise PacketError(f"more than {MAX_SENSORS} sensors on one tracker")
                dev.sensors[f["sensor"]] = {"state": 1, "imu": 0, "celsius": math.nan}
            sid = f"{dev.name}/{f['sensor']}"
            if not valid_id(sid):
                raise PacketError(f"tracker name {sid!r} cannot be a sensor id")
            samples.append((sid, f["q"]))
        elif k == SENSOR_INFO:
            if f["sensor"] not in dev.sensors and len(dev.sensors) >= MAX_SENSORS:
                raise PacketError(f"more than {MAX_SENSORS} sensors on one tracker")
            s = dev.sensors.setdefault(f["sensor"], {"celsius": math.nan})
            s.update(state=f["state"], imu=f["imu"])
            replies.append((struct.pack(">IBB", SENSOR_INFO, f["sensor"], f["state"]),
                            dev.address))
        elif k == PING:
            if f["id"] == dev.ping_id:
                dev.rtt = now - dev.ping_sent
                dev.ping_id = None
        elif k == FEATURES:
            replies.append((struct.pack(">IQ", FEATURES, 0) + SERVER_FEATURES, dev.address))
        elif k == BATTERY:
            if math.isfinite(f["level"]):
                dev.level = min(max(f["level"], 0.0), 1.0)
            dev.volts = f["volts"] if math.isfinite(f["volts"]) else math.nan
        elif k == SIGNAL:
            dev.dbm = f["dbm"]
        elif k == TEMPERATURE:
            s = dev.sensors.get(f["sensor"])
            if s is not None and math.isfinite(f["celsius"]):
                s["celsius"] = f["celsius"]
        elif k == ERROR:
            dev.errors += 1
            s = dev.sensors.get(f["sensor"])
            if s is not None:
                s["state"] = 2
        elif k == USER_ACTION:
            if f["action"] in USER_ACTIONS:
                self.requests.append(USER_ACTIONS[f["action"]])
        elif k == HANDSHAKE:  # a second handshake inside the stream: nothing to do
            pass
        else:
            self.ignored += 1

    def keepalive(self, now: float, last: float) -> list:
        """Heartbeats (every :data:`HEARTBEAT_EVERY` s, from ``last``) and pings (every
        :data:`PING_EVERY` s per device) to the devices heard within :data:`FORGET` s."""
        out = []
        beat = now - last >= HEARTBEAT_EVERY
        for dev in self.devices.values():
            if now - dev.last_seen > FORGET:
                continue
            if beat:
                out.append((struct.pack(">IQ", SEND_HEARTBEAT, 0), dev.address))
            if now - dev.ping_sent >= PING_EVERY:
                dev.ping_id = secrets.randbits(31)
                dev.ping_sent = now
                out.append((struct.pack(">IQi", PING, 0, dev.ping_id), dev.address))
        return out

    def status(self, now: float) -> str:
        """Per device: short name (the MAC's last 4 hex digits), battery, signal, temperature,
        ping; ``gone`` for a device silent for :data:`TIMEOUT` s."""
        parts = []
        for dev in self.devices.values():
            short = dev.name.replace(":", "")[-4:] if ":" in dev.name[:3] else dev.name
            bits = [short]
            if now - dev.last_seen > TIMEOUT:
                bits.append("gone")
            if math.isfinite(dev.level):
                bits.append(f"{dev.level * 100:.0f}%")
            if dev.dbm is not None:
                bits.append(f"{dev.dbm}dBm")
            temps = [s["celsius"] for s in dev.sensors.values()
                     if math.isfinite(s.get("celsius", math.nan))]
            if temps:
                bits.append(f"{max(temps):.0f}C")
            if dev.rtt is not None:
                bits.append(f"{dev.rtt * 1e3:.0f}ms")
            if dev.errors:
                bits.append(f"err{dev.errors}")
            parts.append(" ".join(bits))
        return f"slimevr {len(self.devices)} dev: " + ", ".join(parts) if parts else \
            "slimevr: no tracker yet"


class SlimeVRSource(Source):
    """``slimevr://HOST:PORT``: the SlimeVR server's UDP port (module docstring). Frames of
    samples are queued whole: samples within ``window`` seconds of a frame's first share its
    time; a sensor seen again, or the window passing, closes the frame."""

    trusted_times = True  # the receiver's own clock
    frame = "enu"  # the firmware's z-up earth frame (module docstring)
    squat_default = True  # mostly 6-axis trackers: the two-pose heading procedure

    def __init__(self, host: str, port: int, *, window: float = 0.004, **kw):
        super().__init__(**kw)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            self.sock.bind((host, port))
        except OSError as e:
            self.sock.close()
            raise ImuRigError(f"cannot listen on {host}:{port}: {e.strerror}",
                              fix="stop the SlimeVR server (it uses port 6969), or choose "
                                  "another port and set it in the trackers") from None
        except OverflowError:
            self.sock.close()
            raise ImuRigError(f"port {port} is not a port number", expected="0 to 65535",
                              fix="write e.g. slimevr://0.0.0.0:6969 with --host") from None
        self.address = self.sock.getsockname()[:2]
        self.window = window
        self.sock.settimeout(max(window / 2, 0.001))
        self.protocol = SlimeVRProtocol()
        self.t0 = time.monotonic()
        self.sent = 0
        self.send_failed = 0
        self._frame_t: float | None = None
        self._frame: dict[str, tuple] = {}
        self._arrival = 0.0

    # -- frames -----------------------------------------------------------------------------
    def _flush(self) -> None:
        if self._frame:
            t = self._frame_t
            self._push([(t, sid, q, self._arrival) for sid, q in self._frame.items()])
        self._frame = {}
        self._frame_t = None

    def _add(self, samples: list, now: float) -> None:
        if self._frame_t is not None and (now - self.t0 - self._frame_t > self.window
                                          or any(s in self._frame for s, _ in samples)):
            self._flush()
        if self._frame_t is None:
            self._frame_t = now - self.t0
        for sid, q in samples:
            self._frame[sid] = q
        self._arrival = now

    def handle(self, data: bytes, address: tuple, now: float) -> None:
        """One datagram (the receive thread's step; also what the fuzz tests call)."""
        samples, replies = self.protocol.receive(data, address, now)
        while self.protocol.requests:  # a tracker's button: a request in stream order
            self._flush()
            self._push([(now - self.t0, self.protocol.requests.pop(0), None, now)])
        if samples:
            self._add(samples, now)
        for reply, to in replies:
            self._send(reply, to)

    def _send(self, data: bytes, to) -> None:
        try:
            self.sock.sendto(data, to)
            self.sent += 1
        except OSError:  # a tracker gone from the network: its heartbeat fails, no more
            self.send_failed += 1

    def status_text(self) -> str:
        p = self.protocol
        extra = [f"{n} {v}" for n, v in (("unknown", p.unknown), ("late", p.late),
                                          ("refused", p.refused)) if v]
        return p.status(time.monotonic()) + (" (" + ", ".join(extra) + ")" if extra else "")

    def _run(self) -> None:
        last_beat = -math.inf
        while not self._stop.is_set():
            try:
                data, address = self.sock.recvfrom(65536)
            except TimeoutError:
                data = None
            except OSError:
                break
            now = time.monotonic()
            if data is not None:
                self._packet(lambda d, _now, a=address, n=now: self.handle(d, a, n) or [], data)
            if self._frame_t is not None and now - self.t0 - self._frame_t > self.window:
                self._flush()
            if now - last_beat >= HEARTBEAT_EVERY / 5:
                for reply, to in self.protocol.keepalive(now, last_beat):
                    self._send(reply, to)
                if now - last_beat >= HEARTBEAT_EVERY:
                    last_beat = now
        self._flush()
        self.sock.close()


def open_slimevr(host: str, port, query: str, spec: str) -> SlimeVRSource:
    """``slimevr://HOST[:PORT]`` (default port 6969, the SlimeVR server's)."""
    if query:
        raise ImuRigError(f"the source {spec!r} takes no options", fix="write slimevr://HOST:PORT")
    return SlimeVRSource(host, DEFAULT_PORT if port is None else port)


DEVICE_SCHEMES["slimevr"] = open_slimevr
