"""imurig's local servers (the viewer page, the live control port, the live WebSocket): who may
talk to them, and an HTTP server that a crowd of slow or idle clients cannot exhaust.

They listen on 127.0.0.1 only, but a web page the user visits can still reach loopback: by a
simple cross-origin request (``text/plain`` POST, no preflight) or by DNS rebinding (a name of
the attacker's that resolves to 127.0.0.1, so the browser sends that name as ``Host``). Hence
two checks on every request:

* ``Host`` must be a loopback name with the server's own port (:func:`host_ok`);
* ``Origin``, when the browser sends one, must be one of the server's allowed origins (the
  viewer page's own), never a foreign one and never ``null`` (:func:`origin_ok`).

:class:`LoopbackHTTPServer` parks connections that have sent nothing yet in one selector
thread (an idle socket costs no thread), hands a connection to a small fixed pool of worker
threads only once its request starts arriving, gives a request a deadline to arrive whole and
caps the number of open connections (the longest-idle one is dropped first).
"""

from __future__ import annotations

import collections
import http.server
import io
import queue
import selectors
import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from .errors import ImuRigError

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")


def check_port(port, flag: str) -> int:
    """``port`` as a TCP port number (0 = a free one), or an ImuRigError naming ``flag``."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ImuRigError(f"{flag} {port}: not a TCP port", expected="a port from 1 to 65535 "
                          "(0 or leaving it out: a free one)",
                          fix=f"write e.g. {flag} 8765, or leave {flag} out")
    return port


def listen_error(port: int, flag: str, exc: OSError) -> ImuRigError:
    """The error for a port that cannot be listened on (in use, privileged)."""
    return ImuRigError(f"cannot listen on 127.0.0.1:{port} ({flag}): {exc.strerror or exc}",
                       fix=f"choose another {flag} (another program uses this one?), or leave "
                           f"{flag} out for a free one")


def loopback_origins(port: int) -> set[str]:
    """The origins of a page served by imurig on ``port``, under each loopback name."""
    return {f"http://{name}:{port}" for name in LOOPBACK_NAMES}


def host_ok(values: list[str], port: int) -> bool:
    """Exactly one ``Host`` header, a loopback name with ``port`` (case-insensitive)."""
    return len(values) == 1 and values[0].strip().lower() in {
        f"{name}:{port}" for name in LOOPBACK_NAMES}


def origin_ok(values: list[str], allowed) -> bool:
    """No ``Origin`` header (a non-browser client), or exactly one, in ``allowed``. ``null``
    (sandboxed frames, ``file:`` pages, some redirects) is never allowed."""
    if not values:
        return True
    return len(values) == 1 and values[0].strip().lower() != "null" and \
        values[0].strip().lower() in {a.lower() for a in allowed}


class _DeadlineReader(io.RawIOBase):
    """The request's socket read unbuffered (nothing of a next request is consumed) with one
    deadline for the whole request: a client trickling a byte at a time cannot hold a worker
    longer than ``seconds``."""

    def __init__(self, sock: socket.socket, seconds: float):
        self.sock, self.end = sock, time.monotonic() + seconds

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        left = self.end - time.monotonic()
        if left <= 0:
            raise TimeoutError("request not received in time")
        self.sock.settimeout(left)
        return self.sock.recv_into(buf)


class GuardedHandler(http.server.BaseHTTPRequestHandler):
    """A request handler for :class:`LoopbackHTTPServer`: one request per hand-over (a kept-alive
    connection goes back to the server's selector, not to a waiting thread), read under the
    request deadline, written under the socket timeout; :meth:`origin_allowed` is the check."""

    timeout = 10.0  # socket timeout of the reply's writes

    def setup(self):
        super().setup()
        self.rfile = _DeadlineReader(self.connection, self.server.request_seconds)

    def handle(self):
        self.close_connection = True
        try:
            self.handle_one_request()
        except OSError:  # TimeoutError included: a slow or vanished client
            self.close_connection = True

    def parse_request(self) -> bool:
        ok = super().parse_request()
        self.connection.settimeout(self.timeout)  # the reply: the deadline was for reading
        return ok

    def reply_text(self, code: int, text: str) -> None:
        """A plain-text reply, never cached (a status or a refusal is of this moment)."""
        body = text.encode()
        self.send_response(code)
        self.send_header("Content-Type", "text/plain; charset=utf-8")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def origin_allowed(self) -> bool:
        """Host is this server's loopback address; Origin absent or one the server allows."""
        return host_ok(self.headers.get_all("Host") or [], self.server.server_address[1]) and \
            origin_ok(self.headers.get_all("Origin") or [], self.server.origins)


class LoopbackHTTPServer(http.server.HTTPServer):
    """An HTTP server on 127.0.0.1 with a bounded pool: ``workers`` handler threads, at most
    ``max_connections`` open connections, a connection silent for ``idle_seconds`` closed, a
    request given ``request_seconds`` to arrive whole. ``origins``: the Origins accepted
    besides none (mutable: a page served later adds its own)."""

    request_queue_size = 128  # the kernel's accept backlog while the selector thread is busy
    allow_reuse_address = False  # a port in use is an error, not shared

    def __init__(self, port: int, handler, flag: str, *, workers: int = 8,
                 max_connections: int = 64, idle_seconds: float = 5.0,
                 request_seconds: float = 10.0, origins=(), host: str = "127.0.0.1"):
        check_port(port, flag)
        self.host = host  # another interface only for a device's push (live/phone.py)
        self.origins = set(origins)
        self.max_connections = max_connections
        self.idle_seconds = idle_seconds
        self.request_seconds = request_seconds
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix="imurig-http")
        self._busy = 0  # connections in the pool's hands (the selector thread's count)
        self._back: queue.SimpleQueue = queue.SimpleQueue()  # kept-alive, or finished (None)
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stop = threading.Event()
        self._stopped = threading.Event()
        self._stopped.set()
        try:
            super().__init__((host, port), handler)
        except OSError as e:  # the base class has closed everything above
            raise listen_error(port, flag, e) from None

    def server_bind(self):  # no getfqdn(): it can stall on a machine without DNS
        self.socket.bind(self.server_address)
        self.server_address = self.socket.getsockname()
        self.server_name, self.server_port = self.host, self.server_address[1]

    def serve_forever(self, poll_interval: float = 0.25) -> None:
        """The selector thread: accepts, parks silent connections, hands readable ones to the
        pool, takes kept-alive ones back, closes the idle."""
        self._stop.clear()
        self._stopped.clear()
        sel = selectors.DefaultSelector()
        sel.register(self.socket, selectors.EVENT_READ, "accept")
        sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        parked: collections.OrderedDict = collections.OrderedDict()  # sock -> (addr, since)
        try:
            while not self._stop.is_set():
                for key, _ in sel.select(poll_interval):
                    if key.data == "accept":
                        self._accept(sel, parked)
                    elif key.data == "wake":
                        self._take_back(sel, parked)
                    else:
                        sel.unregister(key.fileobj)
                        addr, _ = parked.pop(key.fileobj)
                        self._busy += 1
                        self._pool.submit(self._serve, key.fileobj, addr)
                now = time.monotonic()
                while parked and now - next(iter(parked.values()))[1] > self.idle_seconds:
                    self._drop(sel, parked, next(iter(parked)))
        finally:
            for sock in list(parked):
                self._drop(sel, parked, sock)
            sel.close()
            self._stopped.set()

    def _park(self, sel, parked, sock, addr) -> None:
        parked[sock] = (addr, time.monotonic())
        sel.register(sock, selectors.EVENT_READ, addr)

    def _accept(self, sel, parked) -> None:
        try:
            sock, addr = self.socket.accept()
        except OSError:
            return
        if parked and len(parked) + self._busy >= self.max_connections:
            self._drop(sel, parked, next(iter(parked)))  # the longest idle makes room
        if len(parked) + self._busy >= self.max_connections:
            self.shutdown_request(sock)  # every slot is working on a request
            return
        sock.setblocking(True)
        self._park(sel, parked, sock, addr)

    def _take_back(self, sel, parked) -> None:
        try:
            while self._wake_r.recv(4096):
                pass
        except BlockingIOError:
            pass
        while not self._back.empty():
            item = self._back.get()
            self._busy -= 1
            if item is not None:
                if self._stop.is_set():
                    self.shutdown_request(item[0])
                else:
                    self._park(sel, parked, *item)

    def _drop(self, sel, parked, sock) -> None:
        sel.unregister(sock)
        del parked[sock]
        self.shutdown_request(sock)

    def _serve(self, sock, addr) -> None:
        """A worker: one request, then the connection goes back to the selector or is closed."""
        keep = False
        try:
            keep = not self.RequestHandlerClass(sock, addr, self).close_connection
        except Exception:  # a handler's failure ends its connection, never the server
            pass
        if not keep:
            self.shutdown_request(sock)
        self._back.put((sock, addr) if keep else None)
        try:
            self._wake_w.send(b"\0")
        except OSError:
            pass

    def shutdown(self) -> None:
        self._stop.set()
        self._stopped.wait(5)

    def server_close(self) -> None:
        super().server_close()
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._wake_r.close()
        self._wake_w.close()
