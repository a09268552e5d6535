"""A tiny HTTP control endpoint of a live session on 127.0.0.1: ``POST /tpose`` captures the
T-pose at the next sample, ``POST /squat`` the squat of the two-pose heading procedure
(``--squat``), ``POST /reset`` resets its heading offsets at a repeated T-pose; ``GET /status``
returns the status line. A request the session cannot take (a squat before the T-pose, a
session without ``--squat``) is answered 409 with the reason. Nothing else is served."""

from __future__ import annotations

import http.server
import threading


class ControlServer:
    """Serve ``session``'s controls on ``127.0.0.1:port`` (0 = a free port) in a thread."""

    def __init__(self, session, port: int = 0):
        owner = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):  # quiet: the status line is the session's voice
                pass

            def _reply(self, code: int, text: str) -> None:
                body = text.encode()
                self.send_response(code)
                self.send_header("Content-Type", "text/plain; charset=utf-8")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_POST(self):  # noqa: N802
                s = owner.session
                if self.path == "/tpose":
                    s.request_tpose()
                    why, done = None, "T-pose will be taken at the next sample"
                elif self.path == "/squat":
                    why, done = s.request_squat(), "squat will be taken at the next sample"
                elif self.path == "/reset":
                    why, done = s.request_reset(), "heading reset at the next sample"
                else:
                    return self._reply(404, "not found\n")
                owner.requests += 1
                return self._reply(409, why + "\n") if why else self._reply(202, done + "\n")

            def do_GET(self):  # noqa: N802
                if self.path != "/status":
                    return self._reply(404, "not found\n")
                return self._reply(200, owner.session.status() + "\n")

        self.session = session
        self.requests = 0
        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", port), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
