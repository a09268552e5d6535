"""Fuzz the local servers with hostile requests: mutated methods, paths, Host and Origin
headers, bodies, lengths, line endings and raw bytes, against the live control port, the viewer
page and the live WebSocket, each running as in a session.

Per case: ``ok`` = a 2xx/101 answer, ``error`` = refused (4xx) or closed without an answer,
``crash`` = a 5xx answer or a server thread gone, ``timeout`` = neither answered nor closed in
the deadline. Every case must end ok or error; a 2xx from the control port must come from a
request that carried the token or a JSON body and a loopback Host; afterwards a normal request
is still served and the thread count has stayed bounded. A quick budget runs by default,
``pytest -m fuzz`` runs 10,000 cases per server."""

import random
import socket
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from imurig.live.control import ControlServer
from imurig.live.sinks import WebSocketSink
from imurig.viewer.server import Site, ViewerServer

from .fake_session import FakeSession
from .harness import Outcome, Tally

QUICK = 150
LONG = 10_000
DEADLINE = 30.0  # seconds per case: generous for a loaded 2-core machine
CLIENTS = {"control": 12, "viewer": 12, "ws": 48}  # cases in flight at once
#: cases that leave the connection open (the server's deadline must end them); a WebSocket
#: server drops a half-closed handshake unanswered, so those all stay open
HALF_OPEN = {"control": 0.05, "viewer": 0.05, "ws": 1.0}


class QuickSink(WebSocketSink):
    open_timeout = 1.0  # an unfinished handshake is dropped sooner than in a session


def hosts(port):
    return [f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}", f"127.0.0.1:{port + 1}",
            "evil.example", f"evil.example:{port}", "", " ", "127.0.0.1", f"LOCALHOST:{port}",
            f"127.0.0.1:{port}\x00", "ü" * 3, "x" * 5000]


ORIGINS = [None, None, "null", "http://evil.example", "http://127.0.0.1:1", "file://", "",
           "http://127.0.0.1:45680", "\xff\xfe", "http://localhost:45680"]
METHODS = ["GET", "POST", "POST", "HEAD", "OPTIONS", "PUT", "DELETE", "PATCH", "CONNECT",
           "TRACE", "G\x00T", "", "POST POST", "get"]
PATHS = ["/tpose", "/squat", "/reset", "/status", "/", "/config.json", "/index.html",
         "/viewer.js", "/three/three.js", "/f/abc", "/../../etc/passwd", "/%2e%2e/x", "*",
         "http://evil.example/tpose", "/tpose?token=", "/tpose?token=x&token=y", "/" * 300,
         "/a" * 40000, "/tpose#frag", "/\x00", "/status?" + "a=b&" * 500]
CTYPES = [None, "text/plain", "application/json", "application/json; charset=utf-8",
          "APPLICATION/JSON", "multipart/form-data; boundary=x",
          "application/x-www-form-urlencoded", "application/json, text/plain", ""]
LENGTHS = [None, "0", "2", "-1", "99999999999", "abc", "1e3", " 2", "65537"]
BODIES = [b"", b"{}", b'{"tpose": true}', b"x" * 70000, bytes(range(256)), b"\r\n\r\n"]
ENDINGS = [b"\r\n", b"\r\n", b"\n", b"\r"]


def make_request(rng: random.Random, port: int, token: str, ws: bool) -> bytes:
    near = rng.random() < 0.5  # a near-valid request: each field is the valid one mostly

    def pick(options, valid):
        return valid if near and rng.random() < 0.85 else rng.choice(options)

    method = pick(METHODS, rng.choice(["GET", "POST"]))
    path = pick(PATHS, rng.choice(["/tpose", "/status", "/", "/config.json"]))
    if rng.random() < 0.3:
        path += ("&" if "?" in path else "?") + "token=" + rng.choice([token, token[:-1], ""])
    version = pick(["HTTP/1.1", "HTTP/1.0", "HTTP/2.0", "HTTP/x", ""], "HTTP/1.1")
    headers = []
    for _ in range(pick([1, 1, 0, 2], 1)):
        headers.append(("Host", pick(hosts(port), f"127.0.0.1:{port}")))
    origin = pick(ORIGINS, None)
    if origin is not None:
        headers += [("Origin", origin)] * rng.choice([1, 1, 2])
    if rng.random() < 0.3:
        headers.append(("X-Imurig-Token", pick([token, token.upper(), "", "x" * 100], token)))
    ctype = pick(CTYPES, rng.choice([None, "application/json"]))
    if ctype is not None:
        headers.append(("Content-Type", ctype))
    if ws or rng.random() < 0.1:
        headers += [("Upgrade", "websocket"), ("Connection", "Upgrade"),
                    ("Sec-WebSocket-Key", pick(["dGhlIHNhbXBsZSBub25jZQ==", "", "!!"],
                                               "dGhlIHNhbXBsZSBub25jZQ==")),
                    ("Sec-WebSocket-Version", pick(["13", "8", ""], "13"))]
    if rng.random() < 0.05:
        headers += [(f"X-{i}", "y" * rng.randint(0, 100)) for i in range(rng.randint(50, 300))]
    body = pick(BODIES, b"")
    length = pick(LENGTHS, None)
    if length is None and body:
        length = str(len(body))
    if length is not None:
        headers.append(("Content-Length", length))
    end = pick(ENDINGS, b"\r\n")
    data = f"{method} {path} {version}".encode("utf-8", "surrogateescape") + end
    data += b"".join(f"{k}: {v}".encode("utf-8", "surrogateescape") + end for k, v in headers)
    data += end + body
    for _ in range(pick([0, 0, 0, 1, 2], 0)):  # raw damage
        i = rng.randrange(len(data) + 1)
        op = rng.choice(["flip", "cut", "insert", "truncate"])
        if op == "flip" and i < len(data):
            data = data[:i] + bytes([data[i] ^ (1 << rng.randrange(8))]) + data[i + 1:]
        elif op == "cut":
            data = data[:i] + data[i + rng.randint(1, 20):]
        elif op == "insert":
            data = data[:i] + bytes(rng.randrange(256) for _ in range(rng.randint(1, 20))) \
                + data[i:]
        else:
            data = data[:i]
    return data


