"""Files a glTF references stay in its folder: buffer and image URIs that lead outside it
(``..``, percent-encoded ``..``, absolute paths, ``file:`` and other schemes, symlinks out),
devices, FIFOs and files shorter than declared are refused with a FormatError, and the bytes
of a file outside the folder never reach an output, an error or the viewer.

Every case runs in a forked child (memory cap, deadline): before the loader checked its URIs,
``/dev/zero`` ate memory and a FIFO blocked forever."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from imurig.animation import Animation
from imurig.errors import FormatError, ImuRigError
from tests.hostile.gltf_files import CANARY, canary_payload, chain_ibm, layout, write_gltf
from tests.hostile.harness import isolated

MEMORY = 1 << 30
VRMA_EXT = {"extensionsUsed": ["VRMC_vrm_animation"],
            "extensions": {"VRMC_vrm_animation": {"humanoid": {"humanBones": {
                "hips": {"node": 1}}}}}}


def _load_and_write(path: str, out: str, entry: str) -> None:
    """What a user's command does with the rig: read it, then write a GLB from it."""
    if entry == "rig":
        from imurig.rigs import load_rig

        rig = load_rig(path, require_humanoid=False)
        anim = Animation(rig, np.arange(3) / 30.0,
                         np.repeat(rig.rest_local[None], 3, axis=0))
        anim.save(out)
    elif entry == "animation":
        from imurig.io.gltf import read_gltf_animation

        read_gltf_animation(path)
    else:
        from imurig.io.vrma import read_vrma_rig

        read_vrma_rig(path)


def _attack(tmp_path: Path, uri_of, entry: str = "rig", **extra):
    """The chain rig in ``tmp/rig`` with its buffer at ``uri_of(rig folder, canary)``."""
    rig_dir, canary = layout(tmp_path)
    uri = uri_of(rig_dir, canary)
    path = write_gltf(rig_dir / "evil.gltf", uri, **VRMA_EXT, **extra)
    out = tmp_path / "out" / "anim.glb"
    out.parent.mkdir()
    res = isolated(_load_and_write, str(path), str(out), entry, memory=MEMORY, timeout=60)
    leaked = [p for p in out.parent.iterdir() if CANARY in p.read_bytes()]
    return res, leaked


def _symlink_out(rig_dir: Path, canary: Path) -> str:
    os.symlink(canary, rig_dir / "link.bin")
    return "link.bin"


def _dir_symlink_out(rig_dir: Path, canary: Path) -> str:
    os.symlink(canary.parent, rig_dir / "assets")
    return "assets/canary.bin"


URIS = {
    "dotdot": lambda d, c: "../outside/canary.bin",
    "dotdot-inside-first": lambda d, c: "sub/../../outside/canary.bin",
    "percent-encoded": lambda d, c: "%2e%2e/outside/canary.bin",
    "percent-encoded-slash": lambda d, c: "..%2foutside%2fcanary.bin",
    "absolute": lambda d, c: str(c),
    "file-uri": lambda d, c: "file://" + str(c),
    "file-uri-relative": lambda d, c: "file:../outside/canary.bin",
    "backslashes": lambda d, c: "..\\outside\\canary.bin",
    "symlink-out": _symlink_out,
    "dir-symlink-out": _dir_symlink_out,
}


@pytest.mark.parametrize("name", list(URIS))
def test_buffer_uri_outside_the_folder_is_refused(tmp_path, name):
    res, leaked = _attack(tmp_path, URIS[name])
    assert res.kind == "error", res
    assert "folder" in res.detail and "evil.gltf" in res.detail, res.detail
    assert CANARY.decode() not in res.detail
    assert not leaked


@pytest.mark.parametrize("entry", ["rig", "animation", "vrma"])
def test_every_reader_refuses_traversal(tmp_path, entry):
    res, leaked = _attack(tmp_path, URIS["dotdot"], entry)
    assert res.kind == "error" and "folder" in res.detail, res
    assert not leaked


def test_image_uri_outside_the_folder_is_refused(tmp_path):
    def inside(rig_dir, canary):
        (rig_dir / "evil.bin").write_bytes(canary_payload())
        return "evil.bin"

    res, leaked = _attack(tmp_path, inside, images=[{"uri": "../outside/canary.bin"}])
    assert res.kind == "error" and "images[0].uri" in res.detail, res
    assert not leaked


def test_dev_zero_buffer_is_refused_without_reading_it(tmp_path):
    res, _ = _attack(tmp_path, lambda d, c: "/dev/zero")
    assert res.kind == "error", res
    res, _ = _attack(tmp_path / "2", lambda d, c: os.symlink("/dev/zero", d / "z.bin")
                     or "z.bin")
    assert res.kind == "error", res


def test_fifo_buffer_is_refused_without_blocking(tmp_path):
    def fifo(rig_dir, canary):
        os.mkfifo(rig_dir / "pipe.bin")
        return "pipe.bin"

    res, _ = _attack(tmp_path, fifo)
    assert res.kind == "error" and "regular file" in res.detail, res


def test_directory_buffer_is_refused(tmp_path):
    res, _ = _attack(tmp_path, lambda d, c: (d / "dir.bin").mkdir() or "dir.bin")
    assert res.kind == "error" and "regular file" in res.detail, res


def test_other_schemes_are_refused(tmp_path):
    for i, uri in enumerate(["http://example.com/a.bin", "https://x/a.bin", "C:/a.bin",
                             "ftp:a.bin"]):
        res, _ = _attack(tmp_path / str(i), lambda d, c, u=uri: u)
        assert res.kind == "error" and "folder" in res.detail, (uri, res)


