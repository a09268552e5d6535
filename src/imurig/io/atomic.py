"""Atomic output files: a write either completes or leaves the previous file as it was.

Every writer goes through :func:`atomic_path` (or :func:`atomic_open`, :func:`write_bytes`,
:func:`write_text` built on it): the data goes to a hidden temporary file in the output's own
folder (``.imurig-tmp-<random>-<name>``, same file system, so the final rename is atomic),
is flushed and fsynced, and only then ``os.replace``\\ s the output. A full disk, a file-size
limit, a permission problem or any exception while writing removes the temporary file and
raises :class:`~imurig.errors.ImuRigError` naming the output; the previous file is untouched.
A process killed mid-write (``kill -9``, power loss) leaves the previous file intact and at
most one stray hidden temporary file.

A missing output folder is created (``-o new/take.bvh`` makes ``new/``).
"""

from __future__ import annotations

import errno
import os
import stat
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..errors import ImuRigError

TMP_PREFIX = ".imurig-tmp-"
_NAME_MAX = 120  # characters of the output name kept in the temporary name


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _umask()  # read once at import: os.umask cannot be read without setting it

_FIXES = {
    errno.ENOSPC: "free space on that disk, or write to another one",
    errno.EDQUOT: "free space within your disk quota, or write to another disk",
    errno.EFBIG: "the file exceeds the size this file system or process may write: write "
                 "to another disk, or shorten the take",
    errno.EACCES: "choose a folder you may write to",
    errno.EPERM: "choose a folder you may write to",
    errno.EROFS: "the disk is read-only: write to another one",
    errno.ENOTDIR: "a part of the output path is a file, not a folder: choose another path",
    errno.EISDIR: "the output is a folder: give a file name",
    errno.ENAMETOOLONG: "choose a shorter output name",
}


def write_error(path, err: OSError) -> ImuRigError:
    """The :class:`ImuRigError` for an ``OSError`` raised while writing ``path``."""
    reason = err.strerror or type(err).__name__
    return ImuRigError(f"could not write the file: {reason}; the previous file (if any) is "
                       "unchanged", file=path,
                       fix=_FIXES.get(err.errno, "check the disk and the output path"))


def _target(path: Path) -> Path:
    """The file actually replaced: a symbolic link's target (writing through the link, as
    ``open(path, "w")`` did), else ``path``."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on folders; the rename itself is done
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; when the block ends without an exception the
    (closed) temporary file is fsynced and renamed onto ``path``. For writers that want a
    file name (Pillow, matplotlib, ffmpeg, Blender): the temporary name ends in ``path``'s own
    name, so tools that choose the format by extension choose the right one."""
    path = Path(path)
    target = _target(path)
    folder = target.parent
    if target.is_dir():
        raise ImuRigError("the output is a folder", file=path, expected="a file name",
                          fix="give -o a file name inside the folder, e.g. "
                              f"{Path(path, 'take' + (path.suffix or '.bvh'))}")
    if target.exists() and not os.access(target, os.W_OK):  # a rename would bypass it
        raise ImuRigError("the output exists and is read-only; it was left as it is",
                          file=path, fix="choose another name, or make the file writable")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=TMP_PREFIX, suffix="-" + target.name[-_NAME_MAX:],
                                        dir=folder)
    except OSError as e:
        raise write_error(path, e) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        try:
            old = os.stat(target)
            mode = stat.S_IMODE(old.st_mode)
        except FileNotFoundError:
            mode = 0o666 & ~_UMASK  # what open(path, "w") would have made
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except OSError as e:
        _remove(tmp)
        raise write_error(path, e) from None
    except BaseException:
        _remove(tmp)
        raise
    _fsync_folder(folder)


def _remove(tmp: Path) -> None:
    try:
        tmp.unlink()
    except OSError:
        pass


@contextmanager
def atomic_open(path, mode: str = "w", **kwargs):
    """``open(path, mode)`` whose result only replaces ``path`` once the block has completed
    (text modes default to UTF-8 and ``\\n`` line ends)."""
    if "b" not in mode:
        kwargs.setdefault("encoding", "utf-8")
        kwargs.setdefault("newline", "\n")
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as f:
        yield f


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns ``Path(path)``."""
    with atomic_open(path, "wb") as f:
        f.write(data)
    return Path(path)


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically; returns ``Path(path)``."""
    with atomic_open(path, "w") as f:
        f.write(text)
    return Path(path)
