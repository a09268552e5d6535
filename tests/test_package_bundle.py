"""The three.js bundle the package ships is what `npm run build` makes from package-lock.json:
rebuilt here from node_modules and compared byte for byte, and of the locked three version."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from imurig.viewer.server import THREE_BUNDLE, THREE_DIR

REPO = Path(__file__).resolve().parents[1]
NODE_MODULES = REPO / "node_modules"


def locked_version(name: str) -> str:
    lock = json.loads((REPO / "package-lock.json").read_text())
    return lock["packages"][f"node_modules/{name}"]["version"]


def need_build_tools():
    if not (REPO / "package.json").is_file():
        pytest.skip("not a source checkout (no package.json)")
    if shutil.which("node") is None:
        pytest.skip("node not found (the bundle is built with esbuild under Node)")
    for mod in ("esbuild", "three"):
        if not (NODE_MODULES / mod / "package.json").is_file():
            pytest.skip(f"node_modules/{mod} missing (run `npm install`; CI: .ci/install.d)")


def test_the_checked_in_bundle_is_the_build_of_package_lock(tmp_path):
    need_build_tools()
    for mod in ("esbuild", "three"):  # node_modules is what the lock says
        installed = json.loads((NODE_MODULES / mod / "package.json").read_text())["version"]
        assert installed == locked_version(mod), f"run `npm ci`: {mod} {installed}"
    script = json.loads((REPO / "package.json").read_text())["scripts"]["build"]
    assert script == "node web/build.mjs"  # `npm run build` is this build
    r = subprocess.run(["node", str(REPO / "web" / "build.mjs"), str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    for name in (THREE_BUNDLE, "LICENSE"):
        assert (tmp_path / name).read_bytes() == (THREE_DIR / name).read_bytes(), \
            f"{name} differs from its build: run `npm run build` and commit the result"


def test_the_bundle_is_the_locked_three_with_the_addons_the_page_imports():
    text = (THREE_DIR / THREE_BUNDLE).read_text(encoding="utf-8")
    banner = text.split("\n", 1)[0]
    assert f"three.js {locked_version('three')} " in banner
    assert "@license" in text and "Three.js Authors" in text  # its licence notice is kept
    # every module the page imports goes to the bundle through the import map, and the
    # bundle exports each name the page takes from it
    html = (THREE_DIR.parent / "index.html").read_text(encoding="utf-8")
    imports = json.loads(re.search(r'<script type="importmap">(.*?)</script>', html,
                                   re.S).group(1))["imports"]
    js = (THREE_DIR.parent / "viewer.js").read_text(encoding="utf-8")
    used = re.findall(r"^import\s+(.+?)\s+from\s+'([^']+)';", js, re.M)
    assert used
    exports = set(re.findall(r"(?:\w+ as )?(\w+)(?=[,}])", text[text.rindex("export{"):]))
    for names, spec in used:
        assert imports.get(spec) == "/three/" + THREE_BUNDLE, spec
        for name in re.findall(r"\{\s*([^}]*)\}", names):
            for n in name.split(","):
                assert n.strip() in exports, (n, spec)
