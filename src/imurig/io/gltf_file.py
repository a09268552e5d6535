"""The bytes of a glTF file and of the files it names, read as untrusted input.

* :func:`read_json` takes a .glb/.vrm (GLB container) or .gltf (JSON) file apart: the JSON
  document, parsed once (:func:`parse_json` is the one place JSON text becomes a document),
  and the GLB binary chunk.
* :func:`resolve_uri` is the one gate for the files a document references (buffers,
  images): a relative path that stays inside the document's folder, or a FormatError. Refused:
  ``..`` (also percent-encoded), absolute paths, ``file:`` and every other scheme,
  backslashes, NUL, and symlinks whose target lies outside the folder.
* :func:`buffer_bytes` reads a buffer: the GLB chunk, a ``data:`` URI or an external file that
  is a regular file (no device, FIFO or folder), at most ``byteLength`` bytes, refused when
  shorter than declared.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import stat
import struct
from pathlib import Path, PurePosixPath
from urllib.parse import unquote

from ..errors import FormatError

JSON_CHUNK, BIN_CHUNK = 0x4E4F534A, 0x004E4942
EXPORT_FIX = "re-export the character from your DCC tool as glTF 2.0 binary (.glb)"
# Characters, with every texture, are tens of MB; 1 GiB per file or buffer is far above any
# real one and keeps a hostile size from taking the machine's memory.
MAX_FILE_BYTES = 1 << 30
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")
URI_FIX = ("keep the files a .gltf uses in its folder (or below) and name them by relative "
           "paths, or export the character as .glb (everything in one file)")


def parse_json(text: str | bytes, path: Path, what: str = "glTF JSON"):
    """JSON text -> document; FormatError for anything that is not strict JSON (NaN and
    Infinity included) or nests too deep to walk."""
    try:
        return json.loads(text, parse_constant=_no_constant)
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as e:
        raise FormatError(f"{what} is not valid JSON ({getattr(e, 'msg', e)})", file=path,
                          expected="strict JSON (no NaN or Infinity)", fix=EXPORT_FIX) from None
    except RecursionError:
        raise FormatError(f"{what} nests too deeply to be a glTF document", file=path,
                          expected="a glTF 2.0 document (a few levels of objects and arrays)",
                          fix=EXPORT_FIX) from None


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def open_regular(path: Path, *, what: str, file: Path, limit: int = MAX_FILE_BYTES):
    """An open binary file object for ``path`` when it is a regular file of at most ``limit``
    bytes (never blocks on a FIFO, never reads a device)."""
    try:
        # O_NONBLOCK: opening a FIFO does not wait for a writer; fstat then refuses it
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise FormatError(f"{what}: cannot open {path.name!r} ({e.strerror or e})", file=file,
                          fix="check that the file exists and may be read") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise FormatError(f"{what}: {path.name!r} is not a regular file", file=file,
                          expected="a regular file (not a device, FIFO, socket or folder)",
                          fix=URI_FIX)
    if st.st_size > limit:
        os.close(fd)
        raise FormatError(f"{what}: {path.name!r} has {st.st_size} bytes, more than imurig "
                          f"reads ({limit})", file=file, fix=EXPORT_FIX)
    return os.fdopen(fd, "rb")


def read_file(path: Path) -> bytes:
    """The bytes of the glTF/GLB file itself (a regular file of sane size)."""
    with open_regular(path, what="the character file", file=path) as f:
        return f.read()


def read_json(path: Path) -> tuple[dict, bytes | None]:
    """(JSON document, GLB binary chunk or None) of a .glb/.vrm/.gltf file."""
    data = read_file(path)
    if data[:4] == b"glTF":
        json_bytes, blob = _split_glb(data, path)
        try:
            text = json_bytes.decode("utf-8")
        except UnicodeDecodeError:
            raise FormatError("GLB JSON chunk is not UTF-8 text", file=path,
                              fix=EXPORT_FIX) from None
        raw = parse_json(text, path, "GLB JSON chunk")
    else:
        blob, raw = None, None
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError:
            text = None
        if text is not None and text.lstrip()[:1] == "{":
            raw = parse_json(text, path)
    if not isinstance(raw, dict) or not isinstance(raw.get("asset"), dict):
        raise FormatError("not a glTF file (neither a GLB container starting with 'glTF' nor "
                          "glTF JSON with an 'asset' object)", file=path,
                          expected="a glTF 2.0 .glb, .gltf or .vrm file",
                          fix=EXPORT_FIX + ", or check that the right file was given")
    version = str(raw["asset"].get("version", ""))
    if not version.startswith("2"):
        raise FormatError(f"glTF version {version[:20] or '?'} is not supported", file=path,
                          expected="glTF 2.0", fix=EXPORT_FIX)
    return raw, blob


def _split_glb(data: bytes, path: Path) -> tuple[bytes, bytes | None]:
    """The JSON chunk and the binary chunk (if any) of a GLB container."""
    if len(data) < 20:
        raise FormatError("GLB file is truncated (shorter than its 12-byte header and first "
                          "chunk header)", file=path, fix=EXPORT_FIX)
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise FormatError(f"GLB container version {version} is not supported",
                          file=path, expected="glTF 2.0 (GLB version 2)", fix=EXPORT_FIX)
    if length > len(data):
        raise FormatError(f"GLB file is truncated: its header says {length} bytes, the file "
                          f"has {len(data)}", file=path,
                          fix="download or export the file again (it was cut short)")
    if length < len(data):
        raise FormatError(f"GLB header says {length} bytes but the file has {len(data)}",
                          file=path, expected="the header's length equal to the file size",
                          fix="download or export the file again")
    json_bytes, blob, at = None, None, 12
    while at < length:
        if at + 8 > length:
            raise FormatError(f"GLB chunk header at byte {at} is cut short", file=path,
                              fix="download or export the file again")
        n, kind = struct.unpack_from("<II", data, at)
        if at + 8 + n > length:
            raise FormatError(f"GLB chunk at byte {at} says {n} bytes: it runs past the end "
                              f"of the file ({length} bytes)", file=path,
                              fix="download or export the file again (it was cut short)")
        chunk = data[at + 8:at + 8 + n]
        if at == 12 and kind != JSON_CHUNK:
            raise FormatError("GLB file does not start with its JSON chunk", file=path,
                              fix=EXPORT_FIX)
        if kind == JSON_CHUNK and json_bytes is None:
            json_bytes = chunk
        elif kind == BIN_CHUNK and blob is None:
            blob = chunk
        at += 8 + n + (-n % 4)
    if json_bytes is None:
        raise FormatError("GLB file has no JSON chunk", file=path, fix=EXPORT_FIX)
    return json_bytes, blob


def resolve_uri(uri, folder: Path, *, where: str, file: Path) -> Path:
    """The file a relative URI names inside ``folder`` (symlinks followed), or FormatError."""
    def refuse(why: str):
        return FormatError(f"{where} {str(uri)[:200]!r} {why}", file=file,
                           expected="a relative path to a file in the glTF's folder",
                           fix=URI_FIX)

    if not isinstance(uri, str) or not uri:
        raise refuse("is not a file name")
    if _SCHEME.match(uri):
        raise refuse("is a URL (file:, http: ...); imurig reads only files in the "
                     "glTF's folder")
    rel = unquote(uri)
    if "\\" in rel or "\0" in rel or "?" in uri or "#" in uri:
        raise refuse("is not a plain relative path (backslash, NUL, query or fragment); "
                     "imurig reads only files in the glTF's folder")
    parts = PurePosixPath(rel).parts
    if rel.startswith("/") or ".." in parts:
        raise refuse("leads outside the glTF's folder")
    root = folder.resolve()
    target = (root / rel).resolve()
    if target == root:
        raise refuse("names the glTF's folder, not a file in it")
    if root not in target.parents:
        raise refuse("is a link that leads outside the glTF's folder")
    return target


def buffer_bytes(buf: dict, i: int, blob: bytes | None, path: Path) -> memoryview:
    """Buffer ``i`` (validated JSON ``buf``): exactly its ``byteLength`` bytes."""
    where, size = f"buffers[{i}]", buf["byteLength"]
    uri = buf.get("uri")
    if uri is None:
        if i != 0 or blob is None:
            raise FormatError(f"{where} has no uri and there is no GLB binary chunk for it",
                              file=path, fix=EXPORT_FIX)
        data = blob
    elif uri.startswith("data:"):
        head, sep, payload = uri.partition(",")
        # base64 makes 4 characters of 3 bytes: a payload much longer than byteLength needs is
        # refused before it is decoded
        if not sep or not head.endswith(";base64") or len(payload) > 4 * (size // 3 + 2) + 64:
            raise FormatError(f"{where}.uri: malformed data URI, or longer than byteLength "
                              f"({size}) needs", file=path,
                              expected="data:application/octet-stream;base64,<data>",
                              fix=EXPORT_FIX)
        try:
            data = base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            raise FormatError(f"{where}.uri: the data URI is not valid base64", file=path,
                              fix=EXPORT_FIX) from None
    else:
        target = resolve_uri(uri, path.parent, where=f"{where}.uri", file=path)
        with open_regular(target, what=f"{where}.uri", file=path) as f:
            data = f.read(size)  # never more than declared
    if len(data) < size:
        raise FormatError(f"{where} is truncated: {len(data)} of {size} bytes",
                          file=path, expected=f"{size} bytes (the buffer's byteLength)",
                          fix="download or export the file again")
    return memoryview(data)[:size]
