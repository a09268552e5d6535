"""The local servers refuse other origins: the live control port, the live WebSocket and the
viewer page check Host (DNS rebinding) and Origin (cross-site requests); the control port's
state-changing requests need the session's token or a JSON body."""

import http.client
import json
import socket

import numpy as np
import pytest

from imurig.live.control import TOKEN_HEADER, ControlServer
from imurig.live.sinks import WebSocketSink
from imurig.loopback import check_port, host_ok, origin_ok

from .fake_session import FakeSession

EVIL = "http://evil.example"


@pytest.fixture
def control():
    session = FakeSession()
    server = ControlServer(session)
    try:
        yield server, session
    finally:
        server.close()


def request(port, method, path, headers, body=None):
    """One raw HTTP request with exactly these headers (``Host`` included); (status, text)."""
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        c.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        for k, v in headers.items():
            c.putheader(k, v)
        if body is not None:
            c.putheader("Content-Length", str(len(body)))
        c.endheaders(body)
        r = c.getresponse()
        return r.status, r.read().decode()
    finally:
        c.close()


def test_the_cross_site_simple_post_of_the_report_is_refused(control):
    # what any web page can send without a preflight: foreign Host, foreign Origin, text/plain
    server, session = control
    port = server.httpd.server_address[1]
    code, _ = request(port, "POST", "/tpose", {"Host": f"evil.example:{port}", "Origin": EVIL,
                                               "Content-Type": "text/plain"}, b"tpose")
    assert code == 403
    assert session.tposes == 0


def test_status_is_not_readable_through_dns_rebinding(control):
    server, _ = control
    port = server.httpd.server_address[1]
    for host in (f"evil.example:{port}", "evil.example", f"127.0.0.1.evil.example:{port}",
                 f"127.0.0.1:{port + 1}", f"localhost:{port}@evil.example"):
        code, text = request(port, "GET", "/status", {"Host": host})
        assert code == 403, host
        assert "frames" not in text
    code, text = request(port, "GET", "/status", {"Host": f"localhost:{port}"})
    assert code == 200 and "frames 12" in text


def test_each_check_on_its_own(control):
    server, session = control
    port = server.port
    token = {TOKEN_HEADER: server.token}
    here = {"Host": f"127.0.0.1:{port}"}
    refused = [
        ({"Host": f"evil.example:{port}", **token}, "/tpose"),  # token, but rebinding
        ({**here, "Origin": EVIL, **token}, "/tpose"),  # token, but a foreign page
        ({**here, "Origin": "null", **token}, "/tpose"),  # a sandboxed frame or file: page
        ({**here, "Content-Type": "text/plain"}, "/tpose"),  # no token
        ({**here, TOKEN_HEADER: "guess"}, "/tpose"),  # a wrong token
        ({**here}, "/tpose?token=" + server.token[:-1]),  # a wrong token in the query
        ({**here, "Content-Type": "text/plain; a=application/json"}, "/tpose"),
        ({**here, "Host": f"[::1]:{port}", "Origin": f"http://127.0.0.1:{port + 7}"}, "/tpose"),
    ]
    for headers, path in refused:
        assert request(port, "POST", path, headers, b"{}")[0] == 403, headers
    assert session.tposes == 0
    accepted = [
        ({**here, **token}, "/tpose"),  # curl -H 'X-Imurig-Token: ...'
        ({"Host": f"localhost:{port}"}, "/tpose?token=" + server.token),
        ({"Host": f"[::1]:{port}", "Content-Type": "application/json; charset=utf-8"},
         "/tpose"),
    ]
    for headers, path in accepted:
        assert request(port, "POST", path, headers, b"{}")[0] == 202, headers
    assert session.tposes == len(accepted)


def test_the_viewer_page_origin_is_accepted_once_added(control):
    server, session = control
    port = server.port
    viewer = "http://127.0.0.1:45678"
    headers = {"Host": f"127.0.0.1:{port}", "Origin": viewer, "Content-Type": "application/json"}
    assert request(port, "POST", "/tpose", headers, b"{}")[0] == 403
    server.origins.add(viewer)
    assert request(port, "POST", "/tpose", headers, b"{}")[0] == 202
    assert session.tposes == 1


