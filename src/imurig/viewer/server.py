"""The viewer's HTTP server: standard library only, 127.0.0.1, a free port.

It sends exactly four kinds of thing and answers 404 to everything else:

* the page's own files (:data:`PAGE_FILES`, from this package's folder), ``/`` being the page;
* ``/config.json``, the scene description built in memory (:mod:`imurig.viewer.scene`);
* each file named on the command line (or made in memory for it) under an opaque URL
  ``/f/<random token>``: the URL carries no part of a path, so nothing else can be asked for;
* three.js under ``/three/``: the ``.js`` files of the bundle folder (:data:`THREE_DIR`, built
  from ``package.json`` by ``npm run build`` and shipped in the wheel), one plain name each (no
  ``..``, no sub-folder, no hidden or encoded name), the resolved real path required to stay in
  that folder (a symlink pointing out is refused) and to be a regular file.

No directory is ever listed. Requests whose ``Host`` is not this server's own loopback address,
or whose ``Origin`` is another site's, are refused (a web page elsewhere cannot reach the user's
files through DNS rebinding). Connections are served by :class:`imurig.loopback.
LoopbackHTTPServer`: a bounded pool with socket timeouts, so slow clients cannot exhaust it.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

from ..errors import ImuRigError
from ..loopback import GuardedHandler, LoopbackHTTPServer, loopback_origins

PAGE_DIR = Path(__file__).resolve().parent
PAGE_FILES = {"/": "index.html", "/index.html": "index.html", "/viewer.js": "viewer.js",
              "/viewer.css": "viewer.css"}
THREE_PREFIX = "/three/"
THREE_DIR = PAGE_DIR / "three"   # three.js and the addons the page imports, one built module
THREE_BUNDLE = "three.js"
FILE_PREFIX = "/f/"
CONFIG_PATH = "/config.json"
_SEGMENT = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".json": "application/json",
          ".glb": "model/gltf-binary", ".vrm": "model/gltf-binary",
          ".gltf": "model/gltf+json", ".bvh": "text/plain; charset=utf-8",
          ".csv": "text/csv; charset=utf-8"}
_IMPORTMAP = re.compile(r'<script type="importmap">(.*?)</script>', re.S)


def find_three(folder: str | os.PathLike | None = None) -> Path:
    """The folder of the viewer's three.js bundle: ``folder`` if given, else the one in this
    package. Raises :class:`ImuRigError` (exit code 2) saying how to get it when it is missing
    (an install that lost its package data, or a checkout whose bundle was deleted)."""
    where = Path(folder) if folder else THREE_DIR
    if (where / THREE_BUNDLE).is_file():
        return where.resolve()
    raise ImuRigError(f"the viewer's three.js bundle is missing: no {THREE_BUNDLE} in {where}",
                      expected=f"{THREE_DIR / THREE_BUNDLE} (built from package.json)",
                      fix="reinstall imurig (pip install --force-reinstall imurig); in a "
                          "source checkout run `npm install && npm run build`")


@dataclass(frozen=True)
class Resource:
    """Something the server may send: a file on disk (``path``) or bytes in memory."""

    content_type: str
    path: str | None = None
    data: bytes | None = None


def content_type(name: str) -> str:
    return _TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


class Site:
    """The URL space: every path the server answers, and nothing else.

    ``three_root`` is the three.js bundle's folder. :meth:`resolve` is the one place where
    a requested path becomes something to send; it returns ``None`` (404) for everything that is
    not the page, the config, an allowed file's token or a three.js module.
    """

    def __init__(self, three_root: str | os.PathLike, page_dir: str | os.PathLike = PAGE_DIR):
        self.three_root = os.path.realpath(three_root)
        self.page_dir = os.path.realpath(page_dir)
        self._files: dict[str, Resource] = {}
        self._config = b"{}"
        self.connect: list[str] = []  # extra connect-src origins (the live WebSocket)

    # -- what is allowed ---------------------------------------------------------------------
    def add_file(self, path: str | os.PathLike) -> str:
        """Allow one file (resolved now, symlinks followed); returns its opaque URL."""
        real = os.path.realpath(path)
        if not os.path.isfile(real):
            raise ImuRigError("not a file", file=path, fix="check the path")
        return self._add(Resource(content_type(real), path=real))

    def add_bytes(self, data: bytes, name: str) -> str:
        """Allow content made in memory (e.g. a GLB built from a CSV); returns its URL."""
        return self._add(Resource(content_type(name), data=bytes(data)))

    def _add(self, res: Resource) -> str:
        token = secrets.token_urlsafe(18)
        self._files[token] = res
        return FILE_PREFIX + token

    def set_config(self, config: dict) -> None:
        self._config = json.dumps(config, separators=(",", ":"), allow_nan=False).encode()

    def allowed_paths(self) -> set[str]:
        """Real paths of every file on disk the server may open (for tests and audits)."""
        return {r.path for r in self._files.values() if r.path} | \
            {os.path.join(self.page_dir, n) for n in set(PAGE_FILES.values())}

    # -- the one resolver --------------------------------------------------------------------
    def resolve(self, raw_path: str) -> Resource | None:
        """What to send for the request target ``raw_path``, or None for 404."""
        path = raw_path.split("?", 1)[0].split("#", 1)[0]
        if not path.startswith("/") or "\\" in path or "\x00" in path:
            return None
        if "%" in path:
            try:
                path = unquote(path, errors="strict")
            except UnicodeDecodeError:
                return None
            if "%" in path or "\\" in path or "\x00" in path:
                return None  # double encoding or encoded separators: never legitimate here
        if path in PAGE_FILES:
            return Resource(content_type(PAGE_FILES[path]),
                            path=os.path.join(self.page_dir, PAGE_FILES[path]))
        if path == CONFIG_PATH:
            return Resource(_TYPES[".json"], data=self._config)
        if path.startswith(FILE_PREFIX):
            return self._files.get(path[len(FILE_PREFIX):])
        if path.startswith(THREE_PREFIX):
            return self._three(path[len(THREE_PREFIX):])
        return None

    def _three(self, name: str) -> Resource | None:
        if not name.endswith(".js") or not _SEGMENT.match(name):
            return None  # one plain name: no sub-folder, no "..", nothing hidden
        real = os.path.realpath(os.path.join(self.three_root, name))
        if os.path.dirname(real) != self.three_root or not os.path.isfile(real):
            return None
        return Resource(_TYPES[".js"], path=real)

    # -- page headers ------------------------------------------------------------------------
    def csp(self) -> str:
        """Content-Security-Policy of the page: scripts from this server and the page's own
        import map (by hash) only, data only from this server and the loaders' blob URLs."""
        html = (Path(self.page_dir) / "index.html").read_text(encoding="utf-8")
        hashes = " ".join(
            "'sha256-" + base64.b64encode(hashlib.sha256(m.encode()).digest()).decode() + "'"
            for m in _IMPORTMAP.findall(html))
        return ("default-src 'none'; script-src 'self' " + hashes + "; style-src 'self'; "
                "img-src 'self' blob: data:; connect-src 'self' blob: data: "
                + " ".join(self.connect) + "; "
                "worker-src 'self' blob:; base-uri 'none'; form-action 'none'; "
                "frame-ancestors 'none'")


