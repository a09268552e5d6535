"""The format registry: which reader reads a file, which writer writes an extension.

The model knows no file format. Each module of :mod:`imurig.io` registers its readers and
writers here with one call at its end (:meth:`Registry.add_reader`, :meth:`Registry.add_writer`,
:meth:`Registry.add_map_reader`); :func:`imurig.recording.read_recording`,
:func:`imurig.raw.read_raw`, :meth:`imurig.animation.Animation.save`, the output checks of the
commands and the help texts all ask :data:`REGISTRY`. The registry fills itself on first use by
calling the loader the package installs (``imurig/__init__.py``: importing
:mod:`imurig.io.registry`, which imports every io module), so no model module imports io.

A reader ``holds`` orientations (it returns a :class:`~imurig.recording.Recording`) or raw
signals (a :class:`~imurig.raw.RawRecording`, which :func:`imurig.recording.read_recording`
turns into orientations with the fusion registered by :mod:`imurig.io.registry`). It claims a
file by its extension (``extensions``; None: any extension) and ``sniff(head, path)``, the
file's first :data:`HEAD_BYTES` as text; ``fallback`` readers take what no other reader of
their extensions claims; ``folders`` readers also read a folder, a glob or a list of files,
``several`` readers a list of files (several sensors of one trial).
``options`` names the keywords its ``read`` takes among :data:`READ_OPTIONS`. See
ARCHITECTURE.md for a worked example.
"""

from __future__ import annotations

import glob
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .errors import FormatError

HEAD_BYTES = 8192
#: keywords a reader may take (each reader names the ones it does in ``Reader.options``)
READ_OPTIONS = ("rate", "quat_order", "trial_prefix", "frame", "acc_unit", "gyr_unit",
                "mag_unit")
HOLDS = ("orientations", "raw")


@dataclass(frozen=True)
class Reader:
    """One input format (module docstring)."""

    name: str
    holds: str
    read: Callable
    describe: str
    extensions: tuple[str, ...] | None = None
    sniff: Callable[[str, Path], bool] | None = None
    fallback: bool = False
    folders: bool = False
    several: bool = False
    options: tuple[str, ...] = ()
    own_folders: bool = False  # reads only the folders it claims (a device app's export)

    def takes(self, ext: str) -> bool:
        return self.extensions is None or ext in self.extensions

    def claims(self, head: str, path: Path) -> bool:
        return self.sniff is None or bool(self.sniff(head, path))

    def __call__(self, src, **options):
        """Read ``src`` passing only the options this reader takes (None ones left out)."""
        kw = {k: v for k, v in options.items() if k in self.options and v is not None}
        return self.read(src, **kw)


@dataclass(frozen=True)
class Writer:
    """One output format: ``write(animation, path, **options)`` for ``extensions``."""

    name: str
    write: Callable
    extensions: tuple[str, ...]
    describe: str