def send_case(port: int, data: bytes, rng: random.Random, half_open: float) -> Outcome:
    """Send ``data`` (in one piece or trickled in chunks), maybe half-close, read the answer."""
    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=DEADLINE)
    except OSError as e:
        return Outcome("error", f"connect: {e}")
    with s:
        try:
            if rng.random() < 0.2:
                for k in range(0, len(data), 7):
                    s.sendall(data[k:k + 7])
            else:
                s.sendall(data)
            if rng.random() >= half_open:
                s.shutdown(socket.SHUT_WR)  # else: the server's deadline has to end it
            head = b""
            while b"\r\n" not in head and len(head) < 100:
                chunk = s.recv(4096)
                if not chunk:
                    break
                head += chunk
        except TimeoutError:
            return Outcome("timeout", repr(data[:200]))
        except OSError as e:  # reset: refused by closing
            return Outcome("error", f"closed: {e}")
    parts = head.split(b" ", 2)
    if len(parts) < 2 or not parts[1].isdigit():
        return Outcome("error", "closed without an answer")
    code = int(parts[1])
    if code >= 500 and code not in (501, 505):  # unsupported method/version: a refusal
        return Outcome("crash", f"{code} for {data[:300]!r}")
    return Outcome("ok" if code < 300 else "error", str(code))


def loopback_host_in(data: bytes, port: int) -> bool:
    low = data.lower()
    return any(f"host: {h}:{port}".encode() in low for h in ("127.0.0.1", "localhost", "[::1]"))


def run(target: str, n: int, seed: int = 0) -> Tally:
    three = None
    session = FakeSession()
    if target == "control":
        server = ControlServer(session)
        server.origins.add("http://127.0.0.1:45680")
        port, token, alive = server.port, server.token, server.thread.is_alive
        server.httpd.request_seconds = server.httpd.idle_seconds = 0.5  # a quicker run
    elif target == "viewer":
        import tempfile

        three = tempfile.TemporaryDirectory()
        server = ViewerServer(Site(three.name)).start()
        port, token, alive = server.port, "", server._thread.is_alive
        server.httpd.request_seconds = server.httpd.idle_seconds = 0.5
    else:
        server = QuickSink(["hips"])
        server.origins.add("http://127.0.0.1:45680")
        port, token, alive = server.port, "", server.thread.is_alive
    tally = Tally(f"{target} server")
    before = threading.active_count()
    peak = [before]
    accepted = [0]  # 202 answers: each is one control that reached the session
    candidates = [0]  # requests that look authorised: no other can reach the session
    lock = threading.Lock()

    def one(i):
        rng = random.Random(f"{seed}-{target}-{i}")
        data = make_request(rng, port, token, ws=target == "ws")
        authorised = data.startswith(b"POST ") and loopback_host_in(data, port) and (
            token.encode() in data or b"application/json" in data.lower())
        out = send_case(port, data, rng, HALF_OPEN[target])
        with lock:
            peak[0] = max(peak[0], threading.active_count())
            accepted[0] += out.kind == "ok" and out.detail == "202"
            candidates[0] += authorised
        if target == "control" and out.detail == "202" and not authorised:
            out = Outcome("crash", f"accepted without authorisation: {data[:300]!r}")
        return out, data

    try:
        with ThreadPoolExecutor(CLIENTS[target]) as pool:
            for out, data in pool.map(one, range(n)):
                tally.add(out, repr(data[:200]))
        # afterwards a normal request is still served
        normal = (f"GET {'/status' if target == 'control' else '/config.json'} HTTP/1.1\r\n"
                  f"Host: 127.0.0.1:{port}\r\n").encode()
        if target == "ws":
            normal = (f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                      "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                      "Sec-WebSocket-Version: 13\r\n").encode()
        after = send_case(port, normal + b"\r\n", random.Random(1), HALF_OPEN[target])
        if not alive() or after.kind != "ok":
            tally.add(Outcome("crash", f"not served after the run: {after}"), "after the run")
        # (a 202 can be lost to a reset when the server closes on an unread body, so the
        # session may have seen more controls than the clients saw answers)
        if not accepted[0] <= session.tposes <= candidates[0]:
            tally.add(Outcome("crash", f"{session.tposes} controls reached the session, "
                                       f"{accepted[0]} answered 202, {candidates[0]} authorised"),
                      "the whole run")
    finally:
        server.close()
        if three is not None:
            three.cleanup()
    # bounded: the client pool, the server's selector and pool; no thread per connection
    assert peak[0] <= before + CLIENTS[target] + 10, peak
    return tally


@pytest.mark.parametrize("target", ["control", "viewer", "ws"])
def test_fuzz_servers_quick(target):
    tally = run(target, QUICK)
    print(tally.line())
    tally.assert_clean()
    assert tally.cases == QUICK and tally.counts["error"] > 0 and tally.counts["ok"] > 0


@pytest.mark.fuzz
@pytest.mark.parametrize("target", ["control", "viewer", "ws"])
def test_fuzz_servers_long(target, capsys):
    tally = run(target, LONG)
    with capsys.disabled():
        print("\nfuzz " + tally.line())
    tally.assert_clean()
    assert tally.cases == LONG