class _Handler(GuardedHandler):
    server_version = "imurig-viewer"
    sys_version = ""
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):  # noqa: A002 - quiet unless asked
        if getattr(self.server, "verbose", False):
            super().log_message(format, *args)

    def _send(self, code: int, body: bytes, ctype: str = "text/plain; charset=utf-8",
              head: bool = False, extra: dict | None = None) -> None:
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Cross-Origin-Resource-Policy", "same-origin")
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def _serve(self, head: bool) -> None:
        if not self.origin_allowed():
            self._send(403, b"forbidden\n", head=head)
            return
        site: Site = self.server.site
        res = site.resolve(self.path)
        if res is None:
            self._send(404, b"not found\n", head=head)
            return
        if res.data is not None:
            body = res.data
        else:
            try:
                with open(res.path, "rb") as f:
                    body = f.read()
            except OSError:
                self._send(404, b"not found\n", head=head)
                return
        extra = {"Content-Security-Policy": site.csp()} if res.content_type.startswith(
            "text/html") else None
        self._send(200, body, res.content_type, head=head, extra=extra)

    def do_GET(self):  # noqa: N802
        self._serve(head=False)

    def do_HEAD(self):  # noqa: N802
        self._serve(head=True)

    def _refuse(self):
        self.close_connection = True  # an unread body must not be taken for the next request
        self._send(405, b"method not allowed\n", extra={"Allow": "GET, HEAD"})

    do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse  # noqa: N815


class ViewerServer:
    """The page's server on ``127.0.0.1:port`` (0 = a free port), in a background thread.

    Use as a context manager or call :meth:`start` / :meth:`close`; :attr:`url` is the page.
    A port that is not one, or cannot be listened on, is an ImuRigError naming ``flag``.
    """

    def __init__(self, site: Site, port: int = 0, verbose: bool = False, flag: str = "--port"):
        self.site = site
        self.httpd = LoopbackHTTPServer(port, _Handler, flag)
        self.httpd.origins = loopback_origins(self.httpd.server_address[1])
        self.httpd.site = site
        self.httpd.verbose = verbose
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def start(self) -> ViewerServer:
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="imurig-viewer",
                                        daemon=True)
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        self.httpd.serve_forever()

    def close(self) -> None:
        if self._thread is not None:
            self.httpd.shutdown()
            self._thread.join(timeout=5)
            self._thread = None
        self.httpd.server_close()

    def __enter__(self) -> ViewerServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()