class Registry:
    """Readers and writers by name and extension (module docstring)."""

    def __init__(self):
        self._readers: list[Reader] = []
        self._writers: list[Writer] = []
        self._maps: dict[str, Callable] = {}
        self.fuse: Callable | None = None
        self.loader: Callable[[], None] | None = None
        self._loaded = False
        self._lock = threading.RLock()

    # -- filling ----------------------------------------------------------------------------
    def add_reader(self, name: str, read: Callable, *, holds: str, describe: str,
                   extensions=None, sniff=None, fallback: bool = False, folders: bool = False,
                   several: bool = False, options=(), own_folders: bool = False) -> Reader:
        if holds not in HOLDS:
            raise ValueError(f"holds must be one of {HOLDS}, got {holds!r}")
        unknown = set(options) - set(READ_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reader options {sorted(unknown)}")
        ext = None if extensions is None else tuple(e.lower() for e in extensions)
        r = Reader(name=name, holds=holds, read=read, describe=describe, extensions=ext,
                   sniff=sniff, fallback=fallback, folders=folders,
                   several=several or folders, options=tuple(options),
                   own_folders=own_folders)
        for i, old in enumerate(self._readers):
            if old.name == name and old.holds == holds:
                if _origin(old.read) != _origin(read):
                    raise ValueError(f"a reader of {holds} named {name!r} is registered "
                                     f"already ({_origin(old.read)})")
                self._readers[i] = r  # the same module imported again (a reload)
                return r
        self._readers.append(r)
        return r

    def add_writer(self, name: str, write: Callable, *, extensions, describe: str) -> Writer:
        ext = tuple(e.lower() for e in extensions)
        w = Writer(name=name, write=write, extensions=ext, describe=describe)
        again = [i for i, o in enumerate(self._writers) if _origin(o.write) == _origin(write)]
        if again:  # the same module imported again (a reload)
            self._writers[again[0]] = w
            return w
        taken = [e for e in ext if any(e in o.extensions for o in self._writers)]
        if taken:
            raise ValueError(f"a writer for {', '.join(taken)} is registered already")
        self._writers.append(w)
        return w

    def add_map_reader(self, extension: str, read: Callable) -> None:
        """``read(path) -> (id -> bone, trial prefix or None)`` for sensor map files."""
        self._maps[extension.lower()] = read

    def set_fusion(self, fuse: Callable) -> None:
        """``fuse(raw, mag=...) -> Recording``: how raw readers feed ``read_recording``."""
        self.fuse = fuse

    def ready(self) -> Registry:
        """The registry, filled (the loader runs once, on first use)."""
        if not self._loaded:
            with self._lock:
                if not self._loaded and self.loader is not None:
                    self._loaded = True  # before: an io module asking while it loads
                    try:
                        self.loader()
                    except BaseException:
                        self._loaded = False
                        raise
        return self

    # -- asking -----------------------------------------------------------------------------
    def readers(self, holds: str | None = None) -> list[Reader]:
        """Registered readers (of ``holds``), claiming readers before fallbacks."""
        rs = [r for r in self.ready()._readers if holds is None or r.holds == holds]
        return [r for r in rs if not r.fallback] + [r for r in rs if r.fallback]

    def reader(self, name: str, holds: str) -> Reader:
        for r in self.readers(holds):
            if r.name == name:
                return r
        raise KeyError(name)

    def writers(self) -> list[Writer]:
        return list(self.ready()._writers)

    def writer_extensions(self) -> tuple[str, ...]:
        return tuple(e for w in self.writers() for e in w.extensions)

    def writer(self, path) -> Writer:
        """The writer for ``path``'s extension; :class:`FormatError` naming the known ones."""
        path = Path(path)
        ext = path.suffix.lower()
        for w in self.writers():
            if ext in w.extensions:
                return w
        known = self.writer_extensions()
        raise FormatError(f"cannot write {path.name}: unknown output format {ext!r}",
                          file=path, expected=self.writers_text(),
                          fix="give -o a file name ending in " + ", ".join(known))

    def map_reader(self, ext: str) -> Callable | None:
        return self.ready()._maps.get(ext.lower())

    def readers_text(self, holds: str | None = None) -> str:
        """The formats read, for help texts and "expected" lines."""
        return ", ".join(dict.fromkeys(r.describe for r in self.readers(holds)))

    def writers_text(self) -> str:
        return ", ".join(f"{w.describe} ({' '.join(w.extensions)})" for w in self.writers())

    # -- choosing a reader ------------------------------------------------------------------
    def claimants(self, src, holds: str | None = None) -> list[Reader]:
        """The readers (of ``holds``; None: of both) that claim ``src`` (a file, folder, glob
        or list), in order; a fallback only when no other reader claims the file."""
        many = is_many(src)
        listed = isinstance(src, (list, tuple))
        rs = [r for r in self.readers(holds)
              if not many or (r.several if listed else r.folders)]
        first = first_member(src, rs) if many else Path(src)
        if first is None:  # an empty folder or a glob that matches nothing
            return []
        if first.is_dir():  # a list of folders: only readers of their own folders look
            return [r for r in rs if r.own_folders and r.claims("", first)]
        ext = first.suffix.lower()
        head = read_head(first) if first.is_file() else ""
        out: list[Reader] = []
        for r in rs:
            if r.takes(ext) and not (r.fallback and out) and r.claims(head, first):
                out.append(r)
        return out

    def folder_reader(self, holds: str) -> Reader | None:
        """The first reader of ``holds`` that reads folders: it reads a folder, glob or list
        that no reader claims, and says what is wrong with it."""
        return next((r for r in self.readers(holds) if r.folders and not r.own_folders), None)


def _origin(fn) -> str:
    return f"{getattr(fn, '__module__', '?')}.{getattr(fn, '__qualname__', repr(fn))}"


def is_many(src) -> bool:
    """True for a folder, a glob or a list of files (what ``folders`` readers read)."""
    if isinstance(src, (list, tuple)):
        return True
    p = Path(src)
    return p.is_dir() or (not p.exists() and any(ch in str(src) for ch in "*?["))


def first_member(src, readers=()) -> Path | None:
    """The file whose head stands for a folder, glob or list: the first one (sorted) with an
    extension one of ``readers`` takes, else the first one."""
    if isinstance(src, (list, tuple)):
        return Path(src[0]) if src else None
    p = Path(src)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file())
        if not files:  # a folder of folders (an x-IMU3 log: one folder per device)
            sub = sorted(f for f in p.iterdir() if f.is_dir() and not f.name.startswith("."))
            files = sorted(f for f in sub[0].iterdir() if f.is_file()) if sub else []
    else:
        files = sorted(f for f in map(Path, glob.glob(str(src))) if f.is_file())
    taken = [f for f in files if any(r.takes(f.suffix.lower()) for r in readers)]
    return (taken or files or [None])[0]


def read_head(path: Path) -> str:
    """The first :data:`HEAD_BYTES` of a file as text (UTF-16 with a byte-order mark, else
    UTF-8 with undecodable bytes replaced), for sniffing. Refuses FIFOs and devices, which
    would block or never end."""
    from .validate import regular_file

    regular_file(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(HEAD_BYTES)
    except OSError as e:
        raise FormatError(f"cannot read the file: {e.strerror}", file=path,
                          fix="check the path and its permissions") from None
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        return raw[:len(raw) // 2 * 2].decode("utf-16", errors="ignore")
    return raw.decode("utf-8", errors="replace").lstrip("\ufeff")


#: The registry every io module fills and every dispatcher asks.
REGISTRY = Registry()
