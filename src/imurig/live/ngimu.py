"""x-io NGIMU over Wi-Fi: its own OSC messages on UDP, one device per port or several.

What the NGIMU sends (x-io, *NGIMU User Manual* v1.6, "Communication protocol" and the
message tables): OSC bundles whose time tag is the device's clock (NTP format: seconds since
1900 and a 32-bit fraction; synchronised by the NGIMU's own NTP client, else counted from
power-on), holding messages such as

* ``/quaternion f f f f``: w, x, y, z, the orientation of the sensor relative to the Earth;
* ``/sensors f f f f f f f f f f``: gyroscope x, y, z (°/s), accelerometer x, y, z (g),
  magnetometer x, y, z (µT), barometer (hPa), in the sensor's axes;
* ``/battery``, ``/temperature``, ``/rssi``, ... (not used here).

The Earth frame is x-io's AHRS convention, North-West-Up (x-io's Fusion library,
``FusionConventionNwu``: x north, y west, z up), imurig's ``xsens-nwu``; the quaternion is
``q_GS`` w-first as imurig's, so it is taken as it comes. ``/sensors`` becomes a raw sample
in SI units (g -> m/s², °/s -> rad/s, µT as is) that the session fuses with the causal VQF
(``--rate`` then required, as for any raw input).

Sample times are the time tags, counted from the first one the source received.

``ngimu://HOST:PORT[,PORT...]`` listens on each port; a sample's sensor id is the port it
arrived on (``8001``), or with ``?id=sender`` the sender's IP address (several NGIMUs sending
to one port). ``?use=sensors`` fuses ``/sensors`` instead of taking ``/quaternion``.
"""

from __future__ import annotations

import math
import select
import socket

from ..errors import ImuRigError
from .sources import (
    DEVICE_SCHEMES,
    MAX_TIME,
    FirstTime,
    PacketError,
    RawSample,
    Source,
    _quat,
    _size,
    osc_messages,
)

DEFAULT_PORT = 8000
G = 9.80665  # m/s² per g
NTP_FRACTION = 2.0 ** -32


def _tag_time(tag: int | None, now: float) -> float:
    """Seconds of an OSC time tag, the arrival time for none or "immediately" (1)."""
    if tag is None or tag <= 1:
        return now
    t = (tag >> 32) + (tag & 0xFFFFFFFF) * NTP_FRACTION
    if not t <= MAX_TIME:
        raise PacketError("OSC time tag beyond the sample-time range")
    return t


def _floats(params, n: int, address: str) -> tuple:
    if len(params) != n or not all(isinstance(v, float) for v in params):
        raise PacketError(f"{address} needs {n} floats")
    if not all(math.isfinite(v) for v in params):
        raise PacketError(f"{address}: not finite")
    return tuple(params)


def parse_ngimu(data: bytes, now: float, sid: str, *, use: str = "quaternion") -> list[tuple]:
    """Samples of one NGIMU datagram for sensor ``sid``: its ``/quaternion`` messages (or, with
    ``use="sensors"``, its ``/sensors`` as raw samples in SI); other addresses are skipped."""
    _size(data)
    out = []
    try:
        for tag, m in osc_messages(data):
            if m.address == "/quaternion" and use == "quaternion":
                q = _quat(_floats(m.params, 4, "/quaternion"), sid)
                out.append((_tag_time(tag, now), sid, q, now))
            elif m.address == "/sensors" and use == "sensors":
                v = _floats(m.params, 10, "/sensors")
                gyr = tuple(math.radians(c) for c in v[0:3])
                acc = tuple(c * G for c in v[3:6])
                out.append((_tag_time(tag, now), sid, RawSample(acc, gyr, v[6:9]), now))
    except PacketError:
        raise
    except Exception as e:  # python-osc raises several types for broken datagrams
        raise PacketError(f"not OSC: {e}") from None
    return out


class NgimuSource(Source):
    """NGIMU datagrams on one or more UDP ports (module docstring)."""

    frame = "xsens-nwu"  # x-io's North-West-Up

    def __init__(self, host: str, ports: list[int], *, by: str = "port",
                 use: str = "quaternion", **kw):
        super().__init__(**kw)
        self.by, self.use = by, use
        self.socks = []
        for port in ports:
            s = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET,
                              socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            try:
                s.bind((host, port))
            except (OSError, OverflowError) as e:
                s.close()
                self.close_sockets()
                raise ImuRigError(f"cannot listen on {host}:{port}: "
                                  f"{getattr(e, 'strerror', None) or e}",
                                  fix="choose another port (the NGIMU's 'send port' setting), "
                                      "or stop the program using it") from None
            s.setblocking(False)
            self.socks.append(s)
        self.address = self.socks[0].getsockname()[:2]
        self.ports = [s.getsockname()[1] for s in self.socks]
        self._rebased = FirstTime()  # time tags from the first one received

    def close_sockets(self) -> None:
        for s in self.socks:
            s.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(self.socks, [], [], 0.1)
            except (OSError, ValueError):
                break
            batch: list = []

            def collect(d, now, sid, batch=batch):
                batch.extend(self._rebased(parse_ngimu(d, now, sid, use=self.use)))
                return []  # queued below, with the other sockets' samples

            for s in ready:
                while len(batch) < 4096:  # every datagram waiting on this port
                    try:
                        data, sender = s.recvfrom(65536)
                    except OSError:  # BlockingIOError: none left
                        break
                    sid = sender[0] if self.by == "sender" else str(s.getsockname()[1])
                    self._packet(lambda d, now, sid=sid: collect(d, now, sid), data)
            # in time order: a late reader thread must not let one device's next sample
            # overtake another's current one (the devices' samples share their time tags)
            batch.sort(key=lambda smp: smp[0])
            if batch:
                self._push(batch)
        self.close_sockets()


def open_ngimu(host: str, port, query: str, spec: str) -> NgimuSource:
    """``ngimu://HOST:PORT[,PORT...][?id=port|sender][&use=quaternion|sensors]``."""
    netloc = spec.split("://", 1)[1].split("?", 1)[0].split("/", 1)[0]
    ports_text = netloc.rpartition("]")[2].rpartition(":")[2] if ":" in netloc else ""
    try:
        ports = [int(p) for p in ports_text.split(",")] if ports_text else [DEFAULT_PORT]
    except ValueError:
        ports = []
    if not ports or not all(0 <= p <= 65535 for p in ports):
        raise ImuRigError(f"cannot read the ports of the source {spec!r}",
                          expected="ports from 0 to 65535, separated by commas",
                          fix="write e.g. ngimu://0.0.0.0:8001,8002 with --host")
    opts = {"id": "port", "use": "quaternion"}
    allowed = {"id": ("port", "sender"), "use": ("quaternion", "sensors")}
    for part in filter(None, query.split("&")):
        k, _, v = part.partition("=")
        if k not in allowed or v not in allowed[k]:
            raise ImuRigError(f"cannot read {part!r} in the source {spec!r}",
                              expected="id=port|sender, use=quaternion|sensors",
                              fix="write e.g. ngimu://127.0.0.1:8001?use=sensors")
        opts[k] = v
    return NgimuSource(host, ports, by=opts["id"], use=opts["use"])


DEVICE_SCHEMES["ngimu"] = open_ngimu
