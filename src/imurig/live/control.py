"""A tiny HTTP control endpoint of a live session on 127.0.0.1: ``POST /tpose`` captures the
T-pose at the next sample, ``POST /squat`` the squat of the two-pose heading procedure
(``--squat``), ``POST /reset`` resets its heading offsets at a repeated T-pose; ``GET /status``
returns the status line. A request the session cannot take (a squat before the T-pose, a
session without ``--squat``) is answered 409 with the reason. Nothing else is served.

Any web page the user opens can send requests to loopback, so (docs/live.md, "Security"):

* every request needs ``Host`` = a loopback name with this port (DNS rebinding is refused) and
  no ``Origin`` or the live viewer page's own (a page elsewhere is refused), else 403;
* a POST also needs the session's :attr:`ControlServer.token` (header ``X-Imurig-Token`` or
  ``?token=``), or a ``Content-Type: application/json`` body, which a page on another origin
  cannot send without a CORS preflight, and preflights are never answered. Else 403.
"""

from __future__ import annotations

import hmac
import secrets
import threading
from urllib.parse import parse_qs, urlsplit

from ..loopback import GuardedHandler, LoopbackHTTPServer

TOKEN_HEADER = "X-Imurig-Token"
MAX_BODY = 65536  # a control request carries nothing; a larger body is not read


class ControlServer:
    """Serve ``session``'s controls on ``127.0.0.1:port`` (0 = a free port) in a thread.
    ``origins``: the Origins accepted besides none (the live viewer page's; may grow later)."""

    def __init__(self, session, port: int = 0, origins=(), flag: str = "--control-port"):
        owner = self

        class Handler(GuardedHandler):
            def log_message(self, *args):  # quiet: the status line is the session's voice
                pass

            def _refused(self) -> bool:
                if self.origin_allowed():
                    return False
                self.reply_text(403, "forbidden: only 127.0.0.1 (Host 127.0.0.1:"
                            f"{owner.port}) and the live viewer page may use this port\n")
                return True

            def _authorised(self, query: dict) -> bool:
                """The session's token, or a JSON body (cross-origin only with a preflight)."""
                given = self.headers.get(TOKEN_HEADER) or (query.get("token") or [""])[0]
                if given and hmac.compare_digest(given.encode(), owner.token.encode()):
                    return True
                ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
                return ctype == "application/json"

            def do_POST(self):  # noqa: N802
                if self._refused():
                    return None
                url = urlsplit(self.path)
                n = self.headers.get("Content-Length", "0")
                if n.isdigit() and 0 < int(n) <= MAX_BODY:
                    self.rfile.read(int(n))  # read off (its content means nothing here)
                if not self._authorised(parse_qs(url.query)):
                    return self.reply_text(403, f"forbidden: send the token printed at start "
                                       f"(header {TOKEN_HEADER}: TOKEN, or ?token=TOKEN) or a "
                                       "Content-Type: application/json body\n")
                s = owner.session
                if url.path == "/tpose":
                    s.request_tpose()
                    why, done = None, "T-pose will be taken at the next sample"
                elif url.path == "/squat":
                    why, done = s.request_squat(), "squat will be taken at the next sample"
                elif url.path == "/reset":
                    why, done = s.request_reset(), "heading reset at the next sample"
                else:
                    return self.reply_text(404, "not found\n")
                owner.requests += 1
                return self.reply_text(409, why + "\n") if why else \
                    self.reply_text(202, done + "\n")

            def do_GET(self):  # noqa: N802
                if self._refused():
                    return None
                if urlsplit(self.path).path != "/status":
                    return self.reply_text(404, "not found\n")
                return self.reply_text(200, owner.session.status() + "\n")

            def _refuse(self):  # OPTIONS (a CORS preflight) and the rest: never allowed
                self.reply_text(405, "method not allowed\n")

            do_OPTIONS = do_PUT = do_DELETE = do_PATCH = _refuse  # noqa: N815

        self.session = session
        self.requests = 0
        self.token = secrets.token_urlsafe(16)
        self.httpd = LoopbackHTTPServer(port, Handler, flag, workers=2, max_connections=16,
                                        origins=origins)
        self.port = self.httpd.server_address[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, name="imurig-control",
                                       daemon=True)
        self.thread.start()

    @property
    def origins(self) -> set[str]:
        """The Origins accepted besides none; add the live viewer page's once it is served."""
        return self.httpd.origins

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