def test_file_shorter_than_declared_is_refused_and_longer_is_read_only_as_declared(tmp_path):
    from imurig.io.gltf import read_gltf_rig

    rig_dir, _ = layout(tmp_path)
    (rig_dir / "short.bin").write_bytes(chain_ibm()[:-8])
    with pytest.raises(FormatError, match=r"buffers\[0\]") as e:
        read_gltf_rig(write_gltf(rig_dir / "short.gltf", "short.bin",
                                 byte_length=len(chain_ibm())))
    assert "short.gltf" in str(e.value) and e.value.fix
    # a longer file: only byteLength bytes are used, so what follows never reaches the output
    (rig_dir / "long.bin").write_bytes(chain_ibm() + CANARY)
    path = write_gltf(rig_dir / "long.gltf", "long.bin", byte_length=len(chain_ibm()))
    rig = read_gltf_rig(path)
    out = Animation(rig, np.arange(2) / 30.0, np.repeat(rig.rest_local[None], 2, 0)) \
        .save(tmp_path / "long_anim.glb")
    assert CANARY not in out.read_bytes()


def test_data_uri_shorter_than_declared_is_refused(tmp_path):
    from imurig.io.gltf import read_gltf_rig
    from tests.hostile.gltf_files import data_uri

    path = write_gltf(tmp_path / "d.gltf", data_uri(chain_ibm()[:100]),
                      byte_length=len(chain_ibm()))
    with pytest.raises(FormatError, match=r"buffers\[0\]"):
        read_gltf_rig(path)
    path = write_gltf(tmp_path / "e.gltf", "data:application/octet-stream;base64,@@@",
                      byte_length=len(chain_ibm()))
    with pytest.raises(FormatError, match=r"buffers\[0\]"):
        read_gltf_rig(path)


def test_buffer_inside_the_folder_still_loads(tmp_path):
    """The checks refuse escapes, not ordinary layouts: a .bin beside the .gltf, in a
    sub-folder, with a percent-encoded space, or through a symlink that stays inside."""
    from imurig.io.gltf import read_gltf_rig

    rig_dir, _ = layout(tmp_path)
    (rig_dir / "sub dir").mkdir()
    (rig_dir / "sub dir" / "b.bin").write_bytes(chain_ibm())
    os.symlink(rig_dir / "sub dir" / "b.bin", rig_dir / "alias.bin")
    for uri in ("sub%20dir/b.bin", "./sub dir/b.bin", "alias.bin"):
        rig = read_gltf_rig(write_gltf(rig_dir / "ok.gltf", uri, byte_length=len(chain_ibm())))
        assert rig.n_joints == 4


# --------------------------------------------------------------------------------------------
# the viewer serves nothing outside the rig's folder
# --------------------------------------------------------------------------------------------
def _site(tmp_path: Path):
    from imurig.viewer.server import Site

    three = tmp_path / "three"
    (three / "build").mkdir(parents=True, exist_ok=True)
    (three / "build" / "three.module.js").write_text("export const REVISION = 'x';\n")
    return Site(three)


def _view_csv_with_rig(tmp: str, rig: str) -> str:
    """``imurig view anim.csv --rig RIG``: build the scene, return every byte it serves."""
    from imurig.viewer.scene import SceneOptions, build_scene

    site = _site(Path(tmp))
    build_scene(site, [str(Path(tmp) / "anim.csv")], SceneOptions(rig=rig))
    served = [r.data if r.data is not None else Path(r.path).read_bytes()
              for r in site._files.values()]
    return "".join("1" if CANARY in b else "0" for b in served)


def test_viewer_serves_nothing_outside_the_rig_folder(tmp_path):
    from imurig.io.gltf import read_gltf_rig

    rig_dir, canary = layout(tmp_path)
    (rig_dir / "good.bin").write_bytes(canary_payload()[:len(chain_ibm())] + b"\0" * 32)
    good = write_gltf(rig_dir / "good.gltf", "good.bin", byte_length=len(chain_ibm()))
    rig = read_gltf_rig(good)
    Animation(rig, np.arange(3) / 30.0, np.repeat(rig.rest_local[None], 3, 0)) \
        .save(tmp_path / "anim.csv")
    evil = write_gltf(rig_dir / "evil.gltf", "../outside/canary.bin")
    res = isolated(_view_csv_with_rig, str(tmp_path), str(evil), memory=MEMORY, timeout=60)
    assert res.kind == "error" and "folder" in res.detail, res
    assert CANARY.decode() not in res.detail
    # the same view with the well-behaved rig works and serves the rig's own bytes only
    res = isolated(_view_csv_with_rig, str(tmp_path), str(good), memory=MEMORY, timeout=60)
    assert res.kind == "ok", res
    assert _view_csv_with_rig(str(tmp_path), str(good)) == "0"  # one GLB, canary-free


def test_viewer_refuses_a_gltf_file_whose_buffer_escapes(tmp_path):
    from imurig.viewer.scene import SceneOptions, build_scene

    rig_dir, _ = layout(tmp_path)
    evil = write_gltf(rig_dir / "evil.gltf", "../outside/canary.bin")
    with pytest.raises(ImuRigError) as e:
        build_scene(_site(tmp_path), [str(evil)], SceneOptions())
    assert CANARY.decode() not in str(e.value)


def test_the_leak_detector_sees_the_canary_when_it_is_inside(tmp_path):
    """The attacks above would succeed if the loader opened the canary: the same bytes inside
    the folder load, and the written GLB carries them (so a leak would be seen)."""
    def inside(rig_dir, canary):
        (rig_dir / "inside.bin").write_bytes(canary.read_bytes())
        return "inside.bin"

    res, leaked = _attack(tmp_path, inside)
    assert res.kind == "ok", res
    assert [p.name for p in leaked] == ["anim.glb"]
