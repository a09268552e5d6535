"""The viewer's server sends only its page, three.js and the files it was given: path traversal
(plain, encoded, absolute, through symlinks, directories) gets 404 and opens no other file."""

from __future__ import annotations

import http.client
import os
from pathlib import Path

import pytest

from imurig.errors import ImuRigError
from imurig.viewer import server as S

SECRET = b"TOP-SECRET-CONTENT"


@pytest.fixture()
def tree(tmp_path):
    """A fake three.js bundle folder, files to allow, and secrets beside and outside them."""
    three = tmp_path / "three"
    (three / "build").mkdir(parents=True)
    (three / "three.js").write_text("export const REVISION = 'x';\n")
    (three / "build" / "three.module.js").write_bytes(SECRET)  # in a sub-folder: never served
    (three / "LICENSE").write_bytes(SECRET)                     # not .js
    (three / ".hidden.js").write_bytes(SECRET)                  # hidden name
    (tmp_path / "secret.js").write_bytes(SECRET)                # outside everything
    (tmp_path / "secret.txt").write_bytes(SECRET)
    os.symlink(tmp_path / "secret.js", three / "evil.js")       # symlink escaping
    os.symlink(three / "three.js", three / "alias.js")          # symlink staying inside
    os.symlink(tmp_path, three / "up")                          # directory symlink out
    data = tmp_path / "data"
    data.mkdir()
    (data / "char.glb").write_bytes(b"glTF-allowed")
    (data / "neighbour.glb").write_bytes(SECRET)                # same folder, not named
    site = S.Site(three)
    url = site.add_file(data / "char.glb")
    site.set_config({"models": []})
    return tmp_path, site, url


def traversal_paths(root: Path, url: str) -> list[str]:
    token = url.rsplit("/", 1)[1]
    a = str(root / "secret.txt")
    return [
        "/../secret.txt",
        "/three/../../secret.txt",
        "/three/build/../../../secret.js",
        "/three/build/%2e%2e/%2e%2e/%2e%2e/secret.js",
        "/three/build/%2E%2E/%2E%2E/%2E%2E/secret.js",
        "/three/build/..%2f..%2f..%2fsecret.js",
        "/three/build/%252e%252e/%252e%252e/%252e%252e/secret.js",
        "/three/build/..\\..\\..\\secret.js",
        "/three/three.js%00.png",
        "/three/evil.js",
        "/three/up/secret.js",
        "/three/.hidden.js",
        "/three/build/three.module.js",
        "/three/LICENSE",
        "/three/..%2fsecret.js",
        "/three/%2e%2e/secret.js",
        "/three/../secret.js",
        "/three/build/",
        "/three/build",
        "/three/",
        "/three",
        "/three//three.js",
        "/f/",
        "/f",
        f"/f/{token}/../neighbour.glb",
        f"/f/{token}/",
        f"/f/{token}%2f..%2fneighbour.glb",
        "/f/../data/neighbour.glb",
        "/f/neighbour.glb",
        "/data/neighbour.glb",
        "//" + a.lstrip("/"),
        a,
        "/" + str(root / "data" / "char.glb").lstrip("/"),
        "/%2F" + a.lstrip("/"),
        "/viewer.js/../../secret.txt",
        "/index.html/",
        "/" + "a" * 5000,
        "/%ff%fe",
        "*",
        "http://127.0.0.1/../secret.txt",
    ]


def test_resolve_refuses_everything_outside(tree):
    root, site, url = tree
    for p in traversal_paths(root, url):
        assert site.resolve(p) is None, p


