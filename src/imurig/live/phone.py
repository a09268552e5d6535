"""Phones live: Sensor Logger's HTTP Push, received by ``sensorlogger://HOST:PORT``.

Sensor Logger (tszheichoi/awesome-sensor-logger, ``PUSHING.md``) POSTs, once per configurable
batch period, a JSON body ``{"messageId": n, "sessionId": "...", "deviceId": "...",
"payload": [{"name": "orientation", "time": <UTC epoch ns>, "values": {"qx": .., "qy": ..,
"qz": .., "qw": .., ...}}, ...]}`` to the URL set in the app (``http://<computer>:<port>/``).
Each ``orientation`` reading becomes a sample ``q_GS`` (w, x, y, z) of the sensor named by the
phone's ``deviceId``, in the app's x-north-z-vertical frame (``xsens-nwu``); other readings are
skipped (the fusion needs the accelerometer and gyroscope at one time, which the batches do not
promise). Times are the readings' own, counted from the first one received.

The receiver is :class:`imurig.loopback.LoopbackHTTPServer` (a bounded pool, deadlines): on
loopback ``Host`` must be a loopback name with the port, as for every imurig server; listening
on a network address (``--host``, the phone on Wi-Fi) it must be an IP address with the port
(a DNS name could be a rebinding attack's). A request with an ``Origin`` (a web page, never
the app) is refused, as is one without ``Content-Length`` or larger than :data:`MAX_BODY`.
"""

from __future__ import annotations

import ipaddress
import json

from ..errors import ImuRigError
from ..loopback import GuardedHandler, LoopbackHTTPServer, host_ok, origin_ok
from .sources import (
    DEVICE_SCHEMES,
    FirstTime,
    PacketError,
    Source,
    _check_depth,
    _id,
    _quat,
    _time,
)

DEFAULT_PORT = 8000
MAX_BODY = 1 << 20  # bytes of one push (a second of every sensor at 100 Hz is ~100 KiB)
FRAME = "xsens-nwu"


def parse_push(data: bytes, now: float) -> list[tuple]:
    """The orientation samples of one push body (module docstring), times in epoch seconds;
    raises :class:`PacketError` for a malformed body."""
    if len(data) > MAX_BODY:
        raise PacketError(f"push of {len(data)} bytes; at most {MAX_BODY}")
    _check_depth(data)
    try:
        obj = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise PacketError(f"not JSON: {e}"[:200]) from None
    if not isinstance(obj, dict) or not isinstance(obj.get("payload"), list):
        raise PacketError('a push is {"deviceId": "...", "payload": [...]}')
    sid = obj.get("deviceId")
    sid = _id(sid if isinstance(sid, str) else "phone")
    out = []
    for r in obj["payload"]:
        if not isinstance(r, dict) or r.get("name") != "orientation":
            continue
        v = r.get("values", r)
        if not isinstance(v, dict):
            raise PacketError("orientation values must be an object")
        t = r.get("time")
        if not isinstance(t, (int, float)) or isinstance(t, bool):
            raise PacketError("an orientation reading needs its time (epoch nanoseconds)")
        q = [v.get(k) for k in ("qw", "qx", "qy", "qz")]
        if not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in q):
            raise PacketError("orientation needs numbers qw, qx, qy, qz")
        out.append((_time(t * 1e-9), sid, _quat(q, sid), now))
    return out


def ip_host_ok(values: list[str], port: int) -> bool:
    """Exactly one ``Host`` header: an IP address (not a name) with ``port``."""
    if len(values) != 1:
        return False
    host, _, p = values[0].strip().rpartition(":")
    try:
        ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        return False
    return p == str(port)


class PushSource(Source):
    """An HTTP receiver of Sensor Logger pushes (module docstring)."""

    frame = FRAME

    def __init__(self, host: str, port: int, **kw):
        super().__init__(**kw)
        source = self
        loopback = host.startswith("127.") or host in ("localhost", "::1")
        rebase = FirstTime()

        class Handler(GuardedHandler):
            def log_message(self, *args):  # quiet: the status line is the session's voice
                pass

            def _body(self, size: int) -> bytes:
                """``size`` bytes of the body (the request's socket gives them in pieces)."""
                parts, left = [], size
                while left > 0:
                    part = self.rfile.read(left)
                    if not part:
                        break
                    parts.append(part)
                    left -= len(part)
                return b"".join(parts)

            def _allowed(self) -> bool:
                port = self.server.server_address[1]
                hosts = self.headers.get_all("Host") or []
                ok = host_ok(hosts, port) if loopback else ip_host_ok(hosts, port)
                return ok and origin_ok(self.headers.get_all("Origin") or [], ())

            def do_POST(self):  # noqa: N802
                try:
                    size = int(self.headers.get("Content-Length", ""))
                except ValueError:
                    return self.reply_text(411, "Content-Length required\n")
                if not 0 <= size <= MAX_BODY:
                    source.refused += 1
                    return self.reply_text(413, f"a push holds at most {MAX_BODY} bytes\n")
                # read whole before any answer: a reply over unread bytes resets the connection
                body = self._body(size)
                if not self._allowed():
                    source.refused += 1
                    return self.reply_text(403, "forbidden: a push comes from the app, to this "
                                            "computer's address\n")
                source._packet(lambda d, now: rebase(parse_push(d, now)), body)
                return self.reply_text(200, "ok\n")

            def do_GET(self):  # noqa: N802
                return self.reply_text(405, "POST the app's pushes here\n")

        self.refused = 0
        try:
            self.server = LoopbackHTTPServer(port, Handler, "sensorlogger://", host=host)
        except ImuRigError as e:
            raise ImuRigError(str(e).replace("127.0.0.1", host).split("\n")[0],
                              fix="choose another port (and set it in the app's push URL)") \
                from None
        self.address = self.server.server_address[:2]

    def status_text(self) -> str:
        return f"push refused {self.refused}" if self.refused else ""

    def _run(self) -> None:
        self.server.serve_forever()

    def stop(self) -> None:
        self.server.shutdown()
        super().stop()
        self.server.server_close()


def open_push(host: str, port, query: str, spec: str) -> PushSource:
    """``sensorlogger://HOST[:PORT]`` (default port 8000)."""
    if query:
        raise ImuRigError(f"the source {spec!r} takes no options",
                          fix="write sensorlogger://HOST:PORT")
    return PushSource(host, DEFAULT_PORT if port is None else port)


DEVICE_SCHEMES["sensorlogger"] = open_push