def test_a_preflight_is_never_answered_with_permission(control):
    server, _ = control
    port = server.port
    code, _ = request(port, "OPTIONS", "/tpose", {
        "Host": f"127.0.0.1:{port}", "Origin": EVIL, "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "content-type"})
    assert code in (403, 405)


def test_tokens_differ_per_session():
    a, b = ControlServer(FakeSession()), ControlServer(FakeSession())
    try:
        assert a.token != b.token and len(a.token) >= 20
    finally:
        a.close()
        b.close()


# ---------------------------------------------------------------------------- the WebSocket
def ws_handshake(port, host, origin=None):
    """The status code of a WebSocket opening handshake with this Host and Origin."""
    lines = ["GET / HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        head = b""
        while b"\r\n" not in head:
            chunk = s.recv(4096)
            if not chunk:
                break
            head += chunk
    return int(head.split(b" ", 2)[1])


@pytest.fixture
def sink():
    s = WebSocketSink(["hips", "spine"])
    try:
        yield s
    finally:
        s.close()


def test_websocket_refuses_foreign_and_null_origins(sink):
    here = f"127.0.0.1:{sink.port}"
    for origin in (EVIL, "null", f"http://127.0.0.1:{sink.port + 1}", "file://"):
        assert ws_handshake(sink.port, here, origin) == 403, origin


def test_websocket_refuses_a_foreign_host(sink):
    for host in (f"evil.example:{sink.port}", "evil.example", f"127.0.0.1:{sink.port + 1}"):
        assert ws_handshake(sink.port, host) == 403, host


def test_websocket_accepts_no_origin_and_the_viewer_page(sink):
    from websockets.sync.client import connect

    assert ws_handshake(sink.port, f"localhost:{sink.port}") == 101
    viewer = "http://127.0.0.1:45679"
    assert ws_handshake(sink.port, f"127.0.0.1:{sink.port}", viewer) == 403
    sink.origins.add(viewer)
    q = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    sink.send(1.5, q)  # the last frame goes to a viewer as it connects
    with connect(sink.url, origin=viewer, open_timeout=10) as ws:
        msg = json.loads(ws.recv(timeout=10))
    assert msg["t"] == 1.5 and msg["bones"]["spine"] == [0.0, 0.0, 1.0, 0.0]  # x y z w


# ---------------------------------------------------------------------------- the viewer page
def test_viewer_page_refuses_foreign_origins(tmp_path):
    from imurig.viewer.server import Site, ViewerServer

    three = tmp_path / "three"
    (three / "build").mkdir(parents=True)
    (three / "examples" / "jsm").mkdir(parents=True)
    with ViewerServer(Site(three)) as server:
        here = {"Host": f"127.0.0.1:{server.port}"}
        assert request(server.port, "GET", "/config.json", here)[0] == 200
        assert request(server.port, "GET", "/config.json", {**here, "Origin": EVIL})[0] == 403
        assert request(server.port, "GET", "/config.json", {**here, "Origin": "null"})[0] == 403
        own = {**here, "Origin": f"http://127.0.0.1:{server.port}"}
        assert request(server.port, "GET", "/config.json", own)[0] == 200


# ------------------------------------------------------------------------------ the helpers
def test_host_and_origin_rules():
    assert host_ok(["LOCALHOST:80"], 80) and host_ok(["[::1]:9"], 9)
    assert not host_ok([], 80) and not host_ok(["127.0.0.1:80", "127.0.0.1:80"], 80)
    assert not host_ok(["127.0.0.1"], 80)  # no port: not this server
    assert origin_ok([], set()) and not origin_ok(["null"], {"null"})
    assert not origin_ok(["http://a", "http://a"], {"http://a"})


def test_port_values():
    from imurig.errors import ImuRigError

    assert check_port(0, "--x") == 0 and check_port(65535, "--x") == 65535
    for bad in (-1, 65536, 99999, True, 1.5):
        with pytest.raises(ImuRigError, match="--x"):
            check_port(bad, "--x")


def test_a_port_in_use_is_an_imurig_error():
    from imurig.errors import ImuRigError

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ImuRigError, match=f"127.0.0.1:{port}.*--control-port"):
            ControlServer(FakeSession(), port)
        with pytest.raises(ImuRigError, match=f"127.0.0.1:{port}.*--ws-port"):
            WebSocketSink(["hips"], port=port)
