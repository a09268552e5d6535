"""The viewer's server under a crowd of slow clients: a bounded number of threads, idle and
trickling connections closed by its timeouts, and a normal client still served."""

import select
import socket
import threading
import time
import urllib.request

import pytest

from imurig.viewer.server import Site, ViewerServer

IDLE = 300  # connect and send nothing
TRICKLE = 20  # send half a request, then nothing
WORKERS = 8  # LoopbackHTTPServer's default pool


@pytest.fixture
def server(tmp_path):
    three = tmp_path / "three"
    (three / "build").mkdir(parents=True)
    (three / "examples" / "jsm").mkdir(parents=True)
    with ViewerServer(Site(three)) as s:
        s.httpd.idle_seconds = 1.0  # shorter than the defaults, for a quicker test
        s.httpd.request_seconds = 2.0
        yield s


def server_threads() -> int:
    return threading.active_count()  # the whole process: nothing else here starts threads


def closed_by_server(sock: socket.socket, deadline: float) -> bool:
    """True once the server has closed its end (EOF or reset) before ``deadline``."""
    while time.monotonic() < deadline:
        r, _, _ = select.select([sock], [], [], 0.5)
        if r:
            try:
                if sock.recv(65536) == b"":
                    return True
            except OSError:
                return True
    return False


def test_slow_clients_cannot_exhaust_the_viewer(server):
    before = server_threads()
    crowd = []
    try:
        for _ in range(IDLE):
            crowd.append(socket.create_connection(("127.0.0.1", server.port), timeout=30))
        half = f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n".encode()
        for _ in range(TRICKLE):
            s = socket.create_connection(("127.0.0.1", server.port), timeout=30)
            s.sendall(half)
            crowd.append(s)
        # the server's threads: the selector thread and at most the pool, however many wait
        peak = server_threads()
        for _ in range(20):
            time.sleep(0.1)
            peak = max(peak, server_threads())
        assert peak <= before + WORKERS
        # a normal client still gets the page (generous deadline: a loaded 2-core machine)
        page = urllib.request.urlopen(server.url, timeout=60).read().decode()
        assert 'type="importmap"' in page
        # every slow connection is closed by the server's timeouts, none stays open forever
        deadline = time.monotonic() + 120
        assert all(closed_by_server(s, deadline) for s in crowd)
        assert server_threads() <= before + WORKERS
    finally:
        for s in crowd:
            s.close()
    assert urllib.request.urlopen(server.url + "config.json", timeout=60).read() == b"{}"


def test_keep_alive_connections_hold_no_thread(server):
    """A browser keeps connections open between requests; each goes back to the selector."""
    import http.client

    server.httpd.idle_seconds = 60.0  # kept alive through the whole test
    conns = [http.client.HTTPConnection("127.0.0.1", server.port, timeout=60)
             for _ in range(3 * WORKERS)]
    try:
        for c in conns:  # more kept-alive connections than workers, each used twice
            c.request("GET", "/config.json")
            assert c.getresponse().read() == b"{}"
        for c in conns:
            c.request("GET", "/config.json")
            assert c.getresponse().read() == b"{}"
    finally:
        for c in conns:
            c.close()