def test_resolve_allows_exactly_the_page_the_files_and_three(tree):
    root, site, url = tree
    assert Path(site.resolve(url).path).read_bytes() == b"glTF-allowed"
    assert site.resolve(url + "?v=1").path == site.resolve(url).path
    mod = site.resolve("/three/three.js")
    assert mod.path.endswith("three.js") and mod.content_type.startswith("text/javascript")
    # a symlink that stays inside three's folder is fine (it resolves to an allowed file)
    assert site.resolve("/three/alias.js").path == mod.path
    for page in ("/", "/index.html", "/viewer.js", "/viewer.css"):
        assert Path(site.resolve(page).path).is_file(), page
    assert site.resolve("/config.json").data == b'{"models":[]}'
    # tokens are unguessable and different per file
    other = site.add_file(root / "data" / "char.glb")
    assert other != url and len(url.rsplit("/", 1)[1]) >= 20


def _request(port, path, host=None, method="GET"):
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    c.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    c.putheader("Host", host or f"127.0.0.1:{port}")
    c.endheaders()
    r = c.getresponse()
    body = r.read()
    c.close()
    return r.status, body, r


def test_http_traversal_gets_404_and_no_other_file_is_opened(tree, monkeypatch):
    root, site, url = tree
    opened = []
    real_open = open

    def spy(path, *args, **kwargs):
        opened.append(os.path.realpath(path))
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(S, "open", spy, raising=False)
    with S.ViewerServer(site) as srv:
        for p in traversal_paths(root, url):
            status, body, _ = _request(srv.port, p)
            assert status == 404, (p, status)
            assert SECRET not in body and b"neighbour" not in body, p
        status, body, r = _request(srv.port, url)
        assert status == 200 and body == b"glTF-allowed"
        assert r.getheader("Content-Type") == "model/gltf-binary"
        assert r.getheader("X-Content-Type-Options") == "nosniff"
        status, body, r = _request(srv.port, "/")
        assert status == 200 and b"importmap" in body
        csp = r.getheader("Content-Security-Policy")
        assert "default-src 'none'" in csp and "'unsafe-inline'" not in csp
        assert _request(srv.port, "/three/three.js")[0] == 200
        assert _request(srv.port, "/three/three.js", method="HEAD")[0] == 200
    three = os.path.realpath(root / "three")
    allowed = site.allowed_paths()
    for p in opened:
        assert p in allowed or os.path.dirname(p) == three, p
    assert not any("secret" in p or "neighbour" in p or ".hidden" in p for p in opened)
    assert any(p.endswith("char.glb") for p in opened)


def test_other_hosts_and_methods_are_refused(tree):
    _, site, url = tree
    with S.ViewerServer(site) as srv:
        assert srv.httpd.server_address[0] == "127.0.0.1"
        # DNS rebinding: a page elsewhere naming this port under its own host name
        assert _request(srv.port, url, host=f"evil.example:{srv.port}")[0] == 403
        assert _request(srv.port, url, host="127.0.0.1:1")[0] == 403
        assert _request(srv.port, url, host=f"localhost:{srv.port}")[0] == 200
        for m in ("POST", "PUT", "DELETE", "OPTIONS"):
            assert _request(srv.port, url, method=m)[0] == 405


def test_directories_are_never_listed(tree):
    root, site, _ = tree
    with S.ViewerServer(site) as srv:
        for p in ("/three/", "/three/build/", "/f/", "/three/up/"):
            status, body, _ = _request(srv.port, p)
            assert status == 404 and b"three.js" not in body and b"secret" not in body


def test_a_missing_file_or_directory_cannot_be_allowed(tree):
    root, site, _ = tree
    with pytest.raises(ImuRigError):
        site.add_file(root / "data")
    with pytest.raises(ImuRigError):
        site.add_file(root / "nothing.glb")


def test_a_missing_three_bundle_says_how_to_get_it(tmp_path):
    with pytest.raises(ImuRigError) as e:
        S.find_three(tmp_path)
    assert "reinstall" in str(e.value) and "npm run build" in str(e.value)
    assert str(tmp_path) in str(e.value)


def test_the_package_ships_its_three_bundle():
    assert S.find_three() == S.THREE_DIR.resolve()
    assert (S.THREE_DIR / "LICENSE").read_text().startswith("The MIT License")
